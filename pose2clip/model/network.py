"""Pose2CLIP: the MLP from a pose encoding to the CLIP image feature of the pose's renders.

As in the GROVE paper: encoding -> Linear 256 -> GELU -> Linear 1024 -> GELU -> Linear 512
(widths configurable; see docs/model.md). The input standardisation (training-set mean and
std of the encoding) lives in the config and is applied inside ``forward``, so callers pass
raw encodings.

Saving, loading and pushing to the Hugging Face Hub come from ``huggingface_hub``'s
``PyTorchModelHubMixin`` (``save_pretrained``, ``from_pretrained``, ``push_to_hub``, the model
card), with the file rules of ``pose2clip.model.checkpoint``: safetensors only, config.json
checked field by field, files replaced atomically.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from pose2clip.clip.factory import unit_rows
from pose2clip.formats.canonical import PoseSequence
from pose2clip.model.checkpoint import load_state, resolve_checkpoint, save_checkpoint
from pose2clip.model.config import Pose2CLIPConfig
from pose2clip.model.encodings import EncodingError, PoseMapping, encode_poses_torch
from pose2clip.model.text import ClipTextTower

PoseInput = PoseSequence | PoseMapping | np.ndarray | torch.Tensor

MODEL_CARD = """
---
{{ card_data }}
---

# Pose2CLIP

A Pose2CLIP model (GROVE, CVPR 2025): a small MLP that predicts the CLIP image feature of
renders of a body pose, from the pose alone. `config.json` names the pose encoding, the
widths, the input standardisation and the CLIP model it was distilled from.

```python
from pose2clip import Pose2CLIP
model = Pose2CLIP.from_pretrained("owner/name")  # this repo's id, or a local copy's directory
sims = model.similarity(poses, ["a person doing a handstand"])
```
"""


class Pose2CLIP(nn.Module, PyTorchModelHubMixin, library_name="pose2clip", tags=["pose2clip", "clip"],
                model_card_template=MODEL_CARD):
    """Predict (unnormalised) CLIP image features from pose encodings."""

    def __init__(self, config: Pose2CLIPConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        dim = config.input_dim
        mean = torch.zeros(dim) if config.input_mean is None else torch.tensor(config.input_mean, dtype=torch.float32)
        std = torch.ones(dim) if config.input_std is None else torch.tensor(config.input_std, dtype=torch.float32)
        self.register_buffer("input_mean", mean, persistent=False)
        self.register_buffer("input_std", std, persistent=False)
        activation = {"gelu": nn.GELU, "relu": nn.ReLU}[config.activation]
        layers: list[nn.Module] = []
        for width in config.hidden:
            layers += [nn.Linear(dim, width), activation()]
            dim = width
        layers.append(nn.Linear(dim, config.output_dim))
        self.mlp = nn.Sequential(*layers)
        self._text_tower: ClipTextTower | None = None

    def num_parameters(self) -> int:
        """The number of trainable parameters."""
        return sum(p.numel() for p in self.parameters())

    def forward(self, encodings: torch.Tensor) -> torch.Tensor:
        """Raw predicted features (N, output_dim) of raw encodings (N, input_dim)."""
        return self.mlp((encodings - self.input_mean) / self.input_std)

    def prepare(self, poses: PoseInput) -> torch.Tensor:
        """Encodings (N, input_dim) on the model's device from any accepted pose input.

        Accepts canonical poses (a PoseSequence or a mapping of pose arrays, numpy or torch, one
        or many; encoded in torch on the model's device) or already-encoded arrays (numpy or
        torch, shape (input_dim,) or (N, input_dim)).
        """
        device = self.input_mean.device
        if isinstance(poses, (PoseSequence, Mapping)):
            return encode_poses_torch(poses, self.config.encoding, device)
        x = torch.as_tensor(np.asarray(poses, np.float32) if not isinstance(poses, torch.Tensor) else poses)
        x = x.to(device=device, dtype=torch.float32)
        if x.ndim == 1:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.config.input_dim:
            raise EncodingError(
                f"poses: expected encodings of shape (N, {self.config.input_dim}) for encoding "
                f"{self.config.encoding!r}, found shape {tuple(x.shape)}"
            )
        return x

    @torch.no_grad()
    def encode(self, poses: PoseInput, batch_size: int = 1024) -> torch.Tensor:
        """Unit-normalised predicted CLIP image features (N, output_dim) of poses (see ``prepare``).

        Runs in chunks of ``batch_size`` (1024 keeps the activations in cache: about 10% faster
        on CPU than one pass over 4096 poses, measured interleaved on the 2-core CI machine).
        """
        x = self.prepare(poses)
        out = [unit_rows(self(x[i : i + batch_size])) for i in range(0, len(x), batch_size)]
        return torch.cat(out) if out else x.new_zeros((0, self.config.output_dim))

    def text_tower(self) -> ClipTextTower:
        """The open_clip text tower of the CLIP model this checkpoint was distilled from (cached)."""
        if self._text_tower is None:
            self._text_tower = ClipTextTower.load(self.config.clip_model, self.config.clip_pretrained,
                                                  self.config.clip_random_seed, self.input_mean.device)
        return self._text_tower

    @torch.no_grad()
    def similarity(self, poses: PoseInput, texts: Sequence[str] | str,
                   text_tower: ClipTextTower | None = None) -> torch.Tensor:
        """Cosine similarity (N poses, T texts) between predicted pose features and text features.

        ``text_tower`` defaults to the open_clip model named in the config (``clip_model``,
        ``clip_pretrained``).
        """
        tower = text_tower or self.text_tower()
        text = tower.encode(texts).to(self.input_mean.device)
        if text.shape[1] != self.config.output_dim:
            raise ValueError(
                f"text_tower: expected {self.config.output_dim}-D text features to match the pose features, "
                f"found {text.shape[1]}-D"
            )
        return self.encode(poses) @ text.T

    def _save_pretrained(self, save_directory: Path) -> None:
        """The mixin's hook: ``config.json`` and ``model.safetensors``, each replaced atomically."""
        save_checkpoint(save_directory, self.config, self.state_dict())

    def save_pretrained(self, save_directory: str | os.PathLike, *, config: Pose2CLIPConfig | None = None,
                        repo_id: str | None = None, push_to_hub: bool = False,
                        model_card_kwargs: dict[str, Any] | None = None, **push_to_hub_kwargs: Any) -> str | None:
        """Write ``config.json``, ``model.safetensors`` and a model card (``README.md``, kept if present).

        The arguments are ``PyTorchModelHubMixin.save_pretrained``'s: ``push_to_hub=True`` also
        uploads the directory to ``repo_id`` (default: the directory's name) and returns the
        commit URL. Unlike the mixin's, an existing ``config.json`` is never deleted first, so an
        interrupted save leaves the previous checkpoint whole. ``config`` may only restate the
        model's own configuration.
        """
        if config is not None and config != self.config:
            raise ValueError("config: a Pose2CLIP checkpoint stores the model's own configuration; "
                             "build the model from the configuration you want to save")
        directory = Path(save_directory)
        self._save_pretrained(directory)
        card = directory / "README.md"
        if not card.exists():
            self.generate_model_card(**(model_card_kwargs or {})).save(card)
        if push_to_hub:
            return self.push_to_hub(repo_id or directory.name, model_card_kwargs=model_card_kwargs,
                                    **push_to_hub_kwargs)
        return None

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path: str | os.PathLike, *, force_download: bool = False,
                        token: str | bool | None = None, cache_dir: str | os.PathLike | None = None,
                        local_files_only: bool = False, revision: str | None = None,
                        device: str | torch.device = "cpu") -> "Pose2CLIP":
        """Load a checkpoint directory or Hugging Face Hub repo id ``owner/name`` (safetensors only).

        The Hub arguments are ``hf_hub_download``'s. Overrides the mixin's, which reads
        ``config.json`` unchecked (unknown fields dropped, errors without the file) and falls back
        to pickled ``pytorch_model.bin``; here both go through ``_from_pretrained``.
        """
        return cls._from_pretrained(model_id=str(pretrained_model_name_or_path), revision=revision,
                                    cache_dir=cache_dir, force_download=force_download,
                                    local_files_only=local_files_only, token=token, device=device)

    @classmethod
    def _from_pretrained(cls, *, model_id: str, revision: str | None, cache_dir: str | os.PathLike | None,
                         force_download: bool, local_files_only: bool, token: str | bool | None,
                         device: str | torch.device = "cpu") -> "Pose2CLIP":
        """The mixin's hook: resolve the files, check the config and the tensors, load in eval mode.

        Pickle files are refused, and every problem raises CheckpointError naming the file, the
        field and what was expected.
        """
        config_path, weights_path = resolve_checkpoint(model_id, revision, cache_dir, local_files_only,
                                                       force_download, token)
        config = Pose2CLIPConfig.load(config_path)
        with torch.device("meta"):  # shapes only: nothing is allocated before the weights file agrees
            expected = {k: tuple(v.shape) for k, v in cls(config).state_dict().items()}
        state = load_state(weights_path, expected)
        model = cls(config)
        model.load_state_dict(state)
        return model.to(device).eval()
