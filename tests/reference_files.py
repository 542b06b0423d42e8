"""Files laid out as the GROVE authors' released Pose2CLIP models, written by the test, and hostile variants.

The authors' files are ``torch.save(model)`` of the class ``MLP`` of their training script, run as
``__main__`` (so the pickle names ``__main__.MLP``), with storages saved on a GPU (``cuda:3``).
:func:`write_reference_files` does the same: a subprocess runs :data:`WRITER` as ``__main__``;
:func:`relocate` rewrites the storages' device strings in ``data.pkl`` (no GPU here); the other
helpers build the hostile variants.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

WRITER = r'''
import json, os, sys
import torch
import torch.nn as nn


class MLP(nn.Module):  # the authors' class, as in their scripts/train_calm.py
    def __init__(self, input_dim, hidden_dims, output_dim):
        super(MLP, self).__init__()
        self.layers = nn.ModuleList()
        in_dim = input_dim
        for hidden_dim in hidden_dims:
            self.layers.append(nn.Linear(in_dim, hidden_dim))
            self.layers.append(nn.ReLU())
            in_dim = hidden_dim
        self.output = nn.Linear(in_dim, output_dim)

    def forward(self, x):
        for layer in self.layers:
            x = layer(x)
        return self.output(x)


class Payload:  # what an attacker pickles: unpickling calls call(arg)
    def __init__(self, call, arg):
        self.call, self.arg = call, arg

    def __reduce__(self):
        return (self.call, (self.arg,))


torch.set_num_threads(1)
for spec in json.load(open(sys.argv[1])):
    torch.manual_seed(spec["seed"])
    model = MLP(spec["input"], spec["hidden"], spec["output"])
    if spec.get("bad_width"):  # a layer whose input width is not the previous layer's output
        model.layers[2] = nn.Linear(spec["hidden"][0] + 1, spec["hidden"][1])
    for p in model.parameters():
        p.data.normal_(0, 0.3)
    payload = spec.get("payload")
    if payload:
        call = {"os.system": os.system, "eval": eval}[payload]
        arg = ("touch " + spec["marker"]) if payload == "os.system" else f"open({spec['marker']!r}, 'w').close()"
        model.extra = Payload(call, arg)
    torch.save(model, spec["path"])
    if payload:  # the payload is live: plain torch.load runs it (here, where __main__.MLP resolves)
        torch.load(spec["path"], weights_only=False)
        assert os.path.exists(spec["marker"]), "the payload did not run under torch.load"
        os.remove(spec["marker"])
    elif not spec.get("bad_width"):
        x = torch.randn(64, spec["input"])
        with torch.no_grad():
            y = model(x)
        torch.save({"x": x, "y": y, **model.state_dict()}, spec["path"] + ".expected")
'''


def write_reference_files(directory: Path, specs: list[dict]) -> None:
    """Run :data:`WRITER` as ``__main__`` in a subprocess for ``specs`` (path, input, hidden, output, seed, ...)."""
    script = directory / "train_calm.py"
    script.write_text(WRITER)
    spec_file = directory / "specs.json"
    spec_file.write_text(json.dumps(specs))
    done = subprocess.run([sys.executable, str(script), str(spec_file)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def rewrite_zip(path: Path, out: Path, change=None, extra: dict[str, bytes] | None = None) -> Path:
    """Copy the zip ``path`` to ``out`` member by member (stored), ``change(name, data) -> data``, then ``extra``."""
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as dst, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate names some variants want
        for info in src.infolist():
            data = src.read(info)
            dst.writestr(info.filename, change(info.filename, data) if change else data)
        for name, data in (extra or {}).items():
            dst.writestr(name, data)
    return out


def relocate(path: Path, device: str = "cuda:3", out: Path | None = None) -> Path:
    """The file with its storages' device strings rewritten in ``data.pkl`` from ``cpu`` to ``device``."""
    old = b"X\x03\x00\x00\x00cpu"  # BINUNICODE 'cpu'
    new = b"X" + len(device).to_bytes(4, "little") + device.encode()

    def change(name: str, data: bytes) -> bytes:
        if name.endswith("/data.pkl"):
            assert old in data, "expected the storages' device string 'cpu' in data.pkl"
            return data.replace(old, new)
        return data

    return rewrite_zip(path, out or path.with_name(path.stem + "-" + device.replace(":", "") + path.suffix), change)


def archive_prefix(path: Path) -> str:
    """The folder of a torch.save archive."""
    with zipfile.ZipFile(path) as z:
        return z.namelist()[0].split("/")[0]
