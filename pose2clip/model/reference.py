"""The GROVE authors' released Pose2CLIP models: read them safely, convert them to this project's checkpoints.

Their models (docs/model.md, "The authors' released models") are whole pickled modules
(``torch.save(model)``) of the class ``MLP`` of their training script, saved from ``__main__``:
``layers`` (a ``ModuleList`` of ``Linear``, ``ReLU``, ``Linear``, ``ReLU``) and ``output`` (a
``Linear``), raw inputs, raw outputs. :func:`read_reference_mlp` reads one with
:func:`pose2clip.formats.torch_pickle.read_pickled_module`, allowing exactly the globals those
files name, and checks the structure and every shape; :func:`import_reference` writes it as a
checkpoint (``config.json`` + ``model.safetensors``) that ``Pose2CLIP.from_pretrained`` loads,
its encoding chosen by the input width (:data:`ENCODING_BY_WIDTH`) unless named, and its
provenance in the config's ``source``.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pose2clip.formats.torch_pickle import PickledModuleError, PickledObject, read_pickled_module, stand_in
from pose2clip.model.config import Pose2CLIPConfig
from pose2clip.model.encodings import get_encoding

#: The classes the authors' files name (besides the tensor machinery of every torch.save file).
REFERENCE_CLASSES: dict[str, type[PickledObject]] = {
    name: stand_in(name) for name in (
        "__main__.MLP",
        "torch.nn.modules.container.ModuleList",
        "torch.nn.modules.linear.Linear",
        "torch.nn.modules.activation.ReLU",
    )
}
MLP, MODULE_LIST, LINEAR, RELU = REFERENCE_CLASSES.values()

#: The encoding an input width was trained with (docs/model.md gives the evidence).
ENCODING_BY_WIDTH = {45: "grove_calm15_euler", 73: "grove_smpl24_euler_height"}

#: The released files by SHA-256: where each lies in jiemingcui/GROVE-pytorch and what it is.
KNOWN_FILES: dict[str, str] = {
    "eaf11bdde41c13211ee310292441f5d47bcc233e333fa7562badb22eaaf76c9e":
        "GROVE-pytorch master:models/pose2clip.pth (45 inputs, CALM-subset Euler)",
    "88fc01ff4feef60ad3eb1af27a184738267bfc7b59b173b8d1d375383b991f0e":
        "GROVE-pytorch main:rendered/blender_model/blender_model.pth (73 inputs, 24-joint Euler + height)",
    "4dd8cabf3ab1f6e792569968e4e47077967c31f39aeee267ae9957d1a8051217":
        "GROVE-pytorch main:rendered/blender_model/calm.pth (45 inputs; input convention unconfirmed)",
    "71e9b35fc612004ec2edb43c9a1f33394cb15699fe304594fefa8b6e314b25a1":
        "GROVE-pytorch main:rendered/blender_model/hybrid.pth (73 inputs; input convention unconfirmed)",
}
#: Module attributes (besides ``_parameters``, ``_buffers``, ``_modules`` and hooks) each class may carry.
_PLAIN_ATTRIBUTES = {LINEAR: {"in_features", "out_features"}, RELU: {"inplace"}, MLP: set(), MODULE_LIST: set()}
_EMPTY_STATE = {"_buffers", "_non_persistent_buffers_set", "_backward_pre_hooks", "_backward_hooks",
                "_forward_hooks", "_forward_hooks_with_kwargs", "_forward_hooks_always_called", "_forward_pre_hooks",
                "_forward_pre_hooks_with_kwargs", "_state_dict_hooks", "_state_dict_pre_hooks",
                "_load_state_dict_pre_hooks", "_load_state_dict_post_hooks", "_is_full_backward_hook"}


@dataclass
class ReferenceMLP:
    """The layers of one of the authors' models: ``(weight (out, in), bias (out,))`` each, input first."""

    linears: list[tuple[torch.Tensor, torch.Tensor]]
    locations: list[str]
    sha256: str

    @property
    def input_dim(self) -> int:
        """The width of the input."""
        return self.linears[0][0].shape[1]

    @property
    def hidden(self) -> list[int]:
        """The hidden widths."""
        return [w.shape[0] for w, _ in self.linears[:-1]]

    @property
    def output_dim(self) -> int:
        """The width of the output."""
        return self.linears[-1][0].shape[0]

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The weights under :class:`pose2clip.model.network.Pose2CLIP`'s names (``mlp.0``, ``mlp.2``, ...)."""
        state = {}
        for i, (weight, bias) in enumerate(self.linears):
            state[f"mlp.{2 * i}.weight"], state[f"mlp.{2 * i}.bias"] = weight, bias
        return state


def _module(path: Path, where: str, obj: Any, kind: type[PickledObject]) -> dict[str, Any]:
    """The state of the stand-in ``obj``, checked to be a ``kind`` with no buffers, hooks or stray attributes."""
    if type(obj) is not kind:
        found = obj.qualname if isinstance(obj, PickledObject) else type(obj).__name__
        raise PickledModuleError(f"{path}: {where}: expected a {kind.qualname}, found {found}")
    state = getattr(obj, "state", None)
    if not isinstance(state, dict) or not isinstance(state.get("_parameters"), dict) \
            or not isinstance(state.get("_modules"), dict):
        raise PickledModuleError(f"{path}: {where}: expected a module's state (_parameters, _modules), found "
                                 f"{sorted(state) if isinstance(state, dict) else state!r}"[:300])
    stray = sorted(set(state) - _EMPTY_STATE - _PLAIN_ATTRIBUTES[kind] - {"_parameters", "_modules", "training"})
    if stray:
        raise PickledModuleError(f"{path}: {where}: unexpected attributes {stray}")
    full = sorted(k for k in _EMPTY_STATE if state.get(k))
    if full:
        raise PickledModuleError(f"{path}: {where}: expected no buffers or hooks, found {full}")
    return state


def _linear(path: Path, where: str, obj: Any) -> tuple[torch.Tensor, torch.Tensor]:
    state = _module(path, where, obj, LINEAR)
    params = state["_parameters"]
    if set(params) != {"weight", "bias"} or state["_modules"]:
        raise PickledModuleError(f"{path}: {where}: expected the parameters weight and bias, found {sorted(params)}")
    weight, bias = params["weight"], params["bias"]
    if not (isinstance(weight, torch.Tensor) and isinstance(bias, torch.Tensor)) or weight.ndim != 2 \
            or bias.shape != (weight.shape[0],) or 0 in weight.shape:
        raise PickledModuleError(f"{path}: {where}: expected weight (out, in) and bias (out,), found "
                                 f"{tuple(getattr(weight, 'shape', ()))} and {tuple(getattr(bias, 'shape', ()))}")
    if (state.get("in_features"), state.get("out_features")) != (weight.shape[1], weight.shape[0]):
        raise PickledModuleError(f"{path}: {where}: in_features/out_features {state.get('in_features')}/"
                                 f"{state.get('out_features')} disagree with its weight {tuple(weight.shape)}")
    if not (torch.isfinite(weight).all() and torch.isfinite(bias).all()):
        raise PickledModuleError(f"{path}: {where}: expected finite weights, found NaN or infinite values")
    return weight, bias


def read_reference_mlp(path: str | os.PathLike) -> ReferenceMLP:
    """Read one of the authors' pickled MLPs without running it; every structural problem is a PickledModuleError.

    Expected: an ``__main__.MLP`` whose ``layers`` alternate ``Linear`` and ``ReLU`` (at least one
    pair) and whose ``output`` is a ``Linear``, each layer's input width the previous one's output.
    """
    path = Path(path)
    archive = read_pickled_module(path, REFERENCE_CLASSES)
    root = _module(path, "the pickled object", archive.root, MLP)
    if root["_parameters"] or list(root["_modules"]) != ["layers", "output"]:
        raise PickledModuleError(f"{path}: MLP: expected the submodules ['layers', 'output'] and no parameters of "
                                 f"its own, found {list(root['_modules'])} and {list(root['_parameters'])}")
    layers = _module(path, "MLP.layers", root["_modules"]["layers"], MODULE_LIST)
    children = layers["_modules"]
    if layers["_parameters"] or list(children) != [str(i) for i in range(len(children))] \
            or len(children) < 2 or len(children) % 2:
        raise PickledModuleError(f"{path}: MLP.layers: expected Linear, ReLU pairs numbered 0, 1, ..., found "
                                 f"{list(children)}")
    linears = []
    for key, child in children.items():
        if int(key) % 2:
            _module(path, f"MLP.layers.{key}", child, RELU)
        else:
            linears.append(_linear(path, f"MLP.layers.{key}", child))
    linears.append(_linear(path, "MLP.output", root["_modules"]["output"]))
    for i in range(1, len(linears)):
        if linears[i][0].shape[1] != linears[i - 1][0].shape[0]:
            raise PickledModuleError(f"{path}: layer {i}: expected {linears[i - 1][0].shape[0]} inputs (the previous "
                                     f"layer's outputs), found {linears[i][0].shape[1]}")
    return ReferenceMLP(linears, archive.locations, _sha256(path))


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


#: The CLIP the released models were distilled from (their scripts/clip_pred.py).
REFERENCE_CLIP = ("ViT-B-32", "laion2b_s34b_b79k")


def reference_config(mlp: ReferenceMLP, path: Path, encoding: str | None = None,
                     clip: tuple[str, str, int | None] = (*REFERENCE_CLIP, None)) -> Pose2CLIPConfig:
    """The checkpoint configuration of a read model: ReLU, no standardisation, its widths, the encoding and provenance.

    ``clip``: (open_clip model, weights tag or file, random seed for ``"random"`` weights) of the
    text tower; the released files' by default.
    """
    from pose2clip import __version__

    if encoding is None:
        if mlp.input_dim not in ENCODING_BY_WIDTH:
            raise PickledModuleError(f"{path}: MLP.layers.0: expected {sorted(ENCODING_BY_WIDTH)} inputs (the "
                                     f"released widths), found {mlp.input_dim}; name the encoding with --encoding")
        encoding = ENCODING_BY_WIDTH[mlp.input_dim]
    dim = get_encoding(encoding).dim
    if dim != mlp.input_dim:
        raise PickledModuleError(f"{path}: MLP.layers.0: encoding {encoding!r} has {dim} values, the model reads "
                                 f"{mlp.input_dim}")
    source = {"file": path.name, "sha256": mlp.sha256, "format": "torch.save of a whole module (__main__.MLP)",
              "saved_on": ", ".join(mlp.locations), "converted_by": f"pose2clip {__version__} import-reference"}
    if mlp.sha256 in KNOWN_FILES:
        source["release"] = KNOWN_FILES[mlp.sha256]
    return Pose2CLIPConfig(encoding=encoding, hidden=mlp.hidden, output_dim=mlp.output_dim, activation="relu",
                           input_mean=None, input_std=None, clip_model=clip[0], clip_pretrained=clip[1],
                           clip_random_seed=clip[2], target="features", source=source)


def import_reference(path: str | os.PathLike, out: str | os.PathLike, encoding: str | None = None,
                     clip: tuple[str, str, int | None] = (*REFERENCE_CLIP, None),
                     force: bool = False) -> tuple[Path, Pose2CLIPConfig]:
    """Convert one of the authors' ``.pth`` files into the checkpoint directory ``out``; returns it and its config.

    Everything is read and checked before anything is written; an existing checkpoint at
    ``out`` is a FileExistsError unless ``force``. The written checkpoint is loaded back and
    must give the same outputs as the read weights.
    """
    from pose2clip.model.checkpoint import CONFIG_NAME, WEIGHTS_NAME
    from pose2clip.model.network import Pose2CLIP

    path, out = Path(path), Path(out)
    mlp = read_reference_mlp(path)
    config = reference_config(mlp, path, encoding, clip)
    model = Pose2CLIP(config)
    model.load_state_dict(mlp.state_dict())
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: expected a checkpoint directory to write, found a file")
    if not force and ((out / CONFIG_NAME).exists() or (out / WEIGHTS_NAME).exists()):
        raise FileExistsError(f"{out}: a checkpoint is already there; pass --force to replace it")
    model.save_pretrained(out)
    loaded = Pose2CLIP.from_pretrained(out)
    probe = torch.linspace(-math.pi, math.pi, 7 * mlp.input_dim).reshape(7, mlp.input_dim)
    with torch.no_grad():
        if not torch.equal(loaded(probe), reference_forward(mlp, probe)):
            raise RuntimeError(f"{out}: the written checkpoint does not reproduce {path}'s outputs")
    return out, config


def reference_forward(mlp: ReferenceMLP, x: torch.Tensor) -> torch.Tensor:
    """The authors' forward pass on the read weights: Linear + ReLU per hidden layer, then the output Linear."""
    for weight, bias in mlp.linears[:-1]:
        x = torch.relu(torch.nn.functional.linear(x, weight, bias))
    weight, bias = mlp.linears[-1]
    return torch.nn.functional.linear(x, weight, bias)


__all__ = ["ENCODING_BY_WIDTH", "KNOWN_FILES", "REFERENCE_CLASSES", "REFERENCE_CLIP", "ReferenceMLP",
           "import_reference", "read_reference_mlp", "reference_config", "reference_forward"]
