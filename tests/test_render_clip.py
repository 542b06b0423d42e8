"""The open_clip image encoder with random-init models (no weights can be downloaded here)."""

import json

import numpy as np
import pytest
import torch

from pose2clip.render.clip_encoder import ClipImageEncoder

TINY = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 224, "layers": 1, "width": 64, "head_width": 32, "patch_size": 32},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "tiny-clip-test.json"
    path.write_text(json.dumps(TINY))
    return str(path)


def images(n, seed=0, size=224):
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


@pytest.mark.heavy
def test_vit_b_32_random_weights_warns_and_encodes(capfd):
    encoder = ClipImageEncoder("ViT-B-32", pretrained="random", batch_size=4)
    assert "RANDOM weights" in capfd.readouterr().err
    batch = images(6)
    features = encoder.encode(batch)
    assert features.shape == (6, 512) and features.dtype == np.float32
    assert np.isfinite(features).all()
    assert not np.allclose(features[0], features[1])
    # batching over 4 then 2 images gives what one image at a time gives
    singles = np.concatenate([encoder.encode(batch[i : i + 1]) for i in range(6)])
    assert np.allclose(features, singles, atol=1e-4)
    info = encoder.provenance()
    assert info["clip_model"] == "ViT-B-32" and info["clip_pretrained"] == "random" and info["feature_dim"] == 512


def test_own_preprocessing_resizes_any_image_size(tiny_config):
    encoder = ClipImageEncoder(tiny_config, pretrained="random")
    big = np.repeat(np.repeat(images(2, size=112), 2, axis=1), 2, axis=2)  # 224 px, each pixel doubled
    small = images(2, size=112)
    assert encoder.encode(small).shape == (2, 32)
    # the model's own resize maps the 112 px image close to its pixel-doubled 224 px twin
    a, b = encoder.encode(small), encoder.encode(big)
    cos = (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert (cos > 0.9).all()


def test_random_weights_are_seeded_and_local_weights_file_loads(tiny_config, tmp_path):
    a = ClipImageEncoder(tiny_config, pretrained="random", seed=3)
    b = ClipImageEncoder(tiny_config, pretrained="random", seed=3)
    c = ClipImageEncoder(tiny_config, pretrained="random", seed=4)
    batch = images(3)
    assert np.array_equal(a.encode(batch), b.encode(batch))
    assert not np.allclose(a.encode(batch), c.encode(batch))
    weights = tmp_path / "weights.pt"
    torch.save(c.model.state_dict(), weights)
    loaded = ClipImageEncoder(tiny_config, weights=str(weights))
    assert np.allclose(loaded.encode(batch), c.encode(batch), atol=1e-6)
    assert loaded.provenance()["clip_weights_sha256"] and loaded.provenance()["clip_pretrained"] == "file:weights.pt"


def test_bf16_autocast_close_to_fp32(tiny_config):
    fp32 = ClipImageEncoder(tiny_config, pretrained="random")
    bf16 = ClipImageEncoder(tiny_config, pretrained="random", autocast="bf16")
    batch = images(4)
    x, y = fp32.encode(batch), bf16.encode(batch)
    assert y.dtype == np.float32
    cos = (x * y).sum(1) / np.linalg.norm(x, axis=1) / np.linalg.norm(y, axis=1)
    assert (cos > 0.98).all()


def test_bad_model_tag_and_files_are_named(tiny_config, tmp_path):
    with pytest.raises(ValueError, match="unknown CLIP model 'ViT-Nope'"):
        ClipImageEncoder("ViT-Nope", pretrained="random")
    with pytest.raises(ValueError, match="no weights tag 'bogus'.*laion2b_s34b_b79k"):
        ClipImageEncoder("ViT-B-32", pretrained="bogus")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        ClipImageEncoder(tiny_config, weights=str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="autocast"):
        ClipImageEncoder(tiny_config, pretrained="random", autocast="fp8")
