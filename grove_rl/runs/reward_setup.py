"""From ``grove train``'s reward flags to the reward hook and the callbacks of a run.

:func:`build_reward` reads :class:`grove_rl.rewards.options.RewardArgs` and the run's
``PPOConfig`` and returns a :class:`RewardSetup`: the optimised reward (``None``: the expert
reward), the training callbacks (the reward design loop, the rollout-pose recorder) and notes
saying what was decided (printed by ``grove train``). Which parts each ``--reward`` uses:

- ``semantic``: R_V alone (Pose2CLIP, or ``--rv render``): "Pose2CLIP only", "VLM only".
- ``llm``: R_L alone, from ``--reward-code FILE`` or the LLM; with an LLM, ``--rdp`` and an R_V
  source (``--pose2clip``, or ``--rv render`` with a target), R_V is computed for the RDP's F
  but not added ("LLM only with RDP").
- ``grove``: both, R_V weighted ``--w-v``, R_L ``--w-l``; the RDP runs with an LLM unless ``--no-rdp``.

The first R_L comes from ``--reward-code`` (a refusal by the sandbox is an input error) or from
the LLM, whose refusals go back to it as feedback (``--rdp-attempts`` tries); when the LLM gives
nothing usable, ``grove`` starts on R_V alone (the RDP may bring an R_L later) and ``llm`` fails
before training (a ``ValueError``: exit 2), since R_V is not part of its total.

``--pose2clip`` names a checkpoint directory; a Hugging Face Hub id is asked for explicitly as
``hf:owner/name`` (a path that does not exist is "no such directory", never a Hub request).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch

from grove_rl.envs.batched import RewardFn
from grove_rl.envs.embodiments import pose2clip_embodiments
from grove_rl.ppo.config import PPOConfig
from grove_rl.rewards.design_loop import RewardDesignLoop, request_reward
from grove_rl.rewards.grove import GroveReward, LLMReward
from grove_rl.rewards.options import REWARDS, RewardArgs


@dataclass
class RewardSetup:
    """What a run optimises and what follows it."""

    reward: RewardFn | None
    """the optimised reward (None: the task's expert reward)"""
    callbacks: list = field(default_factory=list)
    """training callbacks (``grove_rl.ppo.train.TrainCallback``)"""
    notes: list[str] = field(default_factory=list)
    """what was decided, one line each"""


def _semantic_reward(args: RewardArgs, config: PPOConfig) -> RewardFn:
    """R_V as the flags say: Pose2CLIP or render + CLIP, towards the goal pose or the instruction."""
    from grove_rl.rewards.semantic import Pose2ClipReward, RenderClipReward, load_goal_pose

    goal = load_goal_pose(args.goal_pose) if args.goal_pose is not None else None
    if goal is None and args.instruction is None:
        raise ValueError("R_V needs a target: --instruction TEXT or --goal-pose NAME|FILE")
    if args.rv == "pose2clip":
        if args.pose2clip is None:
            raise ValueError("R_V with Pose2CLIP needs --pose2clip CKPT (or --rv render for render + CLIP)")
        if config.env not in pose2clip_embodiments():
            readable = ", ".join(pose2clip_embodiments())
            raise ValueError(f"--pose2clip: Pose2CLIP reads the 15 humanoid bodies ({readable}), "
                             f"not {config.env!r}; use --rv render for other embodiments")
        from pose2clip.model.network import Pose2CLIP

        model = Pose2CLIP.from_pretrained(_checkpoint_name(args.pose2clip))
        if goal is not None:
            return Pose2ClipReward.from_goal_pose(model, goal)
        return Pose2ClipReward.from_instruction(model, args.instruction)
    from pose2clip.render.clip_encoder import ClipImageEncoder

    encoder = ClipImageEncoder.from_options(args.clip_options(config.seed))
    kwargs = {"alpha": args.vlm_alpha, "image_size": args.render_size or encoder.input_size[0]}
    if goal is not None:
        return RenderClipReward.from_goal_pose(config.env, goal, encoder, **kwargs)
    return RenderClipReward.from_instruction(config.env, args.instruction, encoder, baseline=args.vlm_baseline, **kwargs)


#: How ``--pose2clip`` asks for a Hugging Face Hub checkpoint.
HUB_PREFIX = "hf:"


def _checkpoint_name(name: str) -> str:
    """``--pose2clip``'s value for ``from_pretrained``: an existing directory, or a Hub id as ``hf:owner/name``."""
    if name.startswith(HUB_PREFIX):
        return name[len(HUB_PREFIX):]
    if not Path(name).exists():
        raise FileNotFoundError(f"--pose2clip {name}: no such directory (a Hugging Face Hub checkpoint is asked for "
                                f"as {HUB_PREFIX}owner/name)")
    return name


def _llm_writer(args: RewardArgs):
    """The LLM client the flags and environment name, or None when no model is named anywhere."""
    import os

    from grove_rl.llm.client import ENV_MODEL, LLMConfig, RewardWriter

    if args.llm is None and not os.environ.get(ENV_MODEL):
        return None
    overrides = {"model": args.llm, "base_url": args.llm_base_url, "temperature": args.llm_temperature,
                 "timeout_s": args.llm_timeout_s, "max_attempts": args.llm_max_attempts,
                 "cache_dir": args.llm_cache_dir}
    return RewardWriter(LLMConfig.from_env(**overrides))


def sandbox_compiler(env_name: str, max_episode_steps: int | None, num_envs: int = 64):
    """``code -> compiled reward`` through the sandbox, dry-run on ``num_envs`` reset states of the embodiment
    (the training batch size, so that training calls need no second dry run)."""
    from grove_rl.factory import make_vector_env
    from grove_rl.llm.api import constants_for, reward_arguments
    from grove_rl.llm.sandbox import compile_reward

    env = make_vector_env(env_name, num_envs, max_episode_steps=max_episode_steps, nthread=0)
    env.reset(seed=0)
    sample = reward_arguments(env.body_state(), torch.zeros(num_envs, env.model.nu))
    env.close()
    constants = constants_for(env_name, max_episode_steps)
    return lambda code: compile_reward(code, constants, sample)


def build_reward(args: RewardArgs, config: PPOConfig, run_dir: Path) -> RewardSetup:
    """The reward and callbacks of a run (module docstring); one clear ``ValueError`` for flags that do not fit."""
    kind = config.reward
    if kind not in REWARDS:
        raise ValueError(f"--reward {kind!r}: expected one of {REWARDS}")
    setup = RewardSetup(None)
    if args.save_poses_every:
        from grove_rl.rollouts.poses import RolloutPoseRecorder

        if config.env not in pose2clip_embodiments():
            readable = ", ".join(pose2clip_embodiments())
            raise ValueError(f"--save-poses-every: rollout poses are humanoid15's ({readable}), "
                             f"not {config.env!r}")
        from grove_rl.llm.api import constants_for

        setup.callbacks.append(RolloutPoseRecorder(Path(run_dir) / "rollout_poses", args.save_poses_every,
                                                   config.checkpoint_every, prefix=Path(run_dir).name,
                                                   fps=1.0 / constants_for(config.env).dt))
        setup.notes.append(f"rollout poses: every {args.save_poses_every} steps to {Path(run_dir) / 'rollout_poses'}")
    given = [flag for flag, value in (("--instruction", args.instruction), ("--pose2clip", args.pose2clip),
                                      ("--goal-pose", args.goal_pose), ("--llm", args.llm),
                                      ("--reward-code", args.reward_code)) if value is not None]
    if kind == "expert":
        if given:
            raise ValueError(f"{', '.join(given)}: for the GROVE reward; add --reward grove, semantic or llm")
        return setup
    if kind == "semantic" and (args.llm is not None or args.reward_code is not None):
        raise ValueError("--llm/--reward-code: R_L is not part of --reward semantic (use --reward grove)")
    if args.rv == "render" and args.pose2clip is not None:
        raise ValueError("--pose2clip with --rv render: R_V comes from one of them; drop one")
    if args.vlm_baseline is not None and (args.rv != "render" or args.goal_pose is not None):
        raise ValueError("--vlm-baseline: VLM-RM's projection is for --rv render with a text target (--instruction), "
                         "not with --goal-pose or Pose2CLIP")

    writer = _llm_writer(args) if kind in ("grove", "llm") else None
    wants_llm = kind in ("grove", "llm")
    if wants_llm and args.instruction is None:
        raise ValueError(f"--reward {kind}: the LLM reward needs --instruction TEXT")
    if wants_llm and writer is None and args.reward_code is None:
        raise ValueError(f"--reward {kind}: R_L needs --llm MODEL (or $GROVE_LLM_MODEL) or --reward-code FILE")
    rdp = wants_llm and args.rdp and writer is not None
    r_v_source = args.pose2clip is not None or args.rv == "render"
    if kind == "llm" and not (rdp and r_v_source):
        semantic = None
    else:
        semantic = _semantic_reward(args, config)
    if rdp and semantic is None:
        setup.notes.append("RDP off: it needs R_V for F (--pose2clip CKPT, or --rv render)")
        rdp = False
    elif wants_llm and args.rdp and writer is None:
        setup.notes.append("RDP off: it needs an LLM (--llm MODEL)")

    llm = None
    start_event = None
    if wants_llm:
        from grove_rl.llm.sandbox import SandboxError

        compile_code = sandbox_compiler(config.env, config.max_episode_steps, config.num_envs)

        def ask(feedback: str | None, previous: str | None) -> str:
            return writer.generate(args.instruction, config.env, feedback, previous,
                                   max_episode_steps=config.max_episode_steps)

        ask.retries = lambda: list(writer.last_retries)  # type: ignore[attr-defined]  (read by request_reward)

        if args.reward_code is not None:
            from grove_rl.llm.client import load_reward_code

            code = load_reward_code(args.reward_code)
            try:
                llm = LLMReward(compile_code(code), code)
            except SandboxError as err:
                raise ValueError(f"--reward-code {args.reward_code}: refused by the sandbox: {err}") from None
            setup.notes.append(f"R_L: {args.reward_code}")
        else:
            llm, outcome = request_reward(ask, compile_code, None, None, args.rdp_options.attempts, (SandboxError,))
            start_event = {"event": "initial_llm_reward", "global_step": 0, "old_code": None, **outcome,
                           "in_use": "new" if llm is not None else "R_V alone"}
            if llm is None and (semantic is None or kind == "llm"):
                raise ValueError(f"--reward {kind}: the LLM gave no usable reward code ({outcome['status']}), and "
                                 "R_L is the whole reward here: " + "; ".join(outcome["reasons"]))
            setup.notes.append("R_L: from the LLM" if llm is not None else
                               f"R_L: none yet, the LLM's answers were {outcome['status']}; starting on R_V alone")
    reward = GroveReward(semantic, llm, args.weights, use_semantic=kind != "llm", kind=kind)
    if start_event is not None:
        reward.events.append(start_event)
    if rdp:
        setup.callbacks.append(RewardDesignLoop(reward, ask, compile_code, args.instruction, args.rdp_options,
                                                (SandboxError,)))
        setup.notes.append(f"RDP on: regenerate after {args.rdp_options.drops} drops of F below "
                           f"{args.rdp_options.threshold:g}, cool-down {args.rdp_options.cooldown_steps} steps")
    if semantic is not None:
        setup.notes.append(f"R_V: {semantic.__name__}, {semantic.label}" + ("" if reward.use_semantic else
                                                                            " (for F only)"))
    setup.reward = reward
    return setup


__all__ = ["RewardSetup", "build_reward", "sandbox_compiler"]
