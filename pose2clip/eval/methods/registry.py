"""The registry of evaluation methods: each method module declares its :class:`MethodSpec` s, found here.

A method is one module of this package with a module-level ``METHODS`` tuple of specs (name,
place in the table, help line, builder, the shared parts it needs, the GROVE paper's published
score, its renders for the realism probe). :func:`method_specs` imports every module of the
package once and collects them, so adding a method is one new file (plus its test): the
command line's ``--methods`` (names, help, ``all``), the report's paper scores, the realism
probe and the benchmark read the registry.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from pose2clip.eval.methods.clip import SharedClip
    from pose2clip.eval.methods.hq import HQRenders
    from pose2clip.eval.methods.sim import SimRenders


class Method(Protocol):
    """A way to score poses against texts."""

    name: str

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """A (P, T) float matrix: how well each of the P canonical poses shows each of the T texts."""
        ...


@dataclass
class VlmRmSettings:
    """VLM-RM's settings (:class:`pose2clip.eval.methods.render_clip.VlmRm`)."""

    alpha: float = 0.5
    baseline: str = "a humanoid robot"
    robot_goal: bool = True


@dataclass
class MethodParts:
    """What the methods are built from and share: one CLIP, one simulator and one high-quality renderer.

    ``sim`` is needed by the four simulator methods, ``hq`` by ``hq_render``, ``checkpoint`` by
    ``pose2clip`` (each spec's ``needs``); ``shards`` is optional (``hq_render`` reads features from there).
    """

    clip: SharedClip
    sim: SimRenders | None = None
    hq: HQRenders | None = None
    checkpoint: str | Path | None = None
    shards: str | Path | None = None
    vlm_rm: VlmRmSettings | None = None


#: What each part a spec may need is, as the error of a missing one says it.
PART_NEEDS = {"sim": "the simulator renders (MethodParts.sim)", "hq": "the high-quality renders (MethodParts.hq)",
              "checkpoint": "a checkpoint: pass --pose2clip CKPT (a directory or hub id)"}


@dataclass(frozen=True)
class MethodSpec:
    """One evaluation method as the registry knows it.

    Attributes:
        name: the ``--methods`` name.
        order: its place in tables and in ``all`` (ascending).
        help: one line for ``--methods``' help.
        build: the method on the shared parts.
        needs: the :class:`MethodParts` fields it cannot run without (keys of :data:`PART_NEEDS`).
        paper_score: the matrix score the GROVE paper published for it (None: not a paper method).
        render: the name of the render its images come from (methods naming the same one share it in
            the realism probe); None for a method without images.
        probe_images: (images (P, 5, H, W, 3), true 2-D joints (P, 5, J, 2)) of its renders, for the
            realism probe; None for a method without images.
        robot_texts: whether, with these VLM-RM settings, it reads the texts rewritten with the robot subject.
    """

    name: str
    order: float
    help: str
    build: Callable[[MethodParts], Method]
    needs: tuple[str, ...] = ()
    paper_score: float | None = None
    render: str | None = None
    probe_images: Callable[[MethodParts, Mapping[str, np.ndarray]], tuple[np.ndarray, np.ndarray]] | None = None
    robot_texts: Callable[[VlmRmSettings], bool] = lambda settings: False

    def __post_init__(self) -> None:
        unknown = [n for n in self.needs if n not in PART_NEEDS]
        if unknown:
            raise ValueError(f"method {self.name!r}: needs {unknown}: expected some of {sorted(PART_NEEDS)}")


@lru_cache(maxsize=1)
def _discover() -> tuple[MethodSpec, ...]:
    """Every module's ``METHODS`` of this package, in ``order``; a repeated name is an error."""
    import pose2clip.eval.methods as package

    found: dict[str, tuple[MethodSpec, str]] = {}
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        for spec in getattr(module, "METHODS", ()):
            if spec.name in found:
                raise ValueError(f"evaluation method {spec.name!r} is declared twice: in {found[spec.name][1]} "
                                 f"and in {module.__name__}")
            found[spec.name] = (spec, module.__name__)
    return tuple(sorted((spec for spec, _ in found.values()), key=lambda s: (s.order, s.name)))


def method_specs() -> dict[str, MethodSpec]:
    """The registered methods by name, in table order."""
    return {spec.name: spec for spec in _discover()}


def method_names() -> tuple[str, ...]:
    """The registered method names, in table order."""
    return tuple(spec.name for spec in _discover())


def methods_help() -> str:
    """The ``--methods`` help: the names with their help lines, and ``all``."""
    lines = "; ".join(f"{s.name}: {s.help}" for s in _discover())
    return f"comma-separated methods, or all ({lines})"


def paper_scores() -> dict[str, float]:
    """The matrix scores GROVE (CVPR 2025) published for its methods, on its own poses and raters."""
    return {s.name: s.paper_score for s in _discover() if s.paper_score is not None}


def parse_method_names(spec: str) -> tuple[str, ...]:
    """The method names of a comma-separated list (``all``: every method), in table order.

    An unknown or repeated name is a ``ValueError`` naming it and the known names.
    """
    known = method_names()
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if names == ["all"]:
        return known
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ValueError(f"--methods: expected a comma-separated list of {', '.join(known)} (or 'all'), "
                         f"found {spec!r}" + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"--methods: each method once, found {', '.join(repeated)} more than once in {spec!r}")
    return tuple(n for n in known if n in names)


def build_method(name: str, parts: MethodParts) -> Method:
    """The method ``name`` on the shared parts (a ``ValueError`` names a part it needs and lacks)."""
    specs = method_specs()
    if name not in specs:
        raise KeyError(f"unknown method {name!r}; expected one of {', '.join(specs)}")
    spec = specs[name]
    for need in spec.needs:
        if getattr(parts, need) is None:
            raise ValueError(f"method {name!r} needs {PART_NEEDS[need]}")
    return spec.build(parts)


def probe_renders(names: Sequence[str], parts: MethodParts, poses: Mapping[str, np.ndarray],
                  probe: Callable[[np.ndarray, np.ndarray], Any]) -> dict[str, Any]:
    """``probe(images, joints_2d)`` of each named method's renders, once per distinct render."""
    specs = method_specs()
    probed: dict[str, Any] = {}
    out: dict[str, Any] = {}
    for name in names:
        spec = specs[name]
        if spec.probe_images is None:
            continue
        if spec.render not in probed:
            probed[spec.render] = probe(*spec.probe_images(parts, poses))
        out[name] = probed[spec.render]
    return out


__all__ = ["Method", "MethodParts", "MethodSpec", "PART_NEEDS", "VlmRmSettings", "build_method", "method_names",
           "method_specs", "methods_help", "paper_scores", "parse_method_names", "probe_renders"]
