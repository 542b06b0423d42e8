"""Plain-text description of an embodiment's state tensors and bodies (for ``grove envs`` and prompts)."""

from __future__ import annotations

import mujoco

from grove_rl.envs.embodiments import get_embodiment
from grove_rl.rewards.expert import EXPERT_TASKS


def describe_embodiment(name: str, max_episode_steps: int | None = None) -> str:
    """What a reward function for embodiment ``name`` can read: frames, tensors, bodies, tasks.

    ``max_episode_steps`` is the episode length to state (``None``: the embodiment's).
    """
    body = get_embodiment(name)
    max_episode_steps = body.episode_steps if max_episode_steps is None else max_episode_steps
    model = mujoco.MjModel.from_xml_path(str(body.model_path))
    dt = model.opt.timestep * body.frame_skip
    tasks = ", ".join(t.name for t in EXPERT_TASKS.values() if t.embodiment == name)
    lines = [
        f"embodiment {name}: world frame z up (gravity -z), metres, seconds; control step {dt:g} s, "
        f"episodes of at most {max_episode_steps} steps; {model.nu} actions in [-1, 1]",
        "state tensors (torch float32) for N parallel environments and the B bodies below, world frame:",
        "  state.pos (N, B, 3) body frame origin; state.quat (N, B, 4) orientation (w, x, y, z);",
        "  state.lin_vel (N, B, 3) m/s; state.ang_vel (N, B, 3) rad/s;",
        f"  state.qpos (N, {model.nq}) and state.qvel (N, {model.nv}) MuJoCo generalised coordinates;",
        "  state.index(name) -> body index; state.axis(name, k) -> (N, 3) world direction of local axis k",
        f"bodies ({len(body.body_names)}): " + ", ".join(f"{i} {b}" for i, b in enumerate(body.body_names)),
        f"expert tasks: {tasks} (default {body.default_task})",
    ]
    return "\n".join(lines)
