"""The Pose2CLIP model, its training and its checkpoints.

``Pose2CLIP``, ``Pose2CLIPConfig``, ``ClipTextTower`` and ``FitOptions`` are importable from
here; they load lazily so that importing the package (and the command line) does not import
torch. Training: ``from pose2clip.model.fit import fit``.
"""

from importlib import import_module

_EXPORTS = {
    "Pose2CLIP": "pose2clip.model.network",
    "Pose2CLIPConfig": "pose2clip.model.config",
    "ClipTextTower": "pose2clip.model.text",
    "FitOptions": "pose2clip.model.options",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'pose2clip.model' has no attribute {name!r}")
