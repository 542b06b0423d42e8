"""The semantic reward R_V of GROVE: how much the agent's pose looks like the instruction (or a goal pose).

Two ways to compute it, both batched over the N parallel environments, both ``RewardFn``s:

- :class:`Pose2ClipReward` (GROVE's): humanoid15 state -> the checkpoint's encoding through the
  body map (:func:`grove_rl.envs.humanoid15.encode_body_state`: heading removed, the training data's
  joint map and Euler order; for the SMPL-joint encodings, ``smpl24_*`` and the GROVE authors'
  ``grove_*``, each body's rotation shared among its SMPL joints and the pelvis height scaled
  to SMPL's) -> Pose2CLIP -> cosine with a target feature, in torch on the model's device (the
  policy's), no rendering.
- :class:`RenderClipReward` (VLM-RM's and AnySkill's way, the baseline): every environment's
  state rendered by MuJoCo from the evaluation's five simulator views
  (:class:`pose2clip.render.mujoco_backend.MujocoSceneViews`, the camera following the first
  body), encoded by CLIP's image tower (:class:`pose2clip.render.clip_encoder.ClipImageEncoder`),
  mean-pooled, then the cosine with the target, or VLM-RM's goal-baseline regularised reward
  (:func:`pose2clip.eval.methods.prompts.vlm_rm_reward`, the same function the evaluation's
  ``vlm_rm`` method uses) when a baseline text is given.

The target is an instruction's CLIP text feature (through the text tower recorded in the
checkpoint, computed once) or a goal pose's feature (:func:`load_goal_pose`: a named key pose of
:mod:`pose2clip.sources.key_poses` or a canonical pose file of one frame). With a goal pose the
reward is imitation of that pose, and the whole path runs without pretrained CLIP weights.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from grove_rl.envs.body_state import BodyState
from grove_rl.envs.embodiments import get_embodiment, pose2clip_embodiments
from grove_rl.envs.humanoid15 import canonical_to_qpos, encode_body_state, shown_goal_state
from pose2clip.clip.factory import unit_rows
from pose2clip.formats.canonical import PoseSequence
from pose2clip.model.encodings import get_encoding
from pose2clip.model.network import Pose2CLIP
from pose2clip.model.text import ClipTextTower


def load_goal_pose(spec: str) -> PoseSequence:
    """The goal pose ``spec``: a key pose name (``pose2clip.sources.key_poses``) or a canonical pose file.

    A file must hold exactly one frame (the pose to imitate); an unknown name that is not a
    file either is a ``FileNotFoundError`` listing the key pose names.
    """
    from pose2clip.formats.posefile import load_pose_file
    from pose2clip.sources.key_poses import KEY_POSE_NAMES, key_pose

    if spec in KEY_POSE_NAMES:
        return key_pose(spec)
    path = Path(spec)
    if not path.is_file():
        raise FileNotFoundError(f"--goal-pose {spec}: neither a key pose ({', '.join(KEY_POSE_NAMES)}) "
                                "nor a canonical pose file")
    sequences = load_pose_file(path)
    frames = sum(len(s) for s in sequences)
    if frames != 1:
        raise ValueError(f"--goal-pose {spec}: a goal pose file holds one frame (the pose to imitate), "
                         f"found {frames} in {len(sequences)} sequence(s)")
    return next(s for s in sequences if len(s))


def _state_on(state: BodyState, device: torch.device) -> BodyState:
    """The state with its quaternions (all the encoding reads) on ``device``."""
    return state if state.quat.device == device else replace(state, quat=state.quat.to(device))


class Pose2ClipReward:
    """R_V = cos(target, Pose2CLIP(encoding of the humanoid15 state)), batched, on the model's device.

    Args:
        model: a Pose2CLIP checkpoint, any encoding (moved to ``device``).
        target: the target feature (D,), normalised here.
        label: what the target is, for logs (``'text: "raise both arms"'``, ``"pose: key/arms_raised"``).
        device: where the encoding and the MLP run (default: the model's device).
    """

    def __init__(self, model: Pose2CLIP, target: torch.Tensor, label: str = "",
                 device: str | torch.device | None = None) -> None:
        get_encoding(model.config.encoding)  # an unknown encoding fails here, before anything is built
        self.device = torch.device(device) if device is not None else model.input_mean.device
        self.model = model.to(self.device).eval()
        target = torch.as_tensor(target, dtype=torch.float32, device=self.device).reshape(-1)
        if target.shape != (model.config.output_dim,):
            raise ValueError(f"target: expected a {model.config.output_dim}-D feature for this checkpoint, "
                             f"found shape {tuple(target.shape)}")
        if not torch.isfinite(target).all() or float(target.norm()) == 0.0:
            raise ValueError("target: the target feature must be finite and non-zero")
        self.target = unit_rows(target)
        self.label = label
        self.__name__ = "pose2clip"

    @classmethod
    def from_instruction(cls, model: Pose2CLIP, instruction: str, text_tower: ClipTextTower | None = None,
                         device: str | torch.device | None = None) -> "Pose2ClipReward":
        """Target: the instruction's CLIP text feature through ``text_tower`` (default: the checkpoint's)."""
        if not instruction.strip():
            raise ValueError("--instruction: expected a sentence, found an empty one")
        tower = text_tower or model.text_tower()
        return cls(model, tower.encode(instruction)[0], f'text: "{instruction}"', device)

    @classmethod
    def from_goal_pose(cls, model: Pose2CLIP, pose: PoseSequence,
                       device: str | torch.device | None = None) -> "Pose2ClipReward":
        """Target: the Pose2CLIP feature of one canonical goal pose as humanoid15 shows it (imitation).

        The goal is fitted to the humanoid's hinges (:func:`grove_rl.envs.humanoid15.canonical_to_qpos`,
        clipped to their ranges, e.g. ``arms_raised``'s 180-degree shoulders to 160) and its
        state encoded the way every state is, so R_V is 1 exactly at the goal the humanoid can
        reach, as :meth:`RenderClipReward.from_goal_pose` renders that goal. (The canonical pose's
        own feature, out of reach, put R_V's optimum over the reachable poses elsewhere: measured
        in docs/grove_rl.md, "Learning demo".)
        """
        if len(pose) != 1:
            raise ValueError(f"goal pose: expected one frame, found {len(pose)}")
        return cls(model, model.encode(encode_body_state(shown_goal_state(pose), model.config.encoding))[0],
                   f"pose: {pose.sequence}", device)

    @torch.inference_mode()
    def features(self, state: BodyState) -> torch.Tensor:
        """Unit Pose2CLIP features (N, D) of the states' poses, on the model's device."""
        encodings = encode_body_state(_state_on(state, self.device), self.model.config.encoding)
        return unit_rows(self.model(encodings))

    def __call__(self, state: BodyState, action: torch.Tensor) -> torch.Tensor:
        """Cosine (N,) of each environment's pose feature with the target."""
        with torch.inference_mode():
            return self.features(state) @ self.target


class RenderClipReward:
    """R_V the VLM-RM / AnySkill way: render each environment, CLIP image features, compare with the target.

    Each environment's ``qpos`` is put into one MuJoCo data of the embodiment's model, the five
    simulator views of the evaluation are rendered around the first body (the camera keeps the
    world's front direction and the rig's height and distance), CLIP encodes the N x 5 images in
    batches, and the mean of each environment's unit view features is compared with the target:
    plain cosine, or VLM-RM's goal-baseline regularised reward (``baseline`` given).

    Args:
        embodiment: a registered embodiment (its MJCF is rendered; ``qpos`` must be its layout).
        encoder: the CLIP image encoder (its text tower gives text targets).
        target: the unit target feature (D,): a text's CLIP feature or a goal pose's rendered image feature.
        baseline: VLM-RM's baseline text feature (D,), or None for the plain cosine.
        alpha: VLM-RM's projection strength in [0, 1] (with ``baseline``).
        image_size: pixels per side of each view.
        platform: headless GL, ``osmesa`` or ``egl``.
        label: what the target is, for logs.
    """

    def __init__(self, embodiment: str, encoder, target: np.ndarray, baseline: np.ndarray | None = None,
                 alpha: float = 0.5, image_size: int = 224, platform: str = "osmesa", label: str = "") -> None:
        from pose2clip.render.mujoco_backend import MujocoSceneViews, select_mujoco_gl

        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha: expected a number in [0, 1], found {alpha!r}")
        select_mujoco_gl(platform)
        import mujoco

        self._mj = mujoco
        self.embodiment = get_embodiment(embodiment)
        self.model = mujoco.MjModel.from_xml_path(str(self.embodiment.model_path))
        self.data = mujoco.MjData(self.model)
        self.encoder = encoder
        self.target = unit_rows(np.asarray(target, np.float64).reshape(-1))
        self.baseline = None if baseline is None else unit_rows(np.asarray(baseline, np.float64).reshape(-1))
        self.alpha, self.label = alpha, label
        self._views = MujocoSceneViews(self.model, image_size, platform)
        self.__name__ = "render_clip"

    @staticmethod
    def text_tower(encoder) -> ClipTextTower:
        """The text tower of the encoder's own CLIP model (same weights as its image tower)."""
        return ClipTextTower.of(encoder.clip)

    @classmethod
    def from_instruction(cls, embodiment: str, instruction: str, encoder, baseline: str | None = None,
                         **kwargs) -> "RenderClipReward":
        """Target: the instruction's CLIP text feature; ``baseline`` text: VLM-RM's regularisation."""
        if not instruction.strip():
            raise ValueError("--instruction: expected a sentence, found an empty one")
        texts = [instruction] + ([baseline] if baseline is not None else [])
        features = cls.text_tower(encoder).encode(texts).cpu().numpy()
        return cls(embodiment, encoder, features[0], features[1] if baseline is not None else None,
                   label=f'text: "{instruction}"', **kwargs)

    @classmethod
    def from_goal_pose(cls, embodiment: str, pose: PoseSequence, encoder, **kwargs) -> "RenderClipReward":
        """Target: the mean unit image feature of the goal pose shown by the humanoid and rendered the same way."""
        if embodiment not in pose2clip_embodiments():
            raise ValueError(f"--goal-pose: goal poses are for {pose2clip_embodiments()}, not {embodiment!r}")
        reward = cls(embodiment, encoder, np.ones(encoder.dim), label=f"pose: {pose.sequence}", **kwargs)
        reward.target = reward.render_features(canonical_to_qpos(pose).qpos[:1])[0]
        return reward

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """RGB images (N, 5, H, W, 3) uint8 of the configurations ``qpos`` (N, nq)."""
        from pose2clip.humanoid.views import FRONT_AZIMUTH_DEG, LOOKAT

        mj, model, data = self._mj, self.model, self.data
        images = []
        for row in np.asarray(qpos, np.float64):
            data.qpos[:] = row
            mj.mj_kinematics(model, data)
            lookat = np.array([data.xpos[1, 0], data.xpos[1, 1], LOOKAT[2]])
            images.append(self._views.render(data, lookat, FRONT_AZIMUTH_DEG))
        return np.stack(images)

    def render_features(self, qpos: np.ndarray) -> np.ndarray:
        """Mean unit CLIP image features (N, D) of the five views of each configuration."""
        images = self.render(qpos)
        n, views = images.shape[:2]
        features = self.encoder.encode(images.reshape(n * views, *images.shape[2:]))
        return unit_rows(unit_rows(features.astype(np.float64)).reshape(n, views, -1).mean(axis=1))

    def __call__(self, state: BodyState, action: torch.Tensor) -> torch.Tensor:
        """R_V (N,): cosine with the target, or VLM-RM's reward with the baseline."""
        from pose2clip.eval.methods.prompts import vlm_rm_reward

        features = self.render_features(state.qpos.detach().cpu().numpy())
        if self.baseline is None:
            value = features @ self.target
        else:
            value = vlm_rm_reward(features, self.target[None], self.baseline, self.alpha)[:, 0]
        return torch.as_tensor(np.asarray(value, np.float32))

    def close(self) -> None:
        """Free the GL context."""
        self._views.close()


__all__ = ["Pose2ClipReward", "RenderClipReward", "load_goal_pose", "shown_goal_state"]
