"""The only names checked reward code runs with, the runtime guards, and the output check.

``load_function`` turns checked code into the ``compute_reward`` function: compiled from the
rewritten tree (``policy.checked_module``) and executed in a fresh dict whose ``__builtins__``
holds only an ``__import__`` for torch's C code (already-imported torch modules) and whose
other entries are: the whitelisted builtins, ``torch`` and ``math`` as
plain namespaces holding only the whitelisted members (the modules themselves are never
reachable), the embodiment's constants (``BODY`` read-only), and the guards below.

The guards keep every value of the state out of Python: a condition, loop count, membership
test or Python number never depends on what a tensor holds, only on shapes and constants, so
every call on a batch of a given shape runs the same Python path as the dry run on that shape.
"""

from __future__ import annotations

import builtins
import math
import sys
import traceback
import types
from collections.abc import Callable, Mapping
from typing import Any

import torch

from grove_rl.llm.api import FUNCTION_NAME
from grove_rl.llm.sandbox.policy import (
    ALLOWED_BUILTINS,
    ALLOWED_MATH,
    ALLOWED_TORCH,
    CONSTANT_NAMES,
    MAX_LOOP,
    SandboxError,
    checked_module,
)
from grove_rl.rewards.bound import MAX_ABS_REWARD

_Tensor = torch.Tensor
#: Most components a reward may return.
MAX_COMPONENTS = 32
#: Longest component name.
MAX_NAME_CHARS = 64
#: Longest string a module-level name may hold.
MAX_CONSTANT_CHARS = 1000
#: Largest Python integer (in bits) that ``*``, ``**`` and ``<<`` may make.
MAX_INT_BITS = 4096
#: Longest list, tuple or string that ``*`` may make by repetition.
MAX_REPEAT = 1 << 16
_SEQUENCES = (list, tuple, str)


def _holds_tensor(value: object, depth: int = 0) -> bool:
    """Whether ``value`` is a tensor or a (nested) list, tuple or dict holding one."""
    if isinstance(value, _Tensor):
        return True
    if depth > 8:
        return False
    if isinstance(value, (list, tuple)):
        return any(_holds_tensor(v, depth + 1) for v in value)
    if isinstance(value, (dict, types.MappingProxyType)):
        return any(_holds_tensor(v, depth + 1) for v in value.values())
    return False


def _cond(value: object) -> object:
    """The test of an ``if``, conditional expression, ``and``/``or``/``not`` or comprehension filter."""
    if isinstance(value, _Tensor):
        raise SandboxError("a condition on a tensor (if, and, or, not, x if c else y) is not allowed: choose "
                           "per environment with torch.where(condition, a, b)")
    return value


def _loop(iterable: object) -> object:
    """The iterable of a ``for`` or a comprehension: sized, at most ``MAX_LOOP`` items."""
    try:
        count = len(iterable)  # type: ignore[arg-type]
    except TypeError:
        raise SandboxError("loop over a range(...), a list, a tuple, a dict or a tensor; "
                           f"{type(iterable).__name__} objects cannot be looped over") from None
    if count > MAX_LOOP:
        raise SandboxError(f"a loop of {count} iterations exceeds the cap of {MAX_LOOP}")
    return iterable


def _capped(iterable: object) -> object:
    """The argument of ``sum``/``list``/``tuple``/``dict`` and of ``*x`` unpacking: a generator (its own loop
    is capped) or a sized object of at most ``MAX_LOOP`` items."""
    return iterable if isinstance(iterable, types.GeneratorType) else _loop(iterable)


def _index(value: object, key: object) -> object:
    """``value[key]``, never with a size or a choice that depends on a tensor's values.

    Refused: a boolean (mask) tensor as an index (``x[x > 0]`` has as many elements as the mask
    has True values), a slice bound taken from a tensor, and a tensor indexing a list, tuple, dict
    or string. Integer index tensors are fine: the result has the index's shape.
    """
    parts = key if type(key) is tuple else (key,)
    for part in parts:
        if isinstance(part, _Tensor):
            if part.dtype == torch.bool or part.dtype == torch.uint8:
                raise SandboxError("indexing with a boolean mask (x[mask]) gives a size that depends on the values: "
                                   "keep the shape and choose per environment with torch.where(mask, x, 0)")
            if not isinstance(value, _Tensor):
                raise SandboxError("indexing a list, tuple or dict with a tensor is not allowed: a tensor's values "
                                   "never choose Python objects")
        elif type(part) is slice and (isinstance(part.start, _Tensor) or isinstance(part.stop, _Tensor)
                                      or isinstance(part.step, _Tensor)):
            raise SandboxError("a slice bound taken from a tensor (x[:n] with a tensor n) is not allowed: sizes "
                               "come from shapes and constants")
    return value[key]  # type: ignore[index]


def _size(value: object) -> object:
    """A size or dimension argument (``x.view(n)``, ``dim=``): never taken from a tensor's values."""
    if isinstance(value, _Tensor) or (isinstance(value, (tuple, list)) and _holds_tensor(value)):
        raise SandboxError("a size or dimension taken from a tensor (x.view(n), x.sum(dim=d) with a tensor n or d) "
                           "is not allowed: sizes come from shapes (x.shape[0]) and constants")
    return value


def _int_bound(bits: int, what: str) -> None:
    """Refuse a Python integer result of more than ``MAX_INT_BITS`` bits."""
    if bits > MAX_INT_BITS:
        raise SandboxError(f"{what} would make an integer of about {bits} bits; Python integers in reward code are "
                           f"capped at {MAX_INT_BITS} bits")


def _mul(left: object, right: object) -> object:
    """``left * right``: no sequence repeated by a tensor, no huge repetition or integer."""
    left_seq, right_seq = isinstance(left, _SEQUENCES), isinstance(right, _SEQUENCES)
    if left_seq or right_seq:
        count = right if left_seq else left
        if isinstance(count, _Tensor):
            raise SandboxError("repeating a list, tuple or string by a tensor is not allowed: a tensor's values "
                               "never become sizes")
        if isinstance(count, int) and count * len(left if left_seq else right) > MAX_REPEAT:  # type: ignore[arg-type]
            raise SandboxError(f"repeating a list, tuple or string to more than {MAX_REPEAT} items is not allowed")
    elif type(left) is int and type(right) is int:
        _int_bound(left.bit_length() + right.bit_length(), "this multiplication")
    return left * right  # type: ignore[operator]


def _pow(base: object, exponent: object) -> object:
    """``base ** exponent``, with Python integer powers capped at ``MAX_INT_BITS`` bits."""
    if type(base) in (int, bool) and type(exponent) in (int, bool) and exponent > 1 and abs(base) > 1:
        _int_bound(base.bit_length() * exponent, "this power")
    return base ** exponent  # type: ignore[operator]


def _lshift(left: object, right: object) -> object:
    """``left << right``, with Python integers capped at ``MAX_INT_BITS`` bits."""
    if type(left) in (int, bool) and type(right) in (int, bool) and left:
        _int_bound(left.bit_length() + right, "this shift")
    return left << right  # type: ignore[operator]


def _in(item: object, container: object) -> bool:
    """``item in container`` for numbers, strings and names, never deciding on a tensor's values."""
    if _holds_tensor(item) or _holds_tensor(container):
        raise SandboxError("`in` on tensors is not allowed: compare with ==, |, torch.where")
    return item in container  # type: ignore[operator]


def _operand(value: object) -> object:
    """One side of a comparison of two computed values: no container holding tensors."""
    if not isinstance(value, _Tensor) and _holds_tensor(value):
        raise SandboxError("comparing lists, tuples or dicts that hold tensors is not allowed: compare the "
                           "tensors themselves")
    return value


def _mod(left: object, right: object) -> object:
    """``left % right`` for numbers and tensors; no string formatting."""
    if isinstance(left, str):
        raise SandboxError("string formatting is not allowed: reward code needs no text")
    return left % right  # type: ignore[operator]


def _setitem(container: object, key: object, value: object) -> None:
    """``container[key] = value`` for the dicts and lists the code built; tensors are never changed in place."""
    if isinstance(container, _Tensor):
        raise SandboxError("assigning into a tensor (x[...] = v) changes it in place and is not allowed: build the "
                           "values with torch.where(mask, a, b) or torch.stack")
    if type(container) not in (dict, list):
        raise SandboxError(f"cannot assign items of a {type(container).__name__}; only of dicts and lists")
    container[key] = value  # type: ignore[index]


def _no_tensor(name: str, args: tuple, kwargs: Mapping[str, object]) -> None:
    """Refuse a Python-number builtin or math function applied to a tensor."""
    if _holds_tensor(args) or _holds_tensor(tuple(kwargs.values())):
        raise SandboxError(f"{name}() of a tensor is not allowed: a tensor's values never become Python numbers; "
                           "use the torch function (torch.round, torch.maximum, torch.clamp, ...)")


def _numeric_builtin(function: Callable) -> Callable:
    """``function`` refusing tensor arguments."""
    name = function.__name__

    def guarded(*args: Any, **kwargs: Any) -> Any:
        _no_tensor(name, args, kwargs)
        return function(*args, **kwargs)

    guarded.__name__ = name
    return guarded


def _range(*args: Any) -> range:
    """``range`` refusing tensors and more than ``MAX_LOOP`` items."""
    _no_tensor("range", args, {})
    span = builtins.range(*args)
    try:
        count = len(span)
    except OverflowError:
        count = MAX_LOOP + 1
    if count > MAX_LOOP:
        raise SandboxError(f"range of {count if count <= 1 << 62 else 'too many'} iterations exceeds the cap of "
                           f"{MAX_LOOP}")
    return span


def _zip(*iterables: Any) -> list:
    """``zip`` as a list, so loops over it are sized (each iterable at most ``MAX_LOOP`` items)."""
    return list(builtins.zip(*(_capped(i) for i in iterables)))


def _enumerate(iterable: Any, start: int = 0) -> list:
    """``enumerate`` as a list, so loops over it are sized (at most ``MAX_LOOP`` items)."""
    _no_tensor("enumerate", (start,), {})
    return list(builtins.enumerate(_capped(iterable), start))


def _internal_import(name: str, globals: object = None, locals: object = None, fromlist: object = (),
                     level: int = 0) -> types.ModuleType:
    """``__import__`` for torch's own C code, which imports ``torch`` and ``torch.storage`` through the
    builtins of the calling frame (tensor indexing with a list does): already-imported torch
    modules only. Reward code cannot name it (``_`` names and imports are refused)."""
    module = sys.modules.get(name)
    if level or module is None or not (name == "torch" or name.startswith("torch.")):
        raise ImportError(f"import of {name!r} refused in the sandbox")
    return module


def _sum(iterable: Any, start: Any = 0) -> Any:
    """``sum`` of at most ``MAX_LOOP`` items (a tensor counts its first dimension)."""
    return builtins.sum(_capped(iterable), start)


def _sequence(kind: type) -> Callable:
    """``list``/``tuple``/``dict`` of at most ``MAX_LOOP`` items."""

    def build(*args: Any, **kwargs: Any) -> Any:
        return kind(*(_capped(a) for a in args), **kwargs)

    build.__name__ = kind.__name__
    return build


def _builtins() -> dict[str, Callable]:
    """The whitelisted builtins under their names."""
    plain = {"abs": builtins.abs, "len": builtins.len, "sum": _sum,
             **{kind.__name__: _sequence(kind) for kind in (dict, list, tuple)}}
    guarded = {name: _numeric_builtin(getattr(builtins, name)) for name in ("float", "int", "max", "min", "round")}
    table = {**plain, **guarded, "range": _range, "zip": _zip, "enumerate": _enumerate}
    assert set(table) == ALLOWED_BUILTINS, "ALLOWED_BUILTINS and the builtins table must agree"
    return table


def _shape_count(name: str, size: tuple, max_elements: int) -> None:
    """Refuse a tensor-valued size, or one of more than ``max_elements`` elements."""
    dims = size[0] if len(size) == 1 and isinstance(size[0], (tuple, list, torch.Size)) else size
    if _holds_tensor(tuple(dims)):
        raise SandboxError(f"torch.{name} with a size taken from a tensor is not allowed: sizes come from "
                           "shapes (x.shape[0]) and constants")
    count = math.prod(int(d) for d in dims)
    if count > max_elements:
        raise SandboxError(f"torch.{name} of {count} elements exceeds the cap of {max_elements}")


def _creation(max_elements: int) -> dict[str, Callable]:
    """``torch.zeros``/``ones``/``full``/``arange``/``linspace``/``where`` with their sizes checked."""

    def zeros(*size: Any, **kwargs: Any) -> torch.Tensor:
        _shape_count("zeros", size, max_elements)
        return torch.zeros(*size, **kwargs)

    def ones(*size: Any, **kwargs: Any) -> torch.Tensor:
        _shape_count("ones", size, max_elements)
        return torch.ones(*size, **kwargs)

    def full(size: Any, fill_value: Any, **kwargs: Any) -> torch.Tensor:
        _shape_count("full", (size,), max_elements)
        return torch.full(size, fill_value, **kwargs)

    def arange(*args: Any, **kwargs: Any) -> torch.Tensor:
        if _holds_tensor(args) or _holds_tensor(tuple(kwargs.values())):
            raise SandboxError("torch.arange with bounds taken from a tensor is not allowed: bounds come from "
                               "shapes and constants")
        start, end, step = (0, args[0], 1) if len(args) == 1 else (*args[:3], 1)[:3] if args else (0, None, 1)
        start, end, step = kwargs.get("start", start), kwargs.get("end", end), kwargs.get("step", step)
        if end is not None and step and (end - start) / step > max_elements:
            raise SandboxError(f"torch.arange of {int((end - start) / step)} elements exceeds the cap of "
                               f"{max_elements}")
        return torch.arange(*args, **kwargs)

    def linspace(start: Any, end: Any, steps: Any, **kwargs: Any) -> torch.Tensor:
        _shape_count("linspace", (steps,), max_elements)
        return torch.linspace(start, end, steps, **kwargs)

    def where(condition: Any, input: Any = None, other: Any = None) -> torch.Tensor:  # torch's names
        if input is None or other is None:
            raise SandboxError("torch.where needs three arguments: torch.where(condition, a, b)")
        return torch.where(condition, input, other)

    return {f.__name__: f for f in (zeros, ones, full, arange, linspace, where)}


def _torch_namespace(max_elements: int) -> types.SimpleNamespace:
    """``torch`` as reward code sees it: the members of ``ALLOWED_TORCH``, nested namespaces for the dotted ones."""
    replaced = _creation(max_elements)
    root: dict[str, Any] = {}
    for dotted in sorted(ALLOWED_TORCH):
        *path, leaf = dotted.split(".")
        node, real = root, torch
        for part in path:
            node = node.setdefault(part, {})
            real = getattr(real, part)
        node[leaf] = replaced[leaf] if not path and leaf in replaced else getattr(real, leaf)

    def build(members: dict[str, Any]) -> types.SimpleNamespace:
        return types.SimpleNamespace(**{k: build(v) if isinstance(v, dict) else v for k, v in members.items()})

    return build(root)


def _math_namespace() -> types.SimpleNamespace:
    """``math`` as reward code sees it: the members of ``ALLOWED_MATH``, functions refusing tensors."""
    members = {}
    for name in ALLOWED_MATH:
        value = getattr(math, name)
        members[name] = _numeric_builtin(value) if callable(value) else value
    return types.SimpleNamespace(**members)


def build_namespace(constants: Mapping[str, object], max_elements: int) -> dict[str, object]:
    """The globals of reward code: builtins, ``torch``, ``math``, ``constants`` and the guards."""
    if set(constants) != CONSTANT_NAMES:
        raise ValueError(f"constants must be exactly {sorted(CONSTANT_NAMES)}, got {sorted(constants)}")
    values = {k: types.MappingProxyType(dict(v)) if isinstance(v, Mapping) else v for k, v in constants.items()}
    guards = {"_sandbox_cond": _cond, "_sandbox_loop": _loop, "_sandbox_in": _in, "_sandbox_operand": _operand,
              "_sandbox_mod": _mod, "_sandbox_setitem": _setitem, "_sandbox_index": _index, "_sandbox_slice": slice,
              "_sandbox_mul": _mul, "_sandbox_pow": _pow, "_sandbox_lshift": _lshift, "_sandbox_capped": _capped,
              "_sandbox_size": _size}
    return {"__builtins__": {"__import__": _internal_import}, **_builtins(), "torch": _torch_namespace(max_elements),
            "math": _math_namespace(), **values, **guards}


def load_function(code: str, constants: Mapping[str, object], max_elements: int) -> Callable[..., object]:
    """Check ``code``, run its definitions in the restricted namespace, return its ``compute_reward``.

    This executes the module level (the ``def`` and constant assignments): call it only on code
    whose dry run passed, or inside the dry run's child process.

    Raises:
        SandboxError: the code is refused, or a module-level name holds something else than a
            number or a string.
    """
    tree = checked_module(code)
    namespace = build_namespace(constants, max_elements)
    before = set(namespace)
    try:
        exec(compile(tree, "<reward>", "exec"), namespace)  # checked and rewritten code, restricted globals
    except SandboxError:
        raise
    except Exception as error:  # any failure of the code is a reason for the LLM
        raise SandboxError(describe_exception(error, "the module level")) from None
    for name in set(namespace) - before - {FUNCTION_NAME, "__doc__"}:
        value = namespace[name]
        if type(value) not in (int, float, bool, str):
            raise SandboxError(f"module-level name {name!r} holds a {type(value).__name__}; outside "
                               f"{FUNCTION_NAME} names may hold numbers only (build tensors inside it)")
        if (type(value) is str and len(value) > MAX_CONSTANT_CHARS) or (type(value) is int
                                                                      and value.bit_length() > 64):
            raise SandboxError(f"module-level name {name!r} holds a value too large (strings up to "
                               f"{MAX_CONSTANT_CHARS} characters, integers up to 64 bits)")
    return namespace[FUNCTION_NAME]  # type: ignore[return-value]


def describe_exception(error: BaseException, where: str = FUNCTION_NAME) -> str:
    """``"compute_reward raised IndexError at line 7: ..."``, the line taken from the reward's own frames."""
    lines = [f.lineno for f in traceback.extract_tb(error.__traceback__) if f.filename == "<reward>"]
    at = f" at line {lines[-1]}" if lines else ""
    message = str(error).strip().splitlines()[0][:300] if str(error).strip() else ""
    return f"{where} raised {type(error).__name__}{at}" + (f": {message}" if message else "")


def check_output(output: object, num_envs: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The total ``(N,)`` and components (each ``(N,)``) of a ``compute_reward`` result, all finite.

    ``output`` is a floating tensor ``(N,)``, or a pair of one and a dict ``{name: (N,) tensor}``
    (at most ``MAX_COMPONENTS`` names of at most ``MAX_NAME_CHARS`` characters); every value is
    finite and within ``MAX_ABS_REWARD``.

    Raises:
        SandboxError: one reason for the first thing wrong.
    """
    components: dict[str, torch.Tensor] = {}
    total = output
    if isinstance(output, tuple):
        if len(output) != 2 or not isinstance(output[1], dict):
            raise SandboxError(f"{FUNCTION_NAME} must return the total or (total, {{name: component}}); got a "
                               f"tuple of {len(output)}")
        total, components = output
        if len(components) > MAX_COMPONENTS:
            raise SandboxError(f"{len(components)} components; at most {MAX_COMPONENTS}")
    _check_term("the total", total, num_envs, None)
    for name, value in components.items():
        if not isinstance(name, str) or not name or len(name) > MAX_NAME_CHARS:
            raise SandboxError(f"component names must be strings of 1 to {MAX_NAME_CHARS} characters, got "
                               f"{name!r}"[:200])
        _check_term(f"component {name!r}", value, num_envs, total)
    values = torch.stack([total, *components.values()]) if components else total.unsqueeze(0)
    if float(values.abs().amax()) <= MAX_ABS_REWARD:  # one reduction: nan and inf fail the test too
        return total, components
    labels = ["the total", *(f"component {n!r}" for n in components)]
    for name, row in zip(labels, values.view(-1, num_envs)):
        finite = torch.isfinite(row)
        if not bool(finite.all()):
            bad = int((~finite).sum())
            raise SandboxError(f"{name} has non-finite values (nan or inf) in {bad} of {num_envs} environments")
        if float(row.abs().amax()) > MAX_ABS_REWARD:
            raise SandboxError(f"{name} reaches {float(row.abs().amax()):.3g} in magnitude; rewards must stay within "
                               f"|r| <= {MAX_ABS_REWARD:g} (scale the terms with temperatures)")
    return total, components


def _check_term(name: str, value: object, num_envs: int, total: torch.Tensor | None) -> None:
    """One term is a floating tensor of shape ``(num_envs,)`` (on the total's device and of its dtype)."""
    if not isinstance(value, _Tensor):
        raise SandboxError(f"{name} must be a tensor of shape ({num_envs},), got {type(value).__name__}")
    if value.shape != (num_envs,):
        raise SandboxError(f"{name} must have shape ({num_envs},) (one value per environment), got "
                           f"{tuple(value.shape)}")
    if not value.is_floating_point():
        raise SandboxError(f"{name} must be a floating tensor, got {value.dtype}")
    if total is not None and (value.device != total.device or value.dtype != total.dtype):
        raise SandboxError(f"{name} is a {value.dtype} tensor on {value.device}, the total a {total.dtype} "
                           f"tensor on {total.device}; make them alike")
