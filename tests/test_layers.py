"""The layers of the tree, held by reading every module's imports (``ast``, nothing imported).

- ``splitinfer.core``: the nets, cost model, channel, plans, scenarios, wire format. It imports
  only itself: no Zenoh, no stable-baselines3, nothing from ``devices``, ``planner`` or the
  composition above them.
- ``devices`` (the UAV workers) and ``planner`` (planners and their training) import the core and
  themselves, never the composition (``splitinfer.runtime``, ``splitinfer.cli``, ...); ``devices``
  imports no planner and ``planner`` no device.
- No module of ``splitinfer``, ``devices`` or ``planner`` is on an import cycle, counting the
  imports inside functions too: a cycle hidden in a function is a tangle all the same.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

TREE = Path(__file__).resolve().parents[1]
PACKAGES = ("splitinfer", "devices", "planner")
OURS = PACKAGES


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in sorted((TREE / pkg).rglob("*.py")):
            parts = list(path.relative_to(TREE).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _run_time_nodes(tree: ast.AST):
    """Every node but those under ``if TYPE_CHECKING:`` (imports for type hints, never run)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and getattr(child.test, "id", getattr(child.test, "attr", "")) == "TYPE_CHECKING":
                todo.extend(child.orelse)
            else:
                todo.append(child)


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports (absolute names; ``from pkg import mod`` counts as pkg.mod)."""
    is_package = path.name == "__init__.py"
    here = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in _run_time_nodes(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.add(sub if sub in MODULES else target)
    return out


IMPORTS = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(module: str) -> str | None:
    top = module.split(".")[0]
    if module == "splitinfer.core" or module.startswith("splitinfer.core."):
        return "core"
    if top in ("devices", "planner"):
        return top
    if top == "splitinfer":
        return "composition"
    return None


FORBIDDEN_THIRD_PARTY = {
    "core": ("zenoh", "stable_baselines3", "sb3_contrib", "gymnasium"),
    "devices": ("stable_baselines3", "sb3_contrib", "gymnasium", "highspy", "matplotlib"),
    "planner": ("zenoh",),
}
ALLOWED_LAYERS = {"core": {"core"}, "devices": {"core", "devices"}, "planner": {"core", "planner"}}


def layer_violations(imports: dict[str, set[str]]) -> list[str]:
    bad = []
    for mod, targets in sorted(imports.items()):
        layer = _layer(mod)
        if layer not in ALLOWED_LAYERS:
            continue
        for target in sorted(targets):
            tl = _layer(target)
            if tl is not None and tl not in ALLOWED_LAYERS[layer]:
                bad.append(f"{mod} ({layer}) imports {target} ({tl})")
            if target.split(".")[0] in FORBIDDEN_THIRD_PARTY[layer]:
                bad.append(f"{mod} ({layer}) imports {target}")
    return bad


def import_cycles(imports: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), among our modules."""
    graph = {m: sorted(t for t in ts if t in imports and t != m) for m, ts in imports.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_the_tree_has_the_three_packages_and_a_core():
    assert {"splitinfer.core", "devices", "planner", "splitinfer.runtime", "splitinfer.cli"} <= set(MODULES)
    assert len(MODULES) > 60


def test_core_devices_and_planner_import_only_what_is_below_them():
    assert layer_violations(IMPORTS) == []


def test_no_import_cycles():
    assert import_cycles(IMPORTS) == []


@pytest.mark.parametrize("planted, expect", [
    ({"devices.uav": {"splitinfer.runtime.coordinator"}}, "devices.uav (devices) imports splitinfer.runtime"),
    ({"planner.x": {"splitinfer.cli.options"}}, "planner.x (planner) imports splitinfer.cli.options"),
    ({"splitinfer.core.wire": {"zenoh"}}, "splitinfer.core.wire (core) imports zenoh"),
    ({"devices.uav": {"planner.y"}}, "devices.uav (devices) imports planner.y"),
])
def test_the_layer_check_catches_a_planted_import(planted, expect):
    assert any(v.startswith(expect) for v in layer_violations(planted))


def test_the_cycle_check_catches_a_planted_cycle():
    planted = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert import_cycles(planted) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


def test_relative_imports_resolve_to_absolute_names(tmp_path):
    pkg = tmp_path / "splitinfer" / "core"
    pkg.mkdir(parents=True)
    init = pkg / "__init__.py"
    init.write_text("from . import nets\nfrom .plan import SlotPlan\nfrom ..runtime import coordinator\n")
    got = _imports("splitinfer.core", init)
    hinted = pkg / "hinted.py"
    hinted.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from splitinfer.runtime import x\n"
                      "def f():\n    import devices.uav\n")
    assert _imports("splitinfer.core.hinted", hinted) == {"typing", "devices.uav"}
    assert "splitinfer.core.plan" in got or "splitinfer.core" in got
    assert any(g.startswith("splitinfer.runtime") for g in got)
