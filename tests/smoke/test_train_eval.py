"""dgmem train / eval / gridworld as a user runs them, on tiny budgets."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.smoke.test_cli import assert_one_line_error, dgmem

# one env per actor: the budgets below count on one robot's segments (K > 1 runs give each env
# a share of --steps; those are run with sim.envs_per_actor=2 explicitly)
FAST = ["--set", "learner.nsteps=64", "--set", "learner.fc_sizes=[64, 64]",
        "--set", "learner.gru_size=32", "--set", "sim.envs_per_actor=1"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("run")
    res = dgmem("train", "--scene", "studio", "--steps", "400", "--run-dir", str(d), "--json",
                *FAST)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["env_steps"] == 400 and summary["nodes"] > 3 and summary["policy_version"] >= 2
    return d


def test_train_leaves_what_eval_needs_and_resumes(run_dir: Path):
    for name in ("config.toml", "graph.db", "policy.safetensors", "checkpoint.pt",
                 "summary.json", "train_log.jsonl"):
        assert (run_dir / name).is_file(), name
    v0 = json.loads((run_dir / "summary.json").read_text())["policy_version"]
    n0 = json.loads((run_dir / "summary.json").read_text())["nodes"]
    res = dgmem("train", "--scene", "studio", "--steps", "200", "--run-dir", str(run_dir),
                *FAST)
    assert res.returncode == 0, res.stderr
    assert "resumed from" in res.stdout
    s = json.loads(res.stdout.strip().splitlines()[-1])
    assert s["policy_version"] > v0          # versions continue from the checkpoint
    assert s["nodes"] >= n0                  # the graph was reopened, not rebuilt


def test_train_with_two_envs_per_actor_runs_end_to_end(tmp_path: Path):
    """2 actors x 2 envs: 4 robots, 4 tracks, and the update cadence per env step
    of one env per actor (each update trains on train.actors = 2 segments)."""
    res = dgmem("train", "--scene", "studio", "--steps", "520", "--run-dir", str(tmp_path),
                "--json", *FAST[:-2], "--set", "sim.envs_per_actor=2")
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout.strip().splitlines()[-1])
    assert s["env_steps"] == 520 and s["envs_per_actor"] == 2 and s["nodes"] > 3
    assert 0.0 <= s["dropped_stale_fraction"] <= 1.0
    rows = [json.loads(x) for x in (tmp_path / "learner_log.jsonl").read_text().splitlines()]
    # 130 steps per env, nsteps 64: 2 segments of each of 4 envs, 2 per update
    assert len(rows) == 4 and all(r["segments"] == 2 for r in rows)
    # a budget that 4 envs do not divide still ends on it exactly (as dgmem up's quotas)
    res = dgmem("train", "--scene", "studio", "--steps", "7", "--run-dir", str(tmp_path / "b"),
                "--json", *FAST[:-2], "--set", "sim.envs_per_actor=2")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1])["env_steps"] == 7


def test_eval_json_last_line(run_dir: Path):
    res = dgmem("eval", "--run-dir", str(run_dir), "--episodes", "2", "--json",
                "--set", "eval.max_steps=40")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for k in ("success", "spl", "dts", "episodes"):
        assert k in out
    assert out["episodes"] == 2 and 0 <= out["spl"] <= out["success"] <= 1
    assert out["dts"] > 0


def test_eval_bad_run_dirs(tmp_path: Path, run_dir: Path):
    assert_one_line_error(dgmem("eval", "--run-dir", str(tmp_path / "nope")), "not found")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_one_line_error(dgmem("eval", "--run-dir", str(empty)), "has no config.toml")
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("config.toml", "graph.db", "scene.txt"):
        (broken / name).write_bytes((run_dir / name).read_bytes())
    (broken / "policy.safetensors").write_bytes(b"not weights at all")
    assert_one_line_error(dgmem("eval", "--run-dir", str(broken)), "weights")


def test_eval_refuses_weights_of_another_shape(tmp_path: Path, run_dir: Path):
    other = tmp_path / "other"
    res = dgmem("train", "--scene", "studio", "--steps", "70", "--run-dir", str(other), "--json",
                "--set", "learner.nsteps=64", "--set", "learner.fc_sizes=[64, 64]",
                "--set", "learner.gru_size=16")
    assert res.returncode == 0, res.stderr
    (other / "policy.safetensors").write_bytes((run_dir / "policy.safetensors").read_bytes())
    assert_one_line_error(dgmem("eval", "--run-dir", str(other)), "has shape", "expects")


def test_the_edge_probe_walks_stored_edges_both_ways(run_dir: Path, tmp_path: Path):
    res = dgmem("eval", "--run-dir", str(run_dir), "--probe", "edges", "--probe-edges", "6",
                "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["undirected_edges"] == 6 and out["directed_trials"] == out["trials"] == 12
    assert out["moves"]["trials"] + out["turns"]["trials"] == 12
    assert sum(m["trials"] for m in out["by_length"].values()) == 12
    assert 0 <= out["arrived"] <= out["position"]["arrived"] <= 12
    lo, hi = out["arrival_ci95"]
    assert lo <= out["arrival_rate"] <= hi
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--probe", "legs"),
                          "unknown probe")
    # a graph without node truth (a real robot's) cannot be probed
    import sqlite3
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("config.toml", "graph.db", "scene.txt", "policy.safetensors"):
        (bare / name).write_bytes((run_dir / name).read_bytes())
    con = sqlite3.connect(bare / "graph.db")
    con.execute("DELETE FROM node_truth")
    con.commit()
    con.close()
    assert_one_line_error(dgmem("eval", "--run-dir", str(bare), "--probe", "edges"),
                          "no node truth")


def test_eval_goal_image_of_the_wrong_size(tmp_path: Path, run_dir: Path):
    png = tmp_path / "goal.png"
    cv2.imwrite(str(png), np.zeros((10, 20, 3), np.uint8))
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--goal-image", str(png)),
                          "goal image is 20x10")


def test_gridworld_check_json(tmp_path: Path):
    res = dgmem("gridworld", "--json", "--pairs", "40", "--out", str(tmp_path),
                "--set", "gridworld.budget=1200", *FAST)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for k in ("nodes", "success", "spl", "coverage_dgmem", "coverage_rnd"):
        assert k in out
    assert out["nodes"] > 5 and 0 < out["coverage_dgmem"] <= 1 and 0 < out["coverage_rnd"] <= 1
    assert (tmp_path / "visits_dgmem.png").is_file() and (tmp_path / "visits_rnd.png").is_file()


def test_an_episode_set_scores_the_same_episodes_as_its_seed(run_dir: Path, tmp_path: Path):
    f = tmp_path / "studio.json"
    res = dgmem("episodes", "--scene", "studio", "--episodes", "3", "--seed", "5",
                "--out", str(f))
    assert res.returncode == 0, res.stderr
    data = json.loads(f.read_text())
    assert data["version"] == 1 and data["scene"] == "studio" and len(data["episodes"]) == 3
    assert all(e["range"].endswith("m") and e["shortest"] > 0 for e in data["episodes"])
    runs = []
    for how in (["--seed", "5"], ["--episodes-file", str(f)]):
        r = dgmem("eval", "--run-dir", str(run_dir), "--episodes", "3", "--json",
                  "--set", "eval.max_steps=30", *how)
        assert r.returncode == 0, r.stderr
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    by_seed, by_file = runs
    assert by_file["episodes_file"] == str(f)
    for a, b in zip(by_seed["per_episode"], by_file["per_episode"]):
        assert a["start"] == b["start"] and a["goal"] == b["goal"]
        assert (a["success"], a["steps"], a["dts"]) == (b["success"], b["steps"], b["dts"])
    for k in ("success_ci95", "spl_ci95", "spl_over_successes"):
        assert k in by_file
    lo, hi = by_file["success_ci95"]
    assert lo <= by_file["success"] <= hi


def test_eval_refuses_a_foreign_or_malformed_episode_set(run_dir: Path, tmp_path: Path):
    other = tmp_path / "apartment.json"
    assert dgmem("episodes", "--scene", "apartment", "--episodes", "2", "--seed", "0",
                 "--out", str(other)).returncode == 0
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--episodes-file",
                                str(other)), "is for scene 'apartment'")
    mine = tmp_path / "studio.json"
    assert dgmem("episodes", "--scene", "studio", "--episodes", "2", "--seed", "0",
                 "--out", str(mine)).returncode == 0
    data = json.loads(mine.read_text())
    digest = data["scene_digest"]
    data["scene_digest"] = "0" * 64                     # made for another layout
    mine.write_text(json.dumps(data))
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--episodes-file",
                                str(mine)), "another layout")
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--episodes-file",
                                str(junk)), "is not JSON")
    data["scene_digest"] = digest
    data["episodes"][0]["start"] = [1e308, "x", 0]
    mine.write_text(json.dumps(data))
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--episodes-file",
                                str(mine)), "episode 0 start must be 3 finite numbers")
    assert_one_line_error(dgmem("episodes", "--scene", "studio", "--episodes", "0", "--seed",
                                "0", "--out", str(mine)), "--episodes must be >= 1")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert_one_line_error(dgmem("episodes", "--scene", "studio", "--episodes", "1", "--seed",
                                "0", "--out", str(blocker / "x.json")), "cannot write episode set")
    assert_one_line_error(dgmem("episodes", "--scene", "nowhere", "--seed", "0", "--out",
                                str(mine)), "unknown preset")


def test_train_eval_every_writes_a_learning_curve(tmp_path: Path):
    d = tmp_path / "curve"
    res = dgmem("train", "--scene", "studio", "--steps", "400", "--run-dir", str(d),
                "--eval-every", "200", "--set", "eval.curve_episodes=2",
                "--set", "eval.max_steps=30", *FAST)
    assert res.returncode == 0, res.stderr
    rows = [json.loads(x) for x in (d / "eval_curve.jsonl").read_text().splitlines()]
    assert [r["env_steps"] >= 200 for r in rows] == [True] * len(rows)
    assert len(rows) == 2 and rows[-1]["env_steps"] == 400     # every 200 steps, and the end
    for r in rows:
        assert r["episodes"] == 2 and 0 <= r["spl"] <= r["success"] <= 1 and r["dts"] >= 0
    assert rows[0]["episode_source"] == "studio.json"          # the shipped episode set
    assert "eval at step" in res.stdout
    # --total: --steps is the run's whole length; a resumed run trains what it lacks and
    # keeps counting from the run's start (its curve stays on the 200-step grid)
    res = dgmem("train", "--scene", "studio", "--steps", "800", "--total", "--run-dir", str(d),
                "--eval-every", "200", "--set", "eval.curve_episodes=2",
                "--set", "eval.max_steps=30", "--json", *FAST)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout.strip().splitlines()[-1])
    assert s["env_steps"] == 800 and 0 < s["resumed_at_steps"] <= 400   # the learner's count
    rows = [json.loads(x) for x in (d / "eval_curve.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows] == [200, 400, 600, 800]
    logged = [json.loads(x)["env_steps"] for x in (d / "train_log.jsonl").read_text().splitlines()]
    assert logged == sorted(logged) and logged[0] < 400 < logged[-1]   # one count, both calls
    assert_one_line_error(dgmem("train", "--scene", "studio", "--steps", "10", "--run-dir",
                                str(tmp_path / "x"), "--eval-every", "-5"), "--eval-every")
    assert_one_line_error(dgmem("train", "--scene", "gridworld", "--steps", "10", "--run-dir",
                                str(tmp_path / "y"), "--eval-every", "5"), "GridWorld")


def test_eval_in_a_changed_house_scores_its_own_episode_set_only(run_dir: Path, tmp_path: Path):
    """``dgmem eval --changes``: the studio with its door shut, scored on the changed house's
    episodes; either one without the other is refused in one line, exit 2."""
    changes = tmp_path / "shut.toml"
    changes.write_text('[[sim.changes]]\nat_step = 0\nkind = "close_door"\ntarget = "door:0"\n')
    plain, shut = tmp_path / "plain.json", tmp_path / "shut.json"
    for out, extra in ((plain, []), (shut, ["--changes", str(changes)])):
        res = dgmem("episodes", "--scene", "studio", "--episodes", "6", "--seed", "5",
                    "--out", str(out), *extra)
        assert res.returncode == 0, res.stderr
    kept = json.loads(shut.read_text())["episodes"]
    assert 0 < len(kept) <= 6
    r = dgmem("eval", "--run-dir", str(run_dir), "--episodes-file", str(shut), "--changes",
              str(changes), "--json", "--set", "eval.max_steps=30")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["house_changes"] == 1 and got["episodes"] == len(kept)
    for file, extra in ((shut, []), (plain, ["--changes", str(changes)])):
        bad = dgmem("eval", "--run-dir", str(run_dir), "--episodes-file", str(file), *extra)
        assert_one_line_error(bad, "scene digest differs")
    garbage = tmp_path / "garbage.toml"
    garbage.write_text('[[sim.changes]]\nat_step = -1\nkind = "melt"\ntarget = "door:0"\n')
    assert_one_line_error(dgmem("eval", "--run-dir", str(run_dir), "--changes", str(garbage)),
                          "sim.changes[0]")
