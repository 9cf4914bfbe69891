"""The robot package keeps its logic pure: only the adapter and its factory open sessions."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.source_tree import ROOT, source_dir

PACKAGE = source_dir("dgmem.services.actor.robots")
SESSION_MODULES = {"adapter.py", "factory.py", "__main__.py"}


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_pure_robot_modules_import_no_zenoh():
    pure = [p for p in PACKAGE.glob("*.py") if p.name not in SESSION_MODULES]
    assert len(pure) >= 10, "the pure modules moved"
    for path in pure:
        bad = {m for m in _imports(path) if m.split(".")[0] == "zenoh"
               or m in {f"dgmem.services.actor.robots.{n[:-3]}" for n in SESSION_MODULES}}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_the_robot_package_never_reads_ground_truth():
    for path in PACKAGE.glob("*.py"):
        assert not {m for m in _imports(path) if "groundtruth" in m}, path.name
