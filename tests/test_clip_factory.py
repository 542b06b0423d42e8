"""The one open_clip factory: defaults, seeded random weights shared by both towers, the on-device
preprocessing (PIL's bicubic resize bit for bit), unit rows, and the render size from the model."""

import json

import numpy as np
import open_clip
import pytest
import torch
from PIL import Image

from pose2clip.clip.factory import load_clip, unit_rows
from pose2clip.clip.options import DEFAULT_INPUT_SIZE, DEFAULT_MODEL, DEFAULT_PRETRAINED
from pose2clip.clip.preprocess import pil_bicubic_resize, standard_transform
from pose2clip.model.text import ClipTextTower
from pose2clip.render.clip_encoder import ClipImageEncoder
from pose2clip.render.views import RenderSpec

torch.set_num_threads(1)
TINY = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 48, "layers": 1, "width": 32, "head_width": 16, "patch_size": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("clipcfg") / "tiny-factory-test.json"
    path.write_text(json.dumps(TINY))
    return str(path)


def test_defaults_are_one_model_and_its_input_size():
    assert DEFAULT_PRETRAINED in open_clip.list_pretrained_tags_by_model(DEFAULT_MODEL)
    size = open_clip.get_model_config(DEFAULT_MODEL)["vision_cfg"]["image_size"]
    assert DEFAULT_INPUT_SIZE == size
    assert RenderSpec().image_size is None and RenderSpec().sized().image_size == size
    assert RenderSpec().sized(48).image_size == 48 and RenderSpec(image_size=96).sized(48).image_size == 96


def test_random_weights_are_the_same_model_for_both_towers(tiny_config, capfd):
    clip = load_clip(tiny_config, "random", device="cpu", seed=3)
    assert "RANDOM weights" in capfd.readouterr().err
    assert clip.input_size == (48, 48) and clip.dim == 32 and clip.model_name == "tiny-factory-test"
    assert clip.provenance()["clip_random_seed"] == 3 and clip.provenance()["clip_model_config_sha256"]
    text = ClipTextTower.load("tiny-factory-test", "random", random_seed=3)
    for (name, a), (_, b) in zip(clip.model.state_dict().items(), text.model.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    image = ClipImageEncoder(clip=clip)
    assert image.model is clip.model and ClipTextTower.of(clip).model is clip.model and image.input_size == (48, 48)
    other = load_clip(tiny_config, "random", device="cpu", seed=4)
    assert not torch.equal(next(other.model.parameters()), next(clip.model.parameters()))


@pytest.mark.parametrize("size", [16, 31, 48, 64, 97, 224, 500])
def test_batched_resize_is_pils_bicubic_bit_for_bit(size):
    images = np.random.default_rng(size).integers(0, 256, (3, size, size, 3), dtype=np.uint8)
    images[:, size // 3 : size // 2] = 255  # a hard edge: the kernel's negative lobes overshoot and clip
    for out in (48, 224):
        ours = pil_bicubic_resize(torch.from_numpy(images), out).numpy()
        pil = np.stack([np.asarray(Image.fromarray(im).resize((out, out), Image.BICUBIC)) for im in images])
        assert ours.dtype == np.uint8 and np.array_equal(ours, pil), (size, out)


def test_encoder_input_of_any_square_size_is_the_models_own_transform(tiny_config):
    encoder = ClipImageEncoder(tiny_config, "random", device="cpu", autocast="none")
    assert standard_transform(encoder.preprocess).size == (48, 48)
    for size in (32, 48, 64, 200):
        images = np.random.default_rng(size).integers(0, 256, (4, size, size, 3), dtype=np.uint8)
        staged, _ = encoder._stage(images)
        assert staged.dtype == torch.uint8 and staged.shape[1:] == (48, 48, 3)  # pixels, at the input size on a CPU
        own = torch.stack([encoder.preprocess(Image.fromarray(im)) for im in images])
        assert torch.equal(encoder.model_input(staged), own), size
        assert torch.equal(encoder.model_input(torch.from_numpy(images)), own), size  # CUDA's way: resized as tensors
    wide = np.zeros((2, 40, 60, 3), np.uint8)  # not square: the model's transform, image by image
    assert encoder._stage(wide)[0].dtype == torch.float32 and encoder.encode(wide).shape == (2, 32)


def test_unit_rows_numpy_and_torch_agree_and_keep_zero_rows():
    x = np.array([[3.0, 4.0], [0.0, 0.0], [1e-20, 0.0]], np.float64)
    numpy_rows = unit_rows(x)
    assert numpy_rows.dtype == np.float64 and np.allclose(numpy_rows[0], [0.6, 0.8]) and not numpy_rows[1].any()
    assert unit_rows(x.astype(np.float32)).dtype == np.float32 and unit_rows([[2, 0]]).dtype == np.float32
    torch_rows = unit_rows(torch.from_numpy(x))
    assert isinstance(torch_rows, torch.Tensor) and np.array_equal(torch_rows.numpy(), numpy_rows)
