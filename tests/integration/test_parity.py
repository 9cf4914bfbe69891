"""One training cadence: ``dgmem train`` (the services over the in-process bus) and
``dgmem up`` (the same services as processes over Zenoh) train on the same data per update.

Stack actors act on lagged policies, so the graphs and returns differ and are not compared;
what must agree is the cadence: exactly ``train.imitation_batches`` imitation batches and
``train.actors`` segments per PPO update, and the same number of updates within one.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dgmem.common.transport import free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

STEPS = 386           # 2 actors x (3 segments of 64 transitions + 1 observation): 3 updates
SETS = ["learner.nsteps=64", "learner.fc_sizes=[32,32]", "learner.gru_size=16",
        "train.imitation_batches=2", "train.seed=3"]
K1 = ["--set", "sim.envs_per_actor=1"]     # STEPS counts on one env per actor


def _run(args: list[str], timeout: float) -> None:
    cmd = [sys.executable, "-m", "dgmem.cli", *args]
    for s in SETS:
        cmd += ["--set", s]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]


def _log(run_dir: Path) -> list[dict]:
    return [json.loads(x) for x in (run_dir / "learner_log.jsonl").read_text().splitlines()]


def test_train_and_up_share_the_training_cadence(tmp_path):
    _run(["train", "--scene", "studio", "--steps", str(STEPS), "--actors", "2",
          "--run-dir", str(tmp_path / "train"), "--json", *K1], 300)
    port = free_port()
    _run(["up", "--actors", "2", "--steps", str(STEPS), "--run-dir", str(tmp_path / "up"),
          "--set", f"transport.router=tcp/127.0.0.1:{port}", *K1], 300)
    train, up = _log(tmp_path / "train"), _log(tmp_path / "up")
    assert len(train) == 3
    assert abs(len(up) - len(train)) <= 1, (train, up)
    assert all(r["segments"] == 2 for r in train + up), (train, up)
    # every update trains on exactly train.imitation_batches batches in both runs
    assert [r["imitation_batches"] for r in train] == [2] * len(train)
    # over Zenoh a group's imitation batches and its last segment travel on different keys:
    # a batch that lands after its update is trained on by a later one (the learner service
    # takes batches oldest first), so under load one update may find fewer than 2 waiting
    il = [r["imitation_batches"] for r in up]
    assert all(n <= 2 for n in il) and sum(n < 2 for n in il) <= 1, up
    assert sum(il) >= 2 * (len(up) - 1), up


def test_up_with_two_envs_per_actor_runs_its_quotas_exactly(tmp_path):
    """``dgmem up`` honours sim.envs_per_actor through the same ActorService: 2
    actors x 2 envs; the per-actor quotas add up to --steps exactly (the last step of an
    actor steps only the envs within its quota), and every update trains on train.actors
    segments whatever K is."""
    port = free_port()
    steps = 301
    _run(["up", "--actors", "2", "--steps", str(steps), "--run-dir", str(tmp_path / "up"),
          "--set", f"transport.router=tcp/127.0.0.1:{port}", "--set", "sim.envs_per_actor=2"],
         300)
    summary = json.loads((tmp_path / "up" / "summary.json").read_text())
    assert summary["env_steps"] == steps and summary["bad_messages"] == 0
    assert 0.0 <= summary["dropped_stale_fraction"] <= 1.0
    beats = [json.loads((tmp_path / "up" / "heartbeat" / f"actor{i}").read_text())
             for i in range(2)]
    assert sorted(b["counters"]["env_steps"] for b in beats) == [150, 151]
    rows = _log(tmp_path / "up")
    assert rows and all(r["segments"] == 2 for r in rows[:-1]), rows
