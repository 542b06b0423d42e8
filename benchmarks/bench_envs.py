"""Environment-step throughput of grove_rl's batched MuJoCo layer against the raw physics bound and the naive way.

One run prints:

1. Per embodiment (humanoid15, humanoid15_held, ant, cartpole, anymal_c, humanoid_v5), with
   ``--num-envs`` environments on ``--threads`` rollout threads (default: one per core), random
   actions and the expert reward:
   - ``bound``: the raw physics, one ``mujoco.rollout`` call per control step with the same
     model, substeps, thread pool and actions and nothing else (no reward, observation, sensor
     conversion, termination or reset), writing into preallocated arrays;
   - ``env``: ``BatchedMujocoEnv.step`` (reward, body state, observation, flags, autoreset);
   - ``env/bound``: the bound's median step time over the env's; ``(mean)`` the same from total
     times, ``(CPU time)`` from total process CPU time (all threads); ``env work``: the env's
     median step time minus the bound's, the env layer's own work per vector step (us).
   The two alternate step by step on the same states: before each timed bound call the bound's
   state rows are set to the env's current ones (untimed), so both do the same physics (the
   same contacts, the same fresh rows after a reset; checked bit for bit at the end) and see
   the same machine load. The median step time is the figure to read on a shared machine: a
   step another process preempted moves the mean, not the median.
2. The batched layer against gymnasium's ``SyncVectorEnv`` over single environments of the same
   model and rules (``SingleMujocoEnv``, the naive way) and, for ant, cartpole and humanoid_v5,
   gymnasium's own ``Ant-v5`` / ``InvertedPendulum-v5`` / ``Humanoid-v5`` (the same MJCF files).
3. The wall time of PPO for ``--ppo-steps`` environment steps on Ant (64 envs x 32 steps a rollout).

    .venv/bin/python benchmarks/bench_envs.py [--num-envs 64] [--threads N] [--steps 50] [--blocks 7]
        [--naive-steps 100] [--ppo-steps 100000] [--embodiments a,b] [--parts bound,naive,ppo] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import gymnasium
import mujoco
import mujoco.rollout
import numpy as np
import torch

from grove_rl.envs import EMBODIMENTS
from grove_rl.envs.batched import BatchedMujocoEnv
from grove_rl.envs.physics import default_threads
from grove_rl.factory import make_env, make_vector_env
from grove_rl.ppo import PPOConfig
from grove_rl.runs.train import train_from_config

BOUND_EMBODIMENTS = ("humanoid15", "humanoid15_held", "ant", "cartpole", "anymal_c", "humanoid_v5")
GYMNASIUM_TWINS = {"ant": "Ant-v5", "cartpole": "InvertedPendulum-v5", "humanoid_v5": "Humanoid-v5"}


def machine() -> str:
    """CPU model, core count, current load (other processes skew the figures) and library versions."""
    cpu = "unknown CPU"
    if Path("/proc/cpuinfo").is_file():
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    gpu = "CUDA GPU" if torch.cuda.is_available() else "no GPU"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return (f"{cpu}, {os.cpu_count()} cores, {gpu}, load average {load}; python {platform.python_version()}, mujoco {mujoco.__version__}, "
            f"gymnasium {gymnasium.__version__}, torch {torch.__version__} ({torch.get_num_threads()} thread)")


class PhysicsBound:
    """One bare ``mujoco.rollout`` call per control step for ``env``'s model and substeps, on ``env``'s own threads."""

    def __init__(self, env: BatchedMujocoEnv) -> None:
        m, n, k = env.model, env.num_envs, env.embodiment.frame_skip
        self.env = env
        self.rollout = env.physics.pool  # the same thread pool: no second set of threads competing for the cores
        self.models = [m] * n
        self.datas = [mujoco.MjData(m) for _ in range(max(1, env.nthread))]
        self.offset, self.scale = env.embodiment.control_map(m)
        nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.state = np.zeros((n, nstate))
        self.control = np.zeros((n, k, m.nu))
        self.traj_state = np.zeros((n, k, nstate))
        self.traj_sensor = np.zeros((n, k, m.nsensordata))

    def load(self) -> None:
        """Start the next step from the env's current states (not timed)."""
        self.state[:] = self.env.physics_state

    def step(self, actions: np.ndarray) -> None:
        """The physics of one control step: actions to controls, ``frame_skip`` substeps, the last state kept."""
        self.control[:] = (self.offset + self.scale * np.clip(actions, -1.0, 1.0))[:, None, :]
        self.rollout.rollout(
            self.models, self.datas, self.state, self.control,
            control_spec=mujoco.mjtState.mjSTATE_CTRL.value, skip_checks=True,
            nstep=self.env.embodiment.frame_skip, state=self.traj_state, sensordata=self.traj_sensor,
        )
        self.state[:] = self.traj_state[:, -1]


def bench_bound(name: str, num_envs: int, threads: int, steps: int, blocks: int) -> dict[str, float]:
    """Env-steps/s of the bound and of the env, alternating step by step.

    Rates from the median step time of each (a step that another process preempted does not
    drag the median); the CPU-time share from the sums over all steps. Block 0 warms up.
    """
    env = make_vector_env(name, num_envs, nthread=threads)
    bound = PhysicsBound(env)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    walls, cpus = np.zeros((blocks * steps, 2)), np.zeros((blocks * steps, 2))
    resets = 0
    for i, actions in enumerate(rng.uniform(-1, 1, ((blocks + 1) * steps, num_envs, env.model.nu)).astype(np.float32)):
        bound.load()
        wall0, cpu0 = time.perf_counter(), time.process_time()
        bound.step(actions)
        wall1, cpu1 = time.perf_counter(), time.process_time()
        _, _, terminated, truncated, _ = env.step(actions)
        wall2, cpu2 = time.perf_counter(), time.process_time()
        if i >= steps:
            walls[i - steps] = wall1 - wall0, wall2 - wall1
            cpus[i - steps] = cpu1 - cpu0, cpu2 - cpu1
            resets += int((terminated | truncated).sum())
    kept = ~(terminated | truncated)  # rows the env did not reset after its last step
    if not np.array_equal(bound.state[kept], env.physics_state[kept]):
        raise RuntimeError(f"{name}: the bound's physics differs from the env's: the comparison is void")
    env.close()
    bound_time, env_time = np.median(walls, axis=0)
    return {"bound": num_envs / bound_time, "env": num_envs / env_time, "share": bound_time / env_time,
            "mean_share": walls[:, 0].sum() / walls[:, 1].sum(), "cpu_share": cpus[:, 0].sum() / cpus[:, 1].sum(),
            "work_us": (env_time - bound_time) * 1e6, "resets": resets / (steps * blocks)}


def steps_per_second(env: gymnasium.vector.VectorEnv, actions: np.ndarray) -> float:
    """Env-steps/s of ``env`` over the pre-drawn ``actions`` (steps, num_envs, act_dim), after a warm-up step."""
    env.reset(seed=0)
    env.step(actions[0])
    start = time.perf_counter()
    for action in actions[1:]:
        env.step(action)
    elapsed = time.perf_counter() - start
    env.close()
    return (len(actions) - 1) * actions.shape[1] / elapsed


def bench_naive(name: str, num_envs: int, steps: int) -> dict[str, float]:
    """The throughputs of the batched layer and the naive ways for one embodiment, on the same random actions."""
    probe = make_vector_env(name, 1)
    act_dim = probe.single_action_space.shape[0]
    probe.close()
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, num_envs, act_dim)).astype(np.float32)
    results = {
        "batched": steps_per_second(make_vector_env(name, num_envs), actions),
        "batched-1thread": steps_per_second(make_vector_env(name, num_envs, nthread=0), actions),
        "gym-sync": steps_per_second(gymnasium.vector.SyncVectorEnv([lambda: make_env(name)] * num_envs), actions),
    }
    if name in GYMNASIUM_TWINS:
        twin = GYMNASIUM_TWINS[name]
        results[f"gym-sync {twin}"] = steps_per_second(
            gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(twin)] * num_envs), actions)
    return results


def bench_ppo(total_steps: int) -> tuple[float, float]:
    """Wall seconds of a PPO run on Ant, and its final expert return."""
    config = PPOConfig(env="ant", total_steps=total_steps, num_envs=64, num_steps=32, progress_bar=False)
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        result = train_from_config(config, Path(run_dir))
        return time.perf_counter() - start, result.final_expert_return


def bound_table(names: list[str], num_envs: int, threads: int, steps: int, blocks: int) -> None:
    """Print part 1: the env layer against the raw physics bound, per embodiment."""
    print(f"\n1. env layer vs raw physics bound: {num_envs} envs, {threads} rollout threads, random actions, "
          f"expert reward; {blocks * steps} steps, bound and env alternating on the same states and threads; "
          f"env/bound from median step times (mean: from total times; CPU time: from total process CPU time); "
          f"env work: median env step time minus the bound's")
    print(f"{'embodiment':<16} {'bound steps/s':>14} {'env steps/s':>12} {'env/bound':>10} {'(mean)':>8} "
          f"{'(CPU time)':>11} {'env work us':>12} {'resets/step':>12}")
    for name in names:
        r = bench_bound(name, num_envs, threads, steps, blocks)
        print(f"{name:<16} {r['bound']:>14.0f} {r['env']:>12.0f} {r['share']:>9.0%} {r['mean_share']:>8.0%} "
              f"{r['cpu_share']:>11.0%} {r['work_us']:>12.0f} {r['resets']:>12.2f}")


def naive_table(num_envs: int, steps: int) -> None:
    """Print part 2: the batched layer against gymnasium's sync vector env, per embodiment."""
    print(f"\n2. batched layer vs the naive way: {num_envs} envs, random actions, {steps} vector steps each")
    print(f"{'embodiment':<16} {'variant':<32} {'steps/s':>10} {'vs gym-sync':>12}")
    for name in EMBODIMENTS:
        results = bench_naive(name, num_envs, steps)
        naive = results["gym-sync"]
        for variant, rate in results.items():
            print(f"{name:<16} {variant:<32} {rate:>10.0f} {rate / naive:>11.2f}x")


def main() -> None:
    """Run every benchmark once and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--threads", type=int, default=None, help="rollout threads (default: one per core)")
    parser.add_argument("--steps", type=int, default=50, help="vector steps per block of the bound comparison")
    parser.add_argument("--blocks", type=int, default=7,
                        help="timed blocks of the bound comparison (after one warm-up block)")
    parser.add_argument("--naive-steps", type=int, default=100, help="vector steps per naive-way measurement")
    parser.add_argument("--ppo-steps", type=int, default=100_000)
    parser.add_argument("--embodiments", default=",".join(BOUND_EMBODIMENTS),
                        help="embodiments of part 1 (comma-separated)")
    parser.add_argument("--parts", default="bound,naive,ppo",
                        help="which of bound, naive, ppo to run (comma-separated)")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes (seconds), the same measurements")
    args = parser.parse_args()
    if args.smoke:
        args.num_envs, args.steps, args.blocks, args.naive_steps, args.ppo_steps = 8, 5, 2, 4, 2048
    threads = default_threads(args.num_envs) if args.threads is None else args.threads
    torch.set_num_threads(1)
    parts = set(args.parts.split(","))
    if parts - {"bound", "naive", "ppo"}:
        parser.error(f"--parts takes bound, naive and ppo, got {args.parts!r}")
    print(f"machine: {machine()}")
    if "bound" in parts:
        bound_table(args.embodiments.split(","), args.num_envs, threads, args.steps, args.blocks)
    if "naive" in parts:
        naive_table(args.num_envs, args.naive_steps)
    if "ppo" in parts:
        wall, final = bench_ppo(args.ppo_steps)
        print(f"\n3. PPO on ant, {args.ppo_steps} env steps (64 envs x 32 steps a rollout, 5 epochs x 4 minibatches): "
              f"{wall:.1f} s wall, {args.ppo_steps / wall:.0f} steps/s, final expert return {final:.1f}")


if __name__ == "__main__":
    main()
