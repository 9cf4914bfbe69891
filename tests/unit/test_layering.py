"""Architecture rules (docs/architecture.md, "Rooms and floors"), read from the source's
import statements (every ``import``, including those inside functions):

- ``dgmem.common`` imports nothing else of dgmem; ``dgmem.models`` only ``common``;
- each service (actor, memory, learner) imports ``common``, ``models`` and itself: no service
  imports another;
- nothing below the top floor (cli, ops, evaluation, tools, research) imports it: not the
  services, the navigation room or the Gymnasium env;
- the module import graph has no cycle;
- the learning core holds no Zenoh and never sees ground truth; pybullet comes through
  ``sim.pb`` only.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.source_tree import ROOT, modules

SERVICES = ("actor", "memory", "learner")
TOP_FLOOR = ("cli", "ops", "evaluation", "tools", "research")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


ALL = modules()


def _resolve(name: str) -> str | None:
    """The dgmem module an imported name lives in (``a.b.func`` -> ``a.b``), or None."""
    while name and name not in ALL:
        name = name.rpartition(".")[0]
    return name or None


def _deps(module: str) -> set[str]:
    out = set()
    for name in _imports(ALL[module]):
        dep = _resolve(name)
        if dep and dep != module and not module.startswith(dep + "."):
            out.add(dep)
    return out


def room(module: str) -> str:
    """``dgmem.services.memory.coach`` -> ``services.memory``; ``dgmem.ops.train`` -> ``ops``."""
    parts = module.split(".")[1:]
    if not parts:
        return ""
    return ".".join(parts[:2]) if parts[0] == "services" and len(parts) > 1 else parts[0]


ALLOWED = {
    "common": {"common"},
    "models": {"common", "models"},
    **{f"services.{s}": {"common", "models", f"services.{s}"} for s in SERVICES},
}


def _violations(rule_rooms: dict[str, set[str]]) -> list[str]:
    bad = []
    for m in sorted(ALL):
        allowed = rule_rooms.get(room(m))
        if allowed is None:
            continue
        for d in sorted(_deps(m)):
            if room(d) not in allowed and room(d) != "":
                bad.append(f"{m} imports {d}")
    return bad


def test_lower_floors_import_only_what_lies_below_them():
    assert _violations(ALLOWED) == []


def test_nothing_below_the_top_floor_imports_it():
    bad = [f"{m} imports {d}" for m in sorted(ALL) if room(m) not in TOP_FLOOR
           for d in sorted(_deps(m)) if room(d) in TOP_FLOOR]
    assert bad == []


def test_the_rules_see_a_cross_service_import(tmp_path):
    """The checker itself: a memory module importing the learner is caught."""
    name = "dgmem.services.memory._layering_probe"
    fake = tmp_path / "_layering_probe.py"
    fake.write_text("from dgmem.services.learner.ppo import ppo_update\n")
    ALL[name] = fake
    try:
        assert _violations(ALLOWED) == [f"{name} imports dgmem.services.learner.ppo"]
    finally:
        del ALL[name]


def test_the_module_graph_has_no_cycle():
    graph = {m: _deps(m) for m in ALL}
    state: dict[str, int] = {}     # 1: on the current path, 2: done
    cycles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(path[path.index(d):] + [d] if d in path else [m, d])
            elif d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert cycles == []


def _files(*packages: str):
    """The files of ``packages`` and their subpackages (dotted names under dgmem)."""
    for m, p in ALL.items():
        if any(m == f"dgmem.{k}" or m.startswith(f"dgmem.{k}.") for k in packages):
            yield p


def test_the_pure_core_imports_no_transport():
    core = [p for p in _files("services.memory", "services.learner", "services.actor.sim",
                              "models")
            if p.name not in ("service.py", "__main__.py")]
    for path in core:
        bad = {m for m in _imports(path) if m.split(".")[0] == "zenoh"}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_learning_never_sees_ground_truth():
    for path in _files("services.memory", "services.learner", "models"):
        bad = {m for m in _imports(path) if "groundtruth" in m}
        assert not bad, f"{path.relative_to(ROOT)} imports ground truth {bad}"


def test_pybullet_is_imported_quietly_through_pb():
    for path in ALL.values():
        if path.name == "pb.py":
            continue
        bad = {m for m in _imports(path) if m in ("pybullet", "pybullet_data")}
        assert not bad, f"{path.relative_to(ROOT)} imports pybullet directly; use sim.pb"
