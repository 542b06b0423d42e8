"""The open_clip text tower that Pose2CLIP features are compared against."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from pose2clip.clip.factory import LoadedClip, load_clip, unit_rows
from pose2clip.clip.options import RANDOM


class ClipTextTower:
    """An open_clip CLIP model's text encoder and its tokenizer.

    Args:
        model: an open_clip CLIP model (only ``encode_text`` is used).
        tokenizer: the matching open_clip tokenizer (``open_clip.get_tokenizer(name)``).
    """

    def __init__(self, model: torch.nn.Module, tokenizer) -> None:
        self.model = model.eval()
        self.tokenizer = tokenizer

    @classmethod
    def of(cls, clip: LoadedClip) -> "ClipTextTower":
        """The text tower of a loaded CLIP (the same model object as its image tower)."""
        return cls(clip.model, clip.tokenizer)

    @classmethod
    def load(cls, clip_model: str, clip_pretrained: str, random_seed: int | None = None,
             device: str | torch.device = "cpu") -> "ClipTextTower":
        """Build ``clip_model`` with the weights the shards were encoded with (:func:`pose2clip.clip.factory.load_clip`).

        ``clip_pretrained`` is as the renderer records it: an open_clip weights tag (e.g.
        ``laion2b_s34b_b79k``, fetched through huggingface_hub), a local weights file path, or
        ``"random"`` (rebuilt from ``random_seed`` exactly as the renderer built it: only useful
        for smoke runs). ``file:NAME`` (a file whose path was not recorded) cannot be resolved:
        pass the file's path instead.
        """
        if clip_pretrained == RANDOM:
            if random_seed is None:
                raise ValueError(f"clip_pretrained: random weights of {clip_model!r} need their seed, found none")
        elif clip_pretrained.startswith("file:") or not clip_pretrained:
            raise ValueError(
                f"clip_pretrained: expected a weights tag or a local file path for {clip_model!r}, found "
                f"{clip_pretrained!r}; pass ClipTextTower.load({clip_model!r}, '/path/to/weights')"
            )
        weights = clip_pretrained if clip_pretrained != RANDOM and Path(clip_pretrained).is_file() else None
        return cls.of(load_clip(clip_model, clip_pretrained, weights, str(device), random_seed or 0))

    @torch.no_grad()
    def encode(self, texts: Sequence[str] | str) -> torch.Tensor:
        """Unit-normalised text features (T, D) of the texts."""
        texts = [texts] if isinstance(texts, str) else list(texts)
        device = next(self.model.parameters()).device
        tokens = self.tokenizer(texts).to(device)
        return unit_rows(self.model.encode_text(tokens).float())
