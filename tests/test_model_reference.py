"""The GROVE authors' released Pose2CLIP models: the restricted reader, the conversion, the CLI, hostile files.

Files are written the way the authors' were (``torch.save`` of a module whose class lives in
``__main__``, storages on a GPU device string), in both released widths (45 and 73 inputs);
see tests/reference_files.py.
"""

from __future__ import annotations

import json
import pickle
import zipfile

import pytest
import torch
from reference_files import archive_prefix, relocate, rewrite_zip, write_reference_files

from pose2clip.cli import main
from pose2clip.formats.torch_pickle import PickledModuleError, read_pickled_module
from pose2clip.model.config import Pose2CLIPConfig
from pose2clip.model.network import Pose2CLIP
from pose2clip.model.reference import REFERENCE_CLASSES, import_reference, read_reference_mlp

torch.set_num_threads(1)
HIDDEN = [256, 1024]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Authors'-layout files: the two released widths (storages moved to cuda:3 / cuda:1), hostile variants."""
    root = tmp_path_factory.mktemp("reference")
    specs = [
        {"path": str(root / "pose2clip.pth"), "input": 45, "hidden": HIDDEN, "output": 512, "seed": 0},
        {"path": str(root / "blender_model.pth"), "input": 73, "hidden": HIDDEN, "output": 512, "seed": 1},
        {"path": str(root / "width50.pth"), "input": 50, "hidden": [8, 8], "output": 4, "seed": 2},
        {"path": str(root / "bad_width.pth"), "input": 45, "hidden": [8, 16], "output": 4, "seed": 3,
         "bad_width": True},
        {"path": str(root / "system.pth"), "input": 45, "hidden": [8, 8], "output": 4, "seed": 4,
         "payload": "os.system", "marker": str(root / "pwned-system")},
        {"path": str(root / "eval.pth"), "input": 45, "hidden": [8, 8], "output": 4, "seed": 5,
         "payload": "eval", "marker": str(root / "pwned-eval")},
    ]
    write_reference_files(root, specs)
    out = {p.stem: p for p in root.glob("*.pth")}
    out["pose2clip"] = relocate(out["pose2clip"], "cuda:3")
    out["blender_model"] = relocate(out["blender_model"], "cuda:1")
    out["root"] = root
    return out


def expected(path):
    """What the writer's own model gave: inputs, outputs and its state dict (read with weights_only)."""
    return torch.load(str(path).replace("-cuda3", "").replace("-cuda1", "") + ".expected", weights_only=True)


@pytest.mark.parametrize("name,width,location", [("pose2clip", 45, "cuda:3"), ("blender_model", 73, "cuda:1")])
def test_reader_gives_the_weights_and_the_converted_checkpoint_the_outputs(files, tmp_path, name, width, location):
    path = files[name]
    mlp = read_reference_mlp(path)
    want = expected(path)
    assert mlp.input_dim == width and mlp.hidden == HIDDEN and mlp.output_dim == 512 and mlp.locations == [location]
    assert torch.equal(mlp.linears[0][0], want["layers.0.weight"])
    assert torch.equal(mlp.linears[-1][1], want["output.bias"])
    assert all(w.device.type == "cpu" and w.dtype == torch.float32 for pair in mlp.linears for w in pair)

    out, config = import_reference(path, tmp_path / "ckpt")
    model = Pose2CLIP.from_pretrained(out)
    assert model.config == config and config.activation == "relu" and config.input_mean is None
    assert config.encoding == {45: "grove_calm15_euler", 73: "grove_smpl24_euler_height"}[width]
    assert config.source["file"] == path.name and config.source["saved_on"] == location
    assert len(config.source["sha256"]) == 64 and "release" not in config.source  # not one of the released files
    with torch.no_grad():
        got = model(want["x"])
    assert (got - want["y"]).abs().max() < 1e-5  # the authors' forward pass, through this project's network
    assert model.num_parameters() == sum(v.numel() for k, v in want.items() if k not in ("x", "y"))
    saved = json.loads((out / "config.json").read_text())
    assert saved["source"]["file"] == path.name and saved["clip_pretrained"] == "laion2b_s34b_b79k"


def test_the_cli_converts_prints_and_keeps_an_existing_checkpoint(files, tmp_path, capsys):
    out = tmp_path / "ckpt"
    assert main(["import-reference", str(files["pose2clip"]), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "45 -> 256 -> 1024 -> 512, ReLU, raw inputs; encoding grove_calm15_euler" in printed and "cuda:3" in printed
    before = (out / "model.safetensors").read_bytes()
    assert main(["import-reference", str(files["blender_model"]), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert (out / "model.safetensors").read_bytes() == before  # nothing already written is touched
    assert main(["import-reference", str(files["blender_model"]), "-o", str(out), "--force"]) == 0
    assert Pose2CLIP.from_pretrained(out).config.input_dim == 73
    # --encoding names another encoding of the same width; a width that does not fit is refused
    assert main(["import-reference", str(files["pose2clip"]), "-o", str(tmp_path / "amp"), "--encoding",
                 "amp15_euler"]) == 0
    assert Pose2CLIP.from_pretrained(tmp_path / "amp").config.encoding == "amp15_euler"
    assert main(["import-reference", str(files["pose2clip"]), "-o", str(tmp_path / "no"), "--encoding",
                 "smpl24_euler_height"]) == 2
    assert "has 73 values, the model reads 45" in capsys.readouterr().err and not (tmp_path / "no").exists()


def refused(path, out, capsys, *words):
    """The CLI refuses ``path`` with one line containing ``words``, exit 2, and writes nothing."""
    assert main(["import-reference", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pose2clip import-reference: error: "), err
    for word in words:
        assert word in err, err
    assert not out.exists()


@pytest.mark.parametrize("name,global_name,marker", [("system", "posix.system", "pwned-system"),
                                                      ("eval", "__builtin__.eval", "pwned-eval")])
def test_payloads_are_refused_by_name_and_run_nothing(files, tmp_path, capsys, name, global_name, marker):
    refused(files[name], tmp_path / "out", capsys, f"refusing the global '{global_name}'", files[name].name)
    assert not (files["root"] / marker).exists()  # torch.load made it in the writer; the reader did not


def test_a_global_outside_the_list_is_refused_even_where_it_would_be_harmless(tmp_path):
    path = tmp_path / "m.pth"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("m/data.pkl", pickle.dumps(zipfile.ZipInfo, protocol=2))  # GLOBAL 'zipfile ZipInfo'
    with pytest.raises(PickledModuleError, match="refusing the global 'zipfile.ZipInfo'"):
        read_pickled_module(path, REFERENCE_CLASSES)


def test_archives_with_anything_unexpected_are_refused(files, tmp_path, capsys):
    source = files["pose2clip"]
    prefix = archive_prefix(source)
    with zipfile.ZipFile(source) as z:
        pickled = z.read(f"{prefix}/data.pkl")
    second = rewrite_zip(source, tmp_path / "second.pth", extra={f"{prefix}/extra.pkl": pickled})
    refused(second, tmp_path / "o1", capsys, f"member '{prefix}/extra.pkl'", "expected only")
    twice = rewrite_zip(source, tmp_path / "twice.pth", extra={f"{prefix}/data.pkl": pickled})
    refused(twice, tmp_path / "o2", capsys, f"member '{prefix}/data.pkl'", "twice")
    behind = rewrite_zip(source, tmp_path / "behind.pth",
                         lambda n, d: d + pickle.dumps("more", protocol=2) if n.endswith("data.pkl") else d)
    refused(behind, tmp_path / "o3", capsys, "expected one pickle", "more bytes after it")
    short = rewrite_zip(source, tmp_path / "short.pth", lambda n, d: d[:-4] if n.endswith("data/0") else d)
    refused(short, tmp_path / "o4", capsys, "data/0", "expected 11520 FloatStorage elements")
    unused = rewrite_zip(source, tmp_path / "unused.pth", extra={f"{prefix}/data/99": b"\0" * 8})
    refused(unused, tmp_path / "o5", capsys, "data/99", "only storages the pickle uses")
    packed = tmp_path / "packed.pth"
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(packed, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info.filename, src.read(info))
    refused(packed, tmp_path / "o6", capsys, "compressed")
    loose = rewrite_zip(source, tmp_path / "loose.pth", extra={"other/data.pkl": pickled})
    refused(loose, tmp_path / "o7", capsys, "one folder")
    plain = tmp_path / "plain.pth"
    plain.write_bytes(pickled)
    refused(plain, tmp_path / "o8", capsys, "expected a torch.save zip archive")


def test_wrong_shapes_are_refused(files, tmp_path, capsys):
    refused(files["bad_width"], tmp_path / "o1", capsys, "layer 1: expected 8 inputs", "found 9")
    refused(files["width50"], tmp_path / "o2", capsys, "expected [45, 73] inputs", "found 50", "--encoding")
    # a view reaching past its storage: the weight's size claims more rows than data/0 holds
    source = files["pose2clip"]
    grown = rewrite_zip(source, tmp_path / "grown.pth", lambda n, d: d.replace(b"M\x00\x01K-", b"M\x00\x02K-", 1)
                        if n.endswith("data.pkl") else d)
    refused(grown, tmp_path / "o3", capsys, "more elements than its storage")
    odd = relocate(files["width50"], "cuda 3; rm", tmp_path / "odd.pth")  # storages 'saved on' a non-device
    refused(odd, tmp_path / "o4", capsys, "expected a device string", "'cuda 3; rm'")


def test_fitted_checkpoints_keep_their_config_bytes_and_outputs(tmp_path):
    torch.manual_seed(0)
    config = Pose2CLIPConfig(encoding="amp15_euler", hidden=[16, 8], output_dim=4, input_mean=[0.1] * 45,
                             input_std=[2.0] * 45, clip_pretrained="random", clip_random_seed=1)
    model = Pose2CLIP(config)
    model.save_pretrained(tmp_path / "fit")
    text = (tmp_path / "fit" / "config.json").read_text()
    assert "source" not in json.loads(text)  # a fit's config.json is written as before the field existed
    loaded = Pose2CLIP.from_pretrained(tmp_path / "fit")
    x = torch.randn(5, 45)
    assert torch.equal(loaded(x), model(x)) and loaded.config.source is None
    bad = json.loads(text) | {"source": {"file": 3}}
    (tmp_path / "fit" / "config.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="field 'source'"):
        Pose2CLIP.from_pretrained(tmp_path / "fit")


def test_tensor_views_never_outgrow_their_storage():
    from pose2clip.formats.torch_pickle import _rebuild_tensor

    storage = torch.arange(12, dtype=torch.float32)
    assert torch.equal(_rebuild_tensor(storage, 2, (2, 3), (1, 2)), storage[2:8].reshape(3, 2).T)
    with pytest.raises(pickle.UnpicklingError, match="more elements than its storage"):
        _rebuild_tensor(storage, 0, (10**6, 10**6), (0, 0))  # a stride-0 bomb: 10^12 elements from 12
    with pytest.raises(pickle.UnpicklingError, match="reaches element 12"):
        _rebuild_tensor(storage, 1, (3, 4), (4, 1))
