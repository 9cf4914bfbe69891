"""The small exception family of dgmem.

Every exception dgmem raises on purpose is a :class:`DgmemError` and carries the offending
value (or the log to read) in its message, so the CLI can print it as one line,
``dgmem: error: ...``, never a traceback (see ``dgmem.cli``).

Two kinds, told apart by the exit code, so that a script knows whether to change the command
or to look at what happened while it ran:

- exit 2: the command cannot be carried out as given: bad input or configuration
  (:class:`ConfigError`, :class:`SceneError`, :class:`InvalidInput`), and the environment it
  needs is not there: no Zenoh router to join, a port already taken (:class:`TransportError`),
  a stack that does not come up (:class:`StackError`). These are fixed before running again
  (another flag, another port, a look at a child's log).
- exit 1: a :class:`RuntimeFailure`: the command started as asked and then failed, e.g. a
  stack whose child kept crashing (``dgmem.ops.supervisor.StackFailed``).
"""


class DgmemError(Exception):
    """Base of every error dgmem raises on purpose (the CLI exits 2 unless it is a
    :class:`RuntimeFailure`)."""


class ConfigError(DgmemError):
    """A config file, a ``--set`` override or a parameter value is invalid."""


class SceneError(DgmemError):
    """A preset is unknown or a scene file does not load."""


class InvalidInput(DgmemError):
    """An action, image, pose or other input value is malformed."""


class TransportError(DgmemError):
    """Zenoh is not usable as configured: no router answers at an endpoint, a session does
    not open, a port to listen on is taken. Not a config error: the same config works once
    the router runs or the port is free."""


class StackError(DgmemError):
    """The stack could not be started: the router or a service did not come up (the message
    names the child's log)."""


class RuntimeFailure(DgmemError):
    """A command that started as asked failed while it ran; the CLI exits 1, not 2."""


class RobotUnavailable(DgmemError):
    """The robot cannot act now (no fresh camera or odometry, closed). Nothing was commanded
    beyond a stop; the actor logs it, waits (``wait_ready``) and tries again."""


class EStopped(RobotUnavailable):
    """An e-stop is latched; motion is refused until it is released (docs/robots.md)."""


class WeightsNotFound(ConfigError):
    """A model file (encoder weights, detector model) is missing or unreadable: fatal at
    start, as every config error is."""
