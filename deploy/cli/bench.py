"""``dgmem bench sim|encoder|memory|learner|transport|stack|peer``: each rate against its
baseline, measured in the same run."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dgmem.cli.options import Parser, add_config_args, config_from
from dgmem.common.config import MAX_ENVS
from dgmem.common.errors import InvalidInput
from dgmem.services.actor.sim.presets import scene_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``bench`` and its subcommands."""
    bench = sub.add_parser("bench", help="benchmarks, each against a baseline in the same run")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True, parser_class=Parser)
    bs = bench_sub.add_parser("sim", help="robot steps/s against bare getCameraImage/s")
    bs.add_argument("--preset", default=None, metavar="PRESET|FILE")
    bs.add_argument("--resolutions", default="64,96,128", help="comma list of square sizes")
    bs.add_argument("--steps", type=int, default=1500, help="robot steps per resolution")
    bs.add_argument("--json", action="store_true", help="last line: one JSON object")
    add_config_args(bs)
    bs.set_defaults(func=cmd_bench_sim)

    be = bench_sub.add_parser("encoder", help="place-recognition recall@1 and images/s per encoder")
    be.add_argument("--presets", default="apartment,bungalow", help="comma list of presets")
    be.add_argument("--encoders", default=None, help="comma list (default: all offline ones)")
    be.add_argument("--db", type=int, default=400, help="database views per preset")
    be.add_argument("--queries", type=int, default=200, help="query views per preset")
    be.add_argument("--json", action="store_true", help="last line: one JSON object")
    add_config_args(be)
    be.set_defaults(func=cmd_bench_encoder)

    bm = bench_sub.add_parser("memory", help="DGMem observations/s against brute-force NN/s")
    bm.add_argument("--sizes", default="1000,10000,100000", help="comma list of node counts")
    bm.add_argument("--observations", type=int, default=10000, help="observations per size")
    bm.add_argument("--actors", type=int, default=4, help="actors feeding the graph")
    bm.add_argument("--ann", action="store_true", help="also time pose-less HNSW visual search")
    bm.add_argument("--json", action="store_true", help="last line: one JSON object")
    add_config_args(bm)
    bm.set_defaults(func=cmd_bench_memory)

    bl = bench_sub.add_parser("learner", help="PPO + IL samples/s against bare forward+backward")
    bl.add_argument("--feature-dim", type=int, default=512, help="encoder feature width")
    bl.add_argument("--actors", type=int, default=2, help="segments per update")
    bl.add_argument("--rounds", type=int, default=5, help="timed updates")
    bl.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    bl.add_argument("--json", action="store_true", help="last line: one JSON object")
    add_config_args(bl)
    bl.set_defaults(func=cmd_bench_learner)

    bt = bench_sub.add_parser("transport", help="wire msgs/s vs bare Zenoh; weight broadcast")
    bt.add_argument("--messages", type=int, default=3000)
    bt.add_argument("--rounds", type=int, default=5,
                    help="throughput rounds (each way) and broadcasts per actor count")
    bt.add_argument("--envs", default="1,8", metavar="K,K",
                    help="observations per message: obs (1) and obs_batch (K) sizes")
    bt.add_argument("--json", action="store_true")
    add_config_args(bt)
    bt.set_defaults(func=cmd_bench_transport)

    bc = bench_sub.add_parser("cost", help="where one env step's time goes: ms per step by "
                                           "part (simulator, encoder, policy, wire, DGMem, PPO)")
    bc.add_argument("--scene", default="studio", metavar="PRESET|FILE")
    bc.add_argument("--envs-per-actor", default="1,8", metavar="K,K", help="one row per K")
    bc.add_argument("--actors", type=int, default=1, help="actors in the one process")
    bc.add_argument("--rounds", type=int, default=2,
                    help="timed rounds of updates (N x K x 256 env steps each)")
    bc.add_argument("--json", action="store_true")
    add_config_args(bc)
    bc.set_defaults(func=cmd_bench_cost)

    bk = bench_sub.add_parser("stack", help="bare loops vs dgmem train vs the stack: steps/s "
                                            "and CPU ms per env step")
    bk.add_argument("--seconds", type=float, default=30.0,
                    help="measured window of each run")
    bk.add_argument("--envs-per-actor", default="1,4,8", metavar="K,K",
                    help="robots each actor (and each bare loop) steps, one row per K")
    bk.add_argument("--actors", default="1,2", metavar="N,N", help="actor processes, one row "
                                                                  "per N")
    bk.add_argument("--json", action="store_true")
    add_config_args(bk)
    bk.set_defaults(func=cmd_bench_stack)

    bp = bench_sub.add_parser("peer", help="the stack against Sample Factory (APPO) on the same "
                                           "house and workers: trained steps/s, CPU ms/step")
    bp.add_argument("--scene", default="studio", help="house preset")
    bp.add_argument("--workers", type=int, default=2,
                    help="Sample Factory rollout workers = dgmem actor processes")
    bp.add_argument("--envs", default="2,4,8", metavar="K,K",
                    help="envs per worker tried; each side takes its best")
    bp.add_argument("--rounds", type=int, default=3, help="alternations of the two sides")
    bp.add_argument("--seconds", type=float, default=30.0, help="measured window of each run")
    bp.add_argument("--warmup", type=float, default=20.0,
                    help="seconds of each run before its window opens")
    bp.add_argument("--venv", default=None, metavar="DIR",
                    help="Sample Factory's own virtual environment, made on first use "
                         "(default ~/.cache/dgmem/peer-sf)")
    bp.add_argument("--json", action="store_true")
    add_config_args(bp)
    bp.set_defaults(func=cmd_bench_peer)

    so = bench_sub.add_parser("soak", help="chaos: kill a random child every ~30 s, then "
                                           "check the graph")
    so.add_argument("--minutes", type=float, default=30.0)
    so.add_argument("--actors", type=int, default=3)
    so.add_argument("--kill-every", type=float, default=30.0, metavar="SECONDS")
    so.add_argument("--seed", type=int, default=0)
    so.add_argument("--run-dir", default=None, metavar="DIR", help="keep the run (default: "
                                                                    "a temporary directory)")
    so.add_argument("--json", action="store_true")
    add_config_args(so)
    so.set_defaults(func=cmd_bench_soak)

    bv = bench_sub.add_parser("live", help="stack steps/s with the live view: no viewer, a "
                                           "viewer, a stalled viewer vs. no view")
    bv.add_argument("--seconds", type=float, default=20.0, help="measured time per stack")
    bv.add_argument("--actors", type=int, default=2, help="simulated actors per stack")
    bv.add_argument("--rounds", type=int, default=1, help="runs of each mode (the median)")
    bv.add_argument("--json", action="store_true")
    add_config_args(bv)
    bv.set_defaults(func=cmd_bench_live)


def _bar(name: str):  # noqa: ANN202 - a ProgressBar
    """The bench's progress over its measurements, on stderr (stdout: the result)."""
    from dgmem.ops.progressbar import ProgressBar
    return ProgressBar(None, f"bench {name}", "measurement")


def parse_sizes(text: str) -> list[int]:
    """``--resolutions``: comma-separated square image sizes, each in 8..2048."""
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise InvalidInput(f"--resolutions expects comma-separated integers, "
                           f"got {text!r}") from None
    bad = [s for s in sizes if not 8 <= s <= 2048]
    if not sizes or bad:
        raise InvalidInput(f"invalid resolution {bad[0] if bad else text!r}: expected 8..2048")
    return sizes


def parse_names(text: str, what: str) -> list[str]:
    """A non-empty comma-separated list of names (``what`` names the flag in the error)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise InvalidInput(f"{what} expects a comma-separated list, got {text!r}")
    return names


def cmd_bench_sim(args: argparse.Namespace) -> int:
    cfg = scene_config(config_from(args), args.preset, None)
    sizes = parse_sizes(args.resolutions)
    if args.steps < 10:
        raise InvalidInput(f"--steps must be >= 10, got {args.steps}")
    from dgmem.tools.bench import sim as bench_sim
    with _bar("sim") as bar:
        result = bench_sim.run(cfg, sizes, args.steps, progress=bar.callback())
    if not args.json:
        print(f"preset {result['preset']}: robot steps/s vs bare getCameraImage/s")
    for size, r in result["by_resolution"].items():  # type: ignore[attr-defined]
        print(f"  {size}x{size}: robot {r['steps_per_s']:8.1f}/s  raw {r['raw_per_s']:8.1f}/s  "
              f"ratio {r['ratio']:.3f}")
    if args.json:
        print(json.dumps(result))
    return 0


def cmd_bench_encoder(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    from dgmem.models.encoders import NAMES
    from dgmem.services.actor.sim.presets import get_preset
    presets = parse_names(args.presets, "--presets")
    for p in presets:
        get_preset(p)
    names = None
    if args.encoders:
        names = parse_names(args.encoders, "--encoders")
        bad = [n for n in names if n not in NAMES]
        if bad:
            raise InvalidInput(f"unknown encoder {bad[0]!r} (known: {', '.join(NAMES)})")
    if args.db < 10 or args.queries < 10:
        raise InvalidInput(f"--db and --queries must be >= 10, got {args.db} and {args.queries}")
    from dgmem.tools.bench import encoder as bench_encoder
    with _bar("encoder") as bar:
        r = bench_encoder.run(cfg, presets, args.db, args.queries, names, progress=bar.callback())
    print(f"encoder recall@1 (query within {r['protocol']['match_m']} m and "  # type: ignore[index]
          f"{r['protocol']['match_deg']} deg) on {', '.join(presets)}:")  # type: ignore[index]
    for name, c in r["candidates"].items():  # type: ignore[attr-defined]
        print(f"  {name:16s} recall@1 {c['recall_at_1']:.3f}  {c['images_per_s']:8.1f} img/s  "
              f"dim {c['dim']:4d}  same view passes d_s {c['same_view_pass']:.2f}, "
              f"other view {c['other_view_pass']:.2f}")
    print(f"winner: {r['winner']}")
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_memory(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    except ValueError:
        raise InvalidInput(f"--sizes expects comma-separated integers, "
                           f"got {args.sizes!r}") from None
    if not sizes or min(sizes) < 10:
        raise InvalidInput(f"--sizes must be node counts >= 10, got {args.sizes!r}")
    if args.observations < 100:
        raise InvalidInput(f"--observations must be >= 100, got {args.observations}")
    if args.actors < 1:
        raise InvalidInput(f"--actors must be >= 1, got {args.actors}")
    from dgmem.tools.bench import memory as bench_memory
    with _bar("memory") as bar:
        r = bench_memory.run(cfg, sizes, args.observations, args.actors, ann=args.ann,
                             progress=bar.callback())
    print(f"memory ingestion ({r['encoder']}, {r['dim']}-d): obs/s vs bare numpy brute-force NN/s")
    for n, s in r["by_size"].items():  # type: ignore[attr-defined]
        print(f"  {int(n):7d} nodes: {s['obs_per_s']:9.1f} obs/s  brute force "
              f"{s['bruteforce_nn_per_s']:9.1f}/s  ({s['us_per_obs']} us/obs); batches of "
              f"{s['batch']}: {s['obs_per_s_batched']:.1f} obs/s")
        if "ann" in s:
            a = s["ann"]
            print(f"           HNSW visual search: {a['queries_per_s']:.1f} queries/s, recall@1 "
                  f"{a['recall_at_1_vs_bruteforce']:.3f}, built in {a['build_s']} s")
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_learner(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    for name in ("feature_dim", "actors", "rounds", "threads"):
        if getattr(args, name) < 1:
            raise InvalidInput(f"--{name.replace('_', '-')} must be >= 1, "
                               f"got {getattr(args, name)}")
    from dgmem.tools.bench import learner as bench_learner
    with _bar("learner") as bar:
        r = bench_learner.run(cfg, args.feature_dim, args.actors, args.rounds, args.threads,
                              progress=bar.callback())
    print(f"learner: PPO+IL {r['samples_per_s']:.0f} samples/s, bare forward+backward "
          f"{r['raw_samples_per_s']:.0f} samples/s, ratio {r['ratio']:.3f}")
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_transport(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    if args.messages < 10 or args.rounds < 1:
        raise InvalidInput("--messages must be >= 10 and --rounds >= 1")
    envs = _int_list("--envs", args.envs, 1, MAX_ENVS)
    from dgmem.tools.bench import transport
    with _bar("transport") as bar:
        r = transport.run(cfg, args.messages, args.rounds, progress=bar.callback(), envs=envs)
    for row in r["rows"]:  # type: ignore[attr-defined]
        print(f"K={row['envs_per_message']} obs per message ({row['payload_bytes']} B): wire "
              f"{row['obs_per_s']:.0f} obs/s ({row['mb_per_s']} MB/s), bare Zenoh "
              f"{row['raw_obs_per_s']:.0f} obs/s ({row['raw_mb_per_s']} MB/s), ratio "
              f"{row['ratio']:.3f}, lost {row['lost']}")
    print("weight broadcast (announce -> every actor applied), median ms: " +
          ", ".join(f"{k} actors {v}" for k, v in r["broadcast_ms"].items()))  # type: ignore
    if args.json:
        print(json.dumps(r))
    return 0


def _int_list(flag: str, text: str, lo: int, hi: int) -> list[int]:
    try:
        out = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise InvalidInput(f"{flag} must be comma-separated integers, got {text!r}") from None
    if not out or not all(lo <= k <= hi for k in out):
        raise InvalidInput(f"{flag} must be in [{lo}, {hi}], got {text!r}")
    return out


def cmd_bench_cost(args: argparse.Namespace) -> int:
    envs = _int_list("--envs-per-actor", args.envs_per_actor, 1, MAX_ENVS)
    if not 1 <= args.actors <= 16 or args.rounds < 1:
        raise InvalidInput("--actors must be in [1, 16] and --rounds >= 1")
    scene = args.scene
    cfg = scene_config(config_from(args), scene, None)
    from dgmem.tools.bench import cost
    with _bar("cost") as bar:
        r = cost.run(cfg, scene, envs, args.actors, args.rounds, progress=bar.callback())
    rows: list[dict] = r["rows"]  # type: ignore[assignment]
    print(f"ms per env step, {scene}, {args.actors} actor(s):")
    print(f"{'part':<20}" + "".join(f"{'K=' + str(w['envs_per_actor']):>10}" for w in rows))
    for part in cost.ORDER:
        print(f"{part:<20}" + "".join(f"{w['ms_per_step'][part]:10.3f}" for w in rows))
    print(f"{'total (wall)':<20}" + "".join(f"{w['wall_ms_per_step']:10.3f}" for w in rows))
    print(f"{'total (CPU)':<20}" + "".join(f"{w['cpu_ms_per_step']:10.3f}" for w in rows))
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_stack(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    if args.seconds < 5:
        raise InvalidInput(f"--seconds must be >= 5, got {args.seconds}")
    envs = _int_list("--envs-per-actor", args.envs_per_actor, 1, MAX_ENVS)
    actors = _int_list("--actors", args.actors, 1, 16)
    from dgmem.tools.bench import stack
    with _bar("stack") as bar:
        r = stack.run(cfg, args.seconds, args.set, progress=bar.callback(), envs=envs,
                      actors=actors)
    print("N x K   bare/s  inproc/s  stack/s (trained)  CPU ms/step bare inproc stack  "
          "stale  lag  ratio_bare ratio_inproc")
    for w in r["rows"]:  # type: ignore[attr-defined]
        print(f"{w['actors']} x {w['envs_per_actor']:<3} {w['bare_steps_per_s']:7.1f} "
              f"{w['inproc_steps_per_s']:8.1f} {w['stack_steps_per_s']:8.1f} "
              f"({w['stack_trained_steps_per_s']:.1f})      {w['bare_cpu_ms_per_step']:5.2f} "
              f"{w['inproc_cpu_ms_per_step']:6.2f} {w['stack_cpu_ms_per_step']:5.2f}   "
              f"{w['stack_stale_fraction']:.2f} {w['stack_policy_lag_mean']:4.1f}  "
              f"{w['ratio_bare']:.3f}      {w['ratio_inproc']:.3f}")
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_peer(args: argparse.Namespace) -> int:
    from dgmem.services.actor.sim.presets import PRESETS
    from dgmem.tools.bench import peer
    cfg = config_from(args)
    envs = _int_list("--envs", args.envs, 1, MAX_ENVS)
    if args.scene not in PRESETS:
        raise InvalidInput(f"--scene must be a preset ({', '.join(PRESETS)}), got "
                           f"{args.scene!r}")
    if not 1 <= args.workers <= 16 or args.rounds < 1:
        raise InvalidInput("--workers must be in [1, 16] and --rounds >= 1")
    if args.seconds < 10 or args.warmup < 0:
        raise InvalidInput(f"--seconds must be >= 10 (Sample Factory reports every 5 s) and "
                           f"--warmup >= 0, got {args.seconds} and {args.warmup}")
    venv = Path(args.venv) if args.venv else peer.default_venv()
    r = peer.run(cfg, args.scene, args.workers, envs, args.rounds, args.seconds, args.warmup,
                 venv, args.set, log=lambda m: print(m, flush=True))
    med: dict = r["medians"]  # type: ignore[assignment]
    best: dict = r["best_envs"]  # type: ignore[assignment]
    print(f"{args.scene}, {args.workers} workers, median of {args.rounds} alternating rounds "
          f"of {args.seconds:g} s")
    print("side             K   trained steps/s   CPU ms/step")
    for side in ("sample_factory", "dgmem"):
        for k, v in med.get(side, {}).items():
            mark = "  <- best" if int(k) == best.get(side) else ""
            print(f"{side:<15} {k:>3} {v['steps_per_s']:12.1f} {v['cpu_ms_per_step']:13.3f}"
                  f"{mark}")
    if "ratio_steps_per_s" in r:
        print(f"dgmem / Sample Factory (best K each): steps/s {r['ratio_steps_per_s']:.3f}, "
              f"CPU ms/step {r['ratio_cpu_ms_per_step']:.3f}")
    if args.json:
        print(json.dumps(r))
    return 0


def cmd_bench_soak(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    if args.minutes <= 0:
        raise InvalidInput(f"--minutes must be > 0, got {args.minutes}")
    if args.actors < 1:
        raise InvalidInput(f"--actors must be >= 1, got {args.actors}")
    if args.kill_every < 1:
        raise InvalidInput(f"--kill-every must be >= 1 s, got {args.kill_every}")
    from dgmem.tools.bench.soak import soak
    r = soak(cfg, args.minutes, args.actors, args.kill_every, args.seed,
             Path(args.run_dir) if args.run_dir else None,
             log=lambda m: print(m, file=sys.stderr))
    print(f"soak {args.minutes:g} min, {args.actors} actors: {r['kills_total']} kills "
          f"{r['kills']}, {r['restarts']} restarts, committed nodes lost "
          f"{r['committed_nodes_lost']} of {r['committed_nodes_seen']}, lost steps "
          f"{r['lost_steps']} of {r['env_steps']}, graph consistent {r['graph_consistent']} "
          f"({r['graph_nodes']} nodes, {r['graph_edges']} edges), exit {r['exit_code']}")
    if args.json:
        print(json.dumps(r))
    return 0 if r["committed_nodes_lost"] == 0 and r["graph_consistent"] else 1


def cmd_bench_live(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    if args.seconds < 5:
        raise InvalidInput(f"--seconds must be >= 5, got {args.seconds}")
    if not 1 <= args.actors <= 16:
        raise InvalidInput(f"--actors must be in 1..16, got {args.actors}")
    if not 1 <= args.rounds <= 20:
        raise InvalidInput(f"--rounds must be in 1..20, got {args.rounds}")
    from dgmem.tools.bench import live
    with _bar("live") as bar:
        r = live.run(cfg, args.seconds, args.actors, args.rounds, args.set,
                     progress=bar.callback())
    rates, ratio = r["steps_per_s"], r["ratio"]
    print(f"{args.actors} actor(s), stack steps/s: no view {rates['baseline']:.1f}; "  # type: ignore[index]
          f"live view, no viewer {rates['no_viewer']:.1f} ({ratio['no_viewer']:.3f}); "  # type: ignore[index]
          f"a viewer {rates['viewer']:.1f} ({ratio['viewer']:.3f}); "  # type: ignore[index]
          f"a stalled viewer {rates['stalled']:.1f} ({ratio['stalled']:.3f})")  # type: ignore[index]
    for key, what in (("view_cores", "the view's process, cores busy"),
                      ("router_cores", "the router, cores busy"),
                      ("cpu_ms_per_step", "the whole stack, CPU ms per env step")):
        vals = r.get(key) or {}
        if vals:
            print(f"{what}: " + ", ".join(f"{k} {v:.3f}"
                                          for k, v in vals.items()))  # type: ignore[attr-defined]
    if args.json:
        print(json.dumps(r))
    return 0
