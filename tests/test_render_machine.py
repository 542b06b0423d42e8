"""The choices made from the machine: native bf16, --clip-autocast auto, --workers/--encoder-threads/--chunk-size auto
(the rules docs/render.md "Precision and cores" states), and the encoder's staging (batched preprocessing, encode_stream)."""

import json

import numpy as np
import pytest
import torch
from PIL import Image

from pose2clip.clip.options import ClipOptions
from pose2clip.render.clip_encoder import ClipImageEncoder
from pose2clip.render.machine import (
    REFERENCE_ENCODE_S,
    REFERENCE_RENDER_S,
    Layout,
    Machine,
    choose_layout,
    native_bf16,
    reference_encode_s,
    resolve_autocast,
    this_machine,
)
from pose2clip.render.options import RenderOptions, resolve_options

TINY = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 64, "layers": 1, "width": 64, "head_width": 32, "patch_size": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
AVX2 = frozenset("fpu sse sse2 avx fma avx2 f16c".split())
SAPPHIRE = AVX2 | {"avx512f", "avx512bw", "avx512_bf16", "amx_bf16", "amx_tile"}


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "tiny-machine.json"
    path.write_text(json.dumps(TINY))
    return str(path)


def test_native_bf16_from_cpu_flags():
    assert not native_bf16(AVX2)
    assert not native_bf16(AVX2 | {"avx512f", "avx512bw", "avx512_vnni"})  # AVX-512 alone is not bf16
    assert native_bf16(AVX2 | {"avx512_bf16"}) and native_bf16(SAPPHIRE)
    assert native_bf16(frozenset("fp asimd bf16 i8mm".split()))  # Arm (Graviton 3, Neoverse V1) Features
    assert Machine(2, "x", SAPPHIRE, None).native_bf16 and not Machine(2, "x", AVX2, None).native_bf16


@pytest.mark.parametrize(("device", "native", "expected"), [
    ("cuda", False, "fp16"), ("cuda:1", True, "fp16"), ("cpu", True, "bf16"), ("cpu", False, "none"),
])
def test_autocast_auto_is_fp16_on_cuda_bf16_on_native_cpus_else_fp32(device, native, expected):
    assert resolve_autocast("auto", device, native) == expected


def test_explicit_autocast_is_kept():
    assert resolve_autocast("bf16", "cpu", False) == "bf16"
    assert resolve_autocast("none", "cuda", False) == "none"
    assert resolve_autocast("fp16", "cpu", True) == "fp16"


@pytest.mark.parametrize(("cores", "render_s", "encode_s", "cuda", "expected"), [
    (2, 0.045, 5 / 16, False, Layout(1, 2)),      # the 2-core CI machine, fp32: r = 0.126, 1.25*2*r/(1-r) = 0.36 -> 1
    (2, 0.045, 5 / 52, False, Layout(2, 2)),      # native bf16: r = 0.319, 1.17 -> 2
    (2, 0.045, 5 / 0.8, False, Layout(1, 2)),     # bf16 without native support: r = 0.007 -> 1
    (16, 0.045, 5 / 16, False, Layout(3, 16)),    # 2.88 -> 3
    (16, 0.045, 5 / 52, False, Layout(10, 16)),   # 9.36 -> 10
    (2, 1.0, 0.01, False, Layout(2, 2)),          # render-bound: at most one worker per core
    (4, 0.045, 0.0, False, Layout(4, 4)),         # nothing to encode: every core renders
    (1, 0.045, 5 / 16, False, Layout(1, 1)),
    (16, 0.045, 0.0, True, Layout(15, 1)),        # CUDA: every core but one renders, one thread feeds the GPU
    (1, 0.045, 0.0, True, Layout(1, 1)),
])
def test_layout_rule(cores, render_s, encode_s, cuda, expected):
    assert choose_layout(cores, render_s, encode_s, cuda) == expected


def test_layout_refuses_nonsense():
    with pytest.raises(ValueError, match="cores >= 1"):
        choose_layout(0, 0.045, 0.3, False)
    with pytest.raises(ValueError, match="positive stage costs"):
        choose_layout(2, 0.0, 0.3, False)


def test_reference_costs_by_precision():
    assert reference_encode_s("none", False) == reference_encode_s("none", True) == REFERENCE_ENCODE_S["none"]
    assert reference_encode_s("bf16", True) == REFERENCE_ENCODE_S["bf16-native"]
    assert reference_encode_s("bf16", False) == reference_encode_s("fp16", False) == REFERENCE_ENCODE_S["emulated"]
    assert REFERENCE_ENCODE_S["bf16-native"] < REFERENCE_ENCODE_S["none"] < REFERENCE_ENCODE_S["emulated"]


def test_resolve_options_fills_only_auto():
    ci = Machine(2, "AMD EPYC", AVX2, None)
    auto = resolve_options(RenderOptions(), ci, "none", "cpu")
    assert (auto.workers, auto.encoder_threads, auto.chunk_size) == (1, 2, 8)
    explicit = resolve_options(RenderOptions(workers=2, encoder_threads=1, chunk_size=3), ci, "none", "cpu")
    assert (explicit.workers, explicit.encoder_threads, explicit.chunk_size) == (2, 1, 3)
    h100 = Machine(16, "Xeon", SAPPHIRE, "NVIDIA H100")
    gpu = resolve_options(RenderOptions(), h100, "fp16", "cuda")
    assert (gpu.workers, gpu.encoder_threads, gpu.chunk_size) == (15, 1, 64)
    cpu16 = resolve_options(RenderOptions(), h100, "bf16", "cpu")
    expected = choose_layout(16, REFERENCE_RENDER_S, REFERENCE_ENCODE_S["bf16-native"], False)
    assert (cpu16.workers, cpu16.encoder_threads) == (expected.render_workers, expected.encoder_threads) == (10, 16)
    assert resolve_options(RenderOptions(backend="ray"), h100, "bf16", "cpu").workers == 16


def test_bad_explicit_counts_are_refused():
    with pytest.raises(ValueError, match="workers: expected a number >= 0"):
        RenderOptions(workers=-1)
    with pytest.raises(ValueError, match="encoder_threads: expected a number >= 1"):
        RenderOptions(encoder_threads=0)
    with pytest.raises(ValueError, match="chunk_size: expected a number >= 1"):
        RenderOptions(chunk_size=0)


def test_this_machine_describes_cores_cpu_and_gpu():
    machine = this_machine()
    assert machine.cores >= 1 and machine.cpu_model
    assert (machine.gpu is not None) == torch.cuda.is_available()
    line = machine.describe()
    assert f"{machine.cores} cores" in line and "native bf16: " in line and "GPU: " in line


def test_encoder_records_the_resolved_precision(tiny_config):
    encoder = ClipImageEncoder(tiny_config, pretrained="random")  # autocast auto
    expected = resolve_autocast("auto", encoder.device, this_machine().native_bf16)
    assert encoder.autocast == expected and encoder.provenance()["clip_autocast"] == expected != "auto"
    assert encoder.batch_size == (512 if encoder.cuda else 64)
    assert ClipImageEncoder.from_options(ClipOptions(model=tiny_config, pretrained="random", autocast="bf16")).provenance()["clip_autocast"] == "bf16"


def test_batched_preprocessing_equals_the_models_transform_bit_for_bit(tiny_config):
    encoder = ClipImageEncoder(tiny_config, pretrained="random", autocast="none")
    assert encoder._transform is not None  # open_clip's standard transform is recognised
    images = np.random.default_rng(0).integers(0, 256, (5, 64, 64, 3), dtype=np.uint8)
    staged, event = encoder._stage(images)
    assert staged.dtype == torch.uint8 and event is None  # pixels travel as uint8; normalised on the device
    fast = encoder.model_input(staged)
    slow = torch.stack([encoder.preprocess(Image.fromarray(im)) for im in images])
    assert fast.shape == slow.shape and torch.equal(fast, slow)
    other = np.random.default_rng(1).integers(0, 256, (2, 48, 48, 3), dtype=np.uint8)  # another size: the transform
    staged, _ = encoder._stage(other)
    expected = torch.stack([encoder.preprocess(Image.fromarray(im)) for im in other])
    assert torch.equal(encoder.model_input(staged), expected)


def test_encode_stream_equals_encode_and_passes_errors_on(tiny_config):
    encoder = ClipImageEncoder(tiny_config, pretrained="random", autocast="none", batch_size=3)
    rng = np.random.default_rng(2)
    arrays = [rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8) for n in (7, 0, 2)]
    streamed = list(encoder.encode_stream(iter(arrays), ahead=1))
    assert [s.shape for s in streamed] == [(7, 32), (0, 32), (2, 32)]
    for got, images in zip(streamed, arrays, strict=True):
        assert np.array_equal(got, encoder.encode(images))

    def broken():
        yield arrays[0]
        raise OSError("disk gone")

    with pytest.raises(OSError, match="disk gone"):
        list(encoder.encode_stream(broken()))
    stream = encoder.encode_stream(iter(arrays * 5), ahead=1)
    next(stream)
    stream.close()  # stopping early ends the staging thread (no hang)
