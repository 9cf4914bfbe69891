"""``dgmem scene targets|show --changes`` and ``dgmem episodes --changes``, run in-process, and
the changed house's episode sets and digest."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from dgmem.cli import main
from dgmem.common.config import load_changes
from dgmem.common.errors import InvalidInput
from dgmem.navigation.episodes import load_episode_set
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.world import make_robot
from tests.conftest import sim_cfg
from tests.unit.sim.test_changes import free_offset

CLOSE = '[[sim.changes]]\nat_step = 10\nkind = "close_door"\ntarget = "door:0"\n'


def one_line_exit_2(capsys, argv, *needles) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for n in needles:
        assert n in err[0], err[0]


@pytest.fixture
def opening(cfg, tmp_path) -> Path:
    """A changes file opening a new doorway in the studio's one shared wall."""
    r = make_robot(sim_cfg(cfg, width=8, height=8, preset="studio").sim)
    try:
        off = free_offset(r, 0, 1)[0]
    finally:
        r.close()
    path = tmp_path / "opening.toml"
    path.write_text('[[sim.changes]]\nat_step = 0\nkind = "open_door"\ntarget = "wall:0-1"\n'
                    f"width = 1.0\noffset = {off}\n")
    return path


def test_targets_lists_doors_walls_rooms_furniture_and_models(capsys, tmp_path):
    assert main(["scene", "targets", "studio"]) == 0
    ids = [line.split("\t")[0] for line in capsys.readouterr().out.splitlines()]
    assert ids[:2] == ["door:0", "wall:0-1"] and "room:1" in ids
    assert "furniture:0" in ids and "model:sofa" in ids
    changes = tmp_path / "c.toml"
    changes.write_text(CLOSE)
    assert main(["scene", "targets", "studio", "--changes", str(changes)]) == 0
    assert "closed" in capsys.readouterr().out.splitlines()[0]


def test_show_draws_the_house_before_and_after(capsys, tmp_path):
    changes = tmp_path / "c.toml"
    changes.write_text(CLOSE)
    out = tmp_path / "show"
    assert main(["scene", "show", "studio", "--changes", str(changes), "--out", str(out),
                 "--views", "2"]) == 0
    before, after = cv2.imread(str(out / "map.png")), cv2.imread(str(out / "map_after.png"))
    assert before.shape == after.shape and not np.array_equal(before, after)
    assert (out / "views_after.png").exists()


def test_a_bad_change_is_one_line_exit_2_and_writes_nothing(cfg, capsys, tmp_path):
    changes = tmp_path / "c.toml"
    changes.write_text(CLOSE.replace("door:0", "door:4"))
    out = tmp_path / "show"
    one_line_exit_2(capsys, ["scene", "show", "studio", "--changes", str(changes), "--out",
                             str(out)], "sim.changes[0]: unknown target 'door:4'")
    assert not out.exists()
    changes.write_text(CLOSE.replace("close_door", "slam"))
    one_line_exit_2(capsys, ["episodes", "--scene", "studio", "--seed", "1", "--changes",
                             str(changes), "--out", str(tmp_path / "e.json")], "unknown kind")
    changes.write_text(CLOSE + '[[sim.changes]]\nat_step = 0\nkind = "block"\ntarget = '
                       '"room:0"\nx = 5.4\ny = 2.0\nsize = [0.4, 0.4, 1.0]\n')
    r = make_robot(sim_cfg(cfg, width=8, height=8, preset="studio").sim)
    spawn = r.x, r.y
    r.close()
    changes.write_text(changes.read_text().replace("x = 5.4", f"x = {spawn[0]}")
                       .replace("y = 2.0", f"y = {spawn[1]}"))
    one_line_exit_2(capsys, ["scene", "targets", "studio", "--changes", str(changes)],
                    "would put an object on the robot", "(its start pose)")


def test_the_changed_set_keeps_the_pairs_and_lists_the_cut_ones_apart(cfg, capsys, tmp_path):
    changes = tmp_path / "c.toml"
    changes.write_text(CLOSE)
    plain, changed = tmp_path / "plain.json", tmp_path / "changed.json"
    base = ["episodes", "--scene", "studio", "--seed", "3", "--episodes", "30"]
    assert main([*base, "--out", str(plain)]) == 0
    assert main([*base, "--changes", str(changes), "--out", str(changed)]) == 0
    p, c = json.loads(plain.read_text()), json.loads(changed.read_text())
    assert len(c["episodes"]) + len(c["unreachable"]) == 30
    assert c["unreachable"], "closing the studio's only door cuts some pairs"
    for e in c["episodes"]:
        assert e["start"] == p["episodes"][e["index"]]["start"]
        assert e["shortest_before"] == p["episodes"][e["index"]]["shortest"]
    assert c["scene_digest"] != p["scene_digest"]
    assert c["changes"] == [{"at_step": 10, "kind": "close_door", "target": "door:0"}]
    # the file loads against the changed house, and only with its changes
    r = make_robot(sim_cfg(cfg, width=8, height=8, preset="studio").sim)
    try:
        for ch in load_changes(changes):
            r.apply_change(ch)
        gt = GroundTruth(r.scene, cfg.sim.occupancy_res, cfg.sim.robot_radius,
                         cfg.sim.robot_height)
        load_episode_set(changed, gt, "studio", load_changes(changes))
        with pytest.raises(InvalidInput, match="scene digest differs"):
            load_episode_set(changed, gt, "studio")
    finally:
        r.close()


def test_the_dedicated_set_runs_through_the_new_doorway(capsys, tmp_path, opening):
    out = tmp_path / "through.json"
    assert main(["episodes", "--scene", "studio", "--seed", "2", "--changes", str(opening),
                 "--through-opening", "50", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["selection"] == "through_opening" and len(data["episodes"]) == 50
    for e in data["episodes"]:
        walled = e["shortest_walled"]
        assert walled is None or walled > e["shortest"] + 0.1
    assert any(e["shortest_walled"] is not None and
               e["shortest_walled"] - e["shortest"] > 1.0 for e in data["episodes"])
    assert all(math.isfinite(e["shortest"]) for e in data["episodes"])


def test_the_dedicated_set_needs_a_new_doorway(capsys, tmp_path):
    changes = tmp_path / "c.toml"
    changes.write_text(CLOSE)
    one_line_exit_2(capsys, ["episodes", "--scene", "studio", "--seed", "1", "--changes",
                             str(changes), "--through-opening", "5", "--out",
                             str(tmp_path / "e.json")], "open no new doorway")
    one_line_exit_2(capsys, ["episodes", "--scene", "studio", "--seed", "1",
                             "--through-opening", "5", "--out", str(tmp_path / "e.json")],
                    "--through-opening N needs --changes FILE")
