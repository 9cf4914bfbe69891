"""The ``dgmem`` command line. Every user error is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Sequence

from common.config import Config, config_docs, load_config, with_overrides
from common.errors import DgmemError, InvalidInput

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (not usage + error) and exits 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="TOML file overriding deploy/config/default.toml")
    p.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                   help="override one config value (repeatable)")


def _config(args: argparse.Namespace) -> Config:
    return load_config(args.config, args.set)


def _scene_config(cfg: Config, scene: str | None, seed: int | None) -> Config:
    """Interpret a PRESET-or-FILE argument."""
    from services.actor.sim.presets import get_preset
    sim: dict[str, object] = {}
    if scene:
        if scene.lower().endswith((".urdf", ".obj", ".sdf")) or Path(scene).exists():
            sim["scene_file"] = scene
        else:
            get_preset(scene)  # one-line error for an unknown name
            sim["preset"] = scene
            sim["scene_file"] = ""
    if seed is not None:
        sim["seed"] = seed
    return with_overrides(cfg, sim=sim) if sim else cfg


def cmd_scene_list(args: argparse.Namespace) -> int:
    from services.actor.sim.presets import PRESETS
    for name, preset in PRESETS.items():
        print(f"{name}\t{preset.summary}" if args.verbose else name)
    return 0


def cmd_scene_show(args: argparse.Namespace) -> int:
    cfg = _scene_config(_config(args), args.scene, args.seed)
    if args.views < 1:
        raise InvalidInput(f"--views must be >= 1, got {args.views}")
    from deploy.scene_show import show_scene
    from services.actor.sim.world import make_robot
    robot = make_robot(cfg.sim)
    try:
        paths = show_scene(robot, cfg.sim, Path(args.out), n_views=args.views)
    finally:
        robot.close()
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


def _parse_actions(text: str) -> list[int]:
    """Actions as names or indices, comma-separated (``move_ahead,turn_left,0,2``)."""
    from common.robot import ACTION_NAMES
    out = []
    for tok in (t.strip() for t in text.split(",")):
        if tok.isdigit() and int(tok) < len(ACTION_NAMES):
            out.append(int(tok))
        elif tok in ACTION_NAMES:
            out.append(ACTION_NAMES.index(tok))
        else:
            raise InvalidInput(f"invalid action {tok!r}: expected one of {', '.join(ACTION_NAMES)} "
                               f"or 0..{len(ACTION_NAMES) - 1}")
    return out


def cmd_scene_walk(args: argparse.Namespace) -> int:
    cfg = _scene_config(_config(args), args.scene, args.seed)
    actions = _parse_actions(args.actions)
    import cv2

    from services.actor.sim.world import make_robot
    robot = make_robot(cfg.sim)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    try:
        for k, a in enumerate(actions):
            obs = robot.act(a).observation
            t = robot.true_pose
            row = {"step": k + 1, "action": robot.action_names[a], "collided": obs.collided,
                   "pose_estimate": [round(v, 4) for v in (obs.pose.x, obs.pose.y, obs.pose.yaw)],
                   "true_pose": [round(v, 4) for v in (t.x, t.y, t.yaw)]}
            if out:
                path = out / f"frame_{k + 1:05d}.png"
                cv2.imwrite(str(path), cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR))
            print(json.dumps(row))
    finally:
        robot.close()
    return 0


def _parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise InvalidInput(f"--resolutions expects comma-separated integers, got {text!r}") from None
    bad = [s for s in sizes if not 8 <= s <= 2048]
    if not sizes or bad:
        raise InvalidInput(f"invalid resolution {bad[0] if bad else text!r}: expected 8..2048")
    return sizes


def cmd_bench_sim(args: argparse.Namespace) -> int:
    cfg = _scene_config(_config(args), args.preset, None)
    sizes = _parse_sizes(args.resolutions)
    if args.steps < 10:
        raise InvalidInput(f"--steps must be >= 10, got {args.steps}")
    from deploy.bench import sim as bench_sim
    result = bench_sim.run(cfg, sizes, args.steps)
    if not args.json:
        print(f"preset {result['preset']}: robot steps/s vs bare getCameraImage/s")
    for size, r in result["by_resolution"].items():  # type: ignore[union-attr]
        print(f"  {size}x{size}: robot {r['steps_per_s']:8.1f}/s  raw {r['raw_per_s']:8.1f}/s  "
              f"ratio {r['ratio']:.3f}")
    if args.json:
        print(json.dumps(result))
    return 0


def cmd_bench_learner(args: argparse.Namespace) -> int:
    cfg = _config(args)
    for name in ("feature_dim", "actors", "rounds", "threads"):
        if getattr(args, name) < 1:
            raise InvalidInput(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    from deploy.bench import learner as bench_learner
    r = bench_learner.run(cfg, args.feature_dim, args.actors, args.rounds, args.threads)
    print(f"learner: PPO+IL {r['samples_per_s']:.0f} samples/s, bare forward+backward "
          f"{r['raw_samples_per_s']:.0f} samples/s, ratio {r['ratio']:.3f}")
    if args.json:
        print(json.dumps(r))
    return 0


# -- memory benches (issue 3) ----------------------------------------------------------------
def _parse_names(text: str, what: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise InvalidInput(f"{what} expects a comma-separated list, got {text!r}")
    return names


def cmd_bench_encoder(args: argparse.Namespace) -> int:
    cfg = _config(args)
    from services.actor.sim.presets import get_preset
    from services.memory.encoders import NAMES
    presets = _parse_names(args.presets, "--presets")
    for p in presets:
        get_preset(p)
    names = None
    if args.encoders:
        names = _parse_names(args.encoders, "--encoders")
        bad = [n for n in names if n not in NAMES]
        if bad:
            raise InvalidInput(f"unknown encoder {bad[0]!r} (known: {', '.join(NAMES)})")
    if args.db < 10 or args.queries < 10:
        raise InvalidInput(f"--db and --queries must be >= 10, got {args.db} and {args.queries}")
    from deploy.bench import encoder as bench_encoder
    r = bench_encoder.run(cfg, presets, args.db, args.queries, names)
    print(f"encoder recall@1 (query within {r['protocol']['match_m']} m and "  # type: ignore[index]
          f"{r['protocol']['match_deg']} deg) on {', '.join(presets)}:")  # type: ignore[index]
    for name, c in r["candidates"].items():  # type: ignore[union-attr]
        print(f"  {name:16s} recall@1 {c['recall_at_1']:.3f}  {c['images_per_s']:8.1f} img/s  "
              f"dim {c['dim']:4d}  same view passes d_s {c['same_view_pass']:.2f}, "
              f"other view {c['other_view_pass']:.2f}")
    print(f"winner: {r['winner']}")
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_memory(args: argparse.Namespace) -> int:
    cfg = _config(args)
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        raise InvalidInput(f"--sizes expects comma-separated integers, got {args.sizes!r}") from None
    if not sizes or min(sizes) < 10:
        raise InvalidInput(f"--sizes must be node counts >= 10, got {args.sizes!r}")
    if args.observations < 100:
        raise InvalidInput(f"--observations must be >= 100, got {args.observations}")
    if args.actors < 1:
        raise InvalidInput(f"--actors must be >= 1, got {args.actors}")
    from deploy.bench import memory as bench_memory
    r = bench_memory.run(cfg, sizes, args.observations, args.actors, ann=args.ann)
    print(f"memory ingestion ({r['encoder']}, {r['dim']}-d): obs/s vs bare numpy brute-force NN/s")
    for n, s in r["by_size"].items():  # type: ignore[union-attr]
        print(f"  {int(n):7d} nodes: {s['obs_per_s']:9.1f} obs/s  brute force "
              f"{s['bruteforce_nn_per_s']:9.1f}/s  ({s['us_per_obs']} us/obs)")
        if "ann" in s:
            a = s["ann"]
            print(f"           HNSW visual search: {a['queries_per_s']:.1f} queries/s, recall@1 "
                  f"{a['recall_at_1_vs_bruteforce']:.3f}, built in {a['build_s']} s")
    if args.json:
        print(json.dumps(r))
    return 0
# -- end memory benches ----------------------------------------------------------------------


def _train_config(args: argparse.Namespace) -> tuple[Config, str]:
    cfg = _config(args)
    scene = args.scene
    if scene != "gridworld":
        cfg = _scene_config(cfg, scene, args.seed)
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
    cfg, scene = _train_config(args)
    from deploy.train import train
    summary = train(cfg, Path(args.run_dir), scene, args.steps,
                    log=(lambda m: None) if args.json else print)
    print(json.dumps(summary))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    if args.episodes is not None and args.episodes < 1:
        raise InvalidInput(f"--episodes must be >= 1, got {args.episodes}")
    if args.scene is not None and args.scene != "gridworld":
        _scene_config(load_config(), args.scene, None)     # one-line error for a bad name
    from deploy.evaluate import evaluate, read_goal_image
    goal = read_goal_image(args.goal_image) if args.goal_image else None
    r = evaluate(Path(args.run_dir), args.episodes, args.scene, args.seed, args.set, goal)
    if not args.json:
        print(f"{r['episodes']} episodes in {r['scene']}: success {r['success']:.3f} "
              f"SPL {r['spl']:.3f} DTS {r['dts']:.2f} m")
        for rng, m in r["by_range"].items():  # type: ignore[union-attr]
            print(f"  {rng}: success {m['success']:.3f} SPL {m['spl']:.3f} DTS {m['dts']:.2f} "
                  f"({int(m['episodes'])} episodes)")
    print(json.dumps(r))
    return 0


def cmd_gridworld(args: argparse.Namespace) -> int:
    if args.pairs < 0:
        raise InvalidInput(f"--pairs must be >= 0 (0: all pairs), got {args.pairs}")
    cfg = _config(args)
    from deploy.gridworld_check import run
    r = run(cfg, Path(args.out) if args.out else None, args.pairs, args.seed,
            log=(lambda m: None) if args.json else print)
    if not args.json:
        print(f"nodes {r['nodes']}  success {r['success']:.3f}  SPL {r['spl']:.3f} "
              f"({r['pairs']} pairs)")
        print(f"coverage: DGMem {r['coverage_dgmem']:.3f}  RND {r['coverage_rnd']:.3f};  "
              f"entropy/uniform: DGMem {r['entropy_dgmem']:.3f}  RND {r['entropy_rnd']:.3f}")
    print(json.dumps(r))
    return 0


def _stack_config(args: argparse.Namespace) -> Config:
    cfg = _config(args)
    tr: dict[str, object] = {}
    if getattr(args, "namespace", None):
        from common.keys import check_name
        tr["namespace"] = check_name(args.namespace, "namespace")
    return with_overrides(cfg, transport=tr) if tr else cfg


def cmd_up(args: argparse.Namespace) -> int:
    cfg = _stack_config(args)
    train: dict[str, object] = {}
    if args.actors is not None:
        if args.actors < 0:
            raise InvalidInput(f"--actors must be >= 0, got {args.actors}")
        train["actors"] = max(1, args.actors + len(args.robot or []))
    else:
        args.actors = cfg.train.actors
    if args.steps is None:
        args.steps = cfg.train.steps
    if args.steps < 0:
        raise InvalidInput(f"--steps must be >= 0 (0: until stopped), got {args.steps}")
    if train:
        cfg = with_overrides(cfg, train=train)
    from deploy.supervisor import StackFailed, up
    try:
        summary = up(cfg, args)
    except StackFailed as exc:
        sys.stderr.write(f"dgmem: error: {exc}\n")
        return 1
    print(json.dumps(summary))
    return 0


def cmd_actor(args: argparse.Namespace) -> int:
    cfg = _stack_config(args)
    if args.robot == "zenoh" and not args.robot_key:
        raise InvalidInput("--robot zenoh needs --robot-key PREFIX")
    from common.keys import check_name
    check_name(args.id, "actor id")
    from services.actor.service import run
    return run(cfg, Path(args.run_dir), args.connect, args.id, args.robot, args.robot_key,
               args.seed, args.steps)


def cmd_graph(args: argparse.Namespace) -> int:
    cfg = _stack_config(args)
    from deploy.graph_client import NoStack, ask
    params: dict[str, object] = {}
    name = args.graph_command
    if name == "node":
        params = {"id": args.id}
    elif name == "path":
        params = {"a": args.a, "b": args.b}
    query = "nodes" if name == "render" else name
    try:
        answer = ask(cfg, query, params, args.connect, args.timeout)
        if name == "render":
            edges = ask(cfg, "edges", {}, args.connect, args.timeout)["edges"]
    except NoStack as exc:
        sys.stderr.write(f"dgmem: {exc}\n")
        return 1
    if name == "node":
        jpeg = answer.pop("jpeg", b"")
        if not jpeg:
            raise InvalidInput(f"node {args.id} has no stored image")
        Path(args.out).write_bytes(jpeg)
        answer["image"] = args.out
    if name == "render":
        from deploy.plots import render_graph
        render_graph(answer["nodes"], edges, Path(args.out))
        answer = {"nodes": len(answer["nodes"]), "edges": len(edges), "image": args.out}
    print(json.dumps(answer))
    return 0


def cmd_protocol(args: argparse.Namespace) -> int:
    from common.wire import protocol_markdown
    print(protocol_markdown())
    return 0


def cmd_bench_transport(args: argparse.Namespace) -> int:
    cfg = _config(args)
    if args.messages < 10 or args.rounds < 1:
        raise InvalidInput("--messages must be >= 10 and --rounds >= 1")
    from deploy.bench import transport
    r = transport.run(cfg, args.messages, args.rounds)
    print(f"obs messages: wire {r['msgs_per_s']:.0f}/s ({r['mb_per_s']} MB/s), bare Zenoh "
          f"{r['raw_msgs_per_s']:.0f}/s ({r['raw_mb_per_s']} MB/s), ratio {r['ratio']:.3f}")
    print("weight broadcast (announce -> every actor applied), median ms: " +
          ", ".join(f"{k} actors {v}" for k, v in r["broadcast_ms"].items()))  # type: ignore
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_stack(args: argparse.Namespace) -> int:
    cfg = _config(args)
    if args.seconds < 5:
        raise InvalidInput(f"--seconds must be >= 5, got {args.seconds}")
    from deploy.bench import stack
    r = stack.run(cfg, args.seconds, args)
    for k in r["steps_per_s"]:  # type: ignore[union-attr]
        print(f"{k} actor(s): stack {r['steps_per_s'][k]:.1f} steps/s, bare sim "  # type: ignore
              f"{r['raw_steps_per_s'][k]:.1f} steps/s, ratio {r['ratio'][k]:.3f}")  # type: ignore
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    cfg = _config(args)
    if args.json:
        print(json.dumps(cfg.to_dict()))
        return 0
    for key, value, doc in config_docs(cfg):
        print(f"{key} = {json.dumps(value)}    # {doc}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dgmem", description="Dynamic Graph Memory: label-free visual navigation")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    scene = sub.add_parser("scene", help="simulated houses")
    scene_sub = scene.add_subparsers(dest="scene_command", required=True, parser_class=_Parser)
    sl = scene_sub.add_parser("list", help="print the preset names, one a line")
    sl.add_argument("--verbose", action="store_true", help="add each preset's summary")
    sl.set_defaults(func=cmd_scene_list)
    ss = scene_sub.add_parser("show", help="write a top-down map and camera views as PNG")
    ss.add_argument("scene", metavar="PRESET|FILE", help="a preset name or a URDF/SDF/OBJ file")
    ss.add_argument("--out", required=True, metavar="DIR", help="output directory")
    ss.add_argument("--seed", type=int, default=None, help="layout seed (default: the preset's)")
    ss.add_argument("--views", type=int, default=6, help="number of camera views")
    _add_config_args(ss)
    ss.set_defaults(func=cmd_scene_show)

    sw = scene_sub.add_parser("walk", help="drive the robot through a list of actions")
    sw.add_argument("scene", metavar="PRESET|FILE")
    sw.add_argument("--actions", required=True,
                    help="comma list of move_ahead/turn_left/turn_right (or 0/1/2)")
    sw.add_argument("--seed", type=int, default=None, help="layout seed")
    sw.add_argument("--out", metavar="DIR", help="also write each frame as PNG here")
    _add_config_args(sw)
    sw.set_defaults(func=cmd_scene_walk)

    bench = sub.add_parser("bench", help="benchmarks, each against a baseline in the same run")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True, parser_class=_Parser)
    bs = bench_sub.add_parser("sim", help="robot steps/s against bare getCameraImage/s")
    bs.add_argument("--preset", default=None, metavar="PRESET|FILE")
    bs.add_argument("--resolutions", default="64,96,128", help="comma list of square sizes")
    bs.add_argument("--steps", type=int, default=1500, help="robot steps per resolution")
    bs.add_argument("--json", action="store_true", help="last line: one JSON object")
    _add_config_args(bs)
    bs.set_defaults(func=cmd_bench_sim)

    be = bench_sub.add_parser("encoder", help="place-recognition recall@1 and images/s per encoder")
    be.add_argument("--presets", default="apartment,bungalow", help="comma list of presets")
    be.add_argument("--encoders", default=None, help="comma list (default: all offline ones)")
    be.add_argument("--db", type=int, default=400, help="database views per preset")
    be.add_argument("--queries", type=int, default=200, help="query views per preset")
    be.add_argument("--json", action="store_true", help="last line: one JSON object")
    _add_config_args(be)
    be.set_defaults(func=cmd_bench_encoder)

    bm = bench_sub.add_parser("memory", help="DGMem observations/s against brute-force NN/s")
    bm.add_argument("--sizes", default="1000,10000,100000", help="comma list of node counts")
    bm.add_argument("--observations", type=int, default=10000, help="observations per size")
    bm.add_argument("--actors", type=int, default=4, help="actors feeding the graph")
    bm.add_argument("--ann", action="store_true", help="also time pose-less HNSW visual search")
    bm.add_argument("--json", action="store_true", help="last line: one JSON object")
    _add_config_args(bm)
    bm.set_defaults(func=cmd_bench_memory)

    bl = bench_sub.add_parser("learner", help="PPO + IL samples/s against bare forward+backward")
    bl.add_argument("--feature-dim", type=int, default=512, help="encoder feature width")
    bl.add_argument("--actors", type=int, default=2, help="segments per update")
    bl.add_argument("--rounds", type=int, default=5, help="timed updates")
    bl.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    bl.add_argument("--json", action="store_true", help="last line: one JSON object")
    _add_config_args(bl)
    bl.set_defaults(func=cmd_bench_learner)

    tr = sub.add_parser("train", help="train in one process (actors, DGMem, learner)")
    tr.add_argument("--scene", default="studio", metavar="PRESET|FILE|gridworld")
    tr.add_argument("--steps", type=int, required=True, help="environment steps, all actors")
    tr.add_argument("--run-dir", required=True, metavar="DIR", help="where the run lives")
    tr.add_argument("--actors", type=int, default=None, help="robots feeding one graph")
    tr.add_argument("--seed", type=int, default=None, help="run and layout seed")
    tr.add_argument("--json", action="store_true", help="print only the summary JSON")
    _add_config_args(tr)
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("eval", help="ImageNav evaluation of a trained run")
    ev.add_argument("--run-dir", required=True, metavar="DIR")
    ev.add_argument("--episodes", type=int, default=None, help="default: eval.episodes")
    ev.add_argument("--scene", default=None, metavar="PRESET", help="default: the run's scene")
    ev.add_argument("--seed", type=int, default=0, help="fixes the episodes")
    ev.add_argument("--goal-image", default=None, metavar="PNG",
                    help="navigate to this image (camera-sized) from each sampled start")
    ev.add_argument("--json", action="store_true", help="last line only: one JSON object")
    ev.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                    help="override one config value of the run (e.g. eval.max_steps=300)")
    ev.set_defaults(func=cmd_eval)

    gw = sub.add_parser("gridworld", help="the paper's didactic example: DGMem vs RND")
    gw.add_argument("--out", default=None, metavar="DIR", help="heatmaps and the DGMem run")
    gw.add_argument("--pairs", type=int, default=3000,
                    help="start/goal pairs for the navigation table (0: all 65,280)")
    gw.add_argument("--seed", type=int, default=0)
    gw.add_argument("--json", action="store_true", help="last line only: one JSON object")
    _add_config_args(gw)
    gw.set_defaults(func=cmd_gridworld)

    upp = sub.add_parser("up", help="start the stack: router, memory, learner, actors")
    _add_config_args(upp)
    upp.add_argument("--actors", type=int, default=None, help="simulated actors (train.actors)")
    upp.add_argument("--steps", type=int, default=None,
                     help="stop after this many env steps, all actors (train.steps; 0: never)")
    upp.add_argument("--run-dir", default="runs/stack", metavar="DIR")
    upp.add_argument("--record", action="store_true", help="write DIR/recording.mcap")
    upp.add_argument("--connect", default=None, metavar="ENDPOINT",
                     help="join the router at ENDPOINT instead of starting one")
    upp.add_argument("--only", default=None, metavar="ROLES",
                     help="comma list of router,memory,learner,actors to start")
    upp.add_argument("--robot", action="append", default=[], metavar="SPEC",
                     help="add an actor driving a real robot (docs/robots.md); repeatable")
    upp.add_argument("--actor-prefix", default=None, help="actor ids are PREFIX0, PREFIX1, ...")
    upp.add_argument("--namespace", default=None, help="key namespace (transport.namespace)")
    upp.set_defaults(func=cmd_up)

    ac = sub.add_parser("actor", help="run one actor against a running stack")
    ac.add_argument("--robot", default="sim", choices=["sim", "zenoh"])
    ac.add_argument("--robot-key", default="", metavar="PREFIX[,option=value...]",
                    help="the robot's topic prefix and spec options (docs/robots.md)")
    ac.add_argument("--connect", default=None, metavar="ENDPOINT")
    ac.add_argument("--id", default="actor-x", help="actor id (one key chunk)")
    ac.add_argument("--seed", type=int, default=0)
    ac.add_argument("--steps", type=int, default=0, help="stop after N steps (0: until stopped)")
    ac.add_argument("--run-dir", default="runs/actor", metavar="DIR")
    ac.add_argument("--namespace", default=None)
    _add_config_args(ac)
    ac.set_defaults(func=cmd_actor)

    gr = sub.add_parser("graph", help="query a running stack's graph over Zenoh")
    gr_sub = gr.add_subparsers(dest="graph_command", required=True, parser_class=_Parser)
    for gname, ghelp in (("stats", "graph statistics"), ("nodes", "all nodes"),
                         ("edges", "all edges"), ("node", "one node's image and pose"),
                         ("path", "BFS path between two nodes"),
                         ("render", "draw the graph as a PNG")):
        gp = gr_sub.add_parser(gname, help=ghelp)
        if gname == "node":
            gp.add_argument("id", type=int)
            gp.add_argument("--out", required=True, metavar="FILE", help="JPEG to write")
        if gname == "path":
            gp.add_argument("a", type=int)
            gp.add_argument("b", type=int)
        if gname == "render":
            gp.add_argument("--out", required=True, metavar="PNG")
        gp.add_argument("--connect", default=None, metavar="ENDPOINT")
        gp.add_argument("--namespace", default=None)
        gp.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a reply")
        _add_config_args(gp)
        gp.set_defaults(func=cmd_graph)

    rp = sub.add_parser("replay", help="rebuild a graph offline from a recording")
    rp.add_argument("file", metavar="FILE.mcap")
    rp.add_argument("--run-dir", default=None, metavar="DIR",
                    help="where the rebuilt graph goes (default: replay/ beside the file)")
    _add_config_args(rp)
    rp.set_defaults(func=lambda a: __import__("deploy.replay", fromlist=["cmd_replay"]).cmd_replay(a))

    pr = sub.add_parser("protocol", help="print the wire message tables (docs/protocol.md)")
    pr.set_defaults(func=cmd_protocol)

    bt = bench_sub.add_parser("transport", help="wire msgs/s vs bare Zenoh; weight broadcast")
    bt.add_argument("--messages", type=int, default=3000)
    bt.add_argument("--rounds", type=int, default=5,
                    help="throughput rounds (each way) and broadcasts per actor count")
    bt.add_argument("--json", action="store_true")
    _add_config_args(bt)
    bt.set_defaults(func=cmd_bench_transport)
    bk = bench_sub.add_parser("stack", help="stack env steps/s vs bare simulator loops")
    bk.add_argument("--seconds", type=float, default=30.0, help="measured time per actor count")
    bk.add_argument("--json", action="store_true")
    _add_config_args(bk)
    bk.set_defaults(func=cmd_bench_stack)

    cf = sub.add_parser("config", help="print the resolved configuration with field docs")
    cf.add_argument("--json", action="store_true")
    _add_config_args(cf)
    cf.set_defaults(func=cmd_config)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return int(args.func(args) or 0)
    except DgmemError as exc:
        sys.stderr.write(f"dgmem: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
