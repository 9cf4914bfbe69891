"""The ``[[sim.changes]]`` list of tables: every item checked, round trips, the changes file."""

import pytest

from dgmem.common.config import SimChange, load_changes, load_config, save_config
from dgmem.common.errors import ConfigError

CLOSE = '[[sim.changes]]\nat_step = 100\nkind = "close_door"\ntarget = "door:1"\n'
BLOCK = ('[[sim.changes]]\nat_step = 5\nkind = "block"\ntarget = "room:0"\n'
         'x = 1.0\ny = 2\nsize = [0.5, 0.5, 1.0]\n')


def _load(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return load_config(path)


def _errors(tmp_path, text) -> str:
    with pytest.raises(ConfigError) as exc:
        _load(tmp_path, text)
    return str(exc.value)


def test_the_default_house_is_static():
    assert load_config().sim.changes == []


def test_items_load_typed_with_unset_parameters_none(tmp_path):
    cfg = _load(tmp_path, CLOSE + BLOCK)
    assert cfg.sim.changes == [
        SimChange(100, "close_door", "door:1", None, None, None, None, None, None),
        SimChange(5, "block", "room:0", 1.0, 2.0, None, None, None, [0.5, 0.5, 1.0])]
    assert isinstance(cfg.sim.changes[1].y, float)           # an integer is coerced


def test_a_config_with_changes_saves_and_loads_back(tmp_path):
    cfg = _load(tmp_path, CLOSE + BLOCK)
    save_config(cfg, tmp_path / "saved.toml")
    assert load_config(tmp_path / "saved.toml") == cfg


@pytest.mark.parametrize("text, expected", [
    (CLOSE.replace("at_step", "at_stp"), "sim.changes[0]: unknown key at_stp"),
    (CLOSE.replace("at_step = 100", "at_step = 1.5"),
     "sim.changes[0].at_step must be an integer, got 1.5"),
    (CLOSE.replace('"close_door"', '"slam_door"'),
     "sim.changes[0].kind: unknown kind 'slam_door'"),
    (CLOSE.replace('"door:1"', '"furniture:1"'),
     "sim.changes[0].target: close_door takes a target like 'door:2'"),
    (CLOSE.replace("at_step = 100\n", ""), "sim.changes[0] lacks at_step"),
    (CLOSE + "x = 1.0\n", "sim.changes[0]: close_door door:1 does not use x"),
    (BLOCK.replace("size = [0.5, 0.5, 1.0]\n", ""), "block room:0 needs size"),
    (BLOCK.replace("[0.5, 0.5, 1.0]", "[0.5, 0.5]"), "sim.changes[0].size must be [sx, sy, sz]"),
    (BLOCK.replace("[0.5, 0.5, 1.0]", '["a"]'), "sim.changes[0].size must be a number"),
    (CLOSE.replace("100", "-1"), "sim.changes[0].at_step must be >= 0"),
    ("[sim]\nchanges = 3\n", "sim.changes must be a list of tables"),
    ("[sim]\nchanges = [3]\n", "sim.changes[0] must be a table, got 3"),
])
def test_every_bad_item_is_named(tmp_path, text, expected):
    assert expected in _errors(tmp_path, text)


def test_errors_of_several_items_are_all_reported(tmp_path):
    text = CLOSE.replace('"close_door"', '"slam"') + BLOCK.replace("at_step = 5", "at_step = -2")
    msg = _errors(tmp_path, text)
    assert "sim.changes[0].kind" in msg and "sim.changes[1].at_step must be >= 0" in msg


def test_a_new_doorway_needs_its_width_and_offset(tmp_path):
    text = '[[sim.changes]]\nat_step = 0\nkind = "open_door"\ntarget = "wall:0-1"\nwidth = 1.0\n'
    assert "open_door wall:0-1 needs offset" in _errors(tmp_path, text)
    cfg = _load(tmp_path, text + "offset = -0.5\n")
    assert (cfg.sim.changes[0].width, cfg.sim.changes[0].offset) == (1.0, -0.5)


def test_changes_and_a_user_scene_file_do_not_mix(tmp_path):
    msg = _errors(tmp_path, '[sim]\nscene_file = "flat.obj"\n' + CLOSE)
    assert "sim.changes need a preset house" in msg


def test_a_set_override_gives_changes_too():
    cfg = load_config(overrides=['sim.changes=[{at_step=3, kind="close_door", target="door:0"}]'])
    assert [(c.at_step, c.target) for c in cfg.sim.changes] == [(3, "door:0")]


def test_a_changes_file_holds_only_changes(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text(CLOSE)
    assert [c.kind for c in load_changes(good)] == ["close_door"]
    bad = tmp_path / "bad.toml"
    bad.write_text(CLOSE + "[train]\nsteps = 3\n")
    with pytest.raises(ConfigError, match="holds only \\[\\[sim.changes\\]\\] tables, got "
                                          "train.steps"):
        load_changes(bad)
    bad.write_text(CLOSE.replace("close_door", "slam"))
    with pytest.raises(ConfigError, match="unknown kind 'slam'"):
        load_changes(bad)
