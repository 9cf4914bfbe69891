"""``dgmem train``, ``dgmem eval`` and ``dgmem gridworld``: learning in one process, and
measuring what was learnt."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from dgmem.cli.options import add_config_args, config_from
from dgmem.common.config import Config, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.ops.config import load_full_config
from dgmem.services.actor.sim.presets import scene_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``train``, ``eval`` and ``gridworld``."""
    tr = sub.add_parser("train", help="train in one process (actors, DGMem, learner)")
    tr.add_argument("--scene", default="studio", metavar="PRESET|FILE|gridworld")
    tr.add_argument("--steps", type=int, required=True, help="environment steps, all actors")
    tr.add_argument("--run-dir", required=True, metavar="DIR", help="where the run lives")
    tr.add_argument("--actors", type=int, default=None, help="robots feeding one graph")
    tr.add_argument("--seed", type=int, default=None, help="run and layout seed")
    tr.add_argument("--json", action="store_true", help="print only the summary JSON")
    tr.add_argument("--eval-every", type=int, default=0, metavar="STEPS",
                    help="evaluate every STEPS env steps and at the end "
                         "(run_dir/eval_curve.jsonl; houses only)")
    tr.add_argument("--total", action="store_true",
                    help="--steps is the run's whole length: a resumed run trains only what "
                         "it still lacks, and its logs and evaluations count from the run's "
                         "start (default: a resumed run trains --steps more)")
    add_config_args(tr)
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="ImageNav evaluation of a trained run")
    ev.add_argument("--run-dir", required=True, metavar="DIR")
    ev.add_argument("--episodes", type=int, default=None, help="default: eval.episodes")
    ev.add_argument("--scene", default=None, metavar="PRESET", help="default: the run's scene")
    ev.add_argument("--seed", type=int, default=0, help="fixes the episodes")
    ev.add_argument("--goal-image", default=None, metavar="PNG",
                    help="navigate to this image (camera-sized) from each sampled start")
    ev.add_argument("--oracle", default="", metavar="NAME[,NAME]",
                    help="replace by ground truth: localize, policy (both: what the graph "
                         "allows; docs/learning.md)")
    ev.add_argument("--episodes-file", default=None, metavar="JSON",
                    help="an episode set (dgmem episodes) instead of episodes from --seed")
    ev.add_argument("--changes", default=None, metavar="TOML",
                    help="evaluate in the house changed by these [[sim.changes]] (all applied "
                         "before the first episode; an --episodes-file must be the changed "
                         "house's, dgmem episodes --changes)")
    ev.add_argument("--probe", default=None, metavar="NAME",
                    help="instead of episodes, a probe of the learned policy: 'edges' (walk "
                         "sampled stored edges both ways from the source node's true pose)")
    ev.add_argument("--probe-edges", type=int, default=100, metavar="N",
                    help="undirected edges the edge probe samples (0: all); default 100")
    ev.add_argument("--json", action="store_true", help="last line only: one JSON object")
    ev.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                    help="override one config value of the run (e.g. eval.max_steps=300)")
    ev.set_defaults(func=cmd_eval)
    es = sub.add_parser("episodes", help="write a house's ImageNav episode set (JSON)")
    es.add_argument("--scene", required=True, metavar="PRESET")
    es.add_argument("--episodes", type=int, default=100)
    es.add_argument("--seed", type=int, required=True, help="draws the episodes")
    es.add_argument("--layout-seed", type=int, default=None, help="default: the preset's")
    es.add_argument("--out", required=True, metavar="JSON")
    es.add_argument("--changes", metavar="FILE", default=None,
                    help="a TOML file of [[sim.changes]]: the set of the changed house (the "
                         "same pairs, still-reachable ones and the unreachable apart)")
    es.add_argument("--through-opening", type=int, default=0, metavar="N",
                    help="with --changes: instead, N pairs whose shortest path runs through a "
                         "doorway the changes opened")
    add_config_args(es)
    es.set_defaults(func=cmd_episodes)

    gw = sub.add_parser("gridworld", help="the paper's didactic example: DGMem vs RND")
    gw.add_argument("--out", default=None, metavar="DIR", help="heatmaps and the DGMem run")
    gw.add_argument("--pairs", type=int, default=3000,
                    help="start/goal pairs for the navigation table (0: all 65,280)")
    gw.add_argument("--seed", type=int, default=0)
    gw.add_argument("--json", action="store_true", help="last line only: one JSON object")
    add_config_args(gw)
    gw.set_defaults(func=cmd_gridworld)


def train_config(args: argparse.Namespace) -> tuple[Config, str]:
    """The config of ``dgmem train`` (scene, ``--actors``, ``--seed`` applied) and its scene."""
    cfg = config_from(args)
    scene = args.scene
    if scene != "gridworld":
        cfg = scene_config(cfg, scene, args.seed)
    train: dict[str, object] = {}
    if args.actors is not None:
        if args.actors < 1:
            raise InvalidInput(f"--actors must be >= 1, got {args.actors}")
        train["actors"] = args.actors
    if args.seed is not None:
        train["seed"] = args.seed
    return (with_overrides(cfg, train=train) if train else cfg), scene


def cmd_train(args: argparse.Namespace) -> int:
    if args.steps < 1:
        raise InvalidInput(f"--steps must be >= 1, got {args.steps}")
    cfg, scene = train_config(args)
    from dgmem.ops.train import train
    summary = train(cfg, Path(args.run_dir), scene, args.steps,
                    log=(lambda m: None) if args.json else print, eval_every=args.eval_every,
                    progress=True,              # on stderr: --json's stdout stays one object
                    total=args.total)
    print(json.dumps(summary))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    if args.episodes is not None and args.episodes < 1:
        raise InvalidInput(f"--episodes must be >= 1, got {args.episodes}")
    if args.probe is not None:
        return _cmd_probe(args)
    if args.scene is not None and args.scene != "gridworld":
        scene_config(load_full_config(), args.scene, None)     # one-line error for a bad name
    from dgmem.evaluation.evaluate import evaluate, read_goal_image
    from dgmem.navigation.oracle import parse_oracles
    oracles = parse_oracles(args.oracle)              # a bad name: one line, exit 2
    goal = read_goal_image(args.goal_image) if args.goal_image else None
    from dgmem.common.config import load_changes
    changes = load_changes(args.changes) if args.changes else []   # bad: one line, exit 2
    from dgmem.ops.progressbar import ProgressBar
    with ProgressBar(None, "eval", "episode") as bar:     # stderr: stdout stays the result
        r = evaluate(Path(args.run_dir), args.episodes, args.scene, args.seed, args.set, goal,
                     oracles=oracles,
                     episodes_file=Path(args.episodes_file) if args.episodes_file else None,
                     progress=bar.callback(), changes=changes)
    if not args.json:
        print(f"{r['episodes']} episodes in {r['scene']}: success {r['success']:.3f} "
              f"SPL {r['spl']:.3f} DTS {r['dts']:.2f} m")
        for rng, m in r["by_range"].items():  # type: ignore[attr-defined]
            print(f"  {rng}: success {m['success']:.3f} SPL {m['spl']:.3f} DTS {m['dts']:.2f} "
                  f"({int(m['episodes'])} episodes)")
    print(json.dumps(r))
    return 0


def _cmd_probe(args: argparse.Namespace) -> int:
    from dgmem.evaluation.probe import check_probe, probe_edges
    check_probe(args.probe)                           # a bad name: one line, exit 2
    from dgmem.ops.progressbar import ProgressBar
    with ProgressBar(None, "probe", "trial") as bar:
        r = probe_edges(Path(args.run_dir), args.probe_edges, args.seed, args.set,
                        progress=bar.callback())
    if not args.json:
        ci: list[float] = r["arrival_ci95"]  # type: ignore[assignment]
        lo, hi = ci
        print(f"edge probe in {r['scene']}: {r['arrived']} of {r['directed_trials']} directed "
              f"trials arrived ({r['undirected_edges']} edges both ways): "
              f"{r['arrival_rate']:.3f} (95 % CI {lo:.3f}-{hi:.3f}); at the position "
              f"whatever the heading: {r['position']['arrival_rate']:.3f}")  # type: ignore[index]
        parts: dict[str, Any] = {**{f"length {k}": v for k, v in
                                    r["by_length"].items()},  # type: ignore[attr-defined]
                                 "moves": r["moves"], "turns": r["turns"]}
        for name, m in parts.items():
            print(f"  {name}: {m['arrival_rate']:.3f} ({m['trials']} trials)")
    print(json.dumps({k: v for k, v in r.items() if k != "per_trial"}))
    return 0


def cmd_episodes(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise InvalidInput(f"--episodes must be >= 1, got {args.episodes}")
    if args.through_opening < 0 or (args.through_opening and not args.changes):
        raise InvalidInput(f"--through-opening N needs --changes FILE and N >= 1, got "
                           f"{args.through_opening}")
    cfg = scene_config(config_from(args), args.scene, args.layout_seed)
    if args.changes:
        return _changed_episodes(args, cfg)
    from dgmem.navigation.episodes import make_episode_set, write_episode_set
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    from dgmem.services.actor.sim.world import make_robot
    robot = make_robot(cfg.sim, seed=args.seed)
    try:
        gt = GroundTruth(robot.scene, cfg.sim.occupancy_res, cfg.sim.robot_radius,
                         cfg.sim.robot_height)
        from dgmem.services.actor.sim.presets import get_preset
        layout = cfg.sim.seed if cfg.sim.seed >= 0 else get_preset(args.scene).seed
        data = make_episode_set(gt, args.scene, layout, args.episodes, args.seed,
                                list(cfg.eval.distance_bins),
                                lambda x, y: not robot.collides(x, y))
    finally:
        robot.close()
    write_episode_set(Path(args.out), data)
    print(f"{len(data['episodes'])} episodes of {args.scene} (seed {args.seed}) -> {args.out}")
    return 0


def _changed_episodes(args: argparse.Namespace, cfg: Config) -> int:
    """``dgmem episodes --changes FILE``: the changed house's set (navigation/changed_episodes)."""
    import numpy as np

    from dgmem.common.config import load_changes
    from dgmem.navigation.changed_episodes import still_reachable_set, through_opening_set
    from dgmem.navigation.episodes import draw_episodes, write_episode_set
    from dgmem.services.actor.sim.changes import check_changes, new_openings, walled_up
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    from dgmem.services.actor.sim.presets import get_preset
    from dgmem.services.actor.sim.world import check_schedule, make_robot
    changes = load_changes(args.changes)
    check_schedule(cfg.sim, changes)          # one line, exit 2, before any drawing
    s = cfg.sim
    layout = s.seed if s.seed >= 0 else get_preset(args.scene).seed
    bins = list(cfg.eval.distance_bins)
    robot = make_robot(s, seed=args.seed)
    try:
        def truth() -> GroundTruth:
            return GroundTruth(robot.scene, s.occupancy_res, s.robot_radius, s.robot_height)

        def free(x: float, y: float) -> bool:
            return not robot.collides(x, y)
        # the pairs the unchanged house's file holds, drawn in the unchanged house
        before = [] if args.through_opening else draw_episodes(
            truth(), args.episodes, bins, np.random.default_rng(args.seed), free)
        check_changes(robot, changes)
        after = truth()
        if args.through_opening:
            openings = new_openings(robot.scene)
            if not openings:
                raise InvalidInput(f"--through-opening: the changes in {args.changes} open no "
                                   f"new doorway")
            data = through_opening_set(after, walled_up(after, robot.scene, s, openings),
                                       args.scene, layout, args.through_opening, args.seed,
                                       bins, changes, free)
        else:
            data = still_reachable_set(before, after, args.scene, layout, args.seed, bins,
                                       changes, free)
    finally:
        robot.close()
    write_episode_set(Path(args.out), data)
    cut = len(data.get("unreachable", []))
    print(f"{len(data['episodes'])} episodes of {args.scene} after {len(changes)} changes "
          f"(seed {args.seed}; {data['selection']}"
          + (f", {cut} cut off, listed apart" if cut else "") + f") -> {args.out}")
    return 0


def cmd_gridworld(args: argparse.Namespace) -> int:
    if args.pairs < 0:
        raise InvalidInput(f"--pairs must be >= 0 (0: all pairs), got {args.pairs}")
    from dgmem.research.gridworld_check import load_gridworld_config, run
    cfg = load_gridworld_config(args.config, args.set)
    r = run(cfg, Path(args.out) if args.out else None, args.pairs, args.seed,
            log=(lambda m: None) if args.json else print, progress=True)
    if not args.json:
        print(f"nodes {r['nodes']}  success {r['success']:.3f}  SPL {r['spl']:.3f} "
              f"({r['pairs']} pairs)")
        print(f"coverage: DGMem {r['coverage_dgmem']:.3f}  RND {r['coverage_rnd']:.3f};  "
              f"entropy/uniform: DGMem {r['entropy_dgmem']:.3f}  RND {r['entropy_rnd']:.3f}")
    print(json.dumps(r))
    return 0
