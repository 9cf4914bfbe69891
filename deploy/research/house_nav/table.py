"""The house-navigation table from the JSON rows that run_evals.sh wrote (docs/learning.md).

Intervals are recomputed from the per-episode rows (dgmem.navigation.metrics), so rows made
before `dgmem eval` printed intervals get them too.

    .venv/bin/python deploy/research/house_nav/table.py > results/house_nav/table.md
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from dgmem.navigation.metrics import mean_interval, wilson_interval

ROWS = {"default": "odometry navigator (rules 1-13, the default)",
        "policy_tracked": "tracked localization, learned local policy (`controller = policy`)",
        "paper": "images only, learned local policy (rules 1-10, `odometry = false`)",
        "oracle_both": "images only + `--oracle localize,policy`",
        "oracle_localize_odometry": "odometry navigator + `--oracle localize`",
        "oracle_policy_odometry": "odometry navigator + `--oracle policy`",
        "oracle_both_odometry": "odometry navigator + `--oracle localize,policy` (what the graph "
                                "allows)"}


def row(path: Path) -> str:
    d = json.loads(path.read_text())
    eps = d["per_episode"]
    n = len(eps)
    wins = [e for e in eps if e["success"]]
    s_lo, s_hi = wilson_interval(len(wins), n)
    p_lo, p_hi = mean_interval([e["spl"] for e in eps])
    d_lo, d_hi = mean_interval([e["dts"] for e in eps])
    spl_s = sum(e["spl"] for e in wins) / len(wins) if wins else float("nan")
    rng = " / ".join(f"{v['success']:.2f}" for v in d["by_range"].values())
    causes = ", ".join(f"{v} {k}" for k, v in d["failures"].items() if v) or "none"
    return (f"| {d['success']:.3f} ({s_lo:.2f}-{s_hi:.2f}) | {d['spl']:.3f} "
            f"({max(0, p_lo):.2f}-{p_hi:.2f}) | {spl_s:.3f} | {d['dts']:.2f} "
            f"({d_lo:.2f}-{d_hi:.2f}) | {rng} | {d['mean_steps']:.0f} | {causes} |")


def main(out: Path) -> None:
    print("| house (run) | navigator | episodes | success (95 % CI) | SPL (95 % CI) | "
          "SPL over successes | DTS m (95 % CI) | success 1-3 / 3-5 / 5-8 m | steps | "
          "failures |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for f in sorted(out.glob("*.json")):
        run, kind = f.stem.rsplit(".", 1)
        if kind in ROWS:
            n = len(json.loads(f.read_text())["per_episode"])
            print(f"| {run} | {ROWS[kind]} | {n} {row(f)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1
         else Path(__file__).resolve().parents[3] / "results/house_nav")
