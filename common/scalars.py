"""TensorBoard scalars of a run: event files under ``<run_dir>/tensorboard/<writer>/``.

``tensorboard --logdir runs/`` then shows every run's curves; each writer has its own
directory (``learner``: losses, KL, entropy, value, policy lag, dropped stale steps, bad
messages by reason; ``train``: graph size, coverage, success, reward and its terms, steps/s
of ``dgmem train``; ``stack``: every process's metrics as ``dgmem up``'s supervisor receives
them), because TensorBoard reads one directory's event files one after another and would
miss points of two writers sharing one.

The writer is tensorboardX's (the event-file writer alone: no TensorFlow, no tensorboard
server; README, "Dependencies"), created on the first point, so a service that never
updates leaves no file. A value that is not a finite number is skipped, never written.
:func:`read_scalars` reads event files back (tests, scripts) with the protobuf classes
tensorboardX ships.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

TB_DIR = "tensorboard"


def tb_dir(run_dir: Path, writer: str) -> Path:
    """Where ``writer``'s event files of the run in ``run_dir`` go."""
    return Path(run_dir) / TB_DIR / writer


def _number(v: Any) -> float | None:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    try:                                   # numpy scalars
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


class Scalars:
    """One writer's scalars; :meth:`add` a mapping of tag -> value at a step."""

    def __init__(self, log_dir: Path, *, purge_step: int | None = None,
                 flush_secs: int = 5) -> None:
        """``purge_step``: a resumed run restarts at this step; TensorBoard hides the points
        the earlier writer left beyond it (the steps are redone)."""
        self.log_dir = Path(log_dir)
        self.purge_step = purge_step
        self.flush_secs = flush_secs
        self._w: Any = None
        self._closed = False

    def _writer(self) -> Any:
        if self._w is None:
            from tensorboardX import SummaryWriter
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self._w = SummaryWriter(str(self.log_dir), purge_step=self.purge_step,
                                    flush_secs=self.flush_secs, max_queue=1000)
        return self._w

    def add(self, values: Mapping[str, Any], step: int, prefix: str = "",
            wall_time: float | None = None) -> int:
        """Write each finite numeric value as ``prefix/tag``; returns how many were written."""
        if self._closed:
            return 0
        n = 0
        for tag, v in values.items():
            f = _number(v)
            if f is None:
                continue
            self._writer().add_scalar(f"{prefix}/{tag}" if prefix else tag, f, int(step),
                                      walltime=wall_time)
            n += 1
        return n

    def flush(self) -> None:
        if self._w is not None:
            try:
                self._w.flush()
            except OSError as exc:           # a full disk: curves are not worth a crash
                log.warning("TensorBoard scalars in %s not flushed: %s", self.log_dir, exc)

    def close(self) -> None:
        """Flush and close (idempotent); later points are ignored. A full disk loses the
        unwritten points (a warning), never the caller."""
        self._closed = True
        if self._w is not None:
            w, self._w = self._w, None
            try:
                w.close()
            except OSError as exc:
                log.warning("TensorBoard scalars in %s not all written: %s", self.log_dir, exc)


def read_scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the event files under ``log_dir`` (recursively): tag -> [(step,
    value)] in file order. Reads the TFRecord framing itself (length, CRCs unchecked) and
    parses each record with tensorboardX's ``Event`` protobuf."""
    from tensorboardX.proto.event_pb2 import Event
    out: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(log_dir).rglob("events.out.tfevents.*")):
        data = path.read_bytes()
        pos = 0
        while pos + 12 <= len(data):
            (length,) = struct.unpack_from("<Q", data, pos)
            start = pos + 12
            if start + length + 4 > len(data):
                break                       # a record still being written
            ev = Event.FromString(data[start:start + length])
            pos = start + length + 4
            for v in ev.summary.value:
                if v.HasField("simple_value"):
                    out.setdefault(v.tag, []).append((int(ev.step), float(v.simple_value)))
    return out
