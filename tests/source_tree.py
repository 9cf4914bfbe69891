"""Where the source of each dgmem module lies: pyproject.toml's package-dir maps the source
tree's own top level (common/, models/, services/, navigation/, deploy/...) to one installed
root, ``dgmem``. Tests that read the source (imports, layering) find it through this."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def package_dirs() -> dict[str, Path]:
    """Each mapped package name -> its source folder (pyproject's ``package-dir``)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {name: ROOT / d for name, d in cfg["package-dir"].items()}


def declared_packages() -> list[str]:
    return list(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                ["packages"])


def source_dir(package: str) -> Path:
    """The folder of ``package`` (a dotted name under ``dgmem``), from its nearest mapping."""
    dirs = package_dirs()
    head, rest = package, []
    while head not in dirs:
        head, _, tail = head.rpartition(".")
        rest.insert(0, tail)
    return dirs[head].joinpath(*rest)


def modules() -> dict[str, Path]:
    """Every dgmem module's dotted name -> its file: the declared packages' ``*.py``, each
    package's own files only (a subpackage is declared in its own right)."""
    out: dict[str, Path] = {}
    for pkg in declared_packages():
        d = source_dir(pkg)
        for p in sorted(d.glob("*.py")):
            out[pkg if p.stem == "__init__" else f"{pkg}.{p.stem}"] = p
    return out


def link_tree(out: Path) -> Path:
    """``out/dgmem``: the installed package's layout made of symlinks into the source tree
    (each mapped folder linked where its package name puts it), for tools that look for
    ``dgmem`` on a path and cannot see an editable install's import hook (mypy). Made anew."""
    import shutil
    root = out / "dgmem"
    if out.exists():
        shutil.rmtree(out)
    root.mkdir(parents=True)
    dirs = package_dirs()
    for f in dirs["dgmem"].iterdir():
        if f.name != "__pycache__":
            (root / f.name).symlink_to(f.resolve())
    for name, d in dirs.items():
        if name != "dgmem":
            target = root.joinpath(*name.split(".")[1:])
            target.parent.mkdir(parents=True, exist_ok=True)
            target.symlink_to(d.resolve(), target_is_directory=True)
    return root


if __name__ == "__main__":
    import sys
    print(link_tree(Path(sys.argv[1])))
