"""One readable PPO training loop (CleanRL style) over a batched MuJoCo env it is handed.

The caller builds the env (:func:`grove_rl.factory.make_train_env` builds the one a ``PPOConfig``
names; :func:`grove_rl.runs.train.train_from_config` builds it, trains and closes it) and owns it.
The pieces are apart: the rollout per kind of env (:mod:`grove_rl.ppo.rollout_host`,
:mod:`grove_rl.ppo.rollout_device`), the update (:mod:`grove_rl.ppo.update`) and its losses and GAE
(:mod:`grove_rl.ppo.losses`), the run directory and log (:mod:`grove_rl.ppo.run_log`).

The optimised reward is the env's hook, ``env.reward_fn(state, action) -> (N,)``, evaluated batched
on the body-state tensors inside the env step; the task's expert reward (``env.expert_fn``) is
logged alongside, whatever is optimised. Per update the run directory gets a row in ``progress.csv`` and TensorBoard
scalars under ``tb/``; the policy is saved to ``policy/`` every ``checkpoint_every`` updates and
at the end, with ``curve.png`` and ``summary.json`` (reward distance, final expert return).

A reward hook may report more (the GROVE reward does, :class:`grove_rl.rewards.grove.GroveReward`):
``term_names`` (columns added to ``progress.csv``) and ``last_terms`` (the batch means of its
terms after each call: averaged over the rollout's steps, logged per update to the CSV,
TensorBoard and ``reward_terms.jsonl``, which also keeps terms whose names change during the run,
such as an LLM reward's components); ``events`` (a list of dicts, drained into
``reward_events.jsonl`` after every update); ``describe()`` (a dict stored in ``config.json`` as
``reward_setup``); and ``llm`` (an object with ``.code``: the reward code in use at the end is
saved as ``reward_code.py``). Callbacks (:class:`TrainCallback`) see every environment step and
every update: the reward design loop (:mod:`grove_rl.rewards.design_loop`) and the rollout-pose recorder
(:mod:`grove_rl.rollouts.poses`) are callbacks.

Observation statistics are frozen while a rollout is collected, then merged with the rollout's
observations; the behaviour log-probabilities and values are recomputed with the new
statistics before the update, so the PPO ratio starts at 1. Truncated episodes bootstrap
from the value of their final observation; terminated ones (falls) do not.

Handed a :class:`grove_rl.envs.device_env.DeviceBatchedEnv` (``physics="warp"``), the
whole loop runs on its device (the Warp device, as a torch device): rollout buffer, observation
statistics, policy, GAE and update, the env's tensors fed to the policy and back without a copy to
the host per step. The host reads the update's figures once per epoch (the adaptive learning
rate's KL) and once at its end (the logged row). Callbacks, where given, get ``done`` as a host
array (one copy per step).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tqdm import tqdm

from grove_rl.envs.batched import BatchedMujocoEnv
from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.callbacks import TrainCallback
from grove_rl.ppo.checkpoint import save_policy
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.metrics import plot_training_curve, reward_distance
from grove_rl.ppo.rollout import Collector
from grove_rl.ppo.rollout_device import DeviceCollector
from grove_rl.ppo.rollout_host import HostCollector
from grove_rl.ppo.run_log import RunLog, prepare_run_dir
from grove_rl.ppo.update import ppo_update
from grove_rl.rewards.expert import ExpertTask, get_task
from grove_rl.rewards.grove import event_line

if TYPE_CHECKING:
    from grove_rl.envs.device_env import DeviceBatchedEnv

@dataclass
class TrainResult:
    """What a run produced: its directory, the per-update log rows and the summary figures."""

    run_dir: Path
    global_step: int
    history: list[dict[str, float]] = field(default_factory=list)
    reward_distance: float = math.nan
    final_expert_return: float = math.nan


def collector_for(env: BatchedMujocoEnv | DeviceBatchedEnv, config: PPOConfig) -> Collector:
    """The rollout collector of ``env``'s kind: the host one for a ``BatchedMujocoEnv``, else the device loop's."""
    return HostCollector(env, config) if isinstance(env, BatchedMujocoEnv) else DeviceCollector(env, config)


def check_env(env: BatchedMujocoEnv | DeviceBatchedEnv, config: PPOConfig) -> ExpertTask:
    """The config's expert task, once ``env`` is checked to be what ``config`` describes (embodiment, number of envs,
    physics: a ``DeviceBatchedEnv`` for "warp", a ``BatchedMujocoEnv`` for "mujoco"; the task's expert reward);
    a ``ValueError`` naming the mismatch otherwise (``config.json`` and the checkpoint record the config)."""
    kind = "mujoco" if isinstance(env, BatchedMujocoEnv) else "warp"
    found = {"env": env.embodiment.name, "num_envs": env.num_envs, "physics": kind}
    wrong = [f"{key}={value!r} (the config says {getattr(config, key)!r})" for key, value in found.items()
             if value != getattr(config, key)]
    if wrong:
        raise ValueError(f"train(): the env handed in does not fit its PPOConfig: {', '.join(wrong)}")
    task = get_task(config.task or env.embodiment.default_task, config.env)
    if env.expert_fn is not task.reward:
        raise ValueError(f"train(): the env's expert reward is not task {task.name!r}'s (the config's task)")
    return task


def train(env: BatchedMujocoEnv | DeviceBatchedEnv, config: PPOConfig, run_dir: Path, overwrite: bool = False,
          callbacks: Sequence[TrainCallback] = ()) -> TrainResult:
    """Train a policy on ``env`` with PPO and write logs, checkpoints, ``curve.png`` and ``summary.json``.

    ``env`` (built by the caller, who closes it) optimises its ``reward_fn`` (what else the hook may report: the
    module docstring) and must be what ``config`` describes (:func:`check_env`). ``callbacks`` follow every step
    and update. A ``run_dir`` that holds an earlier run is refused (``FileExistsError``) unless ``overwrite``.
    """
    task = check_env(env, config)
    run_dir = prepare_run_dir(run_dir, overwrite)
    torch.manual_seed(config.seed)
    collector = collector_for(env, config)
    generator = torch.Generator(device=collector.device).manual_seed(config.seed)
    config = replace(config, max_episode_steps=env.max_episode_steps)  # the length in use, as saved
    reward_fn = env.reward_fn
    widths = tuple(config.policy_widths or env.embodiment.policy_widths)
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    agent = ActorCritic(obs_dim, act_dim, widths, config.init_log_std).to(collector.device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=config.learning_rate or env.embodiment.learning_rate, eps=1e-5)
    _write_config(run_dir, config, task, reward_fn)

    batch = config.num_envs * config.num_steps
    num_updates = math.ceil(config.total_steps / batch)
    log = RunLog(run_dir, getattr(reward_fn, "term_names", ()))
    next_obs = collector.reset(config.seed)
    next_done = torch.zeros(config.num_envs, device=collector.device)
    curve_steps: list[float] = []
    curve_returns: list[float] = []
    global_step, start = 0, time.perf_counter()
    bar = tqdm(total=num_updates * batch, disable=not config.progress_bar, unit="step", desc=f"ppo {config.env}")

    def checkpoint() -> None:
        save_policy(run_dir / "policy", agent, config, obs_dim, act_dim, widths, task.name, global_step)

    try:
        for update in range(1, num_updates + 1):
            rollout, terms = collector.collect(agent, next_obs, next_done, global_step, callbacks)
            next_obs, next_done = rollout.next_obs, rollout.next_done
            global_step += batch
            losses = ppo_update(agent, optimizer, rollout, config, generator)
            figures = collector.figures()
            wall = time.perf_counter() - start
            row = {
                "update": update, "global_step": global_step, "wall_s": wall, "steps_per_s": global_step / wall,
                "learning_rate": optimizer.param_groups[0]["lr"], **losses, **figures,
            }
            log.write(row, terms)
            _drain_events(reward_fn, log)
            for callback in callbacks:
                callback.on_update(update, global_step)
            if row["episodes"]:
                curve_steps.append(global_step)
                curve_returns.append(row["episode_expert_return"])
            bar.update(batch)
            bar.set_postfix(expert_return=f"{row['episode_expert_return']:.1f}", lr=f"{row['learning_rate']:.1e}")
            if update % config.checkpoint_every == 0:
                checkpoint()
        checkpoint()
    finally:
        for callback in callbacks:
            callback.close()
        _drain_events(reward_fn, log)
        bar.close()
        log.close()
    result = TrainResult(run_dir, global_step, log.history)
    _finish(result, config, task, reward_fn, curve_steps, curve_returns, num_updates * batch, start)
    return result


def _drain_events(reward_fn: object, log: RunLog) -> None:
    """The reward's pending ``events`` into ``reward_events.jsonl`` and, one line each, onto stderr."""
    events = getattr(reward_fn, "events", None)
    while events:
        event = events.pop(0)
        log.append_jsonl("reward_events.jsonl", event)
        tqdm.write(event_line(event), file=sys.stderr)


def _write_config(run_dir: Path, config: PPOConfig, task: ExpertTask, reward_fn: object) -> None:
    """``config.json``: the arguments, the task and the reward hook's ``describe()`` (``reward_setup``)."""
    setup = reward_fn.describe() if hasattr(reward_fn, "describe") else None
    (run_dir / "config.json").write_text(json.dumps({**asdict(config), "task": task.name, "reward_setup": setup},
                                                    indent=2))


def _finish(result: TrainResult, config: PPOConfig, task: ExpertTask, reward_fn: object, curve_steps: list[float],
            curve_returns: list[float], planned_steps: int, start: float) -> None:
    """After the loop: the summary figures into ``result``; ``reward_code.py`` (an LLM reward's code in use),
    ``curve.png`` (where an episode ended) and ``summary.json`` (NaN written as null) into the run directory."""
    run_dir = result.run_dir
    llm = getattr(reward_fn, "llm", None)
    if llm is not None:
        (run_dir / "reward_code.py").write_text(llm.code)
    return_low, return_high = task.return_bounds(config.max_episode_steps)
    result.reward_distance = reward_distance(curve_steps, curve_returns, planned_steps, return_low, return_high)
    result.final_expert_return = _mean(curve_returns[-max(1, len(curve_returns) // 10):])
    if curve_steps:
        plot_training_curve(run_dir / "curve.png", curve_steps, curve_returns, return_low, return_high,
                            title=f"{config.env}: {task.description} (reward: {config.reward})")
    summary = {
        "env": config.env, "task": task.name, "reward": config.reward, "global_step": result.global_step,
        "wall_s": time.perf_counter() - start, "reward_distance": result.reward_distance,
        "final_expert_return": result.final_expert_return,
        "max_episode_steps": config.max_episode_steps, "return_low": return_low, "return_high": return_high,
    }
    summary = {key: (None if isinstance(v, float) and math.isnan(v) else v) for key, v in summary.items()}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan
