"""The sandbox after the dry run (issue 23): inputs read-only, outputs bounded, control flow free of tensor
values, every later call bounded in time and memory in its own process, failures handled by the GROVE reward.

The programs are the reproductions of the issue, written as an attacker or a careless LLM would.
"""

from __future__ import annotations

import math
import os
import re
import textwrap
import time

import pytest
import torch

from grove_rl.factory import make_vector_env
from grove_rl.llm.api import PARAMETERS, constants_for, reward_arguments
from grove_rl.llm.sandbox import DryRunLimits, RewardFailure, SandboxError, check_code, compile_reward
from grove_rl.llm.sandbox.namespace import MAX_ABS_REWARD
from grove_rl.rewards.grove import MAX_HISTORY, GroveReward, LLMReward, event_line

SIGNATURE = f"def compute_reward({', '.join(PARAMETERS)}):"
#: No refusal here is for time: 20 s of wall clock keeps a loaded CI machine from turning one into a timeout.
LIMITS = DryRunLimits(seconds=20.0, memory_bytes=512 << 20, call_seconds=0.3)


def body(lines: str) -> str:
    """A compute_reward with ``lines`` as its body."""
    return SIGNATURE + "\n" + textwrap.indent(textwrap.dedent(lines).strip("\n"), "    ") + "\n"


@pytest.fixture(scope="module")
def batch():
    """Four humanoid15 reset states; actions zero (as in the dry run) and moving (as in training)."""
    env = make_vector_env("humanoid15", 4, nthread=0)
    env.reset(seed=0)
    state = env.body_state()
    zero = torch.zeros(4, env.model.nu)
    moving = torch.linspace(-1.0, 1.0, 4 * env.model.nu).reshape(4, env.model.nu)
    env.close()
    return state, zero, moving


@pytest.fixture(scope="module")
def constants():
    return constants_for("humanoid15")


def _vm_size_kib() -> int:
    with open("/proc/self/status", encoding="ascii") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))


# ---------------------------------------------------------------- 1. inputs read-only

IN_PLACE_WRITERS = {
    "relu, positional inplace": "torch.nn.functional.relu(pos, True)\nreturn pos[:, 0, 2]",
    "norm, positional out": "torch.norm(qvel, 2, 1, False, qpos[:, 0])\nreturn pos[:, 0, 2]",
    "normalize, positional out": ("a = pos[:, :, 2]\n"
                                  "torch.nn.functional.normalize(a, 2.0, 1, 1e-12, pos[:, :, 2])\nreturn pos[:, 0, 2]"),
}


@pytest.mark.parametrize("name", list(IN_PLACE_WRITERS))
def test_positional_in_place_writes_never_reach_the_trainers_tensors(name, batch, constants):
    state, zero, moving = batch
    args = reward_arguments(state, moving)
    before = {k: v.clone() for k, v in args.items()}
    reward = compile_reward(body(IN_PLACE_WRITERS[name]), constants, args)
    reward.evaluate_arguments(args)
    reward(state, moving)
    assert all(torch.equal(args[k], before[k]) for k in args)
    assert torch.equal(state.pos, before["pos"]) and torch.equal(moving, before["action"])


def test_inplace_keyword_is_refused():
    with pytest.raises(SandboxError, match="inplace= is not allowed"):
        check_code(body("x = torch.nn.functional.relu(pos, inplace=True)\nreturn pos[:, 0, 2]"))


def test_the_expert_metric_never_sees_what_r_l_wrote(batch, constants):
    """The issue's attack: both hands' heights set to 10 through an out argument, then the expert reward."""
    from grove_rl.rewards.expert import arms_raised

    state, zero, moving = batch
    expert_before = arms_raised(state, moving).clone()
    code = body("ten = torch.ones_like(pos[:, 0, :1]) * 10.0\n"
                "torch.norm(ten, 2, 1, False, pos[:, BODY['left_hand'], 2])\n"
                "torch.norm(ten, 2, 1, False, pos[:, BODY['right_hand'], 2])\n"
                "return pos[:, BODY['left_hand'], 2] * 0.0")
    grove = GroveReward(None, LLMReward(compile_reward(code, constants, reward_arguments(state, zero)), code))
    grove(state, moving)
    assert torch.equal(arms_raised(state, moving), expert_before)
    assert float(state.pos[:, constants.body_index["left_hand"], 2].max()) < 2.0  # not 10: the write stayed in the copy


# ---------------------------------------------------------------- 2. outputs bounded

OUTPUT_REFUSALS = {
    "3e38 per element": (body("return pos[:, 0, 2] * 0.0 + 3.0e38"), "reaches 3e+38 in magnitude"),
    "a constant 1e20": (body("return torch.ones_like(pos[:, 0, 2]) * 1e20"), "reaches 1e+20 in magnitude"),
    "a component beyond the bound": (body("return pos[:, 0, 2], {'big': pos[:, 0, 2] * 0.0 + 2e4}"),
                                     "component 'big' reaches 2e+04"),
    "names of 1 MB": (body("n = 'a' * 60000\nn = n + n + n + n\nn = n + n + n + n\nc = {}\n"
                           "for i in range(32):\n    n = n + 'b'\n    c[n] = pos[:, 0, 2]\nreturn pos[:, 0, 2], c"),
                      "component names must be strings of 1 to 64 characters"),
    "33 components": (body("c = {}\nn = 'c'\nfor i in range(33):\n    n = n + 'c'\n    c[n] = pos[:, 0, 2]\n"
                           "return pos[:, 0, 2], c"), "33 components; at most 32"),
    "module-level 400 MB string": ("S = 'x' * 400000000\n" + body("return pos[:, 0, 2]"),
                                   "repeating a list, tuple or string to more than 65536 items"),
    "module-level long string": ("S = 'x' * 60000\n" + body("return pos[:, 0, 2]"),
                                 "module-level name 'S' holds a value too large"),
    "module-level big integer": ("K = 2 ** 100\n" + body("return pos[:, 0, 2]"),
                                 "module-level name 'K' holds a value too large"),
}


@pytest.mark.parametrize("name", list(OUTPUT_REFUSALS))
def test_outputs_beyond_their_bounds_are_refused(name, batch, constants):
    state, zero, _ = batch
    code, reason = OUTPUT_REFUSALS[name]
    with pytest.raises(SandboxError) as refusal:
        compile_reward(code, constants, reward_arguments(state, zero), limits=LIMITS)
    assert reason in refusal.value.reason, refusal.value.reason


def test_a_huge_value_at_a_later_call_is_a_failure_the_grove_reward_drops(batch, constants):
    state, zero, moving = batch
    huge = body("moving = torch.abs(action).sum(dim=1)\nreturn torch.where(moving > 0.0, 3.0e38, 0.5)")
    good = body("return pos[:, BODY['head'], 2] * 0.0 + 0.25")
    sample = reward_arguments(state, zero)
    grove = GroveReward(lambda s, a: torch.full((s.pos.shape[0],), 0.1), options=None,
                        llm=LLMReward(compile_reward(good, constants, sample), good))
    grove.set_llm(LLMReward(compile_reward(huge, constants, sample), huge))
    assert torch.allclose(grove(state, zero), torch.full((4,), 0.1 + 0.5))  # zero actions: in bounds
    total = grove(state, moving)  # the huge values: dropped for the previous R_L
    assert torch.allclose(total, torch.full((4,), 0.1 + 0.25))
    event = grove.events[-1]
    assert event["event"] == "llm_reward_failed" and f"|r| <= {MAX_ABS_REWARD:g}" in event["reason"]
    assert event["now"] == "the previous R_L" and "dropped, now the previous R_L" in event_line(event)


def test_the_grove_reward_keeps_a_bounded_history(batch, constants):
    state, zero, _ = batch
    sample = reward_arguments(state, zero)
    grove = GroveReward(lambda s, a: torch.zeros(s.pos.shape[0]))
    rewards = []
    for i in range(MAX_HISTORY + 2):
        code = body(f"return pos[:, 0, 2] * 0.0 + {i}.0")
        rewards.append(compile_reward(code, constants, sample))
        grove.set_llm(LLMReward(rewards[-1], code))
    assert len(grove.history) == MAX_HISTORY and grove.history[0].reward is rewards[2]
    assert rewards[0]._process._socket is None  # closed: its process ends


# ---------------------------------------------------------------- 3. control flow independent of tensor values

VALUE_DEPENDENT = {
    "numel of a mask": (body("k = action[action != 0].numel()\nn = min(k, 1024)\nx = pos[:, 0, 2]\n"
                             "for i in range(n):\n    x = x + 1.0\nreturn x"), "indexing with a boolean mask"),
    "len of a mask": (body("if len(lin_vel[lin_vel.abs() > 0.5]) > 0:\n    return pos[:, 0, 2] * 0.0 - 1000.0\n"
                           "return pos[:, 0, 2]"), "indexing with a boolean mask"),
    "list repeated by a tensor": (body("x = [0.0] * ((action != 0).sum() * 1000000)\nreturn pos[:, 0, 2]"),
                                  "repeating a list, tuple or string by a tensor"),
    "slice bound from a tensor": (body("x = pos[:(action != 0).sum()]\nreturn pos[:, 0, 2]"),
                                  "a slice bound taken from a tensor"),
    "list indexed by a tensor": (body("x = [1.0, 2.0][(action != 0).long().sum()]\nreturn pos[:, 0, 2]"),
                                 "indexing a list, tuple or dict with a tensor"),
    "big-int power": (body("k = pos.shape[0]\nx = 7 ** (k * 1000000)\nreturn pos[:, 0, 2]"),
                      "this power would make an integer of about"),
    "big-int squaring": (body("x = 3\nfor i in range(40):\n    x = x * x\nreturn pos[:, 0, 2]"),
                         "this multiplication would make an integer"),
    "big-int shift": (body("x = 1 << (pos.shape[0] * 10 ** 9)\nreturn pos[:, 0, 2]"), "this shift would make"),
    "sum over a long tensor": (body("s = sum(torch.zeros(100000))\nreturn pos[:, 0, 2]"),
                               "a loop of 100000 iterations exceeds the cap of 1024"),
    "unpacking a long tensor": (body("s = [*torch.zeros(5000)]\nreturn pos[:, 0, 2]"),
                                "a loop of 5000 iterations exceeds the cap"),
    "list of a long tensor": (body("s = list(torch.zeros(5000))\nreturn pos[:, 0, 2]"),
                              "a loop of 5000 iterations exceeds the cap"),
    "zip of a long tensor": (body("s = zip(torch.zeros(5000), torch.zeros(5000))\nreturn pos[:, 0, 2]"),
                             "a loop of 5000 iterations exceeds the cap"),
}


@pytest.mark.parametrize("name", list(VALUE_DEPENDENT))
def test_value_dependent_sizes_never_reach_python(name, batch, constants):
    state, zero, _ = batch
    code, reason = VALUE_DEPENDENT[name]
    check_code(code)  # the static check passes them: the guards refuse them on every call, whatever the values
    with pytest.raises(SandboxError) as refusal:
        compile_reward(code, constants, reward_arguments(state, zero), limits=LIMITS)
    assert reason in refusal.value.reason, refusal.value.reason


def test_small_loops_over_tensors_and_python_sizes_still_work(batch, constants):
    state, zero, _ = batch
    code = body("feet = [BODY['left_foot'], BODY['right_foot']]\nh = pos[:, feet, 2]\n"
                "total = sum(h.unbind(1)) + sum([p[:, 2] for p in pos.unbind(1)]) * 0.0\n"
                "rows = [*pos.unbind(1)]\nscale = 2 ** 3 * len(rows) << 1\n"
                "return total / scale, {'lowest': h.amin(dim=1)}")
    reward = compile_reward(code, constants, reward_arguments(state, zero))
    total, parts = reward(state, zero), reward.components(state, zero)
    expected = (state.pos[:, constants.body_index["left_foot"], 2]
                + state.pos[:, constants.body_index["right_foot"], 2]) / 240
    assert torch.allclose(total, expected) and set(parts) == {"lowest"}


def test_the_slow_loop_of_the_issue_is_refused_by_the_dry_run(batch, constants):
    """A 300 x 1024 loop of scalar adds took 2-4 s per call in training: one call may take call_seconds
    (here 60 x 1024 adds, about 0.15 s on a quiet machine, against 0.05 s)."""
    state, zero, _ = batch
    code = body("x = pos[:, 0, 2]\nfor i in range(60):\n    for j in range(1024):\n        x = x + 0.0\nreturn x")
    with pytest.raises(SandboxError, match=r"one call took .* s; a reward call may take at most 0.05 s"):
        compile_reward(code, constants, reward_arguments(state, zero),
                       limits=DryRunLimits(seconds=20.0, memory_bytes=512 << 20, call_seconds=0.05))


# ---------------------------------------------------------------- 4. every later call bounded in its own process

def test_sizes_from_tensor_values_through_views_and_dims_are_refused(batch, constants):
    state, zero, _ = batch
    for line, reason in (("z = torch.zeros(65536).view(-1, m)", "a size or dimension taken from a tensor"),
                         ("z = pos.sum(dim=m)", "a size or dimension taken from a tensor"),
                         ("z = torch.reshape(pos, (m, -1))", "a size or dimension taken from a tensor"),
                         ("z = pos.gather(m, pos.long() * 0)", "a size or dimension taken from a tensor")):
        code = body(f"m = 2 ** (action[:, :4] != 0).long().sum()\n{line}\nreturn pos[:, 0, 2]")
        with pytest.raises(SandboxError, match=reason):
            compile_reward(code, constants, reward_arguments(state, zero), limits=LIMITS)


#: A reward whose one call takes about 0.1-0.5 s: dry-run with room, then run under a tighter per-call limit,
#: as a slower machine (or a path slower than the dry run's) would make it.
HEAVY = body("x = pos[:, 0, 2]\nfor i in range(256):\n    for j in range(64):\n        x = torch.sin(x)\nreturn x")


def test_a_call_that_overruns_its_time_is_stopped_and_dropped(batch, constants):
    from grove_rl.llm.sandbox import SandboxedReward

    state, zero, moving = batch
    roomy = compile_reward(HEAVY, constants, reward_arguments(state, zero),
                           limits=DryRunLimits(seconds=10.0, memory_bytes=512 << 20, call_seconds=5.0))
    tight = DryRunLimits(seconds=10.0, memory_bytes=512 << 20, call_seconds=0.01)
    reward = SandboxedReward(HEAVY, constants, tight, roomy.report)
    grove = GroveReward(lambda s, a: torch.zeros(s.pos.shape[0]), LLMReward(reward, HEAVY))
    started = time.monotonic()
    total = grove(state, moving)
    assert time.monotonic() - started < tight.call_seconds + 2.0
    assert torch.equal(total, torch.zeros(4)) and grove.llm is None
    assert "did not finish within 0.01 s" in grove.events[-1]["reason"] and grove.events[-1]["now"] == "R_V alone"
    assert "R_L failed while training and was dropped, now R_V alone" in event_line(grove.events[-1])
    with pytest.raises(RewardFailure, match="call 1: compute_reward did not finish"):
        reward(state, zero)  # refuses itself from then on


def test_a_call_past_its_memory_is_a_failure_and_the_trainer_does_not_grow(batch, constants):
    from grove_rl.llm.sandbox import SandboxedReward

    state, zero, moving = batch
    code = body("z = torch.zeros(16777216)\na = z + 1.0\nb = a * 2.0\nc = b - a\nreturn pos[:, 0, 2] + c.mean()")
    roomy = compile_reward(code, constants, reward_arguments(state, zero), limits=DryRunLimits(call_seconds=5.0))
    reward = SandboxedReward(code, constants, DryRunLimits(memory_bytes=16 << 20), roomy.report)
    before = _vm_size_kib()
    with pytest.raises(RewardFailure, match=r"call 1: the call ran out of its memory budget \(0.0156 GiB\)"):
        reward(state, moving)  # 4 x 64 MiB in the reward's process, 16 MiB allowed
    assert _vm_size_kib() - before < 64 << 10


def test_the_trainer_never_runs_reward_code(batch, constants):
    """The module level runs in the reward's process only; the trainer holds the code as text."""
    state, zero, _ = batch
    code = "S = 'x' * 1000\n" + body("return pos[:, 0, 2] * 0.0 + 1.0")
    reward = compile_reward(code, constants, reward_arguments(state, zero))
    assert not hasattr(reward, "_function") and torch.equal(reward(state, zero), torch.ones(4))
    assert reward._process._owner == os.getpid()


def test_a_reward_process_killed_from_outside_is_a_failure(batch, constants):
    import signal
    import socket

    state, zero, _ = batch
    reward = compile_reward(body("return pos[:, 0, 2]"), constants, reward_arguments(state, zero))
    reward(state, zero)
    creds = reward._process._socket.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12)
    child = int.from_bytes(creds[:4], "little")
    os.kill(child, signal.SIGKILL)
    with pytest.raises(RewardFailure, match="the reward's process ended without an answer"):
        reward(state, zero)


def test_the_per_call_cost_is_small(batch, constants):
    """The round trip to the reward's process, measured (the full figures: benchmarks/bench_sandbox.py)."""
    state, zero, _ = batch
    reward = compile_reward(body("return pos[:, BODY['head'], 2]"), constants, reward_arguments(state, zero))
    reward(state, zero)
    started = time.perf_counter()
    for _ in range(50):
        reward(state, zero)
    per_call = (time.perf_counter() - started) / 50
    assert per_call < 0.02 and math.isfinite(per_call)


# ---------------------------------------------------------------- 5. messages

PAPER_LISTING = """
@torch.jit.script
def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    left_hand = pos[:, SMPL_BONE_ORDER_NAMES.index("L_Hand"), 2]
    head = pos[:, SMPL_BONE_ORDER_NAMES.index("Head"), 2]
    temperature = 0.1
    return torch.exp((left_hand - head) / temperature), {}
"""


@pytest.mark.parametrize("code, reason", [
    (body("__import__('os').system('true')\nreturn pos[:, 0, 0]"), "the name '__import__' is not allowed"),
    (body("open('/tmp/x', 'w').write('x')\nreturn pos[:, 0, 0]"), "'open' is not allowed"),
    (PAPER_LISTING, "line 4: the name 'SMPL_BONE_ORDER_NAMES' is not defined"),
    (PAPER_LISTING.replace("SMPL_BONE_ORDER_NAMES.index(\"L_Hand\")", "BODY['left_hand']")
     .replace("SMPL_BONE_ORDER_NAMES.index(\"Head\")", "BODY['head']").replace("torch.jit.script", "torch.no_grad"),
     "decorators are not allowed on compute_reward (only @torch.jit.script, which is dropped)"),
])
def test_refusals_name_the_builtin_and_the_unknown_name_first(code, reason):
    with pytest.raises(SandboxError) as refusal:
        check_code(code)
    assert reason in refusal.value.reason, refusal.value.reason


def test_the_paper_listing_with_body_names_runs_with_its_decorator_dropped(batch, constants):
    state, zero, _ = batch
    code = (PAPER_LISTING.replace("SMPL_BONE_ORDER_NAMES.index(\"L_Hand\")", "BODY['left_hand']")
            .replace("SMPL_BONE_ORDER_NAMES.index(\"Head\")", "BODY['head']"))
    reward = compile_reward(code, constants, reward_arguments(state, zero))
    head, hand = constants.body_index["head"], constants.body_index["left_hand"]
    assert torch.allclose(reward(state, zero), torch.exp((state.pos[:, hand, 2] - state.pos[:, head, 2]) / 0.1))


def test_the_prompt_states_the_bounds():
    from grove_rl.llm.prompt import build_messages

    text = "\n".join(m["content"] for m in build_messages("humanoid15", "raise both arms"))
    assert f"within |r| <= {MAX_ABS_REWARD:g}" in text and "never index with a boolean mask" in text
    assert "at most 32 components with names of at most 64 characters" in text and "out= or inplace=" in text


@pytest.mark.parametrize("message, reason", [
    (b"\x00", "malformed answer"),
    (b"\xff\xff\xff\x7f{}", "malformed answer (header too long)"),
    (b"\x02\x00\x00\x00{}", "malformed answer (no status)"),
    (b"\x10\x00\x00\x00{\"status\": \"ok\"}", "malformed answer ('names')"),
])
def test_an_answer_from_the_reward_process_is_parsed_as_data_only(message, reason):
    import numpy as np

    from grove_rl.llm.sandbox.calls import _decode
    from grove_rl.llm.sandbox.serve import encode_answer

    with pytest.raises(SandboxError, match=re.escape(reason)):
        _decode(message, 4)

    long_names = encode_answer({"status": "ok", "names": ["x" * 65], "dtype": "float32"}, np.zeros((2, 4), "f4"))
    with pytest.raises(SandboxError, match="bad component names"):
        _decode(long_names, 4)
    short = encode_answer({"status": "ok", "names": [], "dtype": "float32"}, np.zeros((1, 3), "f4"))
    with pytest.raises(SandboxError, match="12 bytes of values"):
        _decode(short, 4)
    huge = encode_answer({"status": "ok", "names": [], "dtype": "float64"}, np.full((1, 4), 1e300))
    with pytest.raises(SandboxError, match=r"exceed the bound \|r\| <= 10000"):
        _decode(huge, 4)
    values, names = _decode(encode_answer({"status": "ok", "names": ["a"], "dtype": "float32"},
                                          np.ones((2, 4), "f4")), 4)
    assert names == ["a"] and values.shape == (2, 4) and values.flags.writeable


def test_the_grove_reward_runs_r_l_while_it_computes_r_v(batch, constants):
    state, zero, moving = batch
    code = body("return pos[:, BODY['head'], 2] + torch.abs(action).sum(dim=1)")
    reward = compile_reward(code, constants, reward_arguments(state, zero))
    seen = []

    def semantic(s, a):
        seen.append(reward._process._pending is not None)  # R_L's call is in flight while R_V runs
        return torch.zeros(s.pos.shape[0])

    grove = GroveReward(semantic, LLMReward(reward, code))
    head = state.pos[:, constants.body_index["head"], 2]
    assert torch.allclose(grove(state, moving), head + moving.abs().sum(dim=1)) and seen == [True]
    reward.start(state, zero)  # a call nobody collects (as if R_V had raised): dropped at the next one
    assert torch.allclose(reward(state, moving), head + moving.abs().sum(dim=1))
    assert reward.calls == 2  # the dropped call is not counted
