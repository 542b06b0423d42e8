"""Options of the GROVE reward, the reward design loop and ``grove train``'s reward flags.

Kept apart from the reward code so that the command line reads them without importing torch,
MuJoCo or open_clip; each field's docstring is its ``--help`` text (see docs/cli.md).

``grove train --reward`` picks what is optimised; the paper's ablations are flag sets:

| ablation | flags |
|---|---|
| VLM only (render + CLIP) | ``--reward semantic --rv render --instruction TEXT`` (``--vlm-baseline TEXT``: VLM-RM's projection) |
| LLM only, without RDP | ``--reward llm --llm MODEL --instruction TEXT`` (or ``--reward-code FILE``) |
| LLM only, with RDP | ``--reward llm --llm MODEL --pose2clip CKPT --instruction TEXT`` (R_V only for F) |
| Pose2CLIP only | ``--reward semantic --pose2clip CKPT --instruction TEXT`` (or ``--goal-pose NAME``) |
| Pose2CLIP + LLM, with RDP | ``--reward grove --pose2clip CKPT --llm MODEL --instruction TEXT`` |
| Pose2CLIP + LLM, without RDP | the same with ``--no-rdp`` |
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

from tyro.conf import Suppress, arg

from pose2clip.clip.options import ClipOptions

#: What ``grove train --reward`` can optimise.
REWARDS = ("expert", "grove", "semantic", "llm")


def _flat(name: str) -> object:
    """The flag ``--NAME`` wherever the dataclass is nested."""
    return arg(name=name, prefix_name=False)


@dataclass
class GroveOptions:
    """Weights of the GROVE reward R = w_V R_V + w_L R_L + alive bonus - action cost * mean(action^2)."""

    w_v: Annotated[float, _flat("w_v")] = 1.0
    """weight of the semantic reward R_V (a cosine in [-1, 1])"""
    w_l: Annotated[float, _flat("w_l")] = 1.0
    """weight of the LLM reward R_L (its scale is the LLM's; the prompt asks for temperature-scaled terms)"""
    alive_bonus: Annotated[float, _flat("alive_bonus")] = 0.0
    """constant added every step: when a fall ends the episode and R is mostly negative, falling early pays,
    which a bonus of about 1 prevents (0 suits the held humanoid, which cannot fall)"""
    action_cost: Annotated[float, _flat("action_cost")] = 0.0
    """weight of the mean squared action (actions in [-1, 1]) subtracted every step, as MuJoCo's control
    costs: without it PPO on torque motors tends to push every joint to its limit"""

    def __post_init__(self) -> None:
        for name in ("w_v", "w_l", "alive_bonus", "action_cost"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"GroveOptions.{name}: expected a finite number, found {value!r}")
        if self.w_v < 0 or self.w_l < 0 or self.action_cost < 0:
            raise ValueError(f"GroveOptions: weights must be >= 0, found w_v={self.w_v}, w_l={self.w_l}, "
                             f"action_cost={self.action_cost}")


@dataclass
class RDPOptions:
    """When the reward design loop asks the LLM for a new R_L (``grove_rl.rewards.design_loop``)."""

    drops: Annotated[int, _flat("rdp_drops")] = 8
    """consecutive drops of F (the mean R_V over the environments, each step) that trigger a regeneration"""
    threshold: Annotated[float, _flat("rdp_threshold")] = 0.1
    """a regeneration fires only when the last F is below this"""
    cooldown_steps: Annotated[int, _flat("rdp_cooldown_steps")] = 1000
    """environment steps (the global step: N per step of N environments) after a regeneration before the next may
    fire (the new reward needs time to act)"""
    attempts: Annotated[int, _flat("rdp_attempts")] = 2
    """LLM requests per regeneration: the first, then corrections with the sandbox's refusal as feedback"""
    max_regenerations: Annotated[int, _flat("rdp_max_regenerations")] = 10
    """most regenerations in one run (bounds the LLM requests)"""

    def __post_init__(self) -> None:
        for name, low in (("drops", 1), ("attempts", 1), ("cooldown_steps", 0), ("max_regenerations", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"RDPOptions.{name}: expected an integer >= {low}, found {value!r}")
        if isinstance(self.threshold, bool) or not isinstance(self.threshold, (int, float)) \
                or not math.isfinite(self.threshold):
            raise ValueError(f"RDPOptions.threshold: expected a finite number, found {self.threshold!r}")


@dataclass
class RenderRewardClip(ClipOptions):
    """--rv render: the CLIP of the render reward (as ``pose2clip render``'s; random weights seeded by --seed)."""

    seed: Suppress[int] = 0
    """the run's --seed (set by ``RewardArgs.clip_options``)"""


@dataclass
class RewardArgs:
    """What ``grove train`` optimises besides the expert reward: the GROVE reward and its parts."""

    instruction: str | None = None
    """the skill in words ("raise both arms"): R_V's text target and the LLM's instruction"""
    pose2clip: str | None = None
    """Pose2CLIP checkpoint (a directory, or a Hugging Face Hub id as hf:owner/name; any encoding, e.g. one from
    pose2clip import-reference): R_V without rendering"""
    goal_pose: str | None = None
    """R_V's target as a pose to imitate instead of the instruction's text: a key pose name (arms_raised, ...)
    or a canonical pose file of one frame"""
    rv: Literal["pose2clip", "render"] = "pose2clip"
    """how R_V is computed: Pose2CLIP from the state, or rendering the simulator + CLIP (VLM-RM / AnySkill)"""
    vlm_baseline: str | None = None
    """--rv render: VLM-RM's baseline text ("a humanoid robot") for its goal-baseline projection (None: cosine)"""
    vlm_alpha: float = 0.5
    """--rv render: VLM-RM's projection strength alpha in [0, 1]"""
    render_size: int | None = None
    """--rv render: pixels per side of each of the five views (None: the CLIP model's input size; CLIP gets another
    size resized to its input size on the device, pixel for pixel as its own transform resizes)"""
    clip: Annotated[RenderRewardClip, arg(name="")] = field(
        default_factory=lambda: RenderRewardClip(autocast="none", batch_size=64))
    llm: str | None = None
    """LLM that writes R_L: the model name on an OpenAI-compatible server (None: $GROVE_LLM_MODEL if set);
    the key is $OPENAI_API_KEY, never a flag"""
    llm_base_url: str | None = None
    """the server's API root, e.g. http://localhost:11434/v1 (None: $OPENAI_BASE_URL, else OpenAI's)"""
    llm_temperature: float | None = None
    """sampling temperature (None: the client's default, 0.7)"""
    llm_timeout_s: float | None = None
    """seconds one LLM request may take (None: the client's default, 120)"""
    llm_max_attempts: int | None = None
    """LLM requests tried before giving up (None: the client's default, 4)"""
    llm_cache_dir: Path | None = None
    """directory of cached LLM answers (None: the client's default cache)"""
    reward_code: Path | None = None
    """R_L from a file (written by hand, or a run's reward_code.py) instead of asking the LLM first"""
    rdp: bool = True
    """run the reward design loop (needs an LLM and R_V; --no-rdp for the ablation without it)"""
    rdp_options: Annotated[RDPOptions, arg(name="")] = field(default_factory=RDPOptions)
    weights: Annotated[GroveOptions, arg(name="")] = field(default_factory=GroveOptions)
    save_poses_every: int = 0
    """save the visited poses of every environment every this many steps as canonical pose files
    (OUT/rollout_poses/; humanoid15 and humanoid15_held; 0: off)"""

    def clip_options(self, seed: int) -> ClipOptions:
        """The render reward's CLIP image encoder as ``pose2clip render`` describes one (``seed``: the run's)."""
        return replace(self.clip, seed=seed)

    def __post_init__(self) -> None:
        if not 0.0 <= self.vlm_alpha <= 1.0:
            raise ValueError(f"--vlm-alpha: expected a number in [0, 1], found {self.vlm_alpha!r}")
        if self.render_size is not None and self.render_size < 16:
            raise ValueError(f"--render-size: expected at least 16 pixels, found {self.render_size!r}")
        if self.save_poses_every < 0:
            raise ValueError(f"--save-poses-every: expected 0 (off) or a positive step count, found {self.save_poses_every}")


__all__ = ["GroveOptions", "RDPOptions", "REWARDS", "RenderRewardClip", "RewardArgs"]
