"""The sandbox for LLM-written reward code: check it, dry-run it under limits, run every call in its own process.

LLM code is untrusted input. It runs only through ``compile_reward(code, constants,
sample_args)``, in four layers (docs/grove_rl.md, "The sandbox", says what each stops and what
is not guaranteed):

1. The static check (``check_code``, ``policy.py``) parses the code and refuses, with one
   reason naming the line, anything outside a small language: one top-level
   ``def compute_reward(pos, quat, lin_vel, ang_vel, qpos, qvel, action)`` (annotations and an
   ``@torch.jit.script`` decorator are dropped unevaluated), before it only ``NAME = number``
   lines and ``import torch`` / ``import math`` (dropped: those names are provided); no other
   import, no names or attributes beginning with ``_``, no ``exec``/``eval``/``open``/``getattr``/
   ``vars``/``type`` ... (nothing outside the whitelists is even a known name), ``torch.X`` only
   for ``ALLOWED_TORCH``, ``math.X`` only for ``ALLOWED_MATH``, other attributes only from
   ``ALLOWED_TENSOR_ATTRIBUTES`` and the container methods (no in-place ``*_`` methods,
   ``numpy``, ``item``, ``tolist``, ``format``...), no ``out=`` or ``inplace=``, no ``**kwargs``,
   no attribute assignment, no while, lambda, nested def, class, try, with, raise, assert,
   global, del, yield, f-strings, ``:=``, sets or chained comparisons; loops are ``for`` and
   comprehensions, nested at most ``MAX_LOOP_DEPTH`` deep, of at most ``MAX_LOOP`` iterations
   each; no recursion (``compute_reward`` cannot name itself).
2. The restricted namespace and guards (``namespace.py``): the code runs with an empty
   ``__builtins__``, the whitelisted builtins, ``torch`` and ``math`` as namespaces holding only
   the whitelisted members, read-only ``BODY`` and the other constants. ``x op= v`` becomes
   ``x = x op v``; conditions, loop iterables, ``sum``/``list``/``tuple``/``zip`` and ``*x``,
   membership tests, comparisons of computed values, subscripts (no boolean-mask indexing, no
   slice bounds or list indices from tensors), ``*`` (no repetition by a tensor), ``**`` and
   ``<<`` (Python integers capped), ``%`` and item assignment go through guards that keep tensor
   values out of Python control flow and Python numbers. Tensor creation sizes are capped
   (``DryRunLimits.max_elements``).
3. The dry run (``dryrun.py``): the first call, on the sample batch, runs in a child process
   with kernel limits (address space, CPU time, no file writes) and a wall-clock timeout, so
   an endless computation or a huge allocation is refused instead of hanging or killing the
   trainer; the call itself may take ``call_seconds``. Its result must be ``(N,)`` or
   ``(total (N,), {name: (N,)})``, floating, finite, within ``MAX_ABS_REWARD``, at most
   ``MAX_COMPONENTS`` names of at most ``MAX_NAME_CHARS`` characters.
4. Every later call (``SandboxedReward``, ``calls.py``, ``serve.py``) runs in the reward's own
   persistent process under the same memory limit, each call under an alarm of
   ``call_seconds``, on a copy of the arguments; the trainer never executes the code. Each
   result is checked there and again in the trainer; a new batch shape is dry-run first; the
   first failure (also a time-out, an allocation past the budget, a value past the bound)
   raises ``RewardFailure`` and the reward refuses itself from then on.
"""

from grove_rl.llm.sandbox.dryrun import DryRunLimits, DryRunReport
from grove_rl.llm.sandbox.namespace import MAX_ABS_REWARD, MAX_COMPONENTS, MAX_NAME_CHARS
from grove_rl.llm.sandbox.policy import (
    ALLOWED_BUILTINS,
    ALLOWED_CONTAINER_METHODS,
    ALLOWED_MATH,
    ALLOWED_TENSOR_ATTRIBUTES,
    ALLOWED_TORCH,
    MAX_LOOP,
    MAX_LOOP_DEPTH,
    SandboxError,
    check_code,
)
from grove_rl.llm.sandbox.reward import RewardFailure, SandboxedReward, compile_reward

#: The sandbox's rules in a few sentences, for the prompt (the torch list is ``ALLOWED_TORCH``).
SANDBOX_RULES = (
    "The code runs in a sandbox: define only compute_reward with exactly the given signature; no imports "
    "(torch and math are provided), no names or attributes beginning with '_', no while loops, lambdas, "
    "nested functions, classes, try or with; loop only with for over range(n), a list, a tuple or a dict "
    f"(at most {MAX_LOOP} iterations, nested at most {MAX_LOOP_DEPTH} deep); never use a tensor in an if, "
    "and/or/not or a Python number (int(), float(), .item()): choose per environment with torch.where; "
    "never assign into a tensor (x[...] = v), use in-place methods, out= or inplace=; never index with a "
    "boolean mask (x[x > 0]: its size depends on the values), keep shapes and use torch.where instead; "
    "return a float tensor of shape (N,) or (total, {name: component}) with every component of shape (N,), "
    f"all finite and within |r| <= {MAX_ABS_REWARD:g} (larger values are refused), at most {MAX_COMPONENTS} "
    f"components with names of at most {MAX_NAME_CHARS} characters; one call may take at most "
    f"{DryRunLimits().call_seconds:g} s. Builtins: "
    + ", ".join(sorted(ALLOWED_BUILTINS)) + "; math: " + ", ".join(sorted(ALLOWED_MATH)) + "."
)

__all__ = [
    "ALLOWED_BUILTINS", "ALLOWED_CONTAINER_METHODS", "ALLOWED_MATH", "ALLOWED_TENSOR_ATTRIBUTES", "ALLOWED_TORCH",
    "DryRunLimits", "DryRunReport", "MAX_ABS_REWARD", "MAX_COMPONENTS", "MAX_LOOP", "MAX_LOOP_DEPTH",
    "MAX_NAME_CHARS", "RewardFailure", "SANDBOX_RULES",
    "SandboxError", "SandboxedReward", "check_code", "compile_reward",
]
