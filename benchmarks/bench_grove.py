"""Benchmark: PPO env-steps/s on humanoid15 with the expert reward, the GROVE reward, and render + CLIP.

One run prints the machine and, for ``--num-envs`` environments of ``humanoid15`` (64 by default):

- (a) the expert reward (``bow``): the floor, physics + PPO;
- (b) the GROVE reward with Pose2CLIP: R_V from a Pose2CLIP of the paper's widths (45 -> 256 ->
  1024 -> 512, ``amp15_euler``; random weights cost what trained ones do) through the body map,
  plus R_L, a reward written the way the paper's examples are, compiled by the sandbox; and
  (b') R_V alone;
- (c) R_V the VLM-RM / AnySkill way: each environment rendered by MuJoCo from the five simulator
  views (224 px, OSMesa) and encoded by open_clip ViT-B-32 (random weights: the compute of
  trained ones), mean-pooled, cosine with a text feature.

Each is whole PPO updates (rollouts of 64 x 32 steps, then 5 epochs x 4 minibatches); (c) one
update of 64 x 2 steps (one step of it renders and encodes 320 images). One untimed update runs
first (one-time start-up costs); then (a) and (b) alternate, ``--repeats`` times each, so that
other processes' load falls on both alike. Goal: (b) >= 0.85 x (a); the ratio (c) / (b) is what
rendering costs.

    .venv/bin/python benchmarks/bench_grove.py [--updates 10] [--repeats 2] [--num-envs 64] [--skip-render]
    .venv/bin/python benchmarks/bench_grove.py --smoke  # 4 environments, one update each, a tiny CLIP (for tests)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from pose2clip.gl import prepare_gl

prepare_gl(default_backend="osmesa")  # headless GL for (c), chosen before anything imports mujoco
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_envs import machine  # noqa: E402  (one machine line for every grove benchmark)
from smoke_clip import tiny_clip_config  # noqa: E402  (the --smoke run's CLIP)

from grove_rl.ppo.config import PPOConfig  # noqa: E402
from grove_rl.rewards.grove import GroveReward, LLMReward  # noqa: E402
from grove_rl.rewards.semantic import Pose2ClipReward, RenderClipReward, load_goal_pose  # noqa: E402
from grove_rl.runs.reward_setup import sandbox_compiler  # noqa: E402
from grove_rl.runs.train import train_from_config  # noqa: E402
from pose2clip.model.config import Pose2CLIPConfig  # noqa: E402
from pose2clip.model.network import Pose2CLIP  # noqa: E402

SMOKE = {"updates": 1, "repeats": 1, "num_envs": 4, "calls": 5}  # --smoke: (a) to (c), tiny sizes
R_L_CODE = '''def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    """Both hands above the head, the body upright."""
    head_z = pos[:, BODY["head"], 2]
    hands_z = 0.5 * (pos[:, BODY["left_hand"], 2] + pos[:, BODY["right_hand"], 2])
    temperature_hands = 0.2
    hands_up = torch.exp(-torch.clamp(head_z + 0.2 - hands_z, min=0.0) / temperature_hands)
    temperature_upright = 0.5
    upright = torch.exp(-torch.abs(pos[:, BODY["pelvis"], 2] - 0.95) / temperature_upright)
    total = hands_up + 0.5 * upright
    return total, {"hands_up": hands_up, "upright": upright}
'''


def ppo_steps_per_second(reward, total_steps: int, num_envs: int, num_steps: int = 32) -> float:
    """Env-steps/s of a PPO run of ``total_steps`` on ``num_envs`` humanoid15 with ``reward`` (None: the expert's)."""
    config = PPOConfig(env="humanoid15", reward="bench" if reward else "expert", total_steps=total_steps,
                       num_envs=num_envs, num_steps=num_steps, seed=0, progress_bar=False,
                       checkpoint_every=10_000)
    with tempfile.TemporaryDirectory() as run:
        start = time.perf_counter()
        result = train_from_config(config, Path(run), reward_fn=reward)
        return result.global_step / (time.perf_counter() - start)


def milliseconds_per_call(reward, num_envs: int, calls: int = 200) -> float:
    """Milliseconds of one call of ``reward`` on ``num_envs`` humanoid15 states (after a warm-up call)."""
    from grove_rl.factory import make_vector_env

    env = make_vector_env("humanoid15", num_envs)
    env.reset(seed=0)
    state, action = env.body_state(), torch.zeros(num_envs, env.model.nu)
    env.close()
    reward(state, action)
    start = time.perf_counter()
    for _ in range(calls):
        reward(state, action)
    return 1000 * (time.perf_counter() - start) / calls


def main() -> None:
    """Run (a), (b), (b') alternately, then (c), and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=10, help="PPO updates per run of (a) and (b)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--calls", type=int, default=200, help="reward calls per one-call timing")
    parser.add_argument("--skip-render", action="store_true", help="leave out (c)")
    parser.add_argument("--smoke", action="store_true",
                        help=f"tiny sizes ({SMOKE}): checks that the benchmark runs, figures meaningless")
    args = parser.parse_args()
    if args.smoke:  # the smoke sizes, unless given on the command line
        parser.set_defaults(**SMOKE)
        args = parser.parse_args()
    num_envs = args.num_envs
    torch.set_num_threads(1)
    print(machine())
    torch.manual_seed(0)
    model = Pose2CLIP(Pose2CLIPConfig(encoding="amp15_euler", hidden=[256, 1024], output_dim=512,
                                      clip_pretrained="random", clip_random_seed=0))
    semantic = Pose2ClipReward.from_goal_pose(model, load_goal_pose("arms_raised"))
    llm = LLMReward(sandbox_compiler("humanoid15", None, num_envs)(R_L_CODE), R_L_CODE)
    from grove_rl.rewards.expert import bow

    for label, fn in (("expert bow", bow), ("R_V Pose2CLIP", semantic), ("R_L sandboxed", llm.reward),
                      ("GROVE R_V + R_L", GroveReward(semantic, llm))):
        print(f"one call on {num_envs} states, {label:16s} {milliseconds_per_call(fn, num_envs, args.calls):6.3f} ms")
    steps = args.updates * num_envs * 32
    ppo_steps_per_second(None, num_envs * 32, num_envs)  # untimed: one-time start-up costs would fall on (a)
    figures: dict[str, list[float]] = {"a": [], "b": [], "b'": []}
    for _ in range(args.repeats):
        figures["a"].append(ppo_steps_per_second(None, steps, num_envs))
        figures["b"].append(ppo_steps_per_second(GroveReward(semantic, llm), steps, num_envs))
        figures["b'"].append(ppo_steps_per_second(GroveReward(semantic), steps, num_envs))
    rows = {"a": "(a) expert reward", "b": "(b) GROVE: Pose2CLIP R_V + sandboxed R_L", "b'": "(b') Pose2CLIP R_V alone"}
    for key, label in rows.items():
        runs = " / ".join(f"{v:.0f}" for v in figures[key])
        print(f"{label:44s} {statistics.median(figures[key]):7.0f} env-steps/s (runs {runs})")
    ratio = statistics.median(figures["b"]) / statistics.median(figures["a"])
    print(f"(b) / (a) = {ratio:.3f} (goal >= 0.85); per run: "
          + " / ".join(f"{b / a:.3f}" for a, b in zip(figures["a"], figures["b"])))
    if args.skip_render:
        return
    from pose2clip.render.clip_encoder import ClipImageEncoder

    with tempfile.TemporaryDirectory() as tmp:
        clip_model = tiny_clip_config(tmp) if args.smoke else "ViT-B-32"
        encoder = ClipImageEncoder(clip_model, pretrained="random", batch_size=64)
    render = RenderClipReward.from_instruction("humanoid15", "raise both arms", encoder)
    c = ppo_steps_per_second(render, num_envs * 2, num_envs, num_steps=2)
    render.close()
    label = f"(c) render + CLIP R_V (5 views, {Path(clip_model).stem})"
    print(f"{label:44s} {c:7.2f} env-steps/s ({num_envs} environments)")
    print(f"(c) / (b) = {c / statistics.median(figures['b']):.2e}: Pose2CLIP's GROVE reward trains "
          f"{statistics.median(figures['b']) / c:.0f}x faster")


if __name__ == "__main__":
    main()
