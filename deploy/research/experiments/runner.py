"""``dgmem experiment explore|navigate|noise``: every cell of the paper's three tables.

A *cell* is one method in one house with one seed at one budget (and, for the noise
ablation, one odometry model and tau). Its row is written to
``<results>/<experiment>/cells/<cell>.json`` the moment it finishes; a finished cell is never
rerun. The working state lives under ``<runs>/`` (not committed: graphs, checkpoints):

- DGMem training runs are ``dgmem train`` run directories, keyed by house, seed, budget and
  odometry noise (``runs/dgmem/<key>``), shared between tables whose cells agree on all four
  (the tau = 0 noise cell is the navigation table's DGMem run). ``dgmem train`` resumes from
  its checkpoint, so a killed DGMem cell resumes where its last checkpoint was.
- The PPO baselines checkpoint their learner (``runs/<experiment>/<cell>/checkpoint.pt``)
  every ``train.checkpoint_every`` updates and resume from it.
- The other baseline cells (random, straight, RND, DP, BC, DAgger) are minutes long and start
  again from their beginning when killed (their row is only written once complete).

After every cell the tables (``results.md``) and the plots are rendered again from all rows
present (:mod:`dgmem.research.experiments.report`), so a table stopped half-way is still readable.

A cell runs under an exclusive lock (``<runs>/locks/``), and a DGMem cell under its training
run's as well, so two commands (or ``--jobs``) never train one cell or one run at once: the
second finds it busy and leaves it. ``--jobs N`` runs N cells at a time, each in its own
process (``python -m dgmem.cli experiment ... --child``, one torch thread, its log at
``<runs>/<experiment>/<cell>.log``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from dgmem.common.config import save_config, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.ops.config import FullConfig
from dgmem.research.experiments.explore import EXPLORE_METHODS, explore_cell
from dgmem.research.experiments.navigate import (
    NAV_BASELINES,
    PPO_METHODS,
    RATE_METHODS,
    SANITY_ONLY,
    default_ppo_lr,
)
from dgmem.services.learner.checkpoint import atomic_write

EXPERIMENTS = ("explore", "navigate", "noise")
NAV_METHODS = ("dgmem", *NAV_BASELINES)
NAV_DEFAULT = tuple(m for m in NAV_METHODS if m not in SANITY_ONLY)
"""What ``dgmem experiment navigate`` runs when ``--methods`` is not given."""
QUICK_PROFILE = Path(__file__).resolve().parent.parent / "config" / "experiment_quick.toml"
PROFILE = Path(__file__).resolve().parent.parent / "config" / "experiment.toml"
"""Every experiment's profile (one robot per actor process, as the committed cells ran)."""


@dataclass(frozen=True)
class Cell:
    """One cell of a table."""

    experiment: str
    method: str
    preset: str
    seed: int
    steps: int
    model: str = ""          # noise: sim.odom_model
    tau: float = 0.0         # noise: sim.odom_noise_tau
    pairs: tuple[float, ...] = ()   # navigate baselines: experiment.train_distance_bins
    lr: float | None = None  # PPO-trained baselines: experiment.ppo_lr when not the default

    @property
    def name(self) -> str:
        base = f"{self.method}__{self.preset}__s{self.seed}__{self.steps}"
        if self.pairs:
            base += "__pairs" + "-".join(f"{b:g}" for b in self.pairs)
        if self.lr is not None:
            base += f"__lr{self.lr:g}"
        return base + (f"__{self.model}-t{self.tau:g}" if self.experiment == "noise" else "")

    def dgmem_key(self) -> str:
        """The DGMem training run this cell uses: noise 0 is one run whatever the model."""
        noise = f"__{self.model}-t{self.tau:g}" if self.tau > 0 else ""
        return f"{self.preset}__s{self.seed}__{self.steps}{noise}"


def ppo_lr_of(cfg: FullConfig) -> float | None:
    """``experiment.ppo_lr`` if it differs from the shipped default (common/default.toml),
    else None: the PPO cells' names say only a rate other than the default's."""
    lr = float(cfg.experiment.ppo_lr)
    return None if lr == default_ppo_lr() else lr


def cells(experiment: str, methods: Sequence[str], presets: Sequence[str],
          seeds: Sequence[int], steps: int, taus: Sequence[float] = (),
          models: Sequence[str] = (), pairs: Sequence[float] = (),
          ppo_lr: float | None = None) -> list[Cell]:
    """The table's cells, house by house (every method of a house before the next house).
    ``pairs``: the baselines' own training ranges (``experiment.train_distance_bins``); only
    navigation baselines train on start-goal pairs, so nothing else takes them. ``ppo_lr``:
    ``experiment.ppo_lr`` when it is not the default (:func:`ppo_lr_of`), which makes the
    cells of the baselines PPO trains (``RATE_METHODS``: the PPO baselines, RND, DP) other
    cells."""
    if pairs and (experiment != "navigate" or "dgmem" in methods):
        raise InvalidInput("experiment.train_distance_bins sets the navigation baselines' "
                           "training pairs: use it with `navigate --methods` of baselines only "
                           "(DGMem trains without goals from the simulator)")
    out = []
    for seed in seeds:
        for preset in presets:
            if experiment == "noise":
                for model in models:
                    for tau in taus:
                        out.append(Cell(experiment, "dgmem", preset, seed, steps, model, tau))
            else:
                out += [Cell(experiment, m, preset, seed, steps, pairs=tuple(pairs),
                             lr=ppo_lr if m in RATE_METHODS else None) for m in methods]
    return out


def check_methods(experiment: str, methods: Sequence[str]) -> None:
    known = {"explore": EXPLORE_METHODS, "navigate": NAV_METHODS, "noise": ("dgmem",)}
    if experiment not in known:
        raise InvalidInput(f"unknown experiment {experiment!r} (known: {', '.join(EXPERIMENTS)})")
    bad = [m for m in methods if m not in known[experiment]]
    if bad:
        raise InvalidInput(f"unknown {experiment} method {', '.join(bad)} "
                           f"(known: {', '.join(known[experiment])})")


@contextlib.contextmanager
def _locked(paths: list[Path]) -> Iterator[bool]:
    """Exclusive ``flock``s on ``paths`` (created as needed), held for the block; yields False
    (holding none) when another process holds any of them. A killed holder's lock goes with
    its process, so nothing stale is ever left to clean up."""
    held: list[IO[bytes]] = []
    try:
        for p in paths:
            p.parent.mkdir(parents=True, exist_ok=True)
            fh = open(p, "ab")
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.close()
                yield False
                return
            held.append(fh)
        yield True
    finally:
        for h in held:
            h.close()


class Runner:
    """Runs the missing cells of one experiment, writing each row at once: one at a time
    (:meth:`run`), or several in their own processes (:meth:`run_parallel`)."""

    def __init__(self, cfg: FullConfig, results: Path, runs: Path,
                 log: Callable[[str], None] = print, progress: bool = False,
                 render: bool = True) -> None:
        self.cfg, self.results, self.runs = cfg, Path(results), Path(runs)
        self.log, self.progress, self.render = log, progress, render

    def row_path(self, cell: Cell) -> Path:
        return self.results / cell.experiment / "cells" / f"{cell.name}.json"

    def done(self, cell: Cell) -> bool:
        return self.row_path(cell).is_file()

    def locks(self, cell: Cell) -> list[Path]:
        """The cell's lock, and a DGMem cell's training run's (shared between tables)."""
        d = self.runs / "locks"
        out = [d / f"{cell.experiment}__{cell.name}.lock"]
        if cell.method == "dgmem":
            out.append(d / f"dgmem__{cell.dgmem_key()}.lock")
        return out

    def run(self, todo: list[Cell]) -> dict[str, int]:
        """Run every cell of ``todo`` without a row yet (one another process is running is
        left to it: ``busy``); renders the tables after each."""
        import torch

        from dgmem.research.experiments.report import render
        torch.set_num_threads(1)     # one core per run, as dgmem train: intra-op threads on a
        #                              shared 2-core machine spin and slowed RND/DP ~5x
        ran = skipped = busy = 0
        for k, cell in enumerate(todo):
            if self.done(cell):
                skipped += 1
                self.log(f"[{k + 1}/{len(todo)}] {cell.name}: done, kept")
                continue
            with _locked(self.locks(cell)) as mine:
                if not mine:
                    busy += 1
                    self.log(f"[{k + 1}/{len(todo)}] {cell.name}: busy (another process runs "
                             f"it or its training run), left to it")
                    continue
                if self.done(cell):            # another process finished it since the check
                    skipped += 1
                    continue
                self.log(f"[{k + 1}/{len(todo)}] {cell.name}: running")
                t0 = time.time()
                row = self.run_cell(cell)
                row.update({"cell": cell.name, "experiment": cell.experiment,
                            "cell_wall_s": round(time.time() - t0, 1),
                            "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
                path = self.row_path(cell)
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(path, (json.dumps(row, indent=1) + "\n").encode())
            ran += 1
            if self.render:
                render(self.results, cell.experiment)
            self.log(f"[{k + 1}/{len(todo)}] {cell.name}: {_brief(row)} "
                     f"({row['cell_wall_s']:.0f} s)")
        if todo and self.render:
            render(self.results, todo[0].experiment)
        return {"ran": ran, "kept": skipped, "busy": busy, "failed": 0}

    def run_parallel(self, todo: list[Cell], jobs: int, argv: Callable[[Cell], list[str]]
                     ) -> dict[str, int]:
        """Run the cells of ``todo`` without a row yet, ``jobs`` at a time, each as the
        process ``argv(cell)`` (a ``dgmem experiment --child`` of that one cell), its output
        in ``<runs>/<experiment>/<cell>.log``; renders the tables after each. A child that
        fails is counted and logged, and the others go on. Stopping this process (Ctrl-C,
        SIGTERM) stops the children; their cells resume as any killed cell does."""
        from dgmem.research.experiments.report import render
        pending = [c for c in todo if not self.done(c)]
        kept = len(todo) - len(pending)
        out = {"ran": 0, "kept": kept, "busy": 0, "failed": 0}
        running: dict[subprocess.Popen[bytes], tuple[Cell, float, IO[bytes]]] = {}
        n = len(pending)

        # The handler only records the signal; the loop acts on it between starts. Raising
        # from the handler could land inside Popen after the child exec'd but before it was
        # registered, leaving a child that nobody stops.
        stopping: list[int] = []

        def stop(signum: int, frame: object) -> None:
            stopping.append(signum)

        old = signal.signal(signal.SIGTERM, stop)
        old_int = signal.signal(signal.SIGINT, stop)
        try:
            while pending or running:
                if stopping:
                    raise SystemExit(128 + stopping[0])
                while pending and len(running) < jobs and not stopping:
                    cell = pending.pop(0)
                    log_path = self.runs / cell.experiment / f"{cell.name}.log"
                    log_path.parent.mkdir(parents=True, exist_ok=True)
                    fh = open(log_path, "ab")
                    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
                    running[subprocess.Popen(argv(cell), stdout=fh, stderr=subprocess.STDOUT,
                                             stdin=subprocess.DEVNULL, env=env)] = (
                        cell, time.time(), fh)
                    self.log(f"[{n - len(pending)}/{n}] {cell.name}: running (log {log_path})")
                for proc in [p for p in running if p.poll() is not None]:
                    cell, t0, out_fh = running.pop(proc)
                    out_fh.close()
                    if proc.returncode == 0 and self.done(cell):
                        out["ran"] += 1
                        row = json.loads(self.row_path(cell).read_text())
                        if self.render:
                            render(self.results, cell.experiment)
                        self.log(f"{cell.name}: {_brief(row)} ({time.time() - t0:.0f} s)")
                    elif proc.returncode == 0:
                        out["busy"] += 1
                        self.log(f"{cell.name}: busy (another process runs it), left to it")
                    else:
                        out["failed"] += 1
                        self.log(f"{cell.name}: FAILED (exit {proc.returncode}; log "
                                 f"{self.runs / cell.experiment / f'{cell.name}.log'})")
                if running:
                    time.sleep(0.5)
        finally:
            signal.signal(signal.SIGTERM, old)
            signal.signal(signal.SIGINT, old_int)
            for proc in running:
                proc.terminate()
            for proc, (_, _, out_fh) in running.items():
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
                out_fh.close()
        if todo and self.render:
            render(self.results, todo[0].experiment)
        return out

    # -- one cell -------------------------------------------------------------------------
    def run_cell(self, cell: Cell) -> dict[str, object]:
        work = self.runs / cell.experiment / cell.name
        if cell.experiment == "explore":
            run_dir = self._dgmem_dir(cell) if cell.method == "dgmem" else work
            run_dir.mkdir(parents=True, exist_ok=True)
            if cell.method not in RATE_METHODS:
                return explore_cell(self.cfg, cell.preset, cell.method, cell.steps, cell.seed,
                                    run_dir, self.progress, self.log)
            lr = self._ppo_lr(cell)
            return {"ppo_lr": lr, **explore_cell(
                with_overrides(self.cfg, experiment={"ppo_lr": lr}), cell.preset, cell.method,
                cell.steps, cell.seed, run_dir, self.progress, self.log)}
        if cell.method == "dgmem":
            return self._dgmem_navigate(cell)
        from dgmem.research.experiments.navigate import run_baseline
        cfg = self._house_cfg(cell)
        return {"method": cell.method, "preset": cell.preset, "seed": cell.seed,
                "steps": cell.steps, **({"train_distance_bins": list(cell.pairs)}
                                        if cell.pairs else {}),
                **({"ppo_lr": cfg.experiment.ppo_lr} if cell.method in PPO_METHODS else {}),
                **run_baseline(cfg, cell.method, cell.steps, cell.seed, work,
                               self._episodes(cfg, cell.preset), self.log, self.progress)}

    def _house_cfg(self, cell: Cell) -> FullConfig:
        sim: dict[str, object] = {"preset": cell.preset, "scene_file": ""}
        if cell.tau > 0:
            sim.update(odom_noise_tau=cell.tau, odom_model=cell.model)
        x: dict[str, object] = {"train_distance_bins": list(cell.pairs)}
        if cell.method in RATE_METHODS:
            x["ppo_lr"] = self._ppo_lr(cell)
        return with_overrides(self.cfg, sim=sim, train={"seed": cell.seed}, experiment=x)

    @staticmethod
    def _ppo_lr(cell: Cell) -> float:
        """The PPO rate a cell of :data:`RATE_METHODS` runs at (its name says only another)."""
        return cell.lr if cell.lr is not None else default_ppo_lr()

    def _dgmem_dir(self, cell: Cell) -> Path:
        return self.runs / "dgmem" / cell.dgmem_key()

    def _episodes(self, cfg: FullConfig, preset: str) -> list:
        from dgmem.navigation.episodes import EPISODE_DIR, load_episode_set
        from dgmem.services.actor.sim.groundtruth import GroundTruth
        from dgmem.services.actor.sim.world import make_robot
        path = EPISODE_DIR / f"{preset}.json"
        if not path.is_file():
            raise InvalidInput(f"no episode set for {preset} ({path}); write one with "
                               f"`dgmem episodes --scene {preset} --seed 1 --out {path}`")
        sim = cfg.sim
        robot = make_robot(sim)
        try:
            gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
            eps = load_episode_set(path, gt, preset)[1]
        finally:
            robot.close()
        return eps[:cfg.experiment.eval_episodes]

    def _dgmem_navigate(self, cell: Cell) -> dict[str, object]:
        """Train DGMem (or resume, or reuse a finished run of the same key), then evaluate
        on the house's episode set, as ``dgmem eval --episodes-file`` does."""
        from dgmem.evaluation.evaluate import evaluate
        from dgmem.navigation.episodes import EPISODE_DIR
        from dgmem.ops.train import train
        cfg = self._house_cfg(cell)
        run_dir = self._dgmem_dir(cell)
        summary_path = run_dir / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
        t0 = time.time()
        if int(summary.get("env_steps", 0)) < cell.steps:
            run_dir.mkdir(parents=True, exist_ok=True)
            summary = train(cfg, run_dir, cell.preset, cell.steps, log=self.log,
                            progress=self.progress, progress_desc=f"dgmem {cell.preset}",
                            total=True)
        else:
            self.log(f"{run_dir}: trained already ({summary['env_steps']} steps), evaluating")
        train_s = time.time() - t0
        save_config(cfg, run_dir / "experiment_config.toml")
        r = evaluate(run_dir, episodes=cfg.experiment.eval_episodes, scene=cell.preset,
                     episodes_file=EPISODE_DIR / f"{cell.preset}.json")
        keep = ("episodes", "success", "spl", "dts", "mean_steps", "success_ci95", "spl_ci95",
                "dts_ci95", "spl_over_successes", "failures", "nodes", "by_range")
        return {"method": "dgmem", "preset": cell.preset, "seed": cell.seed,
                "steps": cell.steps, **({"model": cell.model, "tau": cell.tau}
                                        if cell.experiment == "noise" else {}),
                **{k: r[k] for k in keep if k in r},
                "per_episode": [{k: e[k] for k in ("episode", "success", "spl", "dts", "steps")}
                                for e in r["per_episode"]],  # type: ignore[attr-defined]
                "train": {k: summary.get(k) for k in ("env_steps", "wall_s", "steps_per_s",
                                                      "nodes", "edges", "coverage")},
                "train_s_this_session": round(train_s, 1), "run_dir": str(run_dir)}


def _brief(row: dict[str, object]) -> str:
    if "coverage" in row and "success" not in row:
        return f"coverage {float(row['coverage']):.3f}"  # type: ignore[arg-type]
    return (f"success {float(row['success']):.2f} SPL "  # type: ignore[arg-type]
            f"{float(row['spl']):.2f} DTS {float(row['dts']):.2f} m")  # type: ignore[arg-type]
