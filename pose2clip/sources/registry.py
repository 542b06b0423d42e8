"""Registry of motion sources: a manifest names a source kind, this maps it to its loader.

Every loader has the signature ``load(path: Path, **options) -> list[PoseSequence]`` and
returns canonical sequences (``canonical.canonicalize`` already applied), with provenance
(source, sequence, frame, fps, file). It returns an empty list for a file that holds no
motion (AMASS ``shape.npz``) and raises ``PoseDataError`` for a bad file.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

from pose2clip.formats.canonical import PoseSequence

Loader = Callable[..., list[PoseSequence]]

LOADERS: dict[str, str] = {
    "amass": "pose2clip.sources.amass:load_amass",
    "motionx": "pose2clip.sources.motionx:load_motionx",
    "bvh": "pose2clip.sources.bvh:load_bvh",
    "asf_amc": "pose2clip.sources.asf_amc:load_amc",
    "poselib": "pose2clip.sources.poselib:load_poselib",
    "canonical": "pose2clip.formats.posefile:load_pose_file",
}


def get_loader(kind: str) -> Loader:
    """The loader function for a source kind; raises KeyError listing the known kinds."""
    if kind not in LOADERS:
        raise KeyError(f"unknown source kind {kind!r}; expected one of {sorted(LOADERS)}")
    module, name = LOADERS[kind].split(":")
    return getattr(importlib.import_module(module), name)


def load(kind: str, path: str | Path, **options) -> list[PoseSequence]:
    """Load one file of the given source kind into canonical sequences."""
    return get_loader(kind)(Path(path), **options)
