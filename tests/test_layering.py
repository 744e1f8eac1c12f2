"""The package's layering: pure modules import no simulator/file/viewer library, and no import cycle."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "arm_imitation"
HEAVY = ("mujoco", "dm_control", "mcap", "mcap_ros2", "rerun", "matplotlib")
PURE = [
    "arm_imitation.task",
    "arm_imitation.koopman",
    "arm_imitation.eval.scoring",
    "arm_imitation.eval.stats",
    "arm_imitation.data.demo",
    "arm_imitation.data.augment",
]


def _modules(prefix: str) -> list[str]:
    base = PKG.parent / prefix.replace(".", "/")
    if base.with_suffix(".py").is_file():
        return [prefix]
    return sorted(
        ".".join(p.relative_to(PKG.parent).with_suffix("").parts) for p in base.rglob("*.py") if p.name != "__init__.py"
    )


@pytest.mark.parametrize("prefix", PURE)
def test_pure_modules_import_no_simulator_file_or_viewer_library(prefix):
    mods = _modules(prefix)
    code = (
        "import importlib, sys\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        f"print(sorted(k for k in {HEAVY!r} if k in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"{prefix} pulls in {out.stdout.strip()}"


def _imports(path: Path) -> set[str]:
    """arm_imitation modules imported anywhere in ``path`` (module-level or inside functions)."""
    tree, out = ast.parse(path.read_text()), set()
    me = ".".join(path.relative_to(PKG.parent).with_suffix("").parts).removesuffix(".__init__")
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = me.rsplit(".", node.level - (path.name == "__init__.py"))[0]
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            names = [f"{mod}.{a.name}" for a in node.names]
            out |= {n if (PKG.parent / n.replace(".", "/")).with_suffix(".py").is_file() else mod for n in names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {m for m in out if m.startswith("arm_imitation")}


def _graph() -> dict[str, set[str]]:
    graph = {}
    for p in PKG.rglob("*.py"):
        name = ".".join(p.relative_to(PKG.parent).with_suffix("").parts).removesuffix(".__init__")
        graph[name] = {m for m in _imports(p) if m != name}
    return graph


def test_import_graph_has_no_cycle():
    graph, state, stack = _graph(), {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if m not in graph:
                continue
            if state.get(m) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(m) :] + [m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_nothing_in_the_package_imports_the_cli():
    users = sorted(
        n
        for n, deps in _graph().items()
        if not n.startswith("arm_imitation.cli") and any(d.startswith("arm_imitation.cli") for d in deps)
    )
    assert users == []
