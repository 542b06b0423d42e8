"""open_clip, loaded one way for every tower: model name, weights, device, seed -> :class:`LoadedClip`.

A model name may be an open_clip name (``open_clip.list_models()``), ``hf-hub:org/repo``,
``local-dir:PATH``, or the path of a model-config JSON file (registered with
``open_clip.add_model_config`` under the file's stem). Weights are a tag of that model
(checked against ``open_clip.list_pretrained_tags_by_model``; hub tags need internet), a local
weights file (open_clip loads it, ``weights_only``), or :data:`RANDOM`: the architecture with
weights drawn after ``torch.manual_seed(seed)`` (the features mean nothing; a loud warning says
so). Building the same name and seed twice gives the same weights, whichever tower asks.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pose2clip.clip.options import DEFAULT_MODEL, DEFAULT_PRETRAINED, RANDOM

RANDOM_WARNING = (
    "\n" + "!" * 78 + "\n"
    "!! CLIP model {model} built with RANDOM weights (--clip-pretrained random).\n"
    "!! Its features mean nothing: use them only to smoke-test the pipeline, never to train.\n"
    + "!" * 78
)


@dataclass
class LoadedClip:
    """One open_clip model with what every tower needs of it.

    Attributes:
        model: the open_clip CLIP model, in eval mode, on ``device``.
        tokenizer: its tokenizer (``open_clip.get_tokenizer``).
        preprocess: its image transform (PIL image -> tensor).
        input_size: (H, W) of the image tower's input.
        model_name: the open_clip name (a config file's stem).
        pretrained: the weights as recorded: the tag, ``file:NAME`` or ``random``.
        device: the torch device it lives on.
        seed: the seed of random weights.
        weights_sha256, config_sha256: hashes of a local weights file / model-config JSON.
    """

    model: Any
    tokenizer: Any
    preprocess: Any
    input_size: tuple[int, int]
    model_name: str
    pretrained: str
    device: str
    seed: int = 0
    weights_sha256: str | None = None
    config_sha256: str | None = None

    @property
    def dim(self) -> int:
        """Width of the shared image-text embedding."""
        return int(self.model.visual.output_dim)

    def provenance(self) -> dict:
        """What identifies the model: name, weights tag or file hash, package, width (and the seed of random weights)."""
        from importlib.metadata import version

        info = {"clip_model": self.model_name, "clip_pretrained": self.pretrained,
                "clip_package": f"open_clip_torch {version('open_clip_torch')}", "feature_dim": self.dim}
        if self.weights_sha256:
            info["clip_weights_sha256"] = self.weights_sha256
        if self.config_sha256:
            info["clip_model_config_sha256"] = self.config_sha256
        if self.pretrained == RANDOM:
            info["clip_random_seed"] = self.seed
        return info


def load_clip(model: str = DEFAULT_MODEL, pretrained: str = DEFAULT_PRETRAINED, weights: str | None = None,
              device: str | None = None, seed: int = 0) -> LoadedClip:
    """Build open_clip ``model`` with its weights on ``device`` (None: cuda when present, else cpu).

    ``weights`` (a local file) overrides ``pretrained``; ``pretrained`` is a weights tag or
    :data:`RANDOM` (seeded by ``seed``). Errors name the flag and what was expected: an unknown
    model, an unknown tag, a missing file, weights that cannot be loaded (hub tags offline).
    """
    import open_clip
    import torch

    name = resolve_model_name(model)
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    if weights is not None:
        if not Path(weights).is_file():
            raise FileNotFoundError(f"--clip-weights {weights}: no such file (expected an open_clip state dict)")
        source: str | None = str(weights)
    elif pretrained == RANDOM:
        source = None
    else:
        known = open_clip.list_pretrained_tags_by_model(name)
        if known and pretrained not in known:
            raise ValueError(f"CLIP model {name!r} has no weights tag {pretrained!r}; known tags: {known}")
        source = pretrained
    if source is None:
        torch.manual_seed(seed)  # the only state random weights depend on
    try:
        net, _, preprocess = open_clip.create_model_and_transforms(name, pretrained=source, device=device)
    except RuntimeError as exc:
        raise RuntimeError(
            f"could not load open_clip {name!r} with weights {source!r} ({exc}). Hub tags need internet; "
            "offline, pass a local file with --clip-weights PATH or use --clip-pretrained random for a smoke run"
        ) from exc
    if source is None:
        print(RANDOM_WARNING.format(model=name), file=sys.stderr, flush=True)
    size = open_clip.get_model_preprocess_cfg(net)["size"]
    return LoadedClip(
        model=net.eval(), tokenizer=open_clip.get_tokenizer(name), preprocess=preprocess,
        input_size=(size, size) if isinstance(size, int) else (int(size[0]), int(size[1])), model_name=name,
        pretrained=RANDOM if source is None else (f"file:{Path(source).name}" if weights else pretrained),
        device=device, seed=seed, weights_sha256=_sha256(weights) if weights else None,
        config_sha256=_sha256(model) if model.endswith(".json") else None)


def resolve_model_name(model: str) -> str:
    """The open_clip name of ``model``: a model-config JSON path is registered and named by its stem."""
    import open_clip

    path = Path(model)
    if path.suffix == ".json":
        if not path.is_file():
            raise FileNotFoundError(f"CLIP model config {path} not found (expected an open_clip model-config JSON)")
        open_clip.add_model_config(path)
        return path.stem
    if model not in open_clip.list_models() and not model.startswith(("hf-hub:", "local-dir:")):
        raise ValueError(f"unknown CLIP model {model!r}; see open_clip.list_models() or pass a config JSON path")
    return model


def tokenizer_of(model: str):
    """The tokenizer of ``model`` (a name or a config JSON path) without building the model."""
    import open_clip

    return open_clip.get_tokenizer(resolve_model_name(model))


def unit_rows(x):
    """Rows of ``x`` scaled to unit length, ``x / max(|x|, 1e-12)`` (an all-zero row stays zero).

    A torch tensor stays a tensor (``torch.nn.functional.normalize``, its dtype); a floating
    numpy array keeps its dtype; anything else becomes a float32 numpy array.
    """
    if type(x).__module__.startswith("torch"):
        import torch.nn.functional as F

        return F.normalize(x, dim=-1)
    x = np.asarray(x)
    if not np.issubdtype(x.dtype, np.floating):
        x = x.astype(np.float32)
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(norm, 1e-12)


def _sha256(path: str) -> str:
    from pose2clip.formats.shards import file_sha256

    return file_sha256(path)


__all__ = ["LoadedClip", "load_clip", "resolve_model_name", "tokenizer_of", "unit_rows"]
