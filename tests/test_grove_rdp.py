"""The reward design loop: the firing rule on scripted F sequences, and regenerations through the LLM and sandbox."""

from __future__ import annotations

import pytest
import torch
from llm_server import Reply, scripted_server

from grove_rl.factory import make_vector_env
from grove_rl.llm.client import LLMConfig, RewardWriter
from grove_rl.llm.sandbox import SandboxError
from grove_rl.rewards.design_loop import DropRule, RDPOptions, RewardDesignLoop
from grove_rl.rewards.grove import GroveReward, LLMReward
from grove_rl.runs.reward_setup import sandbox_compiler

torch.set_num_threads(1)


def fire_steps(sequence, **rule) -> list[int]:
    """The indices of ``sequence`` at which the rule fires."""
    r = DropRule(**rule)
    return [i for i, f in enumerate(sequence) if r.update(f)]


def falling(start: float, steps: int, by: float = 0.01) -> list[float]:
    return [start - by * k for k in range(steps)]


def test_fires_after_exactly_eight_drops_with_the_last_value_below_the_threshold():
    # 9 values, 8 drops, last 0.07 < 0.1: fires on the 9th value (index 8), not before
    assert fire_steps(falling(0.15, 9), drops=8, threshold=0.1) == [8]
    assert fire_steps(falling(0.15, 8), drops=8, threshold=0.1) == []  # 7 drops
    # 8 drops but the last value 0.12 is not below 0.1: no firing until it gets there
    seq = falling(0.20, 9)  # 0.20 .. 0.12
    assert fire_steps(seq, drops=8, threshold=0.1) == []
    assert fire_steps(seq + [0.11, 0.099], drops=8, threshold=0.1) == [10]
    # the threshold is strict: a last value of exactly 0.1 does not fire
    assert fire_steps([0.5 - 0.05 * k for k in range(8)] + [0.1], drops=8, threshold=0.1) == []


def test_a_rise_or_a_repeat_restarts_the_count():
    seq = falling(0.09, 5) + [0.2] + falling(0.08, 9)  # the rise at index 5 restarts the count
    assert fire_steps(seq, drops=8, threshold=0.1) == [13]  # drops from index 6 on, the 8th at 13
    flat = falling(0.09, 5) + [0.05] + falling(0.05, 8)  # 0.05 twice: equal is not a drop
    assert fire_steps(flat, drops=8, threshold=0.1) == []
    assert fire_steps(flat + [-1.0], drops=8, threshold=0.1) == [len(flat)]


def test_the_cool_down_holds_later_firings_and_the_count_restarts_at_each():
    seq = falling(0.0, 40, by=0.001)  # falling all the time, always below 0.1
    assert fire_steps(seq, drops=8, threshold=0.1, cooldown=0) == [8, 16, 24, 32]
    assert fire_steps(seq, drops=8, threshold=0.1, cooldown=20) == [8, 28]  # 20 steps after 8
    assert fire_steps(seq, drops=3, threshold=0.1, cooldown=5) == [3, 8, 13, 18, 23, 28, 33, 38]
    assert fire_steps(seq, drops=8, threshold=-1.0) == []  # never below the threshold


def test_options_are_checked():
    with pytest.raises(ValueError, match="drops"):
        RDPOptions(drops=0)
    with pytest.raises(ValueError, match="cooldown_steps"):
        RDPOptions(cooldown_steps=-1)
    with pytest.raises(ValueError, match="threshold"):
        RDPOptions(threshold=float("nan"))


GOOD = '''```python
def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    """Both hands above the head."""
    head_z = pos[:, BODY["head"], 2]
    hands_z = 0.5 * (pos[:, BODY["left_hand"], 2] + pos[:, BODY["right_hand"], 2])
    temperature_hands = 0.2
    hands_up = torch.exp(-torch.clamp(head_z + 0.2 - hands_z, min=0.0) / temperature_hands)
    return hands_up, {"hands_up": hands_up}
```'''
BETTER = GOOD.replace("temperature_hands = 0.2", "temperature_hands = 0.1")
HOSTILE = "```python\nimport os\ndef compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):\n" \
          "    return pos[:, 0, 2]\n```"


class ScriptedF:
    """An R_V whose batch mean follows a script: one value per call (the F the RDP sees)."""

    __name__ = "scripted"
    label = "script"

    def __init__(self, values):
        self.values, self.calls = list(values), 0

    def __call__(self, state, action):
        value = self.values[min(self.calls, len(self.values) - 1)]
        self.calls += 1
        return torch.full((state.pos.shape[0],), value)


def test_the_loop_regenerates_by_the_rule_sends_refusals_back_and_keeps_the_last_good_reward():
    env = make_vector_env("humanoid15_held", 4)
    env.reset(seed=0)
    state, action = env.body_state(), torch.zeros(4, 26)
    compile_code = sandbox_compiler("humanoid15_held", None, num_envs=4)
    first = GOOD.strip("`").removeprefix("python\n")
    sequence = falling(0.15, 9) * 2 + [0.5] + falling(0.15, 10)  # 8 drops below 0.1 at steps 8, 17 and 26
    semantic = ScriptedF(sequence)
    reward = GroveReward(semantic, LLMReward(compile_code(first), first))
    answers = [HOSTILE, BETTER, Reply(status=500), Reply(status=500)]
    with scripted_server(answers) as server:
        writer = RewardWriter(LLMConfig(model="m", base_url=server.base_url, cache_dir=None, max_attempts=2,
                                        backoff_s=0.0))
        loop = RewardDesignLoop(reward, lambda feedback, previous: writer.generate("raise both arms", "humanoid15_held",
                                                                                   feedback, previous),
                                compile_code, "raise both arms", RDPOptions(cooldown_steps=10, attempts=2),
                                (SandboxError,))
        fired = []
        for step in range(len(sequence)):
            reward(state, action)
            before = len(reward.events)
            loop.on_step(step, env, None)
            if len(reward.events) > before:
                fired.append(step)
        requests = server.requests
    # the drops at step 17 come 9 steps after the firing at 8, within the cool-down of 10
    assert fired == [8, 26]
    accepted, failed = reward.events
    assert accepted["status"] == "accepted" and accepted["in_use"] == "new"
    assert "import os is not allowed" in accepted["reasons"][0] and accepted["old_code"] == first
    assert "temperature_hands = 0.1" in accepted["new_code"] and reward.llm.code == accepted["new_code"]
    assert accepted["F"] == pytest.approx(sequence[:9])
    # what the LLM was told: the F values and the instruction, then the sandbox's refusal with its code
    feedback = requests[0]["messages"][-1]["content"]
    assert "fell 8 times in a row" in feedback and "0.070" in feedback and "raise both arms" in feedback
    assert "The sandbox refused your code" in requests[1]["messages"][-1]["content"]
    assert "import os" in requests[1]["messages"][-2]["content"]  # the refused code, as the assistant's answer
    # the LLM fails (HTTP 500 twice): the better reward stays in use
    assert failed["status"] == "llm_failed" and failed["in_use"] == "previous R_L" and "500" in failed["reasons"][0]
    assert reward.llm.code == accepted["new_code"] and len(requests) == 4
    env.close()


def test_the_cool_down_counts_environment_steps():
    """--rdp-cooldown-steps counts environment steps: a vector step of 64 environments is 64 of them."""
    rule = DropRule(drops=8, threshold=0.1, cooldown=1000)
    fired = [i for i, f in enumerate(falling(0.0, 40, by=0.001)) if rule.update(f, steps=64)]
    assert fired == [8, 24]  # 16 vector steps = 1024 environment steps after the first firing (8 would be 512)


def test_the_loop_counts_global_steps_and_every_attempts_reason_is_kept():
    from grove_rl.rewards.design_loop import request_reward

    semantic = ScriptedF(falling(0.0, 40, by=0.001))
    reward = GroveReward(semantic)
    asked = []

    def ask(feedback, previous):
        asked.append(feedback)
        return "code"

    ask.retries = lambda: ["timed out after 1 s (the whole request)"]
    loop = RewardDesignLoop(reward, ask, lambda code: (_ for _ in ()).throw(SandboxError("line 1: refused")),
                            "raise both arms", RDPOptions(cooldown_steps=1000, attempts=2), (SandboxError,))
    env = make_vector_env("humanoid15", 2, nthread=0)
    env.reset(seed=0)
    state, action = env.body_state(), torch.zeros(2, env.model.nu)
    env.close()
    for step in range(40):
        reward(state, action)
        loop.on_step((step + 1) * 64)
    assert [e["global_step"] for e in reward.events] == [9 * 64, 25 * 64]
    event = reward.events[0]
    assert event["status"] == "refused" and event["reasons"] == [
        "LLM request retried: timed out after 1 s (the whole request)", "line 1: refused",
        "LLM request retried: timed out after 1 s (the whole request)", "line 1: refused"]
    assert "(try 1 of 2)" in asked[1]
    _, outcome = request_reward(ask, lambda code: code, None, None, 2, (SandboxError,))
    assert outcome["status"] == "accepted" and outcome["reasons"] == [
        "LLM request retried: timed out after 1 s (the whole request)"]
