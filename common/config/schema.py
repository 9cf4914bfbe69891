"""What every section is built from: documented fields and range checks.

A section is a frozen dataclass whose fields carry a one-line doc (:func:`doc`, shown by
``dgmem config``) and no default value (values live in ``common/default.toml`` only),
and whose ``problems()`` method returns every range error of its values, each naming its
dotted key (:class:`Checks`). The loader (:mod:`dgmem.common.config.loading`) type-checks the
fields and asks each section for its problems.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import field
from typing import Any

MAX_ENVS = 64
"""Largest ``sim.envs_per_actor`` (``dgmem.common.messages.MAX_ENVS``: an obs_batch's entries)."""


def doc(text: str) -> Any:
    """A required field with a one-line docstring kept as metadata (shown by ``dgmem config``)."""
    return field(metadata={"doc": text})


# -- range checks ----------------------------------------------------------------------------
class Checks:
    """Collects the range errors of one section, each naming its dotted key and value."""

    def __init__(self, section: str, obj: Any) -> None:
        self.section, self.obj = section, obj
        self.errs: list[str] = []

    def fail(self, text: str) -> None:
        self.errs.append(text)

    def _each(self, names: tuple[str, ...], ok: Callable[[Any], bool], what: str) -> None:
        for name in names:
            v = getattr(self.obj, name)
            if not ok(v):
                self.errs.append(f"{self.section}.{name} must be {what}, got {v!r}")

    def positive(self, *names: str) -> None:
        self._each(names, lambda v: v > 0, "> 0")

    def at_least(self, low: float, *names: str) -> None:
        self._each(names, lambda v: v >= low, f">= {low}")

    def within(self, lo: float, hi: float, *names: str) -> None:
        self._each(names, lambda v: lo <= v <= hi, f"in [{lo}, {hi}]")

    def one_of(self, name: str, allowed: tuple[str, ...]) -> None:
        self._each((name,), lambda v: v in allowed,
                   "one of " + ", ".join(repr(a) for a in allowed))

    def nonempty(self, *names: str) -> None:
        self._each(names, lambda v: bool(str(v).strip()), "a non-empty string")
