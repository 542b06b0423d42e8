"""The five render-based methods: a render of each pose, CLIP's image tower, views mean-pooled,
compared with CLIP's text tower (methods 1 to 5 of the GROVE paper's evaluation).

They share one :class:`SharedClip` and one render of each kind: the simulator render is made
once for ``sim_render``, ``image_prompt``, ``text_prompt`` and ``vlm_rm``, and its features
encoded once for the three that do not circle it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from pose2clip.clip.factory import unit_rows
from pose2clip.eval.methods.clip import SharedClip
from pose2clip.eval.methods.hq import HQRenders, shard_features
from pose2clip.eval.methods.prompts import ROBOT_SUBJECT, draw_red_circle, robot_prompt, vlm_rm_reward
from pose2clip.eval.methods.registry import MethodParts, MethodSpec, VlmRmSettings
from pose2clip.eval.methods.sim import SimRenders, pose_digest


def _sim_features(clip: SharedClip, sim: SimRenders, poses: Mapping[str, np.ndarray]) -> np.ndarray:
    return clip.cached_views("sim:" + pose_digest(poses), lambda: sim.images(poses), "simulator renders")


class SimRenderClip:
    """1. ``sim_render``: humanoid15 rendered by MuJoCo, CLIP image features mean-pooled over five
    views, cosine with each text's CLIP text feature."""

    name = "sim_render"

    def __init__(self, clip: SharedClip, sim: SimRenders) -> None:
        self.clip, self.sim = clip, sim

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """Cosine (P, T) between the pooled render features and the text features."""
        return _sim_features(self.clip, self.sim, poses) @ self.clip.encode_texts(texts).T


class ImagePromptClip:
    """2. ``image_prompt``: the simulator renders with a red circle around the figure (a visual
    prompt), then as ``sim_render``."""

    name = "image_prompt"

    def __init__(self, clip: SharedClip, sim: SimRenders) -> None:
        self.clip, self.sim = clip, sim

    def images(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """The circled renders (P, 5, H, W, 3) uint8."""
        images, boxes = self.sim.images(poses), self.sim.figure_boxes(poses)
        return np.stack([[draw_red_circle(im, box) for im, box in zip(views, view_boxes)]
                         for views, view_boxes in zip(images, boxes)]) if len(images) else images.copy()

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """Cosine (P, T) between the pooled features of the circled renders and the text features."""
        features = self.clip.cached_views("circled:" + pose_digest(poses), lambda: self.images(poses),
                                          "circled simulator renders")
        return features @ self.clip.encode_texts(texts).T


class TextPromptClip:
    """3. ``text_prompt``: the simulator renders as ``sim_render``, each text rewritten with a
    humanoid-robot subject (:func:`pose2clip.eval.methods.prompts.robot_prompt`)."""

    name = "text_prompt"

    def __init__(self, clip: SharedClip, sim: SimRenders) -> None:
        self.clip, self.sim = clip, sim

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """Cosine (P, T) between the pooled render features and the rewritten texts' features."""
        return _sim_features(self.clip, self.sim, poses) @ self.clip.encode_texts([robot_prompt(t) for t in texts]).T


class VlmRm:
    """4. ``vlm_rm``: VLM-RM's goal-baseline regularised reward
    (:func:`pose2clip.eval.methods.prompts.vlm_rm_reward`) on the simulator renders, each text
    the goal, "a humanoid robot" the baseline, alpha 0.5.

    Args:
        alpha: the projection's strength (VLM-RM's alpha), in [0, 1].
        baseline: the baseline text ``b`` (VLM-RM's humanoid experiments: "a humanoid robot").
        robot_goal: the goal ``g`` is the text rewritten with the robot subject
            (:func:`robot_prompt`), as VLM-RM wrote its goals ("a humanoid robot kneeling"
            against "a humanoid robot"): goal and baseline then differ in the pose alone, the
            line that the projection keeps. With False the text is the goal as given ("a
            person kneeling"), and the line also runs from robot to person.
    """

    name = "vlm_rm"

    def __init__(self, clip: SharedClip, sim: SimRenders, alpha: float = 0.5, baseline: str = ROBOT_SUBJECT,
                 robot_goal: bool = True) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"vlm_rm alpha: expected a number in [0, 1], found {alpha!r}")
        self.clip, self.sim = clip, sim
        self.alpha, self.baseline, self.robot_goal = alpha, baseline, robot_goal

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """Reward (P, T) of each pose's pooled render feature for each text as the goal."""
        goals = [robot_prompt(t) for t in texts] if self.robot_goal else list(texts)
        text = self.clip.encode_texts([*goals, self.baseline])
        return vlm_rm_reward(_sim_features(self.clip, self.sim, poses), text[:-1], text[-1], self.alpha)


class HQRenderClip:
    """5. ``hq_render``: the render stage's five-view mannequin renders, CLIP image features
    mean-pooled, cosine with the text features; poses already in ``shards`` take their
    ``features_mean`` from there (matched by their pose fields exactly) instead of a new encoding.

    After :meth:`similarity`, ``from_shards`` holds the (P,) mask of the poses whose features
    came from the shards (None without shards).
    """

    name = "hq_render"

    def __init__(self, clip: SharedClip, hq: HQRenders, shards: str | Path | None = None) -> None:
        self.clip, self.hq, self.shards = clip, hq, shards
        self.from_shards: np.ndarray | None = None

    def features(self, poses: Mapping[str, np.ndarray]) -> np.ndarray:
        """Unit pooled features (P, D): from the shards where found, encoded from new renders elsewhere."""
        key = "hq:" + pose_digest(poses)
        if self.shards is None:
            return self.clip.cached_views(key, lambda: self.hq.images(poses), "high-quality renders")
        looked = shard_features(self.shards, poses, self.clip, self.hq.spec)
        self.from_shards = looked.found
        out = unit_rows(looked.features)
        missing = np.flatnonzero(~looked.found)
        if len(missing):
            fresh = self.clip.cached_views(key + ":missing", lambda: self.hq.images(poses)[missing],
                                           "high-quality renders not in the shards")
            out[missing] = fresh
        return out

    def similarity(self, poses: Mapping[str, np.ndarray], texts: Sequence[str]) -> np.ndarray:
        """Cosine (P, T) between the pooled render features and the text features."""
        return self.features(poses) @ self.clip.encode_texts(texts).T


def _sim_images(parts: MethodParts, poses: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return parts.sim.images(poses), parts.sim.joints_2d(poses)


def _circled_images(parts: MethodParts, poses: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return ImagePromptClip(parts.clip, parts.sim).images(poses), parts.sim.joints_2d(poses)


def _hq_images(parts: MethodParts, poses: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    from pose2clip.eval.realism import rig_joints_2d

    return parts.hq.images(poses), rig_joints_2d(poses, parts.hq.spec.image_size)


def _vlm_rm(parts: MethodParts) -> VlmRm:
    v = parts.vlm_rm or VlmRmSettings()
    return VlmRm(parts.clip, parts.sim, v.alpha, v.baseline, v.robot_goal)


METHODS = (
    MethodSpec("sim_render", 1, "humanoid15 through MuJoCo's renderer, CLIP, five views mean-pooled",
               lambda parts: SimRenderClip(parts.clip, parts.sim), ("sim",), 0.37, "sim", _sim_images),
    MethodSpec("image_prompt", 2, "the same renders with a red circle around the figure",
               lambda parts: ImagePromptClip(parts.clip, parts.sim), ("sim",), 0.38, "circled", _circled_images),
    MethodSpec("text_prompt", 3, "the same renders, texts rewritten with a humanoid-robot subject",
               lambda parts: TextPromptClip(parts.clip, parts.sim), ("sim",), 0.38, "sim", _sim_images,
               robot_texts=lambda settings: True),
    MethodSpec("vlm_rm", 4, "VLM-RM's goal-baseline projection on the same renders (--vlm-rm-*)",
               _vlm_rm, ("sim",), 0.36, "sim", _sim_images, robot_texts=lambda settings: settings.robot_goal),
    MethodSpec("hq_render", 5, "the render stage's five-view mannequin, CLIP, mean-pooled (or its --shards)",
               lambda parts: HQRenderClip(parts.clip, parts.hq, parts.shards), ("hq",), 0.49, "hq", _hq_images),
)
