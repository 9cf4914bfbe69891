"""The source tree's folders map to one installed root, dgmem (pyproject.toml's package-dir):
the explicit package list matches the folders, and nothing imports the old top-level names."""

from __future__ import annotations

import ast
import re

from tests.source_tree import ROOT, declared_packages, modules, package_dirs, source_dir

OLD_ROOTS = ("common", "services", "deploy", "models", "navigation", "cli", "ops",
             "evaluation", "tools", "research")


def test_every_folder_with_an_init_is_a_declared_package_and_back():
    found = set()
    for name, d in package_dirs().items():
        for init in d.rglob("__init__.py"):
            if "__pycache__" in init.parts:
                continue
            rel = init.parent.relative_to(d).parts
            found.add(".".join((name, *rel)) if rel else name)
    assert found == set(declared_packages())
    assert all(source_dir(p).is_dir() for p in declared_packages())
    assert all(name == "dgmem" or name.startswith("dgmem.") for name in package_dirs())


def _imported(tree: ast.AST) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_no_code_imports_a_folder_by_its_own_name():
    """The folders are importable only as dgmem.*: code (and the Python programs benches and
    tests run from strings) never imports ``common``, ``services``, ``deploy``, ..."""
    bad = []
    files = list(modules().values()) + sorted((ROOT / "tests").rglob("*.py")) + \
        sorted((ROOT / "examples").rglob("*.py"))
    for path in files:
        text = path.read_text()
        trees = [ast.parse(text)]
        for m in re.finditer(r"r?'''(.*?)'''|r?\"\"\"(.*?)\"\"\"", text, re.S):
            body = m.group(1) or m.group(2) or ""
            try:
                trees.append(ast.parse(body))
            except SyntaxError:
                continue           # a docstring, not a program
        for tree in trees:
            hit = _imported(tree) & set(OLD_ROOTS)
            if hit:
                bad.append(f"{path.relative_to(ROOT)}: {sorted(hit)}")
    assert bad == []
