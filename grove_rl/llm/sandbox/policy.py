"""What reward code may say: the whitelists, the static check and the rewrite that inserts guards.

``checked_module(code)`` parses the code, refuses it with one ``SandboxError`` reason if it
steps outside the language described in the package docstring, and returns the module
rewritten for execution: annotations and ``import torch`` / ``import math`` lines dropped,
``x op= v`` turned into ``x = x op v`` (never in place), and calls to the runtime guards of
``grove_rl.llm.sandbox.namespace`` put around every condition, loop iterable, membership
test, comparison of two computed values, ``%`` and subscript assignment. Guard names begin
with ``_``, which the checked code itself can never write.
"""

from __future__ import annotations

import ast

from grove_rl.llm.api import FUNCTION_NAME, PARAMETERS


class SandboxError(Exception):
    """Reward code was refused; ``reason`` is one sentence for the LLM's next request."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


#: Names under ``torch`` that reward code may use (dotted below ``torch``: ``"linalg.norm"``).
ALLOWED_TORCH: frozenset[str] = frozenset({
    # elementwise
    "abs", "acos", "acosh", "add", "asin", "asinh", "atan", "atan2", "atanh", "ceil", "clamp", "clip", "cos",
    "cosh", "deg2rad", "div", "erf", "exp", "exp2", "expm1", "floor", "fmod", "frac", "hypot", "isfinite",
    "isinf", "isnan", "lerp", "log", "log10", "log1p", "log2", "logaddexp", "logical_and", "logical_not",
    "logical_or", "logical_xor", "maximum", "minimum", "mul", "nan_to_num", "neg", "pow", "rad2deg",
    "reciprocal", "relu", "remainder", "round", "rsqrt", "sigmoid", "sign", "sin", "sinh", "sqrt", "square",
    "sub", "tan", "tanh", "trunc", "where",
    # reductions and products
    "all", "amax", "amin", "any", "argmax", "argmin", "cosine_similarity", "cross", "cumsum", "dist", "dot",
    "einsum", "logsumexp", "matmul", "max", "mean", "min", "norm", "prod", "softmax", "std", "sum", "var",
    # shapes
    "cat", "flatten", "flip", "gather", "index_select", "permute", "reshape", "squeeze", "stack",
    "transpose", "unbind", "unsqueeze",
    # creation (sizes must be Python ints, capped: see namespace.py)
    "arange", "full", "full_like", "linspace", "ones", "ones_like", "tensor", "zeros", "zeros_like",
    # dtypes and constants
    "bool", "double", "e", "float", "float32", "float64", "inf", "int32", "int64", "long", "pi",
    # two small namespaces
    "linalg.cross", "linalg.norm", "linalg.vector_norm",
    "nn.functional.cosine_similarity", "nn.functional.normalize", "nn.functional.relu", "nn.functional.softplus",
})

#: Tensor methods and properties reward code may use (no in-place ``*_`` method, nothing that
#: leaves torch: no ``numpy``, ``tolist``, ``item``, ``storage``, ``data_ptr``, ``tofile``).
ALLOWED_TENSOR_ATTRIBUTES: frozenset[str] = frozenset({
    "T", "abs", "acos", "add", "all", "amax", "amin", "any", "argmax", "argmin", "asin", "atan", "atan2",
    "bool", "ceil", "clamp", "clamp_max", "clamp_min", "clip", "clone", "contiguous", "cos", "cosh", "cross",
    "cumsum", "detach", "device", "diff", "dim", "div", "dot", "double", "dtype", "eq", "exp", "expand_as",
    "expm1", "flatten", "flip", "float", "floor", "fmod", "frac", "gather", "ge", "gt", "index_select",
    "indices", "int", "isfinite", "isinf", "isnan", "le", "lerp", "log", "log10", "log1p", "log2",
    "logical_and", "logical_not", "logical_or", "logsumexp", "long", "lt", "masked_fill", "matmul", "max",
    "maximum", "mean", "min", "minimum", "mul", "nan_to_num", "ndim", "ne", "neg", "new_tensor", "norm", "numel",
    "permute",
    "pow", "prod", "reciprocal", "relu", "remainder", "reshape", "reshape_as", "round", "rsqrt", "shape",
    "sigmoid", "sign", "sin", "sinh", "size", "softmax", "sqrt", "square", "squeeze", "std", "sub", "sum", "t",
    "tan", "tanh", "to", "transpose", "trunc", "type_as", "unbind", "unsqueeze", "values", "var", "view",
    "view_as", "where",
})

#: Methods of the Python containers reward code builds (dicts of components, lists of terms).
ALLOWED_CONTAINER_METHODS: frozenset[str] = frozenset({"append", "extend", "get", "items", "keys", "values"})

#: Names under ``math``.
ALLOWED_MATH: frozenset[str] = frozenset({
    "acos", "asin", "atan", "atan2", "ceil", "cos", "cosh", "degrees", "e", "exp", "fabs", "floor", "hypot",
    "inf", "log", "log10", "pi", "pow", "radians", "sin", "sinh", "sqrt", "tan", "tanh", "tau",
})

#: Python builtins reward code may call (``int``, ``float``, ``round``, ``min``, ``max`` and ``range``
#: refuse tensors, ``range`` and every loop stop at ``MAX_LOOP``: see namespace.py).
ALLOWED_BUILTINS: frozenset[str] = frozenset({
    "abs", "dict", "enumerate", "float", "int", "len", "list", "max", "min", "range", "round", "sum", "tuple",
    "zip",
})

#: The constants of ``RewardConstants.as_names()``.
CONSTANT_NAMES: frozenset[str] = frozenset({"BODY", "NUM_BODIES", "DT", "EPISODE_STEPS"})

#: Most iterations of one loop (``for``, comprehension); loops nest at most ``MAX_LOOP_DEPTH`` deep.
MAX_LOOP = 1024
MAX_LOOP_DEPTH = 2
#: Longest code and largest syntax tree accepted.
MAX_CODE_CHARS = 20_000
MAX_NODES = 5_000
#: Deepest nesting of the syntax tree (the check and Python's compiler recurse on it).
MAX_DEPTH = 100

#: Names that hostile code reaches for; each gets the same plain refusal.
_FORBIDDEN_NAMES = frozenset({
    "exec", "eval", "compile", "open", "getattr", "setattr", "delattr", "hasattr", "globals", "locals", "vars",
    "dir", "breakpoint", "input", "type", "object", "print", "help", "exit", "quit", "memoryview", "bytearray",
    "bytes", "super", "id", "hash", "iter", "next", "format", "repr", "str", "chr", "ord", "isinstance",
    "issubclass", "classmethod", "staticmethod", "property", "callable", "os", "sys", "subprocess", "builtins",
    "importlib", "np", "numpy",
})

#: Syntax that reward code never needs, with the reason given for it.
_REFUSED_SYNTAX: dict[type, str] = {
    ast.While: "while loops are not allowed: loop with `for ... in range(n)` (at most {cap} iterations)",
    ast.Lambda: "lambda is not allowed: write the expression inline",
    ast.FunctionDef: "only one function, compute_reward, may be defined: write helpers inline",
    ast.AsyncFunctionDef: "async functions are not allowed",
    ast.ClassDef: "classes are not allowed",
    ast.Try: "try/except is not allowed: a reward that fails is reported, not hidden",
    ast.With: "with statements are not allowed",
    ast.AsyncWith: "with statements are not allowed",
    ast.AsyncFor: "async for is not allowed",
    ast.Raise: "raise is not allowed",
    ast.Assert: "assert is not allowed",
    ast.Global: "global is not allowed",
    ast.Nonlocal: "nonlocal is not allowed",
    ast.Delete: "del is not allowed",
    ast.ImportFrom: "imports are not allowed: torch and math are already provided",
    ast.Yield: "yield is not allowed",
    ast.YieldFrom: "yield is not allowed",
    ast.Await: "await is not allowed",
    ast.NamedExpr: "assignment expressions (:=) are not allowed",
    ast.JoinedStr: "f-strings are not allowed: reward code needs no text",
    ast.Set: "set displays are not allowed",
    ast.SetComp: "set comprehensions are not allowed",
    ast.Match: "match statements are not allowed",
}
if hasattr(ast, "TryStar"):
    _REFUSED_SYNTAX[ast.TryStar] = _REFUSED_SYNTAX[ast.Try]

_ALLOWED_NODES: tuple[type, ...] = (
    ast.Module, ast.FunctionDef, ast.arguments, ast.arg, ast.Return, ast.Assign, ast.AugAssign, ast.AnnAssign,
    ast.For, ast.If, ast.Expr, ast.Pass, ast.Break, ast.Continue, ast.Import, ast.alias,
    ast.BoolOp, ast.BinOp, ast.UnaryOp, ast.IfExp, ast.Dict, ast.List, ast.Tuple, ast.ListComp, ast.DictComp,
    ast.GeneratorExp, ast.comprehension, ast.Compare, ast.Call, ast.keyword, ast.Constant, ast.Attribute,
    ast.Subscript, ast.Starred, ast.Name, ast.Slice, ast.Load, ast.Store,
    ast.operator, ast.unaryop, ast.cmpop, ast.boolop,
)

#: The names the rewritten code calls (provided by namespace.py, unwritable by reward code).
GUARD_NAMES = ("_sandbox_cond", "_sandbox_loop", "_sandbox_in", "_sandbox_operand", "_sandbox_mod",
               "_sandbox_setitem", "_sandbox_index", "_sandbox_slice", "_sandbox_mul", "_sandbox_pow",
               "_sandbox_lshift", "_sandbox_capped", "_sandbox_size")
#: Methods and torch functions whose arguments are sizes or dimensions (the guard refuses tensors there),
#: with how many leading arguments of the torch function are tensors (skipped); ``(skip, count)``:
#: only ``count`` size arguments follow (None: all the rest).
SIZE_ARGUMENTS: dict[str, tuple[int, int | None]] = {
    **dict.fromkeys(("view", "reshape", "permute", "transpose", "squeeze", "unsqueeze", "flatten", "size",
                     "unbind", "diff", "flip", "cumsum", "softmax", "logsumexp", "sum", "mean", "amax", "amin",
                     "argmax", "argmin", "prod", "std", "var", "all", "any", "cat", "stack"), (1, None)),
    "gather": (1, 1), "index_select": (1, 1), "cosine_similarity": (2, None),
    "norm": (1, 3), "vector_norm": (1, 3), "normalize": (1, 2),  # (p, dim, keepdim); a positional out= is left
}
#: Keywords that are sizes or dimensions wherever they appear.
SIZE_KEYWORDS = frozenset({"dim", "dims", "start_dim", "end_dim", "shape", "size", "n", "keepdim"})
#: Decorators LLMs write by habit that change nothing here; dropped unrun (any other is refused).
DROPPED_DECORATORS = frozenset({"torch.jit.script"})


def _refuse(node: ast.AST | None, reason: str) -> SandboxError:
    """A refusal naming the line of ``node``."""
    line = getattr(node, "lineno", None)
    return SandboxError(f"line {line}: {reason}" if line else reason)


def _dotted(node: ast.expr) -> str | None:
    """``"torch.nn.functional.normalize"`` for that attribute chain on a plain name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id, *reversed(parts)])


def _namespace_prefixes(names: frozenset[str]) -> frozenset[str]:
    """Every dotted prefix of ``names`` (``"nn"``, ``"nn.functional"``): the sub-namespaces."""
    return frozenset(".".join(n.split(".")[:i]) for n in names for i in range(1, n.count(".") + 1))


_TORCH_NAMESPACES = _namespace_prefixes(ALLOWED_TORCH)
#: Every attribute name that exists on some object reward code can hold.
_ANY_ATTRIBUTE = (ALLOWED_TENSOR_ATTRIBUTES | ALLOWED_CONTAINER_METHODS | ALLOWED_MATH
                  | {part for name in ALLOWED_TORCH for part in name.split(".")})


def _is_constant(node: ast.expr) -> bool:
    """A literal number, string, bool or None (signed numbers included)."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        node = node.operand
    return isinstance(node, ast.Constant)


class _Checker(ast.NodeVisitor):
    """Walks the whole tree once; the first rule broken raises ``SandboxError``."""

    def __init__(self, top_names: frozenset[str], local_names: frozenset[str]) -> None:
        self.known = (top_names | local_names | ALLOWED_BUILTINS | CONSTANT_NAMES | {"torch", "math"})
        self.loop_depth = 0

    def generic_visit(self, node: ast.AST) -> None:
        if type(node) in _REFUSED_SYNTAX:
            raise _refuse(node, _REFUSED_SYNTAX[type(node)].format(cap=MAX_LOOP))
        if not isinstance(node, _ALLOWED_NODES):
            raise _refuse(node, f"{type(node).__name__} is not allowed in reward code")
        super().generic_visit(node)

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        raise _refuse(node, _REFUSED_SYNTAX[ast.FunctionDef])  # only the top-level one, checked apart

    def visit_Import(self, node: ast.Import) -> None:
        if not _is_provided_import(node):
            raise _refuse(node, f"import {', '.join(a.name for a in node.names)} is not allowed: imports are "
                                "not allowed (torch and math are already provided)")

    def visit_Name(self, node: ast.Name) -> None:
        name = node.id
        if name.startswith("_"):
            raise _refuse(node, f"the name {name!r} is not allowed (names beginning with '_' are refused)")
        if name in _FORBIDDEN_NAMES:
            raise _refuse(node, f"{name!r} is not allowed: reward code has no access to files, imports, "
                                "printing or Python internals")
        if isinstance(node.ctx, ast.Store):
            if name in ALLOWED_BUILTINS or name in CONSTANT_NAMES or name in ("torch", "math", FUNCTION_NAME):
                raise _refuse(node, f"{name!r} is provided and cannot be assigned")
        elif name == FUNCTION_NAME:
            raise _refuse(node, f"{FUNCTION_NAME} may not refer to itself: recursion is not allowed")
        elif name not in self.known:
            raise _refuse(node, f"the name {name!r} is not defined: reward code can use its arguments, its own "
                                "variables, BODY, NUM_BODIES, DT, EPISODE_STEPS, torch, math and the builtins "
                                f"{', '.join(sorted(ALLOWED_BUILTINS))}")

    def visit_Attribute(self, node: ast.Attribute) -> None:
        if isinstance(node.ctx, ast.Store):
            raise _refuse(node, "assigning to an attribute is not allowed")
        value = node.value
        name_first = (isinstance(value, ast.Call) and isinstance(value.func, ast.Name)) or (
            isinstance(value, ast.Name) and value.id not in ("torch", "math"))
        if name_first:  # __import__("os").system, open(p).write, UNKNOWN.index: the name says more than the attribute
            self.visit(value)
        if node.attr.startswith("_"):
            raise _refuse(node, f"the attribute {node.attr!r} is not allowed (names beginning with '_' are refused)")
        path = _dotted(node)
        if path is not None and path.split(".")[0] == "torch":
            below = path.partition(".")[2]
            if below not in ALLOWED_TORCH and below not in _TORCH_NAMESPACES:
                raise _refuse(node, f"torch.{below} is not allowed: reward code may use only the whitelisted "
                                    "torch functions (ALLOWED_TORCH)")
        elif path is not None and path.split(".")[0] == "math" and path.count(".") == 1:
            if node.attr not in ALLOWED_MATH:
                raise _refuse(node, f"math.{node.attr} is not allowed; math offers {', '.join(sorted(ALLOWED_MATH))}")
        elif node.attr not in _ANY_ATTRIBUTE:
            raise _refuse(node, f"the attribute .{node.attr} is not allowed: tensors offer only the whitelisted "
                                "methods (ALLOWED_TENSOR_ATTRIBUTES)")
        self.visit(node.value)

    def visit_Constant(self, node: ast.Constant) -> None:
        if isinstance(node.value, (bytes, complex)):
            raise _refuse(node, f"{type(node.value).__name__} constants are not allowed")

    def visit_Compare(self, node: ast.Compare) -> None:
        if len(node.ops) > 1:
            raise _refuse(node, "chained comparisons are not allowed: write (a < b) & (b < c)")
        self.generic_visit(node)

    def visit_BinOp(self, node: ast.BinOp) -> None:
        if isinstance(node.op, ast.Mod) and isinstance(node.left, ast.Constant) and isinstance(node.left.value, str):
            raise _refuse(node, "string formatting is not allowed: reward code needs no text")
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        for keyword in node.keywords:
            if keyword.arg is None:
                raise _refuse(node, "**keyword unpacking in calls is not allowed: name the keywords")
            if keyword.arg.startswith("_"):
                raise _refuse(node, f"the keyword {keyword.arg!r} is not allowed (names beginning with '_' are "
                                    "refused)")
            if keyword.arg == "out":
                raise _refuse(node, "out= is not allowed: results are new tensors, never written into others")
            if keyword.arg == "inplace":
                raise _refuse(node, "inplace= is not allowed: tensors are never changed in place")
        self.generic_visit(node)

    def visit_Assign(self, node: ast.Assign) -> None:
        for target in node.targets:
            if isinstance(target, ast.Subscript) and len(node.targets) > 1:
                raise _refuse(node, "assign into a subscript on its own line: d[k] = v")
            self._check_target(target, allow_subscript=len(node.targets) == 1)
        self.visit(node.value)

    def visit_AugAssign(self, node: ast.AugAssign) -> None:
        if not isinstance(node.target, ast.Name):
            raise _refuse(node, "augmented assignment works on plain names only: write d[k] = d[k] + v")
        self.generic_visit(node)

    def visit_AnnAssign(self, node: ast.AnnAssign) -> None:
        if node.value is None or not isinstance(node.target, ast.Name):
            raise _refuse(node, "annotated assignments need a plain name and a value")
        self.visit(node.target)
        self.visit(node.value)  # the annotation itself is dropped, never evaluated

    def _check_target(self, target: ast.expr, allow_subscript: bool) -> None:
        """Assignment targets: names, tuples of names, and (alone) ``container[key]``."""
        if isinstance(target, (ast.Tuple, ast.List)):
            for element in target.elts:
                self._check_target(element.value if isinstance(element, ast.Starred) else element, False)
        elif isinstance(target, ast.Subscript):
            if not allow_subscript:
                raise _refuse(target, "assign into a subscript on its own line: d[k] = v")
            self.visit(target.value)
            self.visit(target.slice)
        elif isinstance(target, ast.Name):
            self.visit(target)
        elif isinstance(target, ast.Attribute):
            raise _refuse(target, "assigning to an attribute is not allowed")
        else:
            raise _refuse(target, f"cannot assign to {type(target).__name__}")

    def visit_For(self, node: ast.For) -> None:
        if node.orelse:
            raise _refuse(node, "for ... else is not allowed")
        self._check_target(node.target, False)
        self.visit(node.iter)
        self._nested(node, node.body)

    def _comprehension(self, node: ast.ListComp | ast.DictComp | ast.GeneratorExp, elements: list[ast.expr]) -> None:
        for generator in node.generators:
            if generator.is_async:
                raise _refuse(node, "async comprehensions are not allowed")
            self._check_target(generator.target, False)
            self.visit(generator.iter)
            for condition in generator.ifs:
                self.visit(condition)
        self.loop_depth += len(node.generators)
        if self.loop_depth > MAX_LOOP_DEPTH:
            raise _refuse(node, f"loops may nest at most {MAX_LOOP_DEPTH} deep")
        for element in elements:
            self.visit(element)
        self.loop_depth -= len(node.generators)

    def visit_ListComp(self, node: ast.ListComp) -> None:
        self._comprehension(node, [node.elt])

    def visit_GeneratorExp(self, node: ast.GeneratorExp) -> None:
        self._comprehension(node, [node.elt])

    def visit_DictComp(self, node: ast.DictComp) -> None:
        self._comprehension(node, [node.key, node.value])

    def _nested(self, node: ast.AST, body: list[ast.stmt]) -> None:
        self.loop_depth += 1
        if self.loop_depth > MAX_LOOP_DEPTH:
            raise _refuse(node, f"loops may nest at most {MAX_LOOP_DEPTH} deep")
        for statement in body:
            self.visit(statement)
        self.loop_depth -= 1


def _assigned_names(nodes: list[ast.stmt]) -> frozenset[str]:
    """Names stored anywhere in ``nodes`` (assignments, loop and comprehension targets)."""
    found = set()
    for statement in nodes:
        for node in ast.walk(statement):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                found.add(node.id)
    return frozenset(found)


def _signature_error(node: ast.FunctionDef) -> str | None:
    """Why ``node``'s signature is not exactly ``compute_reward(pos, quat, ...)``, or None."""
    args = node.args
    names = tuple(a.arg for a in args.args)
    wanted = f"{FUNCTION_NAME}({', '.join(PARAMETERS)})"
    if (args.posonlyargs or args.vararg or args.kwarg or args.kwonlyargs or args.defaults or args.kw_defaults
            or names != PARAMETERS):
        got = ast.unparse(args)
        return f"the signature must be exactly def {wanted}; got def {FUNCTION_NAME}({got})"
    if any(_dotted(d) not in DROPPED_DECORATORS for d in node.decorator_list):
        return f"decorators are not allowed on {FUNCTION_NAME} (only @torch.jit.script, which is dropped)"
    return None


def _is_provided_import(node: ast.stmt) -> bool:
    """``import torch`` or ``import math``: names the sandbox already provides, dropped unrun."""
    return (isinstance(node, ast.Import) and len(node.names) == 1 and node.names[0].asname is None
            and node.names[0].name in ("torch", "math"))


def _parse(code: str) -> ast.Module:
    """The syntax tree of ``code``, or a refusal naming the line of the syntax error."""
    if not isinstance(code, str):
        raise SandboxError(f"reward code must be text, got {type(code).__name__}")
    if len(code) > MAX_CODE_CHARS:
        raise SandboxError(f"the code is {len(code)} characters long; at most {MAX_CODE_CHARS} are accepted")
    try:
        tree = ast.parse(code, filename="<reward>")
    except SyntaxError as error:
        raise SandboxError(f"syntax error at line {error.lineno}: {error.msg}") from None
    except (ValueError, RecursionError, MemoryError) as error:
        raise SandboxError(f"the code cannot be parsed: {type(error).__name__} (nested too deeply?)") from None
    count, stack = 0, [(tree, 1)]
    while stack:  # no recursion here: the tree may be deep
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise SandboxError(f"the code has more than {MAX_NODES} syntax nodes; write a shorter reward")
        if depth > MAX_DEPTH:
            raise _refuse(node, f"the code is nested more than {MAX_DEPTH} levels deep (a very long chain of "
                                "operators?); split it into several assignments")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    return tree


def _check(tree: ast.Module) -> None:
    """Raise ``SandboxError`` for the first rule ``tree`` breaks (see the package docstring)."""
    body = [s for s in tree.body if not _is_provided_import(s)]
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        body = body[1:]  # a module docstring
    for statement in body:
        if isinstance(statement, (ast.Import, ast.ImportFrom)):
            _Checker(frozenset(), frozenset()).visit(statement)  # raises the import's own reason
    functions = [s for s in body if isinstance(s, (ast.FunctionDef, ast.AsyncFunctionDef))]
    named = [f for f in functions if f.name == FUNCTION_NAME]
    if not named:
        raise SandboxError(f"the code defines no function {FUNCTION_NAME}; define "
                           f"def {FUNCTION_NAME}({', '.join(PARAMETERS)})")
    if len(functions) > 1:
        other = next(f for f in functions if f is not named[0] or len(named) > 1)
        raise _refuse(other, f"only one function, {FUNCTION_NAME}, may be defined (found {len(functions)})")
    function = named[0]
    if isinstance(function, ast.AsyncFunctionDef):
        raise _refuse(function, f"{FUNCTION_NAME} must be a plain def, not async")
    if (reason := _signature_error(function)) is not None and not reason.startswith("decorators"):
        raise _refuse(function, reason)
    top = [s for s in body if s is not function]
    for statement in top:
        if not (isinstance(statement, ast.Assign) and all(isinstance(t, ast.Name) for t in statement.targets)) \
                and not (isinstance(statement, ast.AnnAssign) and statement.value is not None):
            raise _refuse(statement, f"outside {FUNCTION_NAME} only constant assignments (NAME = number) "
                                     "are allowed")
    top_names = _assigned_names(top)
    checker = _Checker(top_names, frozenset())
    for statement in top:
        checker.visit(statement)
    local = _assigned_names(function.body) | frozenset(PARAMETERS)
    checker = _Checker(top_names, local)
    for statement in function.body:
        checker.visit(statement)
    if not any(isinstance(n, ast.Return) for n in ast.walk(function)):
        raise _refuse(function, f"{FUNCTION_NAME} never returns: return the total (N,) and a dict of components")
    if reason is not None:  # a decorator: refused after the body, whose mistakes say more
        raise _refuse(function, reason)


def _guard(name: str, *args: ast.expr) -> ast.Call:
    """A call of guard ``name`` on ``args``."""
    return ast.Call(func=ast.Name(id=name, ctx=ast.Load()), args=list(args), keywords=[])


class _Rewriter(ast.NodeTransformer):
    """The execution form of checked code (see the module docstring)."""

    def visit_Import(self, node: ast.Import) -> ast.Pass:
        return ast.copy_location(ast.Pass(), node)  # only `import torch` / `import math` got past the check

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.FunctionDef:
        for arg in node.args.args:
            arg.annotation = None
        node.returns = None
        node.decorator_list = []  # only DROPPED_DECORATORS got past the check
        self.generic_visit(node)
        return node

    def visit_AnnAssign(self, node: ast.AnnAssign) -> ast.Assign:
        return ast.copy_location(ast.Assign(targets=[node.target], value=self.visit(node.value)), node)

    def visit_AugAssign(self, node: ast.AugAssign) -> ast.Assign:
        load = ast.Name(id=node.target.id, ctx=ast.Load())
        value = ast.copy_location(ast.BinOp(left=load, op=node.op, right=node.value), node)
        return ast.copy_location(ast.Assign(targets=[node.target], value=self.visit(value)), node)

    def visit_Assign(self, node: ast.Assign) -> ast.stmt:
        self.generic_visit(node)
        target = node.targets[0]
        if isinstance(target, ast.Subscript):
            call = _guard("_sandbox_setitem", target.value, _slice_value(target.slice), node.value)
            return ast.copy_location(ast.Expr(value=call), node)
        return node

    def visit_If(self, node: ast.If) -> ast.If:
        self.generic_visit(node)
        node.test = _guard("_sandbox_cond", node.test)
        return node

    def visit_IfExp(self, node: ast.IfExp) -> ast.IfExp:
        self.generic_visit(node)
        node.test = _guard("_sandbox_cond", node.test)
        return node

    def visit_BoolOp(self, node: ast.BoolOp) -> ast.BoolOp:
        self.generic_visit(node)
        node.values = [_guard("_sandbox_cond", v) for v in node.values]
        return node

    def visit_UnaryOp(self, node: ast.UnaryOp) -> ast.UnaryOp:
        self.generic_visit(node)
        if isinstance(node.op, ast.Not):
            node.operand = _guard("_sandbox_cond", node.operand)
        return node

    def visit_For(self, node: ast.For) -> ast.For:
        self.generic_visit(node)
        node.iter = _guard("_sandbox_loop", node.iter)
        return node

    def visit_comprehension(self, node: ast.comprehension) -> ast.comprehension:
        self.generic_visit(node)
        node.iter = _guard("_sandbox_loop", node.iter)
        node.ifs = [_guard("_sandbox_cond", c) for c in node.ifs]
        return node

    def visit_Compare(self, node: ast.Compare) -> ast.expr:
        self.generic_visit(node)
        op, right = node.ops[0], node.comparators[0]
        if isinstance(op, (ast.In, ast.NotIn)):
            call = _guard("_sandbox_in", node.left, right)
            return call if isinstance(op, ast.In) else ast.UnaryOp(op=ast.Not(), operand=call)
        if not (_is_constant(node.left) or _is_constant(right) or isinstance(op, (ast.Is, ast.IsNot))):
            node.left = _guard("_sandbox_operand", node.left)
            node.comparators = [_guard("_sandbox_operand", right)]
        return node

    def visit_BinOp(self, node: ast.BinOp) -> ast.expr:
        self.generic_visit(node)
        if isinstance(node.op, ast.Mod) and not _is_constant(node.left):
            return _guard("_sandbox_mod", node.left, node.right)
        guard = _BINOP_GUARDS.get(type(node.op))
        if guard is not None and not (_is_number(node.left) and _is_number(node.right) and guard == "_sandbox_mul"):
            return ast.copy_location(_guard(guard, node.left, node.right), node)
        return node

    def visit_Subscript(self, node: ast.Subscript) -> ast.expr:
        self.generic_visit(node)
        if not isinstance(node.ctx, ast.Load):
            return node
        return ast.copy_location(_guard("_sandbox_index", node.value, _slice_value(node.slice)), node)

    def visit_Call(self, node: ast.Call) -> ast.Call:
        self.generic_visit(node)
        func = node.func
        if isinstance(func, ast.Attribute) and func.attr in SIZE_ARGUMENTS:
            skip, count = SIZE_ARGUMENTS[func.attr]
            path = _dotted(func)
            start = skip if path is not None and path.startswith("torch.") else skip - 1  # x.m(...): x is the first
            stop = len(node.args) if count is None else start + count
            node.args = [_guard("_sandbox_size", a) if start <= i < stop and not isinstance(a, ast.Starred) else a
                         for i, a in enumerate(node.args)]
        for keyword in node.keywords:
            if keyword.arg in SIZE_KEYWORDS:
                keyword.value = _guard("_sandbox_size", keyword.value)
        return node

    def visit_Starred(self, node: ast.Starred) -> ast.Starred:
        self.generic_visit(node)
        if isinstance(node.ctx, ast.Load):
            node.value = _guard("_sandbox_capped", node.value)
        return node


#: Operators whose Python-number results can grow without bound, and their guards.
_BINOP_GUARDS = {ast.Mult: "_sandbox_mul", ast.Pow: "_sandbox_pow", ast.LShift: "_sandbox_lshift"}


def _is_number(node: ast.expr) -> bool:
    """A literal int or float (signed included)."""
    return _is_constant(node) and isinstance(getattr(node, "operand", node).value, (int, float))


def _slice_value(node: ast.expr) -> ast.expr:
    """A subscript's key as an expression: ``a:b:c`` becomes ``_sandbox_slice(a, b, c)``, also inside a tuple."""
    if isinstance(node, ast.Slice):
        none = ast.Constant(value=None)
        return _guard("_sandbox_slice", node.lower or none, node.upper or none, node.step or none)
    if isinstance(node, ast.Tuple):
        return ast.Tuple(elts=[_slice_value(e) for e in node.elts], ctx=ast.Load())
    return node


def checked_module(code: str) -> ast.Module:
    """Parse and check ``code``; return its execution form (see the module docstring).

    Raises:
        SandboxError: the code breaks a rule; the reason names the rule and, where there is
            one, the line.
    """
    tree = _parse(code)
    _check(tree)
    rewritten = _Rewriter().visit(tree)
    return ast.fix_missing_locations(rewritten)


def check_code(code: str) -> None:
    """Refuse ``code`` with one ``SandboxError`` reason unless it keeps to the sandbox's language."""
    checked_module(code)
