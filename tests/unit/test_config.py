"""The one TOML configuration: layering, every section's range checks, renamed keys."""

import dataclasses
import logging
import tomllib
from pathlib import Path

import pytest

import dgmem.common
from dgmem.common.config import (
    DEFAULT_CONFIG_PATH,
    RENAMED,
    Config,
    config_docs,
    learner_config,
    load_config,
    parse_override,
    policy_lag_bound,
    resolve_total_steps,
    save_config,
    validate,
    with_overrides,
)
from dgmem.common.errors import ConfigError
from dgmem.ops.config import FullConfig, load_full_config

ROOT = Path(__file__).resolve().parents[2]
OLD_RUN_CONFIG = ROOT / "tests" / "fixtures" / "v0_1_0" / "run" / "config.toml"


def test_defaults_load_and_every_field_is_documented():
    cfg = load_full_config()
    docs = config_docs(cfg)
    assert docs, "config has fields"
    assert all(doc for _, _, doc in docs), [k for k, _, d in docs if not d]
    assert cfg.sim.move_step == 0.25 and cfg.sim.turn_deg == 30.0   # paper §III-A
    assert cfg.gridworld.size * cfg.gridworld.size == 256           # paper §IV
    assert (cfg.learner.lr, cfg.learner.lr_final) == (1e-4, 1e-5)   # paper, Implementation
    assert cfg.learner.beta == 0.1                                  # paper §III-D, Eq. 8


def test_set_override_parses_toml_values():
    cfg = load_full_config(overrides=["sim.width=96", "sim.preset=villa", "sim.odom_noise_tau=0.2"])
    assert (cfg.sim.width, cfg.sim.preset, cfg.sim.odom_noise_tau) == (96, "villa", 0.2)


def test_user_file_overlays_defaults(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text("[sim]\nheight = 32\n")
    cfg = load_full_config(f)
    assert cfg.sim.height == 32 and cfg.sim.width == load_full_config().sim.width


def test_all_errors_are_collected_in_one_message(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text("[sim]\nwidth = 'big'\nnope = 1\n[bogus]\nx = 1\n"
                 "[eval]\ntop_k = 0\n[coach]\nstep_share = 2.0\n")
    with pytest.raises(ConfigError) as exc:
        load_full_config(f, ["learner.lr_final=1.0", "transport.queue_size=0"])
    msg = str(exc.value)
    assert "sim.width must be an integer" in msg
    assert "unknown key sim.nope" in msg
    assert "unknown section [bogus]" in msg
    # range errors of the well-typed sections come in the same message as the type errors
    assert "eval.top_k must be >= 1" in msg
    assert "coach.step_share must be in [0.0, 1.0]" in msg
    assert "learner.lr_final (1.0) must not exceed learner.lr" in msg
    assert "transport.queue_size must be >= 1" in msg
    assert "\n" not in msg


@pytest.mark.parametrize("text", ["not toml [", "[sim\n"])
def test_invalid_toml_is_a_config_error(tmp_path: Path, text: str):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_full_config(f)


def test_every_section_has_range_checks_beside_its_fields_and_the_defaults_pass():
    cfg = load_full_config()
    for f in dataclasses.fields(cfg):
        section = type(getattr(cfg, f.name))
        assert "problems" in vars(section), f"[{f.name}] has no range checks of its own"
    assert validate(cfg) == []


def test_the_top_floor_sections_live_on_the_top_floor():
    """[experiment] and [live] are declared by the top floor's FullConfig; the config below it
    reads past them (their keys still checked against the default file), and a run's saved
    config, written whole, loads below the top floor."""
    import dgmem.common.config as common_config
    assert {f.name for f in dataclasses.fields(Config)} == \
        {f.name for f in dataclasses.fields(FullConfig)} - set(Config.TOP_FLOOR)
    assert not hasattr(common_config, "ExperimentConfig") and not hasattr(common_config,
                                                                           "LiveConfig")
    assert type(FullConfig.__dataclass_fields__["live"].type) is str   # declared, not imported
    core = load_config(overrides=["live.port=70000"])        # not this config's to range-check
    assert not hasattr(core, "live")
    with pytest.raises(ConfigError, match="live.port must be in 0..65535"):
        load_full_config(overrides=["live.port=70000"])
    for loader in (load_config, load_full_config):
        with pytest.raises(ConfigError, match="unknown key live.nope"):
            loader(overrides=["live.nope=1"])
        with pytest.raises(ConfigError, match=r"unknown section \[liev\]"):
            loader(overrides=["liev.port=1"])


@pytest.mark.parametrize("override, needle", [
    ("sim.width=2", "sim.width must be in [8, 2048]"),
    ("sim.odom_noise_tau=-1", "sim.odom_noise_tau must be >= 0"),
    ("sim.renderer='opengl'", "sim.renderer must be one of 'tiny', 'egl'"),
    ("gridworld.size=7", "gridworld.size must be an even number >= 4"),
    ("gridworld.spawn=[1, 99]", "gridworld.spawn must be [row, col] inside the grid"),
    ("gridworld.cell_size=0", "gridworld.cell_size must be > 0"),
    ("gridworld.budget=0", "gridworld.budget must be >= 1"),
    ("memory.d_s=-2", "memory.d_s must be in [-1, 1]"),
    ("memory.detector_conf=1.5", "memory.detector_conf must be in [0, 1]"),
    ("learner.device='tpu'", "learner.device must be 'cpu', 'cuda' or 'cuda:N'"),
    ("learner.fc_sizes=[]", "learner.fc_sizes must be a non-empty list"),
    ("learner.clip=1.5", "learner.clip must be in (0, 1)"),
    ("learner.discount=0", "learner.discount must be in (0, 1]"),
    ("learner.gae_lambda=1.1", "learner.gae_lambda must be in [0.0, 1.0]"),
    ("learner.nsteps=0", "learner.nsteps must be >= 1"),
    ("learner.beta=-0.1", "learner.beta must be >= 0.0"),
    ("learner.total_steps=-5", "learner.total_steps must be >= 0"),
    ("learner.segment_wait_s=0", "learner.segment_wait_s must be > 0"),
    ("coach.hindsight_k=0", "coach.hindsight_k must be >= 1"),
    ("coach.step_demos=-1", "coach.step_demos must be >= 0"),
    ("train.actors=0", "train.actors must be >= 1"),
    ("train.steps=-1", "train.steps must be >= 0"),
    ("train.seed=-3", "train.seed must be >= 0"),
    ("eval.reach_cos=1.5", "eval.reach_cos must be in [-1.0, 1.0]"),
    ("eval.distance_bins=[3.0, 1.0]", "eval.distance_bins must be >= 2 increasing"),
    ("eval.loop_visits=0", "eval.loop_visits must be >= 1"),
    ("eval.local_margin=-0.1", "eval.local_margin must be in [0.0, 2.0]"),
    ("transport.namespace='a/b'", "transport.namespace must be 1-64 letters"),
    ("transport.router='localhost'", "transport.router must be a Zenoh endpoint"),
    ("transport.connect='10.0.0.2'", "transport.connect must be empty or a Zenoh endpoint"),
    ("transport.chunk_bytes=16777216", "transport.chunk_bytes (16777216) must be below"),
    ("transport.weights_dtype=bfloat16", "transport.weights_dtype must be one of"),
    ("transport.weights_window=0", "transport.weights_window must be >= 1"),
    ("memory.world_bound_m=0", "memory.world_bound_m must be in (0, 1e9]"),
    ("memory.max_pose_step_m=-1", "memory.max_pose_step_m must be in (0, 1e9]"),
    ("memory.max_image_pixels=0", "memory.max_image_pixels must be in [1, 2^28]"),
    ("robot.mode=ros1", "robot.mode must be one of"),
    ("live.port=70000", "live.port must be in 0..65535"),
    ("live.host='0.0.0.0'", "live.host must be a loopback address"),
    ("live.camera_hz=-1", "live.camera_hz must be >= 0"),
    ("live.snapshot_s=0", "live.snapshot_s must be > 0"),
    ("live.backlog=0", "live.backlog must be >= 1"),
])
def test_range_checks_of_every_section(override: str, needle: str):
    with pytest.raises(ConfigError) as exc:
        load_full_config(overrides=[override])
    assert needle in str(exc.value)


def test_valid_edge_values_pass():
    cfg = load_full_config(overrides=["transport.weights_dtype=float32", "learner.device='cuda:1'",
                                 "transport.connect='tcp/10.0.0.2:7447'", "train.steps=0",
                                 "coach.step_demos=0", "eval.shortcut_radius=0"])
    assert cfg.transport.weights_dtype == "float32" and cfg.learner.device == "cuda:1"


def test_with_overrides_checks_ranges_too(cfg):
    with pytest.raises(ConfigError, match="eval.top_k must be >= 1"):
        with_overrides(cfg, eval={"top_k": 0})
    assert with_overrides(cfg, eval={"top_k": 3}).eval.top_k == 3


def test_bad_override_syntax():
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("width=3")


def test_saved_config_loads_back_identical(tmp_path: Path):
    cfg = load_full_config(overrides=["learner.beta=0.3", "coach.hindsight_k=3"])
    save_config(cfg, tmp_path / "config.toml")
    assert load_full_config(tmp_path / "config.toml") == cfg
    core = load_config(tmp_path / "config.toml")             # a service on the run's config
    assert all(getattr(core, f.name) == getattr(cfg, f.name) for f in dataclasses.fields(core))


# -- the default file lives in common/ ------------------------------------------------------
def test_default_file_is_common_package_data():
    """common/ reads its default from its own package (not from a top-floor folder), and
    the wheel ships it there."""
    assert DEFAULT_CONFIG_PATH.is_file()
    assert DEFAULT_CONFIG_PATH.parent == Path(dgmem.common.__file__).resolve().parent
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data = pyproject["tool"]["setuptools"]["package-data"]
    assert DEFAULT_CONFIG_PATH.name in data["dgmem.common"]


# -- the learning-rate schedule's length ----------------------------------------------------
def test_total_steps_follows_the_run_by_default(cfg):
    """0 (the default) is the run's length: train.steps, or the length the command was given;
    a value > 0 is kept; a run until stopped has no schedule (0)."""
    assert cfg.learner.total_steps == 0
    assert resolve_total_steps(cfg) == cfg.train.steps
    assert resolve_total_steps(cfg, run_steps=400) == 400
    fixed = with_overrides(cfg, learner={"total_steps": 1_000_000})
    assert resolve_total_steps(fixed, run_steps=400) == 1_000_000
    assert resolve_total_steps(with_overrides(cfg, train={"steps": 0})) == 0
    assert learner_config(cfg, 400) == dataclasses.replace(
        cfg.learner, total_steps=400, max_policy_lag=policy_lag_bound(cfg))


def test_the_default_run_decays_the_learning_rate_to_lr_final(cfg):
    """paper: 1e-4 -> 1e-5 linearly over training; here over the run's train.steps."""
    from dgmem.services.learner.learner import Learner
    learner = Learner(learner_config(cfg), 8, 3, cfg.learner.beta, seed=0)
    learner.c.env_steps = cfg.train.steps // 2
    assert learner.lr_now() == pytest.approx((cfg.learner.lr + cfg.learner.lr_final) / 2)
    learner.c.env_steps = cfg.train.steps
    assert learner.lr_now() == pytest.approx(cfg.learner.lr_final)


def test_an_open_ended_run_keeps_the_learning_rate(cfg):
    from dgmem.services.learner.learner import Learner
    open_ended = with_overrides(cfg, train={"steps": 0})
    learner = Learner(learner_config(open_ended), 8, 3, cfg.learner.beta, seed=0)
    learner.c.env_steps = 5_000_000
    assert learner.lr_now() == pytest.approx(cfg.learner.lr)


# -- renamed keys ---------------------------------------------------------------------------
def _deprecations(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.name == "dgmem.common.config" and "deprecated" in r.getMessage()]


def test_a_run_directory_of_the_previous_release_loads_and_warns_once(caplog):
    with caplog.at_level(logging.WARNING, logger="dgmem.common.config"):
        cfg = load_full_config(OLD_RUN_CONFIG)
    assert cfg.learner.beta == 0.1 and cfg.learner.fc_sizes == [32, 32]
    assert cfg.learner.total_steps == 1_000_000          # what that run was trained with
    (line,) = _deprecations(caplog)
    assert "memory.beta" in line and "learner.beta" in line and "\n" not in line


def test_an_old_key_sets_the_new_one(tmp_path: Path, caplog):
    f = tmp_path / "old.toml"
    f.write_text("[memory]\nbeta = 0.3\n")
    with caplog.at_level(logging.WARNING, logger="dgmem.common.config"):
        cfg = load_full_config(f)
    assert cfg.learner.beta == 0.3
    assert len(_deprecations(caplog)) == 1
    with pytest.warns(DeprecationWarning, match="cfg.learner.beta"):
        assert cfg.memory.beta == 0.3      # code not yet reading learner.beta


def test_old_and_new_name_in_one_file_is_an_error(tmp_path: Path):
    f = tmp_path / "both.toml"
    f.write_text("[memory]\nbeta = 0.3\n[learner]\nbeta = 0.2\n")
    with pytest.raises(ConfigError, match="memory.beta and learner.beta both given"):
        load_full_config(f)


def test_renames_point_from_gone_keys_to_current_ones():
    current = {k for k, _, _ in config_docs(load_full_config())}
    for old, new in RENAMED.items():
        assert old not in current and new in current, (old, new)


# -- profiles -------------------------------------------------------------------------------
def test_a_profile_lies_under_the_users_values(tmp_path: Path):
    """A user's value wins over a profile even when it equals the default."""
    profile = tmp_path / "profile.toml"
    profile.write_text("[learner]\nlr = 3e-4\nil_every = 1\n")
    default_lr = load_full_config().learner.lr
    cfg = load_full_config(None, [f"learner.lr={default_lr}"], profiles=[profile])
    assert cfg.learner.lr == default_lr and cfg.learner.il_every == 1
    user = tmp_path / "user.toml"
    user.write_text("[learner]\nil_every = 2\n")
    cfg = load_full_config(user, [], profiles=[profile])
    assert (cfg.learner.lr, cfg.learner.il_every) == (3e-4, 2)


def test_a_profile_with_an_unknown_key_names_itself(tmp_path: Path):
    profile = tmp_path / "profile.toml"
    profile.write_text("[learner]\nlrr = 3e-4\n")
    with pytest.raises(ConfigError, match=r"profile\.toml: unknown key learner\.lrr"):
        load_full_config(profiles=[profile])
