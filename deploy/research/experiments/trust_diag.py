"""Why edge trust removes (or not) the edges a change made stale: a diagnostic.

    python -m dgmem.research.experiments.trust_diag BASE_RUN CHANGES.toml STEPS [--bump-any]

Copies ``BASE_RUN`` (a ``dgmem train`` run of a preset house) to a scratch directory, applies
the changes at its last step and trains ``STEPS`` more in process with edge trust on
(``memory.edge_fail_limit = 3``), watching every call of the trust: per stale edge (ground
truth, evaluation only) the failures counted, the walks that cleared them, and the steps
robots spent localized at either end. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import torch

from dgmem.common.config import load_changes, with_overrides
from dgmem.ops.config import load_full_config
from dgmem.ops.train import Trainer, make_world
from dgmem.research.experiments.lifelong import graph_edges, stale_of
from dgmem.services.actor.sim.presets import scene_config
from dgmem.services.memory.graph import edge_key


def main() -> int:
    p = argparse.ArgumentParser(prog="python -m dgmem.research.experiments.trust_diag")
    p.add_argument("base_run")
    p.add_argument("changes")
    p.add_argument("steps", type=int)
    p.add_argument("--bump-any", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    src = Path(args.base_run)
    scene = (src / "scene.txt").read_text().strip()
    run = Path(tempfile.mkdtemp(prefix="trust_diag_")) / "run"
    shutil.copytree(src, run, ignore=shutil.ignore_patterns("*.lock"))
    cfg = scene_config(load_full_config(src / "config.toml", [
        "memory.edge_fail_limit=3", f"memory.edge_bump_any={str(args.bump_any).lower()}"]),
        scene, None)
    start = json.loads((src / "summary.json").read_text())["env_steps"]
    changes = [dataclasses.replace(c, at_step=start) for c in load_changes(args.changes)]
    cfg = with_overrides(cfg, sim={"changes": changes})
    edges, truth = graph_edges(run)
    stale = stale_of(edges, truth, cfg, changes)
    world = make_world(cfg, scene, cfg.train.actors, cfg.train.seed)
    tr = Trainer(cfg, run, world, scene)
    try:
        tr.run_step0 = tr.learner.learner.c.env_steps
        tr.schedule_changes(changes, run, lambda m: None)
        trust = tr.memory.coach.trust
        walks: Counter[str] = Counter()
        fails: Counter[str] = Counter()
        at_end: Counter[str] = Counter()
        real = trust.step

        def watched(visit, at, aimed, now, walked, *rest):  # noqa: ANN001, ANN002, ANN202
            if walked is not None and edge_key(*walked) in stale:
                walks[str(edge_key(*walked))] += 1
            for k in stale:
                if at in k:
                    at_end[str(k)] += 1
            before = dict(trust.fails)
            visit, out = real(visit, at, aimed, now, walked, *rest)
            for k in stale:
                if trust.fails.get(k, 0) > before.get(k, 0) or k in out:
                    fails[str(k)] += 1
            return visit, out
        trust.step = watched  # type: ignore[method-assign]
        tr.split_budget(tr.env_steps + args.steps)
        while any(a.steps < a.budget for a in tr.actors):
            tr.round()
        left = [str(k) for k in stale if tr.memory.mem.graph.edge(*k) is not None]
        print(json.dumps({"steps": args.steps, "bump_any": args.bump_any,
                          "stale_at_change": len(stale), "stale_left": left,
                          "failures": trust.failures, "removed": trust.removed,
                          "stale_failures": dict(fails), "stale_walks": dict(walks),
                          "steps_at_a_stale_edge_end": dict(at_end)}))
    finally:
        tr.close()
        for r in world.robots:
            r.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
