"""The methods of the GROVE paper's evaluation, behind one interface: poses, texts -> (P, T).

Each method module declares its methods in a ``METHODS`` tuple of
:class:`~pose2clip.eval.methods.registry.MethodSpec` (``registry.py`` finds them): the GROVE
paper's six are in ``render_clip.py`` (``sim_render``, ``image_prompt``, ``text_prompt``,
``vlm_rm``, ``hq_render``: a render, CLIP's image tower, five views mean-pooled) and
``pose2clip_model.py`` (``pose2clip``: a checkpoint, no render). The parts they share: one
open_clip model (``clip.py``, :class:`SharedClip`), the simulator render (``sim.py``), the
high-quality render (``hq.py``), the prompt baselines' image and text changes (``prompts.py``).

Importing this package imports no torch, MuJoCo or open_clip (the command line reads the
method names from it); ``METHOD_NAMES`` is the registry's names in table order.
"""

from __future__ import annotations

from pose2clip.eval.methods.registry import (
    Method,
    MethodParts,
    MethodSpec,
    VlmRmSettings,
    build_method,
    method_names,
    method_specs,
    parse_method_names,
)


def __getattr__(name: str):
    if name == "METHOD_NAMES":  # found on first use: the registry imports every method module
        return method_names()
    raise AttributeError(f"module 'pose2clip.eval.methods' has no attribute {name!r}")


__all__ = ["METHOD_NAMES", "Method", "MethodParts", "MethodSpec", "VlmRmSettings", "build_method", "method_names",
           "method_specs", "parse_method_names"]
