"""Loading the one TOML configuration: defaults, profiles, the user's file, ``--set``.

Values have one home: ``common/default.toml`` (the paper's defaults), shipped beside
this package because every layer reads it. The section dataclasses (one module each, beside
their range checks) hold each field's type and a one-line doc; they carry no default values,
so a field can never disagree with the file. Loading starts from the default file, overlays
profiles (a command's own defaults, e.g. the GridWorld check's), then a user file, then
``--set section.key=value`` overrides, so what the user writes always wins. It collects
*every* error (types, ranges, unknown keys) before raising (Sample Factory's ``verify_cfg``
habit). Keys that moved between releases are still read, with one warning line each
(``RENAMED``), so old config files and old run directories keep loading.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import logging
import tomllib
import types
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar, Union, get_type_hints

from dgmem.common.config.evaluation import EvalConfig, RewardConfig
from dgmem.common.config.learning import CoachConfig, LearnerConfig, TrainConfig
from dgmem.common.config.memory import MemoryConfig
from dgmem.common.config.robot import RobotConfig
from dgmem.common.config.sim import GridWorldConfig, SimChange, SimConfig, change_problems
from dgmem.common.config.stack import StackConfig
from dgmem.common.config.transport import TransportConfig
from dgmem.common.errors import ConfigError

DEFAULT_CONFIG_PATH = Path(str(importlib.resources.files("dgmem.common") / "default.toml"))

C = TypeVar("C", bound="Config")


# Keys that moved: old dotted key -> its new home. A file using an old key loads as if it used
# the new one, with one warning line; giving both in one file is an error.
RENAMED: dict[str, str] = {
    "memory.beta": "learner.beta",      # β weighs the learner's imitation loss, not the graph
}


log = logging.getLogger("dgmem.common.config")    # one name for the whole package


@dataclass(frozen=True)
class Config:
    """The configuration of everything below the top floor; one section per concern.

    The top floor's own sections (:attr:`TOP_FLOOR`: ``[experiment]``, ``[live]``) live with
    the code that reads them and are declared by :class:`dgmem.ops.config.FullConfig`, which
    the commands load. This class reads past them: their keys are still checked against the
    default file's (a misspelt key is an error either way), their types and ranges only by the
    full config. A process below the top floor (a service started on a run's config) never
    reads them."""

    TOP_FLOOR: ClassVar[tuple[str, ...]] = ("experiment", "live")

    sim: SimConfig
    gridworld: GridWorldConfig
    memory: MemoryConfig
    learner: LearnerConfig
    coach: CoachConfig
    train: TrainConfig
    eval: EvalConfig
    reward: RewardConfig
    transport: TransportConfig
    robot: RobotConfig
    stack: StackConfig

    def __post_init__(self) -> None:
        # the section still answers cfg.memory.beta for callers not yet reading learner.beta
        object.__setattr__(self.memory, "_learner_beta", self.learner.beta)

    def to_dict(self) -> dict[str, Any]:
        """Plain data, as TOML holds it: a list item's unset optional field is left out
        (TOML has no null), so the dict saves and loads back to the same config."""
        return _drop_none(dataclasses.asdict(self))

    def problems(self) -> list[str]:
        """Range checks that types alone cannot express: every section's own
        (``problems()``), then those across sections; every problem found."""
        errs: list[str] = []
        for f in dataclasses.fields(self):
            errs += getattr(self, f.name).problems()
        envs = self.train.actors * self.sim.envs_per_actor
        if envs > self.memory.max_actors:   # else the memory would evict live envs round robin
            errs.append(f"train.actors x sim.envs_per_actor = {envs} envs > memory.max_actors = "
                        f"{self.memory.max_actors}: raise memory.max_actors (the memory keeps "
                        f"state for each env)")
        return errs


def _drop_none(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _drop_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_drop_none(x) for x in v]
    return v


def _section_types(schema: type) -> dict[str, type]:
    hints = get_type_hints(schema)
    return {f.name: hints[f.name] for f in dataclasses.fields(schema)}


def _check_value(section: str, key: str, value: Any, typ: Any) -> tuple[Any, str | None]:
    """Coerce/validate one value against its declared type; return (value, error)."""
    where = f"{section}.{key}"
    origin = getattr(typ, "__origin__", None)
    inner_type = _optional_of(typ)
    if inner_type is not None:                   # ``X | None``: only list items omit it
        return (None, None) if value is None else _check_value(section, key, value, inner_type)
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{where} must be a number, got {value!r}"
        return float(value), None
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return value, f"{where} must be an integer, got {value!r}"
        return value, None
    if typ is bool:
        if not isinstance(value, bool):
            return value, f"{where} must be true or false, got {value!r}"
        return value, None
    if typ is str:
        if not isinstance(value, str):
            return value, f"{where} must be a string, got {value!r}"
        return value, None
    if origin is list:
        if not isinstance(value, list):
            return value, f"{where} must be a list, got {value!r}"
        (inner,) = typ.__args__
        out = []
        for v in value:
            cv, err = _check_value(section, key, v, inner)
            if err:
                return value, err
            out.append(cv)
        return out, None
    return value, None


def _optional_of(typ: Any) -> Any:
    """``X`` when ``typ`` is ``X | None``, else None."""
    if isinstance(typ, types.UnionType) or getattr(typ, "__origin__", None) is Union:
        args = [a for a in typ.__args__ if a is not type(None)]
        if len(args) == 1 and len(typ.__args__) == 2:
            return args[0]
    return None


def _table_list_of(typ: Any) -> Any:
    """The dataclass ``X`` when ``typ`` is ``list[X]`` (a TOML list of tables, ``[[a.b]]``),
    else None."""
    if getattr(typ, "__origin__", None) is list:
        (inner,) = typ.__args__
        if dataclasses.is_dataclass(inner):
            return inner
    return None


def _build_items(cls: type, raw: Any, where: str, errors: list[str]) -> list[Any] | None:
    """A list of tables (``[[sim.changes]]``), every item checked as strictly as a section:
    unknown keys, missing fields (a field typed ``X | None`` may be left out: None), types.
    Errors name the item, ``sim.changes[2].at_step``; None when any item is bad."""
    if not isinstance(raw, list):
        errors.append(f"{where} must be a list of tables ([[{where}]]), got {raw!r}")
        return None
    hints = get_type_hints(cls)
    out: list[Any] = []
    ok = True
    for k, item in enumerate(raw):
        at = f"{where}[{k}]"
        if not isinstance(item, dict):
            errors.append(f"{at} must be a table, got {item!r}")
            ok = False
            continue
        unknown = sorted(set(item) - set(hints))
        if unknown:
            errors.append(f"{at}: unknown key {', '.join(unknown)} (known: "
                          f"{', '.join(f.name for f in dataclasses.fields(cls))})")
            ok = False
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name not in item:
                if _optional_of(hints[f.name]) is None:
                    errors.append(f"{at} lacks {f.name}")
                    ok = False
                values[f.name] = None
                continue
            value, err = _check_value(at, f.name, item[f.name], hints[f.name])
            if err:
                errors.append(err)
                ok = False
            values[f.name] = value
        if ok:
            out.append(cls(**values))
    return out if ok else None


def _merge(base: dict[str, Any], over: dict[str, Any], source: str, errors: list[str]) -> None:
    """Overlay ``over`` (one file, profile or ``--set``) on ``base``; a renamed key lands on its
    new home with one warning line, and giving it under both names is an error."""
    moved: dict[str, Any] = {}
    for section, values in over.items():
        if not isinstance(values, dict):
            errors.append(f"{source}: [{section}] must be a table")
            continue
        unknown_section = False
        for key, value in values.items():
            dotted = f"{section}.{key}"
            if dotted in RENAMED:
                moved[dotted] = value
            elif section not in base:
                unknown_section = True
            elif key not in base[section]:
                errors.append(f"{source}: unknown key {dotted}")
            elif isinstance(base[section][key], dict):       # a sub-table: [transport.tls]
                _merge_table(base[section][key], value, dotted, source, errors)
            else:
                base[section][key] = value
        if unknown_section:
            errors.append(f"{source}: unknown section [{section}]")
    for old, value in moved.items():
        new = RENAMED[old]
        sec, key = new.split(".", 1)
        given = over.get(sec)
        if isinstance(given, dict) and key in given:
            errors.append(f"{source}: {old} and {new} both given; {old} is the old name of "
                          f"{new}, keep only {new}")
            continue
        log.warning("%s: config key %s is deprecated, read as %s (rename it)", source, old, new)
        base[sec][key] = value


def _merge_table(base: dict[str, Any], over: Any, where: str, source: str,
                 errors: list[str]) -> None:
    """Overlay a sub-table (``[transport.tls]``) key by key, so a file giving one of its keys
    keeps the others."""
    if not isinstance(over, dict):
        errors.append(f"{source}: {where} must be a table ([{where}]), got {over!r}")
        return
    for key, value in over.items():
        if key not in base:
            errors.append(f"{source}: unknown key {where}.{key}")
        elif isinstance(base[key], dict):
            _merge_table(base[key], value, f"{where}.{key}", source, errors)
        else:
            base[key] = value


def _nested(key: str, value: Any) -> dict[str, Any]:
    """``tls.ca``, v -> {'tls': {'ca': v}}: a ``--set`` of a sub-table's key."""
    head, _, rest = key.partition(".")
    return {head: _nested(rest, value) if rest else value}


def _sub_table(typ: Any) -> bool:
    return dataclasses.is_dataclass(typ)


def _build(cls: type, raw: Any, where: str, errors: list[str]) -> Any:
    """One section (or sub-table) of ``cls`` from ``raw``, every field type-checked; None
    (errors appended) when a field is missing or of the wrong type."""
    if not isinstance(raw, dict):
        errors.append(f"{where} must be a table, got {raw!r}")
        return None
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    typed = True
    for f in dataclasses.fields(cls):
        if f.name not in raw:
            errors.append(f"config lacks {where}.{f.name}")
            typed = False
            continue
        if _sub_table(hints[f.name]):
            value = _build(hints[f.name], raw[f.name], f"{where}.{f.name}", errors)
            err = None if value is not None else "(reported)"
        elif _table_list_of(hints[f.name]) is not None:
            value = _build_items(_table_list_of(hints[f.name]), raw[f.name],
                                 f"{where}.{f.name}", errors)
            err = None if value is not None else "(reported)"
        else:
            value, err = _check_value(where, f.name, raw[f.name], hints[f.name])
            if err:
                errors.append(err)
        if err:
            typed = False
        values[f.name] = value
    return cls(**values) if typed else None


def _unknown_keys(cls: type, table: dict[str, Any], where: str) -> list[str]:
    """Keys of the default file that no field declares (recursively)."""
    hints = get_type_hints(cls)
    out = []
    for key, value in table.items():
        if key not in hints:
            out.append(f"default config has unknown key {where}.{key}")
        elif _sub_table(hints[key]) and isinstance(value, dict):
            out += _unknown_keys(hints[key], value, f"{where}.{key}")
    return out


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value``; the value is read as TOML, else kept as a plain string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"--set expects section.key=value, got {text!r}")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return section, key, value


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a directory") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None


def save_config(cfg: Config, path: str | Path) -> None:
    """Write the resolved config as TOML (saved with every run; loads back with load_config)."""
    import tomli_w
    Path(path).write_text(tomli_w.dumps(cfg.to_dict()))


def load_config(path: str | Path | None = None, overrides: Sequence[str] = (),
                profiles: Sequence[str | Path] = (), schema: type[Config] = Config) -> Config:
    """The default config, then each of ``profiles`` (a command's own defaults), then ``path``
    (the user's file), then ``overrides`` (``--set``); every error found, in one ConfigError.

    Profiles lie under the user's values: a key the user gives wins even when it equals the
    default. ``schema`` is the config class to build: :class:`Config` (below the top floor)
    or a subclass that declares more sections (:class:`dgmem.ops.config.FullConfig`)."""
    raw = _read_toml(DEFAULT_CONFIG_PATH)
    errors: list[str] = []
    types = _section_types(schema)
    for name in types:
        if name not in raw:
            errors.append(f"default config lacks section [{name}]")
            raw[name] = {}
    for name, table in raw.items():
        if name in types:
            errors += _unknown_keys(types[name], table, name)
        elif name not in Config.TOP_FLOOR:
            errors += [f"default config has unknown key {name}.{key}" for key in table]
    for profile in profiles:
        _merge(raw, _read_toml(Path(profile)), str(profile), errors)
    if path is not None:
        _merge(raw, _read_toml(Path(path)), str(path), errors)
    for text in overrides:
        section, key, value = parse_override(text)
        _merge(raw, {section: _nested(key, value)}, f"--set {text}", errors)
    sections: dict[str, Any] = {}
    for name, cls in types.items():
        built = _build(cls, raw[name], name, errors)
        if built is not None:  # a section of the right types gets its range checks anyway
            sections[name] = built
            errors += built.problems()
    if errors:
        raise ConfigError("; ".join(errors))
    return schema(**sections)


def load_changes(path: str | Path) -> list[SimChange]:
    """The ``[[sim.changes]]`` tables of a changes file (``--changes FILE``: the same tables a
    config file would hold, and nothing else), every item checked as :func:`load_config`
    checks them; one ConfigError with every problem otherwise."""
    raw = _read_toml(Path(path))
    errors: list[str] = []
    others = [f"{sec}.{key}" if isinstance(tab, dict) else sec
              for sec, tab in raw.items()
              for key in (tab if isinstance(tab, dict) else [""]) if f"{sec}.{key}" !=
              "sim.changes"]
    if others:
        errors.append(f"{path}: a changes file holds only [[sim.changes]] tables, got "
                      f"{', '.join(others)}")
    items = raw.get("sim", {}).get("changes", []) if isinstance(raw.get("sim"), dict) else []
    built = _build_items(SimChange, items, "sim.changes", errors)
    for k, ch in enumerate(built or []):
        errors += change_problems(f"sim.changes[{k}]", ch)
    if errors:
        raise ConfigError("; ".join(f"{path}: {e}" if not e.startswith(str(path)) else e
                                    for e in errors))
    return list(built or [])


@functools.lru_cache(maxsize=1)
def default_config() -> Config:
    """The default file's config, loaded once (for code built without a config in hand)."""
    return load_config()


def validate(cfg: Config) -> list[str]:
    """Range checks that types alone cannot express, of every section and across them
    (:meth:`Config.problems`); every problem found."""
    return cfg.problems()


def config_docs(cfg: Config) -> list[tuple[str, Any, str]]:
    """(dotted key, value, doc) for every field, for ``dgmem config``."""
    out: list[tuple[str, Any, str]] = []

    def walk(obj: Any, where: str) -> None:
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):        # a sub-table: its own keys
                walk(value, f"{where}.{f.name}")
            else:
                out.append((f"{where}.{f.name}", value, f.metadata.get("doc", "")))
    for sf in dataclasses.fields(cfg):
        walk(getattr(cfg, sf.name), sf.name)
    return out


def with_overrides(cfg: C, **sections: dict[str, Any]) -> C:
    """A copy of ``cfg`` with some fields replaced and range-checked, e.g.
    ``with_overrides(cfg, sim={'width': 96})``."""
    new = {}
    for sf in dataclasses.fields(cfg):
        sec = getattr(cfg, sf.name)
        new[sf.name] = dataclasses.replace(sec, **sections.get(sf.name, {}))
    out = type(cfg)(**new)
    errs = out.problems()
    if errs:
        raise ConfigError("; ".join(errs))
    return out


def without_house_changes(cfg: C) -> C:
    """``cfg`` with ``sim.changes`` emptied: what the memory and the learner run on. The change
    schedule is the simulator's alone; what they learn of a change they must learn from the
    robots' observations, so their processes drop it from the config they load and their
    services refuse a config that still has it (:func:`refuse_house_changes`)."""
    return with_overrides(cfg, sim={"changes": []}) if cfg.sim.changes else cfg


def refuse_house_changes(cfg: Config, who: str) -> None:
    """ValueError when ``cfg`` carries the house's change schedule: ``who`` must not see it."""
    if cfg.sim.changes:
        raise ValueError(f"the {who} must not know the house's change schedule "
                         f"(sim.changes): give it without_house_changes(cfg)")


def resolve_total_steps(cfg: Config, run_steps: int | None = None) -> int:
    """The environment steps over which the learning rate decays from ``learner.lr`` to
    ``learner.lr_final`` (paper, Implementation Details: 1e-4 -> 1e-5, linearly).

    ``learner.total_steps`` > 0 is taken as given. 0 means the run's own length: ``run_steps``
    when the caller knows it (``dgmem train --steps N``, ``dgmem up --steps N``), else
    ``train.steps``. A run of unknown length (both 0: a stack that runs until stopped) returns 0,
    and 0 means no schedule: the learning rate stays at ``learner.lr``."""
    if cfg.learner.total_steps > 0:
        return cfg.learner.total_steps
    steps = cfg.train.steps if run_steps is None else int(run_steps)
    return max(0, steps)


def learner_config(cfg: Config, run_steps: int | None = None) -> LearnerConfig:
    """``cfg.learner`` with ``total_steps`` resolved for a run of ``run_steps`` (see
    :func:`resolve_total_steps`): what the Learner is built from."""
    return dataclasses.replace(cfg.learner, total_steps=resolve_total_steps(cfg, run_steps),
                               max_policy_lag=policy_lag_bound(cfg))


def policy_lag_bound(cfg: Config) -> int:
    """The versions a rollout step may lag the learner before it is dropped:
    ``learner.max_policy_lag`` x ``sim.envs_per_actor``. The K envs of an actor step in
    lockstep and finish their segments in the same step, which the learner turns into K
    updates back to back (an update takes ``train.actors`` segments, whatever K is), so a
    step of the same age in actor steps is K times as many versions old; the bound keeps the
    age it allows in actor steps, not in versions (at K = 8 a bound of 4 versions
    dropped 0.48 of the steps)."""
    return int(cfg.learner.max_policy_lag) * max(1, int(cfg.sim.envs_per_actor))
