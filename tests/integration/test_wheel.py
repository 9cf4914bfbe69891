"""The wheel installs one root package, ``dgmem``, and runs beside other projects' ``common``,
``services`` and ``deploy`` packages (names that exist on the public index and in many
checkouts).

The wheel is built from a copy of the tracked files and installed into a fresh virtual
environment that sees this environment's dependencies (through a ``.pth`` path line, so the
editable checkout of dgmem is *not* visible there) and holds three decoy packages that raise
when imported. Every command then runs with the temporary directory as its working directory,
so nothing can come from the checkout: ``dgmem --help``, ``import dgmem.envs`` (making an
environment) and a short ``dgmem train``; then a short ``dgmem up`` from the checkout's root
itself (its children start as ``python -P -m dgmem.services.X``, so the root's folders never
shadow the installed package).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from dgmem.common.transport import free_port

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.integration, pytest.mark.slow]
DECOYS = ("common", "services", "deploy")


def _tracked(src: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for f in files:
        if f and not f.startswith(("results/", "tests/", "docs/")) and (ROOT / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    src, dist, env = base / "src", base / "dist", base / "venv"
    _tracked(src)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(dist), str(src)], check=True,
                   capture_output=True)
    wheel = next(dist.glob("dgmem-*.whl"))
    (base / "wheel_path").write_text(str(wheel))
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
    py = env / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                "['purelib'])"], capture_output=True, text=True,
                               check=True).stdout.strip())
    # this environment's dependencies as plain path lines: .pth files there (the editable
    # dgmem's finder among them) are not processed, so dgmem can only come from the wheel
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    for name in DECOYS:
        (site / name).mkdir()
        (site / name / "__init__.py").write_text(
            f"raise ImportError('the decoy package {name!r} was imported')\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, capture_output=True)
    return env, base


def _run(env: Path, cwd: Path, *argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(list(argv), cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={"PATH": f"{env / 'bin'}:/usr/bin:/bin", "HOME": str(cwd)})


def test_the_wheel_holds_one_root_and_the_decoys_stay_apart(venv):
    env, base = venv
    got = _run(env, base, str(env / "bin" / "python"), "-c",
               "import dgmem, dgmem.common.config as c, importlib.util as u, json; "
               "print(json.dumps([dgmem.__file__, c.DEFAULT_CONFIG_PATH.is_file(), "
               "[u.find_spec(n).origin for n in ('common', 'services', 'deploy')]]))")
    assert got.returncode == 0, got.stderr
    where, has_default, decoys = json.loads(got.stdout)
    assert "site-packages" in where and not where.startswith(str(ROOT))
    assert has_default
    assert all("site-packages" in d and not d.startswith(str(ROOT)) for d in decoys)
    top = {p.name for p in Path(where).parent.parent.iterdir()
           if p.is_dir() and not p.name.endswith((".dist-info", "__pycache__"))}
    assert top == {"dgmem", *DECOYS}


def test_the_wheel_holds_every_tracked_file_of_every_package(venv):
    """Every tracked file in a mapped package folder (sources, the default config, the episode
    sets, the profiles, the Foxglove layout, py.typed) is in the wheel under its dgmem.* path;
    folders without an ``__init__.py`` (the ablation and tuning scripts run from a checkout)
    are not packages and stay out."""
    import zipfile

    from tests.source_tree import declared_packages, source_dir
    _, base = venv
    names = set(zipfile.ZipFile((base / "wheel_path").read_text()).namelist())
    tracked = set(subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                                 check=True).stdout.split())
    missing = []
    for pkg in declared_packages():
        d = source_dir(pkg)
        for f in sorted(d.iterdir()):
            rel = str(f.relative_to(ROOT))
            if f.is_file() and rel in tracked:
                want = "/".join([*pkg.split("."), f.name])
                if want not in names:
                    missing.append(f"{rel} -> {want}")
    import tomllib
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]
    for pkg, patterns in data.items():
        for pattern in patterns:
            for f in sorted(source_dir(pkg).glob(pattern)):
                rel = str(f.relative_to(ROOT))
                want = "/".join([*pkg.split("."), str(f.relative_to(source_dir(pkg)))])
                if rel in tracked and want not in names:
                    missing.append(f"{rel} -> {want}")
    assert missing == []
    assert "dgmem/common/default.toml" in names and "dgmem/py.typed" in names
    assert any(n.startswith("dgmem/navigation/episodes/") for n in names)


def test_the_cli_and_the_gymnasium_env_run_from_the_wheel(venv):
    env, base = venv
    got = _run(env, base, str(env / "bin" / "dgmem"), "--help")
    assert got.returncode == 0 and "usage: dgmem" in got.stdout, got.stderr
    got = _run(env, base, str(env / "bin" / "python"), "-c",
               "import gymnasium, dgmem.envs; e = gymnasium.make('dgmem/Explore-v0', "
               "preset='studio'); o, _ = e.reset(seed=0); o, *_ = e.step(0); e.close(); "
               "print('ok')")
    assert got.returncode == 0 and got.stdout.strip().endswith("ok"), got.stderr


def test_train_and_up_run_from_the_wheel(venv):
    env, base = venv
    got = _run(env, base, str(env / "bin" / "dgmem"), "train", "--scene", "studio",
               "--steps", "200", "--run-dir", str(base / "train"), "--json")
    assert got.returncode == 0, got.stderr[-2000:]
    assert json.loads(got.stdout.strip().splitlines()[-1])["env_steps"] >= 200
    # dgmem up from the checkout's root, whose own folders (common/, services/, deploy/ and the
    # root's partial dgmem/) would shadow the installed package if the children had the
    # working directory on their path (they start as python -P -m dgmem...)
    got = _run(env, ROOT, str(env / "bin" / "python"), "-P", "-c",
               "import dgmem.common.config as c; print(c.__file__)")
    assert got.returncode == 0 and not got.stdout.startswith(str(ROOT)), got.stderr
    port = free_port()
    got = _run(env, ROOT, str(env / "bin" / "dgmem"), "up", "--actors", "1", "--steps", "300",
               "--run-dir", str(base / "up"), "--set", f"transport.router=tcp/127.0.0.1:{port}",
               "--set", f"transport.namespace=w{port}", "--set", "sim.envs_per_actor=1",
               timeout=400)
    assert got.returncode == 0, got.stderr[-2000:]
    summary = json.loads((base / "up" / "summary.json").read_text())
    assert summary["env_steps"] >= 300
