"""``dgmem bench soak`` as a user runs it, briefly: children killed, the graph found whole."""

from __future__ import annotations

import json
from pathlib import Path

from tests.smoke.test_cli import dgmem


def test_bench_soak_kills_children_and_finds_the_graph_whole(tmp_path: Path):
    res = dgmem("bench", "soak", "--minutes", "0.5", "--kill-every", "8", "--actors", "1",
                "--json", timeout=400)
    assert res.returncode == 0, res.stderr
    r = json.loads(res.stdout.strip().splitlines()[-1])
    assert r["kills_total"] >= 1 and r["restarts"] >= 1
    assert r["committed_nodes_lost"] == 0 and r["graph_consistent"] is True
    assert r["graph_nodes"] >= r["committed_nodes_seen"] > 0
    assert r["graph_negative_visits"] == 0
