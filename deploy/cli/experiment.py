"""``dgmem experiment explore|navigate|noise``: the paper's three tables, resumable
(:mod:`dgmem.research.experiments.runner`; docs/experiments.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dgmem.cli.options import EXIT_FAILURE, add_config_args
from dgmem.common.errors import InvalidInput
from dgmem.ops.config import load_full_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``experiment``."""
    ex = sub.add_parser("experiment", help="the paper's tables: exploration, navigation "
                                           "baselines, pose noise (resumable)")
    ex.add_argument("which", choices=("explore", "navigate", "noise", "lifelong"))
    ex.add_argument("--presets", default=None, metavar="A,B",
                    help="houses (default: experiment.presets, all eight)")
    ex.add_argument("--methods", default=None, metavar="A,B",
                    help="explore: random,straight,rnd,dp,dgmem; navigate: dgmem,bc,dagger,"
                         "ppo_dense,ppo_sparse,random (default: these), and ppo_point (the "
                         "PPO baselines' sanity check: told where the goal is)")
    ex.add_argument("--seeds", default=None, metavar="0,1",
                    help="training seeds (default: experiment.seeds)")
    ex.add_argument("--steps", type=int, default=None,
                    help="env steps per cell (default: experiment.explore_steps / "
                         "navigate_steps)")
    ex.add_argument("--rows", default=None, metavar="A,B",
                    help="lifelong: the changes (default: every row; "
                         "deploy/research/experiments/lifelong.py)")
    ex.add_argument("--taus", default=None, metavar="0,0.1",
                    help="noise: tau values (default: experiment.noise_taus)")
    ex.add_argument("--models", default=None, metavar="reading,drift",
                    help="noise: odometry models (default: experiment.noise_models)")
    ex.add_argument("--results", default="results/experiments", metavar="DIR",
                    help="cell rows, results.md and plots (commit these)")
    ex.add_argument("--runs", default="runs/experiments", metavar="DIR",
                    help="training runs and checkpoints (kept for re-evaluation)")
    ex.add_argument("--quick", action="store_true",
                    help="CI-sized budgets (deploy/research/config/experiment_quick.toml)")
    ex.add_argument("--render", action="store_true",
                    help="only render results.md and the plots from the rows present")
    ex.add_argument("--list", action="store_true", help="print the cells and whether done")
    ex.add_argument("--jobs", type=int, default=1, metavar="N",
                    help="cells run at a time, each in its own process with one torch thread "
                         "(default 1: one after another in this process)")
    ex.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    add_config_args(ex)
    ex.set_defaults(func=cmd_experiment)


def _split(text: str | None, what: str, conv=str) -> list | None:  # noqa: ANN001
    if text is None:
        return None
    try:
        out = [conv(t.strip()) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InvalidInput(f"--{what}: cannot read {text!r}") from None
    if not out:
        raise InvalidInput(f"--{what} is empty")
    return out


def cmd_experiment(args: argparse.Namespace) -> int:
    from dgmem.research.experiments.report import render
    from dgmem.research.experiments.runner import (
        PROFILE,
        QUICK_PROFILE,
        Runner,
        cells,
        check_methods,
        ppo_lr_of,
    )
    from dgmem.services.actor.sim.presets import get_preset
    cfg = load_full_config(args.config, args.set, profiles=[PROFILE, QUICK_PROFILE] if args.quick
                     else [PROFILE])
    x = cfg.experiment
    if args.which == "lifelong":
        return _lifelong(cfg, args)
    if args.render:
        print(render(Path(args.results)))
        return 0
    presets = _split(args.presets, "presets") or list(x.presets)
    for p in presets:
        get_preset(p)            # one line for an unknown house (also from experiment.presets)
    seeds = _split(args.seeds, "seeds", int) or list(x.seeds)
    if any(s < 0 for s in seeds):
        raise InvalidInput("--seeds must be >= 0")
    from dgmem.research.experiments.explore import EXPLORE_METHODS
    from dgmem.research.experiments.runner import NAV_DEFAULT
    default_methods = {"explore": EXPLORE_METHODS, "navigate": NAV_DEFAULT,
                       "noise": ("dgmem",)}[args.which]
    methods = _split(args.methods, "methods") or list(default_methods)
    check_methods(args.which, methods)
    steps = args.steps if args.steps is not None else (
        x.explore_steps if args.which == "explore" else x.navigate_steps)
    if steps < 1:
        raise InvalidInput(f"--steps must be >= 1, got {steps}")
    taus = _split(args.taus, "taus", float) or list(x.noise_taus)
    if any(t < 0 for t in taus):
        raise InvalidInput("--taus must be >= 0")
    models = _split(args.models, "models") or list(x.noise_models)
    bad = [m for m in models if m not in ("drift", "reading")]
    if bad:
        raise InvalidInput(f"--models: unknown model {', '.join(bad)} (known: drift, reading)")
    todo = cells(args.which, methods, presets, seeds, steps, taus, models,
                 x.train_distance_bins, ppo_lr_of(cfg))
    if args.jobs < 1:
        raise InvalidInput(f"--jobs must be >= 1, got {args.jobs}")
    # a --child runs one cell for a parent's --jobs: no bar, and the parent renders
    runner = Runner(cfg, Path(args.results), Path(args.runs), progress=not args.child,
                    render=not args.child)
    if args.list:
        for c in todo:
            print(f"{'done' if runner.done(c) else 'todo'}  {c.name}")
        return 0
    if args.jobs > 1:
        out = runner.run_parallel(todo, args.jobs, lambda c: _child_argv(args, c))
    else:
        out = runner.run(todo)
    busy = f", {out['busy']} busy elsewhere" if out["busy"] else ""
    failed = f", {out['failed']} FAILED" if out["failed"] else ""
    print(f"{args.which}: {out['ran']} cells run, {out['kept']} kept{busy}{failed}; "
          f"{Path(args.results) / 'results.md'}")
    return EXIT_FAILURE if out["failed"] else 0


def _child_argv(args: argparse.Namespace, cell) -> list[str]:  # noqa: ANN001 - a Cell
    """The command that runs exactly ``cell`` under this command's config (``--jobs``)."""
    argv = [sys.executable, "-P", "-m", "dgmem.cli", "experiment", args.which,
            "--presets", cell.preset, "--methods", cell.method, "--seeds", str(cell.seed),
            "--steps", str(cell.steps), "--results", str(args.results),
            "--runs", str(args.runs), "--child"]
    if cell.experiment == "noise":
        argv += ["--taus", repr(cell.tau), "--models", cell.model]
    if args.quick:
        argv.append("--quick")
    if args.config:
        argv += ["--config", str(args.config)]
    for s in args.set:
        argv += ["--set", s]
    return argv


def _lifelong(cfg, args: argparse.Namespace) -> int:  # noqa: ANN001 - a Config
    """``dgmem experiment lifelong``: every row and seed not yet done, then the tables."""
    from dgmem.research.experiments import lifelong
    rows = _split(args.rows, "rows") or list(lifelong.ROWS)
    bad = [r for r in rows if r not in lifelong.ROWS]
    if bad:
        raise InvalidInput(f"--rows: unknown row {', '.join(bad)} (known: "
                           f"{', '.join(lifelong.ROWS)})")
    seeds = _split(args.seeds, "seeds", int) or list(cfg.experiment.seeds)
    if any(s < 0 for s in seeds):
        raise InvalidInput("--seeds must be >= 0")
    if args.steps is not None and args.steps < 1:
        raise InvalidInput(f"--steps must be >= 1, got {args.steps}")
    results, runs = Path(args.results), Path(args.runs)
    for name in rows:
        exp = lifelong.Lifelong(cfg, lifelong.ROWS[name], results, runs, budget=args.steps)
        if args.list:
            for seed in seeds:
                for method, since in exp.points(seed):
                    done = exp.cell(method, seed, since).exists()
                    print(f"{'done' if done else 'todo'}  {name} {method} s{seed} +{since}")
            continue
        if not args.render:
            for seed in seeds:
                exp.run_seed(seed)
        print(lifelong.render(results, name), end="")
    return 0
