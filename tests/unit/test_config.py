from pathlib import Path

import pytest

from common.config import DEFAULT_CONFIG_PATH, config_docs, load_config, parse_override
from common.errors import ConfigError


def test_defaults_load_and_every_field_is_documented():
    cfg = load_config()
    docs = config_docs(cfg)
    assert docs, "config has fields"
    assert all(doc for _, _, doc in docs), [k for k, _, d in docs if not d]
    assert cfg.sim.move_step == 0.25 and cfg.sim.turn_deg == 30.0   # paper §III-A
    assert cfg.gridworld.size * cfg.gridworld.size == 256           # paper §IV


def test_set_override_parses_toml_values():
    cfg = load_config(overrides=["sim.width=96", "sim.preset=villa", "sim.odom_noise_tau=0.2"])
    assert (cfg.sim.width, cfg.sim.preset, cfg.sim.odom_noise_tau) == (96, "villa", 0.2)


def test_user_file_overlays_defaults(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text("[sim]\nheight = 32\n")
    cfg = load_config(f)
    assert cfg.sim.height == 32 and cfg.sim.width == load_config().sim.width


def test_all_errors_are_collected_in_one_message(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text("[sim]\nwidth = 'big'\nnope = 1\n[bogus]\nx = 1\n")
    with pytest.raises(ConfigError) as exc:
        load_config(f)
    msg = str(exc.value)
    assert "sim.width must be an integer" in msg
    assert "unknown key sim.nope" in msg
    assert "unknown section [bogus]" in msg


@pytest.mark.parametrize("text", ["not toml [", "[sim\n"])
def test_invalid_toml_is_a_config_error(tmp_path: Path, text: str):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(f)


def test_range_checks():
    with pytest.raises(ConfigError, match="sim.width must be in"):
        load_config(overrides=["sim.width=2"])
    with pytest.raises(ConfigError, match="odom_noise_tau"):
        load_config(overrides=["sim.odom_noise_tau=-1"])
    with pytest.raises(ConfigError, match="transport.weights_dtype must be"):
        load_config(overrides=["transport.weights_dtype=bfloat16"])
    assert load_config(overrides=["transport.weights_dtype=float32"]).transport.weights_dtype \
        == "float32"


def test_bad_override_syntax():
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("width=3")


def test_default_file_is_packaged_beside_deploy():
    assert DEFAULT_CONFIG_PATH.is_file()
