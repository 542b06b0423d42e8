"""One readable PPO training loop (CleanRL style) over the batched MuJoCo env.

The optimised reward is a hook, ``reward_fn(state, action) -> (N,)``, evaluated batched on the
body-state tensors inside the env step; the task's expert reward is logged alongside, whatever
is optimised. Per update the run directory gets a row in ``progress.csv`` and TensorBoard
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

With ``physics="warp"`` the env is a :class:`grove_rl.envs.device_env.DeviceBatchedEnv` and the
whole loop runs on its device (the Warp device, as a torch device): rollout buffer, observation
statistics, policy, GAE and update, the env's tensors fed to the policy and back without a copy to
the host per step. The host reads the update's figures once per epoch (the adaptive learning
rate's KL) and once at its end (the logged row). Callbacks, where given, get ``done`` as a host
array (one copy per step).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch
from tqdm import tqdm

from grove_rl.envs.batched import BatchedMujocoEnv, RewardFn
from grove_rl.factory import make_device_env, make_vector_env
from grove_rl.ppo.agent import ActorCritic
from grove_rl.ppo.checkpoint import save_policy
from grove_rl.ppo.config import PPOConfig
from grove_rl.ppo.metrics import plot_training_curve, reward_distance
from grove_rl.rewards.expert import ExpertTask, get_task
from grove_rl.rewards.grove import event_line

if TYPE_CHECKING:
    from grove_rl.envs.device_env import DeviceBatchedEnv

CSV_FIELDS = (
    "update", "global_step", "wall_s", "steps_per_s", "learning_rate", "policy_loss", "value_loss",
    "entropy", "approx_kl", "clip_fraction", "reward_per_step", "expert_reward_per_step",
    "episodes", "episode_return", "episode_expert_return", "episode_length",
)


class TrainCallback(Protocol):
    """Something that follows a run: told about every environment step and every update."""

    def on_step(self, global_step: int, env: BatchedMujocoEnv | DeviceBatchedEnv, done: np.ndarray) -> None:
        """After an environment step (``global_step`` counts it; ``done``, a host array, flags the rows that were
        reset; a ``DeviceBatchedEnv``'s state is torch tensors on its device)."""

    def on_update(self, update: int, global_step: int) -> None:
        """After a PPO update."""

    def close(self) -> None:
        """At the end of the run, also when it failed."""


@dataclass
class TrainResult:
    """What a run produced: its directory, the per-update log rows and the summary figures."""

    run_dir: Path
    global_step: int
    history: list[dict[str, float]] = field(default_factory=list)
    reward_distance: float = math.nan
    final_expert_return: float = math.nan


@dataclass
class _Rollout:
    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    next_obs: torch.Tensor
    next_done: torch.Tensor


def _gaussian_kl(mu_old: torch.Tensor, std_old: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Mean KL(old || new) between diagonal Gaussians."""
    kl = torch.log(std / std_old) + (std_old**2 + (mu_old - mu) ** 2) / (2.0 * std**2) - 0.5
    return kl.sum(-1).mean()


def _gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, next_value: torch.Tensor,
         next_done: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates; ``dones[t]`` flags that ``obs[t]`` starts a new episode."""
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(steps)):
        not_done = 1.0 - (next_done if t == steps - 1 else dones[t + 1])
        following = next_value if t == steps - 1 else values[t + 1]
        delta = rewards[t] + gamma * following * not_done - values[t]
        last = delta + gamma * lam * not_done * last
        advantages[t] = last
    return advantages


class _RunLog:
    """CSV, TensorBoard and the in-memory history of one run."""

    def __init__(self, run_dir: Path, term_names: Sequence[str] = ()) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.history: list[dict[str, float]] = []
        self._csv_file = (run_dir / "progress.csv").open("w", newline="")
        self._csv = csv.DictWriter(self._csv_file, fieldnames=(*CSV_FIELDS, *term_names), extrasaction="ignore")
        self._csv.writeheader()
        self._tb = SummaryWriter(str(run_dir / "tb"))
        self._run_dir = run_dir

    def write(self, row: dict[str, float], terms: dict[str, float]) -> None:
        """One update: the CSV row (with the reward's fixed terms), TensorBoard, and every term to JSONL."""
        row = {**row, **terms}
        self.history.append(row)
        self._csv.writerow(row)
        self._csv_file.flush()
        for key, value in row.items():
            if key not in ("update", "global_step") and not math.isnan(value):
                self._tb.add_scalar(f"{'reward' if key in terms else 'train'}/{key}", value, int(row["global_step"]))
        if terms:
            self.append_jsonl("reward_terms.jsonl", {"update": row["update"], "global_step": row["global_step"],
                                                     **{k: (None if math.isnan(v) else v) for k, v in terms.items()}})

    def append_jsonl(self, name: str, record: dict) -> None:
        """Append one JSON record to ``name`` in the run directory."""
        with (self._run_dir / name).open("a") as f:
            f.write(json.dumps(record) + "\n")

    def close(self) -> None:
        self._csv_file.close()
        self._tb.close()


def _collect_device(env: DeviceBatchedEnv, agent: ActorCritic, config: PPOConfig, next_obs: torch.Tensor,
                    next_done: torch.Tensor, global_step: int = 0, callbacks: Sequence[TrainCallback] = ()
                    ) -> tuple[_Rollout, torch.Tensor, dict[str, float]]:
    """:func:`_collect` on a device env: every tensor stays on its device, no host copy per step.

    Returns the rollout, the device tensor of its figures (:data:`_DEVICE_FIGURES`: reward and
    expert reward summed over steps of the batch mean; count and sums of the ended episodes'
    return, expert return and length), and the reward terms as :func:`_collect` does.
    """
    T, N, device = config.num_steps, config.num_envs, env.device
    obs = torch.zeros((T, N) + next_obs.shape[1:], device=device)
    actions = torch.zeros((T, N, env.single_action_space.shape[0]), device=device)
    rewards, dones = torch.zeros((T, N), device=device), torch.zeros((T, N), device=device)
    figures = torch.zeros(len(_DEVICE_FIGURES), dtype=torch.float64, device=device)
    term_sums: dict[str, list[float]] = {}
    for t in range(T):
        obs[t], dones[t] = next_obs, next_done
        with torch.no_grad():
            actions[t] = agent.act(next_obs)
            o, r, terminated, truncated, info = env.step(actions[t])
            for name, value in getattr(env.reward_fn, "last_terms", {}).items():
                if not math.isnan(value):
                    term_sums.setdefault(name, []).append(value)
            done = terminated | truncated
            if callbacks:
                done_host = done.cpu().numpy()
                for callback in callbacks:
                    callback.on_step(global_step + (t + 1) * N, env, done_host)
            # truncated episodes bootstrap from their final observation (valued in every row: no sync)
            rewards[t] = torch.where(truncated, r + config.gamma * agent.value(info["final_obs"]), r)
            ended, episode = info["_episode"], info["episode"]
            figures += torch.stack([r.double().mean(), info["expert_reward"].double().mean(), ended.double().sum(),
                                    episode["r"].sum(), episode["expert"].sum(), episode["l"].double().sum()])
        next_obs, next_done = o, done.float()
    terms = {name: math.nan for name in getattr(env.reward_fn, "term_names", ())}
    terms.update({name: float(np.mean(values)) for name, values in term_sums.items()})
    return _Rollout(obs, actions, rewards, dones, next_obs, next_done), figures, terms


#: The figures of a device rollout, in the order of :func:`_collect_device`'s tensor.
_DEVICE_FIGURES = ("reward_sum", "expert_sum", "episodes", "return_sum", "expert_return_sum", "length_sum")


def _device_rollout_row(figures: torch.Tensor, steps: int) -> dict[str, float]:
    """The logged figures of a device rollout (one host read): per-step means and episode means."""
    values = dict(zip(_DEVICE_FIGURES, figures.tolist()))
    count = values["episodes"]
    mean = (lambda key: values[key] / count) if count else (lambda key: math.nan)
    return {"reward_per_step": values["reward_sum"] / steps, "expert_reward_per_step": values["expert_sum"] / steps,
            "episodes": int(count), "episode_return": mean("return_sum"),
            "episode_expert_return": mean("expert_return_sum"), "episode_length": mean("length_sum")}


def _collect(env: BatchedMujocoEnv, agent: ActorCritic, config: PPOConfig, next_obs: torch.Tensor,
             next_done: torch.Tensor, episodes: dict[str, list[float]], global_step: int = 0,
             callbacks: Sequence[TrainCallback] = ()) -> tuple[_Rollout, dict[str, float], dict[str, float]]:
    """Run ``num_steps`` steps of every env with the current policy.

    Returns the rollout, its reward statistics and the mean of each reward term over its steps
    (the hook's ``last_terms``; terms absent at some steps are averaged over the steps that have them).
    """
    T, N = config.num_steps, config.num_envs
    obs = torch.zeros((T, N) + next_obs.shape[1:])
    actions = torch.zeros((T, N, env.single_action_space.shape[0]))
    rewards, dones = torch.zeros((T, N)), torch.zeros((T, N))
    reward_sum = expert_sum = 0.0
    term_sums: dict[str, list[float]] = {}
    for t in range(T):
        obs[t], dones[t] = next_obs, next_done
        with torch.no_grad():
            actions[t] = agent.act(next_obs)
        o, r, terminated, truncated, info = env.step(actions[t].numpy())
        for name, value in getattr(env.reward_fn, "last_terms", {}).items():
            if not math.isnan(value):
                term_sums.setdefault(name, []).append(value)
        for callback in callbacks:
            callback.on_step(global_step + (t + 1) * N, env, terminated | truncated)
        reward = torch.from_numpy(r).float()
        reward_sum += float(reward.mean())
        if truncated.any():  # bootstrap truncated episodes from their final observation
            with torch.no_grad():
                final_value = agent.value(torch.from_numpy(info["final_obs"]))
            reward = reward + config.gamma * final_value * torch.from_numpy(truncated).float()
        rewards[t] = reward
        expert_sum += float(np.mean(info["expert_reward"]))
        if "episode" in info:
            ended = info["_episode"]
            episodes["return"] += info["episode"]["r"][ended].tolist()
            episodes["expert"] += info["episode"]["expert"][ended].tolist()
            episodes["length"] += info["episode"]["l"][ended].tolist()
        next_obs = torch.from_numpy(o)
        next_done = torch.from_numpy(terminated | truncated).float()
    stats = {"reward_per_step": reward_sum / T, "expert_reward_per_step": expert_sum / T}
    terms = {name: math.nan for name in getattr(env.reward_fn, "term_names", ())}
    terms.update({name: float(np.mean(values)) for name, values in term_sums.items()})
    return _Rollout(obs, actions, rewards, dones, next_obs, next_done), stats, terms


def _update(agent: ActorCritic, optimizer: torch.optim.Optimizer, rollout: _Rollout, config: PPOConfig,
            generator: torch.Generator) -> dict[str, float]:
    """Merge observation statistics, recompute the behaviour policy, run the PPO epochs."""
    T, N = rollout.rewards.shape
    agent.obs_norm.update(rollout.obs)
    flat_obs = rollout.obs.reshape(T * N, -1)
    flat_actions = rollout.actions.reshape(T * N, -1)
    with torch.no_grad():
        dist = agent.distribution(flat_obs)
        old_mu, old_std = dist.mean, dist.stddev
        old_logprob = dist.log_prob(flat_actions).sum(-1)
        values = agent.value(flat_obs).reshape(T, N)
        next_value = agent.value(rollout.next_obs)
    advantages = _gae(rollout.rewards, values, rollout.dones, next_value, rollout.next_done,
                      config.gamma, config.gae_lambda).reshape(-1)
    returns = advantages + values.reshape(-1)

    batch = T * N
    minibatch = batch // config.num_minibatches
    # Figures summed in float64 on the policy's device (the same sums as Python floats; read once at the end).
    names = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")
    sums = torch.zeros(len(names), dtype=torch.float64, device=flat_obs.device)
    count = 0
    for _ in range(config.update_epochs):
        order = torch.randperm(batch, generator=generator, device=generator.device)
        epoch_kl = torch.zeros((), dtype=torch.float64, device=flat_obs.device)
        for start in range(0, batch, minibatch):
            idx = order[start : start + minibatch]
            dist = agent.distribution(flat_obs[idx])
            logratio = dist.log_prob(flat_actions[idx]).sum(-1) - old_logprob[idx]
            ratio = logratio.exp()
            adv = advantages[idx]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            policy_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef)).mean()
            value_loss = 0.5 * ((agent.value(flat_obs[idx]) - returns[idx]) ** 2).mean()
            entropy = dist.entropy().sum(-1).mean()
            loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_([*agent.actor.parameters(), agent.log_std], config.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(agent.critic.parameters(), config.max_grad_norm)
            optimizer.step()

            with torch.no_grad():
                kl = _gaussian_kl(old_mu[idx], old_std[idx], dist.mean, dist.stddev).double()
                epoch_kl += kl / config.num_minibatches
                clip_fraction = ((ratio - 1.0).abs() > config.clip_coef).float().mean()
                sums += torch.stack([policy_loss.double(), value_loss.double(), entropy.double(), kl,
                                     clip_fraction.double()])
            count += 1
        _adapt_learning_rate(optimizer, float(epoch_kl), config)  # the one host read per epoch
    return {key: value / count for key, value in zip(names, sums.tolist())}


def _adapt_learning_rate(optimizer: torch.optim.Optimizer, kl: float, config: PPOConfig) -> None:
    """rl_games' rule, once per epoch on its mean KL: /1.5 above 2 x threshold, x1.5 below threshold / 2."""
    for group in optimizer.param_groups:
        if kl > 2.0 * config.kl_threshold:
            group["lr"] = max(group["lr"] / 1.5, config.min_learning_rate)
        elif kl < config.kl_threshold / 2.0:
            group["lr"] = min(group["lr"] * 1.5, config.max_learning_rate)


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


RUN_OUTPUTS = ("policy", "summary.json", "progress.csv")  # what a finished or running run leaves behind
#: What a run may also have written, removed when a run is overwritten.
RUN_EXTRAS = ("reward_terms.jsonl", "reward_events.jsonl", "reward_code.py", "rollout_poses")


def check_run_dir(run_dir: Path, overwrite: bool = False) -> None:
    """Refuse (``FileExistsError``) a run directory that holds an earlier run, unless ``overwrite``."""
    earlier = [name for name in RUN_OUTPUTS if (Path(run_dir) / name).exists()]
    if earlier and not overwrite:
        raise FileExistsError(f"{run_dir}: holds an earlier run ({', '.join(earlier)}); "
                              "choose another output directory or pass --overwrite to replace it")


def train(config: PPOConfig, run_dir: Path, reward_fn: RewardFn | None = None, overwrite: bool = False,
          callbacks: Sequence[TrainCallback] = ()) -> TrainResult:
    """Train a policy with PPO and write logs, checkpoints, ``curve.png`` and ``summary.json``.

    ``reward_fn`` is the optimised reward hook (what else it may report: the module docstring);
    ``None`` optimises the task's expert reward. ``callbacks`` follow every step and update.
    A ``run_dir`` that holds an earlier run is refused (``FileExistsError``) unless ``overwrite``.
    """
    run_dir = Path(run_dir)
    check_run_dir(run_dir, overwrite)
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in RUN_EXTRAS:  # an overwritten run's
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    torch.manual_seed(config.seed)
    on_device = config.physics == "warp"  # the device loop (module docstring)
    if on_device:
        env = make_device_env(config.env, config.num_envs, config.task, reward_fn, config.max_episode_steps,
                              config.physics_device)
    else:
        env = make_vector_env(config.env, config.num_envs, config.task, reward_fn, config.max_episode_steps,
                              config.nthread)
    device = env.device if on_device else torch.device("cpu")
    generator = torch.Generator(device=device).manual_seed(config.seed)
    config = replace(config, max_episode_steps=env.max_episode_steps)  # the length in use, as saved
    task: ExpertTask = get_task(config.task or env.embodiment.default_task, config.env)
    return_low, return_high = task.return_bounds(env.max_episode_steps)
    widths = config.policy_widths or env.embodiment.policy_widths
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    agent = ActorCritic(obs_dim, act_dim, widths, config.init_log_std).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=config.learning_rate or env.embodiment.learning_rate, eps=1e-5)
    setup = reward_fn.describe() if hasattr(reward_fn, "describe") else None
    (run_dir / "config.json").write_text(json.dumps({**asdict(config), "task": task.name, "reward_setup": setup},
                                                    indent=2))

    batch = config.num_envs * config.num_steps
    num_updates = math.ceil(config.total_steps / batch)
    log = _RunLog(run_dir, getattr(reward_fn, "term_names", ()))
    obs, _ = env.reset(seed=config.seed)
    next_obs = obs if on_device else torch.from_numpy(obs)
    next_done = torch.zeros(config.num_envs, device=device)
    curve_steps: list[float] = []
    curve_returns: list[float] = []
    global_step, start = 0, time.perf_counter()
    bar = tqdm(total=num_updates * batch, disable=not config.progress_bar, unit="step", desc=f"ppo {config.env}")

    def checkpoint() -> None:
        save_policy(run_dir / "policy", agent, config, obs_dim, act_dim, tuple(widths), task.name, global_step)

    def drain_events() -> None:
        events = getattr(reward_fn, "events", None)
        while events:
            event = events.pop(0)
            log.append_jsonl("reward_events.jsonl", event)
            tqdm.write(event_line(event), file=sys.stderr)

    try:
        for update in range(1, num_updates + 1):
            if on_device:
                rollout, figures, terms = _collect_device(env, agent, config, next_obs, next_done, global_step,
                                                          callbacks)
            else:
                episodes: dict[str, list[float]] = {"return": [], "expert": [], "length": []}
                rollout, stats, terms = _collect(env, agent, config, next_obs, next_done, episodes, global_step,
                                                 callbacks)
            next_obs, next_done = rollout.next_obs, rollout.next_done
            global_step += batch
            losses = _update(agent, optimizer, rollout, config, generator)
            if on_device:
                env.check_overflow()
                rollout_row = _device_rollout_row(figures, config.num_steps)
            else:
                rollout_row = {
                    **stats, "episodes": len(episodes["expert"]), "episode_return": _mean(episodes["return"]),
                    "episode_expert_return": _mean(episodes["expert"]), "episode_length": _mean(episodes["length"]),
                }
            wall = time.perf_counter() - start
            row = {
                "update": update, "global_step": global_step, "wall_s": wall, "steps_per_s": global_step / wall,
                "learning_rate": optimizer.param_groups[0]["lr"], **losses, **rollout_row,
            }
            log.write(row, terms)
            drain_events()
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
        drain_events()
        bar.close()
        log.close()
        env.close()
    llm = getattr(reward_fn, "llm", None)
    if llm is not None:
        (run_dir / "reward_code.py").write_text(llm.code)

    result = TrainResult(run_dir, global_step, log.history)
    result.reward_distance = reward_distance(curve_steps, curve_returns, num_updates * batch, return_low, return_high)
    tail = curve_returns[-max(1, len(curve_returns) // 10):]
    result.final_expert_return = _mean(tail)
    if curve_steps:
        plot_training_curve(run_dir / "curve.png", curve_steps, curve_returns, return_low, return_high,
                            title=f"{config.env}: {task.description} (reward: {config.reward})")
    summary = {
        "env": config.env, "task": task.name, "reward": config.reward, "global_step": global_step,
        "wall_s": time.perf_counter() - start, "reward_distance": result.reward_distance,
        "final_expert_return": result.final_expert_return,
        "max_episode_steps": env.max_episode_steps, "return_low": return_low, "return_high": return_high,
    }
    summary = {key: (None if isinstance(v, float) and math.isnan(v) else v) for key, v in summary.items()}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return result
