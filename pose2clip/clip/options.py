"""Which CLIP: the ``--clip-*`` options of every command, and the defaults, defined once.

Kept apart from the factory so that command lines read them without importing torch or open_clip.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from tyro.conf import arg

from pose2clip.checks import at_least

#: The CLIP the GROVE reference code distilled from: every command's default.
DEFAULT_MODEL = "ViT-B-32"
DEFAULT_PRETRAINED = "laion2b_s34b_b79k"
#: The default model's input size in pixels: what is rendered when no CLIP is at hand to ask
#: (``tests/test_clip_factory.py`` checks it against open_clip's config of ``DEFAULT_MODEL``).
DEFAULT_INPUT_SIZE = 224
#: The weights tag of seeded random weights (smoke runs only).
RANDOM = "random"
AUTOCAST_DTYPES = ("auto", "none", "bf16", "fp16")


def _clip_flag(name: str) -> object:
    """The flag ``--clip-NAME`` wherever ``ClipOptions`` is nested (render, eval, demo, grove train)."""
    return arg(name=f"clip_{name}", prefix_name=False)


@dataclass
class ClipOptions:
    """Which CLIP model and weights, and how its image tower runs (``pose2clip.clip.factory.load_clip``)."""

    model: Annotated[str, _clip_flag("model")] = DEFAULT_MODEL
    """open_clip model name, or the path of a model-config JSON"""
    pretrained: Annotated[str, _clip_flag("pretrained")] = DEFAULT_PRETRAINED
    """open_clip weights tag, or 'random' (seeded random weights: smoke runs only)"""
    weights: Annotated[str | None, _clip_flag("weights")] = None
    """local open_clip weights file (overrides --clip-pretrained)"""
    device: Annotated[str | None, _clip_flag("device")] = None
    """torch device (None: cuda when present, else cpu)"""
    autocast: Annotated[Literal[AUTOCAST_DTYPES], _clip_flag("autocast")] = "auto"
    """autocast dtype of the image tower (auto: fp16 on CUDA, bf16 on a CPU with native bf16, else none = fp32)"""
    batch_size: Annotated[int | None, _clip_flag("batch_size")] = None
    """images per encoder forward pass (None: 64 on CPU, 512 on CUDA)"""
    seed: Annotated[int, arg(prefix_name=False)] = 0
    """seed of the random weights of --clip-pretrained random"""

    def __post_init__(self) -> None:
        if self.batch_size is not None:
            at_least(self, 1, "batch_size")


__all__ = ["AUTOCAST_DTYPES", "ClipOptions", "DEFAULT_INPUT_SIZE", "DEFAULT_MODEL", "DEFAULT_PRETRAINED", "RANDOM"]
