"""Options of the render-and-encode pipeline: which encoder, which renderer, how to run.

These dataclasses are what ``pose2clip render`` exposes as flags (one field, one flag); the
pipeline and both backends read them. ``RenderSpec`` (body, renderer, image size) lives with
the renderer in :mod:`pose2clip.render.views`; ``ClipOptions`` (which CLIP) in
:mod:`pose2clip.clip.options`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Annotated, Literal

from tyro.conf import OmitArgPrefixes, arg

from pose2clip.checks import at_least
from pose2clip.clip.options import ClipOptions
from pose2clip.render.machine import REFERENCE_RENDER_S, Layout, Machine, choose_layout, reference_encode_s
from pose2clip.render.views import RenderSpec

BACKENDS = ("local", "ray")
AUTO = "auto"
#: Poses per render chunk (one encoder batch of their views) under ``--chunk-size auto``.
AUTO_CHUNK = {"cpu": 8, "cuda": 64}


class RenderError(RuntimeError):
    """A render run that cannot go on; the finished shards stay intact."""


@dataclass
class RenderOptions:
    """Options of ``render_pose_store``; the CLI flags map one to one onto these fields."""

    render: Annotated[OmitArgPrefixes[RenderSpec], arg(name="renderer")] = field(default_factory=RenderSpec)
    """body, renderer and image size"""
    clip: ClipOptions = field(default_factory=ClipOptions)
    """the CLIP image encoder"""
    workers: Annotated[int | Literal["auto"], arg(aliases=("-j",), metavar="N|auto")] = "auto"
    """render processes, one thread each (0: render in this process; auto: from the cores and stage costs)"""
    encoder_threads: Annotated[int | Literal["auto"], arg(metavar="N|auto")] = "auto"
    """CPU: chunks encoded side by side, one torch thread each (auto: one per core); CUDA: always 1"""
    shard_size: int = 1000
    """poses per shard"""
    limit: int | None = None
    """render only the first LIMIT rows of the store (None: all)"""
    chunk_size: Annotated[int | Literal["auto"], arg(metavar="N|auto")] = "auto"
    """poses per render task; the encoder batches one chunk's views at a time (auto: 8 on CPU, 64 on CUDA)"""
    backend: Literal[BACKENDS] = "local"
    """local processes, or a Ray cluster"""
    ray_address: str | None = None
    """Ray cluster address (None: start a local cluster)"""
    save_images: Annotated[str | None, arg(metavar="DIR")] = None
    """folder for one PNG contact sheet (the five views) per pose"""
    progress: bool = True
    """show a progress bar"""

    def __post_init__(self) -> None:
        for name, minimum in (("workers", 0), ("encoder_threads", 1), ("chunk_size", 1)):
            if getattr(self, name) != AUTO:
                at_least(self, minimum, name)
        at_least(self, 1, "shard_size")
        at_least(self, 1, "limit", optional=True)


def resolve_options(options: RenderOptions, machine: Machine, autocast: str, device: str) -> RenderOptions:
    """``options`` with every ``auto`` replaced by what this machine gets (docs/render.md, "Precision and cores").

    ``autocast`` and ``device`` are the encoder's resolved precision and device. The local
    backend's split comes from ``choose_layout`` with the reference stage costs; the Ray backend
    runs one actor (renderer + encoder) per core. Explicit values are kept.
    """
    cuda = device.split(":")[0] == "cuda"
    if options.backend == "ray":
        layout = Layout(machine.cores, 1)
    else:
        encode_s = 0.0 if cuda else reference_encode_s(autocast, machine.native_bf16)
        layout = choose_layout(machine.cores, REFERENCE_RENDER_S, encode_s, cuda)
    pick = {"workers": layout.render_workers, "encoder_threads": 1 if cuda else layout.encoder_threads,
            "chunk_size": AUTO_CHUNK["cuda" if cuda else "cpu"]}
    return replace(options, **{k: v for k, v in pick.items() if getattr(options, k) == AUTO})
