"""One typed configuration for the whole stack, read from TOML (``common/default.toml``).

One module per section, each section's fields beside its range checks (``problems()``):
:mod:`.sim` ([sim], [gridworld], [[sim.changes]]), :mod:`.memory`, :mod:`.learning`
([learner], [coach], [train]), :mod:`.evaluation` ([eval], [reward]), :mod:`.transport`,
:mod:`.robot`, :mod:`.stack`; :mod:`.schema` holds what they are built from and
:mod:`.loading` the loader and :class:`Config`. The top floor's own sections ([experiment],
[live]) live with the code that reads them, gathered by :class:`dgmem.ops.config.FullConfig`.
"""

from dgmem.common.config.evaluation import EvalConfig, RewardConfig
from dgmem.common.config.learning import CoachConfig, LearnerConfig, TrainConfig
from dgmem.common.config.loading import (
    DEFAULT_CONFIG_PATH,
    RENAMED,
    Config,
    config_docs,
    default_config,
    learner_config,
    load_changes,
    load_config,
    parse_override,
    policy_lag_bound,
    refuse_house_changes,
    resolve_total_steps,
    save_config,
    validate,
    with_overrides,
    without_house_changes,
)
from dgmem.common.config.memory import MemoryConfig
from dgmem.common.config.robot import RobotConfig
from dgmem.common.config.schema import MAX_ENVS, Checks, doc
from dgmem.common.config.sim import GridWorldConfig, SimChange, SimConfig
from dgmem.common.config.stack import StackConfig
from dgmem.common.config.transport import AclConfig, AuthConfig, TlsConfig, TransportConfig

__all__ = ["DEFAULT_CONFIG_PATH", "MAX_ENVS", "RENAMED", "AclConfig", "AuthConfig", "Checks",
           "CoachConfig", "Config", "EvalConfig", "GridWorldConfig", "LearnerConfig",
           "MemoryConfig", "RewardConfig", "RobotConfig", "SimChange", "SimConfig",
           "StackConfig", "TlsConfig", "TrainConfig", "TransportConfig", "config_docs",
           "default_config", "doc", "learner_config", "load_changes", "load_config",
           "parse_override", "policy_lag_bound", "refuse_house_changes", "resolve_total_steps",
           "save_config", "validate", "with_overrides", "without_house_changes"]
