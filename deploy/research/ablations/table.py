"""The local-policy ablation table (docs/learning.md) from results/local_policy/*/summary.json.

    python deploy/research/ablations/table.py [RESULTS_DIR] [VARIANT ...]

Rows in the order given (default: every summary, sorted by name); missing values print "-".
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

COLUMNS = [  # (header, key, format)
    ("variant", "variant", "{}"), ("nodes", "nodes", "{}"), ("coverage", "coverage", "{:.3f}"),
    ("entropy", "entropy", "{:.2f}"), ("goal sens.", "goal_sensitivity", "{:.2f}"),
    ("IL acc", "il_accuracy", "{:.2f}"), ("IL acc unseen", "il_accuracy_heldout", "{:.2f}"),
    ("probe", "probe", "{:.3f}"), ("probe moves", "probe_moves", "{:.3f}"),
    ("probe turns", "probe_turns", "{:.3f}"), ("nav success", "nav_success", "{:.2f}"),
    ("nav SPL", "nav_spl", "{:.2f}"),
]


def row(summary: dict) -> str:
    cells = []
    for _, key, fmt in COLUMNS:
        v = summary.get(key)
        cell = "-" if v is None else fmt.format(v)
        ci = summary.get("nav_success_ci95") if key == "nav_success" else None
        cells.append(f"{cell} ({ci[0]:.2f}-{ci[1]:.2f})" if ci else cell)
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str]) -> int:
    root = Path(argv[0]) if argv else Path(__file__).resolve().parents[3] / "results/local_policy"
    names = argv[1:]
    paths = ([root / f"{n}/summary.json" for n in names] if names
             else sorted(root.glob("*/summary.json")))
    print("| " + " | ".join(h for h, _, _ in COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for p in paths:
        print(row(json.loads(p.read_text())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
