"""The shape of the code base: no import cycle between packages, pose2clip never imports grove_rl, docs that name
real paths."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP_PACKAGES = ("pose2clip", "grove_rl")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str) -> set[str]:
    """Every module this file imports, at the top or inside functions (relative ones resolved)."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{alias.name}" for alias in node.names)  # `from pkg import submodule`
    return found


def package_of(module: str, modules: set[str]) -> str | None:
    """The package a project module belongs to: its first two name parts (``pose2clip.render``),
    or the module itself for a top-level module (``pose2clip.cli``); None outside the project."""
    while module and module not in modules:
        module = module.rpartition(".")[0]
    if not module or module.split(".")[0] not in TOP_PACKAGES:
        return None
    return ".".join(module.split(".")[:2])


def package_graph() -> dict[str, dict[str, str]]:
    """package -> {imported package: one importing module, as evidence}."""
    files = [p for top in TOP_PACKAGES for p in (ROOT / top).rglob("*.py")]
    modules = {_module_name(p) for p in files}
    graph: dict[str, dict[str, str]] = {}
    for path in files:
        module = _module_name(path)
        source = package_of(module, modules)
        for name in _imports(path, module):
            target = package_of(name, modules)
            if target and target != source and target not in TOP_PACKAGES:  # the bare package: only __version__
                graph.setdefault(source, {}).setdefault(target, module)
    return graph


def find_cycle(graph: dict[str, dict[str, str]]) -> list[str] | None:
    """One cycle of the graph as a list of nodes (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in graph.get(node, {}):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_find_cycle_sees_a_cycle_and_its_absence():
    assert find_cycle({"a": {"b": "a.x"}, "b": {"c": "b.y"}, "c": {"a": "c.z"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": "a.x"}, "b": {"c": "b.y"}, "c": {}}) is None


def test_no_import_cycle_between_packages():
    graph = package_graph()
    assert "pose2clip.render" in graph and "pose2clip.formats" in graph["pose2clip.render"]  # the walk sees imports
    cycle = find_cycle(graph)
    if cycle:
        evidence = [f"{a} -> {b} (in {graph[a][b]})" for a, b in zip(cycle, cycle[1:])]
        pytest.fail("import cycle between packages: " + "; ".join(evidence))


def test_the_walk_sees_imports_inside_functions():
    """An import inside a function body counts: ``SimRenders.__init__`` imports the humanoid's body map there."""
    sim = ROOT / "pose2clip" / "eval" / "methods" / "sim.py"
    assert "pose2clip.humanoid.body_map" in _imports(sim, "pose2clip.eval.methods.sim")
    top_level = {n.module for n in ast.parse(sim.read_text(encoding="utf-8")).body if isinstance(n, ast.ImportFrom)}
    assert "pose2clip.humanoid.body_map" not in top_level  # only a function-level import brings it
    # and the package graph carries such edges: grove_rl's rewards read the key poses only in load_goal_pose
    assert package_graph()["grove_rl.rewards"]["pose2clip.sources"] == "grove_rl.rewards.semantic"


def test_pose2clip_never_imports_grove_rl():
    """grove_rl builds on pose2clip (imports it downward); no pose2clip module, at the top or in a function, imports
    grove_rl."""
    graph = package_graph()
    upward = [f"{source} -> {target} (in {module})" for source, targets in graph.items() if source.startswith("pose2clip")
              for target, module in targets.items() if target.startswith("grove_rl")]
    assert not upward, "pose2clip imports grove_rl: " + "; ".join(upward)
    assert "pose2clip.model" in graph["grove_rl.rewards"]  # the walk sees the edges between the two


def test_the_humanoid_imports_neither_the_model_nor_its_users():
    """pose2clip.humanoid sits below the pose encodings (which import its tables) and the eval."""
    graph = package_graph()
    assert "pose2clip.humanoid" in graph["pose2clip.model"]
    assert not {t for t in graph.get("pose2clip.humanoid", {}) if t in ("pose2clip.model", "pose2clip.eval")}


def test_data_flows_one_way():
    """Formats are read by every stage and import none of them; sources never import later stages."""
    graph = package_graph()
    later = {"pose2clip.dataset", "pose2clip.render", "pose2clip.model", "pose2clip.eval", "grove_rl"}
    assert not {t for t in graph.get("pose2clip.formats", {}) if t.startswith(("pose2clip.sources", *later))}
    assert not {t for t in graph.get("pose2clip.sources", {}) if t.startswith(tuple(later))}


_PATH = re.compile(r"`([A-Za-z0-9_.\-*/]+/[A-Za-z0-9_.\-*/]*)`")


def test_docs_tables_name_only_paths_that_exist():
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    top = {p.name for p in ROOT.iterdir()}
    missing = []
    for doc in docs:
        for number, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            if not line.lstrip().startswith("|"):
                continue
            for path in _PATH.findall(line):
                if path.split("/")[0] not in top and not path.endswith((".py", "/")):
                    continue  # a schema name or an example data path, not a path in this repository
                if not (list(ROOT.glob(path)) if "*" in path else (ROOT / path).exists()):
                    missing.append(f"{doc.relative_to(ROOT)}:{number}: {path}")
    assert not missing, "docs name paths that do not exist:\n" + "\n".join(missing)


def test_package_face_is_lazy():
    import subprocess
    import sys

    code = ("import sys, pose2clip; assert 'torch' not in sys.modules; "
            "from pose2clip import Pose2CLIP; assert 'torch' in sys.modules; print(Pose2CLIP.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "pose2clip.model.network"
