"""The interface an LLM-written reward is written against: one signature, the names it may use.

One owner for these facts: the prompt shows them to the LLM (``grove_rl.llm.prompt``), the
sandbox provides exactly them and nothing else (``grove_rl.llm.sandbox``), and the GROVE
reward calls the function with them (``reward_arguments``).

The function the LLM writes::

    def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
        ...
        return total, {"name": component, ...}

Every argument is a torch float32 tensor of N parallel environments in the world frame (z up,
metres, seconds, radians): ``pos (N, B, 3)``, ``quat (N, B, 4)`` (w, x, y, z), ``lin_vel (N, B, 3)``,
``ang_vel (N, B, 3)`` per body in the embodiment's order, ``qpos (N, nq)``, ``qvel (N, nv)``,
``action (N, nu)`` in [-1, 1]. It returns the total reward ``(N,)`` and a dict of its
components (each ``(N,)``), or the total alone. Constants it may read: ``BODY`` (body name ->
index along B), ``NUM_BODIES``, ``DT`` (control step in seconds) and ``EPISODE_STEPS``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from grove_rl.envs.body_state import BodyState

FUNCTION_NAME = "compute_reward"
PARAMETERS: tuple[str, ...] = ("pos", "quat", "lin_vel", "ang_vel", "qpos", "qvel", "action")

#: What each argument holds, for the prompt (``N`` environments, ``B`` bodies).
PARAMETER_DOCS: dict[str, str] = {
    "pos": "(N, B, 3) body frame origins, metres",
    "quat": "(N, B, 4) body orientations as unit quaternions (w, x, y, z)",
    "lin_vel": "(N, B, 3) linear velocities of the body frame origins, m/s",
    "ang_vel": "(N, B, 3) angular velocities of the bodies, rad/s",
    "qpos": "(N, nq) MuJoCo generalised positions",
    "qvel": "(N, nv) MuJoCo generalised velocities",
    "action": "(N, nu) the actions just applied, in [-1, 1]",
}

def template(body: str) -> str:
    """The code template shown to the LLM: the exact signature, a named temperature, the components.

    Its example term reads body ``body``, which must be one the embodiment has (the prompt names
    its first body, the root: ``pelvis``, ``torso``, ``cart``, ``base``).
    """
    return f'''def {FUNCTION_NAME}({", ".join(PARAMETERS)}):
    """Reward for the instruction, one value per environment."""
    body_height = pos[:, BODY[{body!r}], 2]
    temperature_height = 0.5  # one named temperature per transformed term
    height = torch.exp(-torch.abs(body_height - 1.0) / temperature_height)
    total = height
    return total, {{"height": height}}
'''


@dataclass(frozen=True)
class RewardConstants:
    """The constants of one embodiment that reward code may read."""

    body_index: dict[str, int]
    dt: float
    episode_steps: int

    def as_names(self) -> dict[str, object]:
        """The constants under the names the code uses."""
        return {"BODY": dict(self.body_index), "NUM_BODIES": len(self.body_index), "DT": self.dt,
                "EPISODE_STEPS": self.episode_steps}


def reward_arguments(state: BodyState, action: torch.Tensor) -> dict[str, torch.Tensor]:
    """The keyword arguments of ``compute_reward`` for a batch of states and actions."""
    return {"pos": state.pos, "quat": state.quat, "lin_vel": state.lin_vel, "ang_vel": state.ang_vel,
            "qpos": state.qpos, "qvel": state.qvel, "action": action}


def constants_for(embodiment: str, max_episode_steps: int | None = None) -> RewardConstants:
    """The reward constants of a registered embodiment (episode length: its own unless given)."""
    import mujoco

    from grove_rl.envs.embodiments import get_embodiment

    body = get_embodiment(embodiment)
    model = mujoco.MjModel.from_xml_path(str(body.model_path))
    return RewardConstants(
        body_index={name: i for i, name in enumerate(body.body_names)},
        dt=float(model.opt.timestep * body.frame_skip),
        episode_steps=body.episode_steps if max_episode_steps is None else int(max_episode_steps),
    )
