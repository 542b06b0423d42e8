"""Benchmark: what the sandbox costs per call of an LLM-written reward, against the same code as plain Python.

One run prints the machine and, for ``--num-envs`` states of ``humanoid15`` (64 by default), the
microseconds per call of bench_grove's R_L, a reward written the way the paper's examples are (torch
ops on body positions, temperature variables, a dict of components), three ways:

- plain: the code ``exec``-ed as ordinary Python with real torch and math (the naive way, no
  protection; done here only because the code is the benchmarks' own);
- restricted: the function as the sandbox builds it (checked and rewritten source with its guards,
  restricted namespace), called in this process (``load_function``: only the benchmark does that);
- checked: ``SandboxedReward.evaluate_arguments``, the call training makes: the arguments copied to
  the reward's own process, the restricted function called there under its memory limit and
  alarm, the output checked there (shape, dtype, finite, bounded) and again here, the values back.

The three alternate in ``--rounds`` rounds of ``--calls`` calls and the best round of each is
kept, so other processes' load falls on all alike.

    .venv/bin/python benchmarks/bench_sandbox.py [--num-envs 64] [--rounds 15] [--calls 40]
    .venv/bin/python benchmarks/bench_sandbox.py --smoke  # 8 environments, 3 rounds (for tests)
"""

from __future__ import annotations

import argparse
import math
import sys
import timeit
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_envs import machine  # noqa: E402  (one machine line for every grove benchmark)
from bench_grove import R_L_CODE  # noqa: E402  (the paper-style R_L that bench_grove times in PPO)

from grove_rl.factory import make_vector_env  # noqa: E402
from grove_rl.llm.api import constants_for, reward_arguments  # noqa: E402
from grove_rl.llm.sandbox import compile_reward  # noqa: E402
from grove_rl.llm.sandbox.namespace import load_function  # noqa: E402

SMOKE = {"num_envs": 8, "rounds": 3, "calls": 10}


def best_microseconds(variants: dict, rounds: int, calls: int) -> dict[str, float]:
    """The best round's microseconds per call of each variant, the variants interleaved round by round."""
    best = dict.fromkeys(variants, math.inf)
    for _ in range(rounds):
        for name, call in variants.items():
            best[name] = min(best[name], timeit.timeit(call, number=calls) / calls * 1e6)
    return best


def main() -> None:
    """Measure and print the three per-call costs and their ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--calls", type=int, default=40)
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, for the test suite")
    args = parser.parse_args()
    if args.smoke:  # the smoke sizes, unless given on the command line
        parser.set_defaults(**SMOKE)
        args = parser.parse_args()
    torch.set_num_threads(1)
    print(machine())
    env = make_vector_env("humanoid15", args.num_envs, nthread=0)
    env.reset(seed=1)
    arguments = reward_arguments(env.body_state(), torch.zeros(args.num_envs, env.model.nu))
    env.close()
    constants = constants_for("humanoid15")
    reward = compile_reward(R_L_CODE, constants, arguments)
    namespace = {"torch": torch, "math": math, **constants.as_names()}
    exec(R_L_CODE, namespace)  # the naive way: this script's own code, run unprotected
    plain = namespace["compute_reward"]
    restricted = load_function(R_L_CODE, constants.as_names(), reward.limits.max_elements)  # our own code
    variants = {"plain": lambda: plain(**arguments), "restricted": lambda: restricted(**arguments),
                "checked": lambda: reward.evaluate_arguments(arguments)}
    best = best_microseconds(variants, args.rounds, args.calls)
    print(f"per call on {args.num_envs} states (best of {args.rounds} rounds of {args.calls} calls):")
    for name, us in best.items():
        print(f"  {name:10s} {us:8.1f} us   {us / best['plain']:5.2f} x plain")


if __name__ == "__main__":
    main()
