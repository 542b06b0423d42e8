"""6. ``pose2clip``: a Pose2CLIP checkpoint's predicted image features, no render."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

from pose2clip.eval.methods.clip import SharedClip
from pose2clip.eval.methods.registry import MethodSpec


class Pose2ClipMethod:
    """Cosine between Pose2CLIP's predicted CLIP image features and the text features.

    The text tower is the CLIP the checkpoint was distilled from (its ``config.json``'s
    ``clip_model``, ``clip_pretrained``, ``clip_random_seed``). When that is the shared CLIP of
    the other methods, the shared model's text tower is used (one model, one set of text
    features for every method); otherwise the checkpoint's own CLIP is loaded, and ``note``
    says that Pose2CLIP is compared through another CLIP than the render methods.

    Args:
        checkpoint: a checkpoint directory or a Hugging Face hub id (``Pose2CLIP.from_pretrained``).
        clip: the evaluation's shared CLIP.
    """

    name = "pose2clip"

    def __init__(self, checkpoint: str | os.PathLike, clip: SharedClip) -> None:
        from pose2clip.model.network import Pose2CLIP

        self.model = Pose2CLIP.from_pretrained(checkpoint).eval()
        config = self.model.config
        self.same_clip, why = clip.same_as(config.clip_model, config.clip_pretrained, config.clip_random_seed)
        if self.same_clip:
            if config.output_dim != clip.dim:
                raise ValueError(f"{checkpoint}: field 'output_dim': expected {clip.dim} (the CLIP's width), "
                                 f"found {config.output_dim}")
            self.text_tower = clip.text
            self.note = (f"the checkpoint was distilled from this run's CLIP ({config.clip_model!r} / "
                         f"{config.clip_pretrained!r}): one text tower for every method")
        else:
            self.text_tower = self.model.text_tower()
            self.note = (f"Pose2CLIP's texts go through its own CLIP, not the render methods' ({why}): "
                         "the scores are not comparable model for model")

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """Cosine (P, T) between the predicted pose features and the text features."""
        return self.model.similarity(poses, list(texts), text_tower=self.text_tower).cpu().numpy().astype(np.float32)


METHODS = (
    MethodSpec("pose2clip", 6, "a Pose2CLIP checkpoint (--pose2clip CKPT), no render",
               lambda parts: Pose2ClipMethod(parts.checkpoint, parts.clip), ("checkpoint",), 0.48),
)
