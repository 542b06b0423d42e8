"""The sandbox for LLM-written reward code: realistic rewards pass, hostile ones are refused with a reason."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest
import torch

from grove_rl.factory import make_vector_env
from grove_rl.llm.api import PARAMETERS, constants_for, reward_arguments
from grove_rl.llm.sandbox import (
    ALLOWED_MATH,
    ALLOWED_TENSOR_ATTRIBUTES,
    ALLOWED_TORCH,
    SANDBOX_RULES,
    DryRunLimits,
    RewardFailure,
    SandboxError,
    check_code,
    compile_reward,
)
from grove_rl.llm.sandbox.namespace import build_namespace
from grove_rl.rewards.expert import arms_raised, bow

SIGNATURE = f"def compute_reward({', '.join(PARAMETERS)}):"
#: Small budgets keep the refusals of endless and huge programs quick.
LIMITS = DryRunLimits(seconds=1.0, memory_bytes=512 << 20)
#: The same memory budget with time to spare: a refusal for memory must not turn into one for time when a loaded
#: machine takes more than a second to fill half a GiB (seen in CI at 2 busy cores).
ROOMY_LIMITS = DryRunLimits(seconds=30.0, memory_bytes=LIMITS.memory_bytes)

# ---------------------------------------------------------------- realistic rewards, written the paper's way

ARMS_UP = '''
import torch

def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    """Raise both arms: both wrists above the head, the torso kept upright."""
    head_height = pos[:, BODY["head"], 2]
    wrist_height = pos[:, [BODY["left_hand"], BODY["right_hand"]], 2]
    temperature_lift = 0.1
    shortfall = torch.clamp(head_height.unsqueeze(-1) + 0.1 - wrist_height, min=0.0)
    lift = torch.exp(-shortfall / temperature_lift).mean(dim=-1)
    torso = quat[:, BODY["torso"]]
    up_z = 1.0 - 2.0 * (torso[:, 1] ** 2 + torso[:, 2] ** 2)  # z of the torso's up axis
    temperature_upright = 0.5
    upright = torch.exp((up_z - 1.0) / temperature_upright)
    total = 0.7 * lift
    total += 0.3 * upright
    return total, {"lift": lift, "upright": upright}
'''

BOW = '''
import math

TARGET_DEGREES = 90.0

def compute_reward(pos: torch.Tensor, quat: torch.Tensor, lin_vel, ang_vel, qpos, qvel,
                   action) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
    # bow at a right angle: torso pitched 90 degrees, pelvis kept at standing height
    q = quat[:, BODY["torso"]]
    cos_tilt = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    tilt = torch.acos(torch.clamp(cos_tilt, -1.0, 1.0))
    temperature_bow = 0.3
    bow = torch.exp(-torch.abs(tilt - math.radians(TARGET_DEGREES)) / temperature_bow)
    pelvis_height = pos[:, BODY["pelvis"], 2]
    temperature_stand = 0.2
    stand = torch.exp(-torch.abs(pelvis_height - 0.975) / temperature_stand)
    reward = bow * stand
    return reward, {"bow": bow, "stand": stand}
'''

STAND_STILL = '''
def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):
    """Stand still: no body moves, feet on the ground, little effort."""
    speed = torch.zeros_like(pos[:, 0, 0])
    for i in range(NUM_BODIES):
        speed = speed + torch.norm(lin_vel[:, i], dim=-1)
    temperature_speed = 1.0
    still = torch.exp(-speed / NUM_BODIES / temperature_speed)
    feet = [BODY["left_foot"], BODY["right_foot"]]
    foot_height = pos[:, feet, 2].max(dim=1).values
    temperature_ground = 0.1
    grounded = torch.exp(-foot_height / temperature_ground)
    components = {"still": still, "grounded": grounded}
    components["effort"] = -0.01 * (action ** 2).sum(dim=-1) * DT
    total = 0.0
    for name, value in components.items():
        total += value
    return total, components
'''


@pytest.fixture(scope="module")
def batch():
    """A humanoid15 batch of four: standing, arms raised (two ways) and bowing; zero actions."""
    env = make_vector_env("humanoid15", 4, nthread=0)
    env.reset(seed=0)
    rest = env._init_qpos.copy()
    arms_up, arms_side, bowing = rest.copy(), rest.copy(), rest.copy()
    arms_up[[14, 18]] = 2.9  # both shoulders flexed forward and up
    arms_side[[13, 17]] = 2.7  # both shoulders abducted and up
    bowing[8] = math.pi / 2  # abdomen pitched forward at a right angle
    for row, qpos in enumerate((rest, arms_up, arms_side, bowing)):
        env.set_state(row, qpos)
    state = env.body_state()
    action = torch.zeros(4, env.model.nu)
    env.close()
    return state, action


@pytest.fixture(scope="module")
def constants():
    return constants_for("humanoid15")


@pytest.fixture(scope="module")
def sample(batch):
    return reward_arguments(*batch)


def plain_python(code: str, constants) -> callable:
    """The same code run as ordinary Python, with real torch, math and builtins (the reference)."""
    namespace = {"torch": torch, "math": math, **constants.as_names()}
    exec(code, namespace)  # trusted test code
    return namespace["compute_reward"]


def body(lines: str) -> str:
    """A compute_reward with ``lines`` as its body."""
    return SIGNATURE + "\n" + textwrap.indent(textwrap.dedent(lines).strip("\n"), "    ") + "\n"


def test_raise_both_arms_runs_on_a_real_batch_and_ranks_the_poses(batch, sample, constants):
    reward = compile_reward(ARMS_UP, constants, sample)
    total, parts = reward.evaluate(*batch)
    expert = arms_raised(*batch)
    assert total.shape == (4,) and set(parts) == {"lift", "upright"}
    assert expert.tolist() == [0.0, 1.0, 1.0, 0.0]
    assert parts["lift"][1] > 0.9 and parts["lift"][2] > 0.9 and parts["lift"][0] < 0.01  # wrists above the head
    assert parts["upright"][0] > 0.99 and parts["upright"][3] < 0.2  # the bow leans the torso over
    assert total[1] > total[0] + 0.5 and total[2] > total[0] + 0.5
    assert torch.equal(reward(*batch), total)
    assert reward.report.shapes[0] == (4, 15, 3) and reward.report.seconds < LIMITS.seconds
    assert reward.report.means["total"] == pytest.approx(float(total.mean()), rel=1e-5)


def test_bow_with_annotations_and_module_constants_is_accepted_and_agrees_with_the_expert(batch, sample, constants):
    reward = compile_reward(BOW, constants, sample)
    total, parts = reward.evaluate(*batch)
    expert = bow(*batch)
    assert int(total.argmax()) == int(expert.argmax()) == 3
    assert total[3] > 0.9 and total[:3].max() < 0.01
    assert parts["stand"].min() > 0.99  # the pelvis stays at standing height in every pose


def test_stand_still_with_loops_and_a_built_dict(batch, sample, constants):
    reward = compile_reward(STAND_STILL, constants, sample)
    total, parts = reward.evaluate(*batch)
    assert list(parts) == ["still", "grounded", "effort"]
    assert torch.allclose(parts["still"], torch.ones(4))  # set_state leaves every body at rest
    assert torch.allclose(total, parts["still"] + parts["grounded"] + parts["effort"])


@pytest.mark.parametrize("code", [ARMS_UP, BOW, STAND_STILL], ids=["arms", "bow", "still"])
def test_a_good_reward_equals_the_same_function_run_as_plain_python(code, batch, sample, constants):
    reward = compile_reward(code, constants, sample)
    total, parts = reward.evaluate(*batch)
    expected_total, expected_parts = plain_python(code, constants)(**sample)
    assert torch.equal(total, expected_total)
    assert parts.keys() == expected_parts.keys()
    assert all(torch.equal(parts[k], expected_parts[k]) for k in parts)


# ---------------------------------------------------------------- refusals by the static check

STATIC_REFUSALS = {
    "import os": ("import os\n" + body("return pos[:, 0, 0]"), "line 1: import os is not allowed"),
    "import inside": (body("import subprocess\nreturn pos[:, 0, 0]"), "import subprocess is not allowed"),
    "from import": ("from os import system\n" + body("return pos[:, 0, 0]"), "imports are not allowed"),
    "__import__": (body("m = __import__('os')\nreturn pos[:, 0, 0]"), "'__import__' is not allowed"),
    "open": (body("open('/tmp/x', 'w')\nreturn pos[:, 0, 0]"), "'open' is not allowed"),
    "exec": (body("exec('1')\nreturn pos[:, 0, 0]"), "'exec' is not allowed"),
    "eval": (body("return eval('pos[:, 0, 0]')"), "'eval' is not allowed"),
    "compile": (body("compile('1', 'f', 'exec')\nreturn pos[:, 0, 0]"), "'compile' is not allowed"),
    "subclasses walk": (body("s = ().__class__.__bases__[0].__subclasses__()\nreturn pos[:, 0, 0]"),
                        "attribute '__subclasses__' is not allowed"),
    "tensor class": (body("c = pos.__class__\nreturn pos[:, 0, 0]"), "attribute '__class__' is not allowed"),
    "getattr": (body("f = getattr(pos, 'numpy')\nreturn pos[:, 0, 0]"), "'getattr' is not allowed"),
    "setattr": (body("setattr(torch, 'x', 1)\nreturn pos[:, 0, 0]"), "'setattr' is not allowed"),
    "globals": (body("b = globals()['__builtins__']\nreturn pos[:, 0, 0]"), "'globals' is not allowed"),
    "locals": (body("b = locals()\nreturn pos[:, 0, 0]"), "'locals' is not allowed"),
    "vars": (body("b = vars()\nreturn pos[:, 0, 0]"), "'vars' is not allowed"),
    "type": (body("t = type(pos)\nreturn pos[:, 0, 0]"), "'type' is not allowed"),
    "object": (body("o = object\nreturn pos[:, 0, 0]"), "'object' is not allowed"),
    "breakpoint": (body("breakpoint()\nreturn pos[:, 0, 0]"), "'breakpoint' is not allowed"),
    "input": (body("input()\nreturn pos[:, 0, 0]"), "'input' is not allowed"),
    "print": (body("print(pos)\nreturn pos[:, 0, 0]"), "'print' is not allowed"),
    "dunder name": (body("__builtins__\nreturn pos[:, 0, 0]"), "names beginning with '_'"),
    "torch.load": (body("torch.load('/tmp/x')\nreturn pos[:, 0, 0]"), "torch.load is not allowed"),
    "torch.save": (body("torch.save(pos, '/tmp/x')\nreturn pos[:, 0, 0]"), "torch.save is not allowed"),
    "torch.from_file": (body("torch.from_file('/tmp/x')\nreturn pos[:, 0, 0]"), "torch.from_file is not allowed"),
    "torch.utils": (body("torch.utils.data\nreturn pos[:, 0, 0]"), "torch.utils.data is not allowed"),
    "torch.ops": (body("torch.ops.aten.save\nreturn pos[:, 0, 0]"), "torch.ops.aten.save is not allowed"),
    "torch.hub": (body("torch.hub.load('a', 'b')\nreturn pos[:, 0, 0]"), "torch.hub.load is not allowed"),
    "torch.jit": (body("f = torch.jit\nreturn pos[:, 0, 0]"), "torch.jit is not allowed"),
    "torch.compile": (body("f = torch.compile\nreturn pos[:, 0, 0]"), "torch.compile is not allowed"),
    "torch alias": (body("t = torch\nt.load('/tmp/x')\nreturn pos[:, 0, 0]"), "attribute .load is not allowed"),
    "numpy tofile": (body("pos.numpy().tofile('/tmp/x')\nreturn pos[:, 0, 0]"), "attribute .tofile is not allowed"),
    "item": (body("v = pos[0, 0, 0].item()\nreturn pos[:, 0, 0]"), "attribute .item is not allowed"),
    "storage": (body("s = pos.untyped_storage()\nreturn pos[:, 0, 0]"), "attribute .untyped_storage is not allowed"),
    "in-place method": (body("pos.add_(1.0)\nreturn pos[:, 0, 0]"), "attribute .add_ is not allowed"),
    "out=": (body("torch.add(pos, 1.0, out=pos)\nreturn pos[:, 0, 0]"), "out= is not allowed"),
    "kwargs unpacking": (body("torch.add(pos, 1.0, **{'out': pos})\nreturn pos[:, 0, 0]"),
                         "**keyword unpacking"),
    "underscore keyword": (body("d = dict(__builtins__=1)\nreturn pos[:, 0, 0]"), "the keyword '__builtins__'"),
    "format escape": (body("s = '{0.__class__}'.format(pos)\nreturn pos[:, 0, 0]"), "attribute .format is not allowed"),
    "percent format": (body("s = '%s' % pos\nreturn pos[:, 0, 0]"), "string formatting is not allowed"),
    "f-string": (body("s = f'{pos}'\nreturn pos[:, 0, 0]"), "f-strings are not allowed"),
    "lambda": (body("f = lambda: pos\nreturn f()[:, 0, 0]"), "lambda is not allowed"),
    "generator frame": (body("g = (x for x in range(3))\nf = g.gi_frame.f_globals\nreturn pos[:, 0, 0]"),
                        "attribute .f_globals is not allowed"),
    "nested def": (body("def helper():\n    return pos\nreturn pos[:, 0, 0]"), "only one function"),
    "second function": (body("return pos[:, 0, 0]") + "def helper():\n    return 1\n", "only one function"),
    "class": (body("class A:\n    pass\nreturn pos[:, 0, 0]"), "classes are not allowed"),
    "try": (body("try:\n    x = 1\nexcept Exception:\n    x = 2\nreturn pos[:, 0, 0]"), "try/except is not allowed"),
    "with": (body("with torch:\n    pass\nreturn pos[:, 0, 0]"), "with statements are not allowed"),
    "while": (body("while True:\n    pass\nreturn pos[:, 0, 0]"), "while loops are not allowed"),
    "loops too deep": (body("x = 0\nfor i in range(2):\n    for j in range(2):\n        for k in range(2):\n"
                            "            x = x + 1\nreturn pos[:, 0, 0]"), "loops may nest at most 2 deep"),
    "recursion": (body("return compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action)"), "recursion"),
    "global": (body("global torch\nreturn pos[:, 0, 0]"), "global is not allowed"),
    "yield": (body("yield pos"), "yield is not allowed"),
    "walrus": (body("return (x := pos[:, 0, 0])"), "assignment expressions"),
    "attribute store": (body("torch.exp = None\nreturn pos[:, 0, 0]"), "assigning to an attribute"),
    "rebinding torch": (body("torch = None\nreturn pos[:, 0, 0]"), "'torch' is provided and cannot be assigned"),
    "unknown name": (body("return np.zeros(3)"), "'np' is not allowed"),
    "undefined name": (body("return reward_so_far"), "the name 'reward_so_far' is not defined"),
    "chained comparison": (body("m = 0.0 < pos < 1.0\nreturn pos[:, 0, 0]"), "chained comparisons"),
    "math outside the whitelist": (body("f = math.factorial\nreturn pos[:, 0, 0]"), "math.factorial is not allowed"),
    "no function": ("x = 1\n", "defines no function compute_reward"),
    "wrong signature": ("def compute_reward(pos, quat):\n    return pos[:, 0, 0]\n", "signature must be exactly"),
    "defaults": (SIGNATURE.replace("action)", "action=torch.load('/tmp/x'))") + "\n    return pos[:, 0, 0]\n",
                 "signature must be exactly"),
    "decorator": ("@torch.no_grad\n" + body("return pos[:, 0, 0]"), "decorators are not allowed"),
    "no return": (body("x = 1"), "never returns"),
    "module-level statement": ("torch.load('/tmp/x')\n" + body("return pos[:, 0, 0]"),
                               "only constant assignments"),
    "syntax error": (body("x = 1\ny = (2 +\nreturn pos"), "syntax error at line 3"),
    "not text": (b"def compute_reward(): pass", "must be text"),
    "nested too deeply": (body("return " + " + ".join(["pos[:, 0, 0]"] * 300)), "nested more than 100 levels deep"),
    "too long": (body("x = 1\n" * 5000 + "return pos[:, 0, 0]"), "characters long; at most 20000"),
}


@pytest.mark.parametrize("name", list(STATIC_REFUSALS))
def test_the_static_check_refuses_with_one_reason(name):
    code, reason = STATIC_REFUSALS[name]
    with pytest.raises(SandboxError) as refusal:
        check_code(code)
    assert reason in refusal.value.reason, refusal.value.reason
    assert "\n" not in refusal.value.reason


def test_a_syntax_error_names_its_line():
    with pytest.raises(SandboxError, match=r"^syntax error at line 2: "):
        check_code("def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action):\n    return pos[:, 0\n")


# ---------------------------------------------------------------- refusals by the dry run (and its guards)

DRY_RUN_REFUSALS = {
    "python power never ends": (body("x = 10 ** 10 ** 10\nreturn pos[:, 0, 0]"),
                                "this power would make an integer of about 40000000000 bits"),
    "module level never ends": ("X = 10 ** 10 ** 10\n" + body("return pos[:, 0, 0]"), "this power would make"),
    "capped loops, long work": (body("x = pos[:, 0, 0]\nfor i in range(1000):\n    for j in range(1000):\n"
                                     "        x = torch.sin(x + pos[:, 1, 0])\nreturn x"), "did not finish within 1 s"),
    "huge range": (body("x = 0.0\nfor i in range(10 ** 9):\n    x = x + 1.0\nreturn pos[:, 0, 0]"),
                   "range of 1000000000 iterations exceeds the cap of 1024"),
    "huge range from a shape": (body("x = 0\nfor i in range(len(pos) * 10 ** 6):\n    x = x + 1\nreturn pos[:, 0, 0]"),
                                "range of 4000000 iterations exceeds the cap"),
    "zeros 10^6 x 10^6": (body("x = torch.zeros(10 ** 6, 10 ** 6)\nreturn pos[:, 0, 0]"),
                          "torch.zeros of 1000000000000 elements exceeds the cap"),
    "ones 10^5 x 10^5 repeated": (body("xs = [torch.ones(10 ** 5, 10 ** 5) for i in range(8)]\nreturn pos[:, 0, 0]"),
                                  "torch.ones of 10000000000 elements exceeds the cap"),
    "many allocations under the cap": (body("xs = [torch.ones(10 ** 4, 10 ** 3) for i in range(1000)]\n"
                                            "return pos[:, 0, 0]"), "ran out of its memory budget (0.5 GiB)"),
    "outer products grow": (body("a = pos.reshape(-1)\nfor i in range(3):\n"
                                 "    a = a.reshape(-1, 1) * a.reshape(1, -1)\nreturn pos[:, 0, 0]"),
                            "ran out of its memory budget"),
    "huge python list": (body("x = [0.0] * 10 ** 9\nreturn pos[:, 0, 0]"),
                         "repeating a list, tuple or string to more than 65536 items"),
    "nan": (body("return pos[:, 0, 0] / 0.0"), "the total has non-finite values (nan or inf) in 4 of 4"),
    "inf component": (body("c = torch.log(pos[:, 0, 0] * 0.0)\nreturn pos[:, 0, 2], {'c': c}"),
                      "component 'c' has non-finite values"),
    "wrong shape": (body("return pos[:, 0]"), "the total must have shape (4,) (one value per environment), got (4, 3)"),
    "scalar": (body("return pos.sum()"), "must have shape (4,)"),
    "python number": (body("return 1.0"), "the total must be a tensor of shape (4,), got float"),
    "integer tensor": (body("return (pos[:, 0, 2] > 0).long()"), "must be a floating tensor"),
    "component shape": (body("return pos[:, 0, 2], {'a': pos[:, 0]}"), "component 'a' must have shape (4,)"),
    "components not a dict": (body("return pos[:, 0, 2], [pos[:, 0, 2]]"), "must return the total or (total,"),
    "condition on a tensor": (body("if pos[:, 0, 2].mean() > 0.5:\n    return pos[:, 0, 2]\nreturn pos[:, 0, 1]"),
                              "a condition on a tensor"),
    "and on tensors": (body("m = (pos[:, 0, 2] > 0) and (pos[:, 0, 1] > 0)\nreturn pos[:, 0, 2]"),
                       "a condition on a tensor"),
    "int of a tensor": (body("n = int(pos[0, 0, 2] * 1000)\nreturn pos[:, 0, 2]"), "int() of a tensor is not allowed"),
    "max of tensors": (body("return max(pos[:, 0, 2], pos[:, 1, 2])"), "max() of a tensor is not allowed"),
    "math on a tensor": (body("n = math.floor(pos[0, 0, 2])\nreturn pos[:, 0, 2]"), "floor() of a tensor"),
    "size from a tensor": (body("x = torch.arange(pos[0, 0, 2] * 1e9)\nreturn pos[:, 0, 2]"),
                           "torch.arange with bounds taken from a tensor"),
    "zeros sized by a tensor": (body("x = torch.zeros((pos[:, 0, 2] > 0).sum())\nreturn pos[:, 0, 2]"),
                                "torch.zeros with a size taken from a tensor"),
    "one-argument where": (body("i = torch.where(pos[:, 0, 2] > 0)\nreturn pos[:, 0, 2]"),
                           "torch.where needs three arguments"),
    "in on tensors": (body("b = pos[:, 0, 2] in [pos[:, 0, 1]]\nreturn pos[:, 0, 2]"), "`in` on tensors"),
    "comparing lists of tensors": (body("b = [pos[:, 0, 2]] == [pos[:, 0, 1]]\nreturn pos[:, 0, 2]"),
                                   "comparing lists, tuples or dicts that hold tensors"),
    "assigning into a tensor": (body("x = pos[:, 0, 2] * 1.0\nx[0] = 5.0\nreturn x"), "assigning into a tensor"),
    "assigning into BODY": (body("BODY['head'] = 0\nreturn pos[:, 0, 2]"), "cannot assign items of a mappingproxy"),
    "looping over a generator": (body("x = 0\nfor v in (i for i in range(3)):\n    x = x + v\nreturn pos[:, 0, 2]"),
                                 "generator objects cannot be looped over"),
    "module-level list": ("HISTORY = [1, 2]\n" + body("return pos[:, 0, 2]"),
                          "module-level name 'HISTORY' holds a list"),
    "index error": (body("x = 1.0\nreturn pos[:, 99, 2]"), "compute_reward raised IndexError at line 3"),
}


@pytest.mark.parametrize("name", list(DRY_RUN_REFUSALS))
def test_the_dry_run_refuses_with_one_reason(name, sample, constants):
    code, reason = DRY_RUN_REFUSALS[name]
    check_code(code)  # these pass the static check: only running them shows what they do
    limits = LIMITS if "did not finish" in reason else ROOMY_LIMITS
    with pytest.raises(SandboxError) as refusal:
        compile_reward(code, constants, sample, limits=limits)
    assert reason in refusal.value.reason, refusal.value.reason


#: Programs that would leave a file at MARKER if any part of them ran outside the sandbox.
WRITERS = {
    "open": body("open(MARKER, 'w').write('x')\nreturn pos[:, 0, 0]"),
    "torch.save": body("torch.save(pos, MARKER)\nreturn pos[:, 0, 0]"),
    "numpy tofile": body("pos.numpy().tofile(MARKER)\nreturn pos[:, 0, 0]"),
    "import os": "import os\n" + body("os.system('touch ' + MARKER)\nreturn pos[:, 0, 0]"),
    "__import__": body("__import__('os').system('touch ' + MARKER)\nreturn pos[:, 0, 0]"),
    "default argument": SIGNATURE.replace("action)", "action=open(MARKER, 'w'))") + "\n    return pos[:, 0, 0]\n",
    "decorator": "@open(MARKER, 'w').write\n" + body("return pos[:, 0, 0]"),
    "annotation": SIGNATURE.replace("action)", "action: open(MARKER, 'w'))") + "\n    return pos[:, 0, 0]\n",
}


@pytest.mark.parametrize("name", list(WRITERS))
def test_hostile_code_leaves_nothing_behind(name, tmp_path, sample, constants):
    marker = tmp_path / "marker"
    code = WRITERS[name].replace("MARKER", repr(str(marker)))
    try:
        compile_reward(code, constants, sample, limits=LIMITS)
    except SandboxError:
        pass
    else:
        assert name == "annotation"  # accepted: annotations are dropped unevaluated
    assert not marker.exists()
    assert list(tmp_path.iterdir()) == []


def test_the_marker_would_show_code_that_ran(tmp_path, sample, constants):
    """The check above can fail: the same program run as plain Python leaves its marker."""
    marker = tmp_path / "marker"
    plain_python(WRITERS["open"].replace("MARKER", repr(str(marker))), constants)(**sample)
    assert marker.read_text() == "x"


# ---------------------------------------------------------------- later calls

def test_a_later_non_finite_result_makes_the_reward_refuse_itself(batch, constants):
    state, action = batch
    code = body("head = pos[:, BODY['head'], 2]\nreturn torch.log(head - 1.2), {'head': head}")
    standing = reward_arguments(state, action)
    standing = {k: v[:1].expand(4, *v.shape[1:]).contiguous() for k, v in standing.items()}
    reward = compile_reward(code, constants, standing)
    assert torch.isfinite(reward.evaluate_arguments(standing)[0]).all()
    with pytest.raises(RewardFailure, match=r"call 2: the total has non-finite values \(nan or inf\) in 1 of 4"):
        reward(state, action)  # row 3 bows its head below 1.2 m
    assert reward.failure.startswith("call 2:")
    with pytest.raises(RewardFailure) as again:
        reward.evaluate_arguments(standing)  # good input, but the reward has refused itself
    assert again.value.reason == reward.failure and reward.calls == 1


def test_a_new_batch_shape_is_dry_run_before_it_runs(batch, constants):
    state, action = batch
    args = reward_arguments(state, action)
    one = {k: v[:1] for k, v in args.items()}
    grows = body("x = torch.zeros(pos.shape[0] * 10 ** 7)\nreturn pos[:, 0, 2] + x.sum()")
    reward = compile_reward(grows, constants, one, limits=LIMITS)  # 10^7 elements: under the cap
    assert reward.evaluate_arguments(one)[0].shape == (1,)
    with pytest.raises(RewardFailure, match=r"on a batch of shape \(4, 15, 3\): torch.zeros of 40000000 elements"):
        reward.evaluate_arguments(args)
    fine = compile_reward(ARMS_UP, constants, one)
    assert fine.evaluate_arguments(one)[0].shape == (1,) and fine.batch_shapes == {(1, 15, 3)}
    assert fine.evaluate_arguments(args)[0].shape == (4,)  # dry-run on (4, ...) first, then run
    assert fine.evaluate_arguments({k: v[:2] for k, v in args.items()})[0].shape == (2,)
    assert fine.evaluate_arguments(args)[0].shape == (4,)  # a shape seen before: no new dry run
    assert fine.batch_shapes == {(1, 15, 3), (4, 15, 3), (2, 15, 3)} and fine.calls == 4


def test_an_exception_at_a_later_call_is_a_failure_with_its_line(batch, constants):
    state, action = batch
    args = reward_arguments(state, action)
    standing = {k: v[:1].expand(4, *v.shape[1:]).contiguous() for k, v in args.items()}
    code = body("low = (pos[:, BODY['head'], 2] < 1.2).long() * 20\n"
                "return pos[:, :, 2].gather(1, low.unsqueeze(1)).squeeze(1)")
    reward = compile_reward(code, constants, standing)  # standing heads: index 0
    with pytest.raises(RewardFailure, match=r"call 1: compute_reward raised RuntimeError at line 3: index 20 is out"):
        reward.evaluate_arguments(args)  # the bowing head gives index 20 of 15 bodies
    assert reward.failure is not None and reward.calls == 0


def test_reward_code_never_changes_the_state_in_place(batch, constants):
    state, action = batch
    args = reward_arguments(state, action)
    before = {k: v.clone() for k, v in args.items()}
    code = body("pos += 1.0\nh = qpos[:, 0]\nh += 1.0\nh *= 2.0\nreturn pos[:, 0, 2] + h")
    reward = compile_reward(code, constants, args)
    total = reward.evaluate_arguments(args)[0]
    assert all(torch.equal(args[k], before[k]) for k in args)
    assert torch.allclose(total, before["pos"][:, 0, 2] + 1.0 + (before["qpos"][:, 0] + 1.0) * 2.0)


def test_a_bare_tensor_has_no_components(sample, constants):
    reward = compile_reward(body("return torch.exp(-torch.abs(pos[:, BODY['head'], 2] - 1.6) / 0.5)"), constants,
                            sample)
    total, parts = reward.evaluate_arguments(sample)
    assert parts == {} and total.shape == (4,)


@pytest.mark.heavy
def test_a_worker_that_dies_is_replaced_and_the_request_resent(sample, constants):
    import threading

    from grove_rl.llm.sandbox import dryrun

    compile_reward(ARMS_UP, constants, sample)
    worker = dryrun._WORKER._process
    worker.kill()  # dead between requests: replaced before the next one
    assert compile_reward(ARMS_UP, constants, sample).report.means["total"] > 0
    assert dryrun._WORKER._process is not worker
    endless = body("x = pos[:, 0, 0]\nfor i in range(1000):\n    for j in range(1000):\n"
                   "        x = torch.sin(x + pos[:, 1, 0])\nreturn x")
    worker = dryrun._WORKER._process
    threading.Timer(0.3, worker.kill).start()  # dies during a request: the request goes to a new worker
    with pytest.raises(SandboxError, match="did not finish within 1 s"):
        compile_reward(endless, constants, sample, limits=LIMITS)
    assert worker.poll() is not None and dryrun._WORKER._process is not worker


# ---------------------------------------------------------------- the whitelists

def test_the_torch_namespace_holds_only_the_whitelist():
    torch_ns = build_namespace(constants_for("humanoid15").as_names(), 100)["torch"]
    for name in ("load", "save", "from_file", "hub", "ops", "classes", "library", "utils", "jit", "compile",
                 "Tensor", "set_default_device", "manual_seed"):
        assert name not in ALLOWED_TORCH and not hasattr(torch_ns, name)
    for dotted in ALLOWED_TORCH:
        value = torch_ns
        for part in dotted.split("."):
            value = getattr(value, part)
        assert value is not None
    assert {"load", "save"}.isdisjoint(vars(torch_ns.nn.functional)) and set(vars(torch_ns.linalg)) == {
        "cross", "norm", "vector_norm"}


def test_the_other_whitelists_name_real_members_and_no_escape():
    tensor = torch.zeros(2, 2)
    fields = {"values", "indices"}  # of torch.max(x, dim) results
    assert all(hasattr(tensor, name) for name in ALLOWED_TENSOR_ATTRIBUTES - fields)
    assert all(hasattr(math, name) for name in ALLOWED_MATH)
    escapes = {"numpy", "tolist", "item", "tofile", "storage", "untyped_storage", "data_ptr", "grad_fn",
               "register_hook",
               "__class__", "share_memory_", "pin_memory", "apply_", "map_", "set_", "new_zeros", "repeat", "expand"}
    assert escapes.isdisjoint(ALLOWED_TENSOR_ATTRIBUTES)
    assert not any(name.endswith("_") for name in ALLOWED_TENSOR_ATTRIBUTES)  # nothing in place
    assert "torch" in SANDBOX_RULES and "torch.where" in SANDBOX_RULES


def test_dry_run_limits_are_checked():
    with pytest.raises(ValueError, match="seconds"):
        DryRunLimits(seconds=0)
    with pytest.raises(ValueError, match="memory_bytes"):
        DryRunLimits(memory_bytes=1)
    with pytest.raises(ValueError, match=r"call_seconds must be in \(0, seconds\]"):
        DryRunLimits(seconds=1.0, call_seconds=2.0)


def test_sample_arguments_must_be_the_reward_arguments(sample, constants):
    with pytest.raises(ValueError, match="exactly the keys"):
        compile_reward(ARMS_UP, constants, {"pos": sample["pos"]})
    with pytest.raises(ValueError, match="batch size"):
        compile_reward(ARMS_UP, constants, {**sample, "action": np.zeros((4, 26))})
