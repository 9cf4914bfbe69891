"""One ``dgmem up`` from start to summary: check the endpoint, start the children in order
(:mod:`.startup`), supervise them (restarts by :mod:`.restart`, the status line of
:mod:`.status`), stop them in order (:mod:`.shutdown`), and write the summary and plots
(:mod:`.summary`)."""

from __future__ import annotations

import logging
import signal
import sys
import time

import zenoh

from dgmem.common import keys
from dgmem.common.config import save_config
from dgmem.common.transport import local_endpoint, open_client
from dgmem.ops.config import FullConfig
from dgmem.ops.stack_scalars import StackScalars
from dgmem.ops.supervisor.children import Child, build_children, by_kind
from dgmem.ops.supervisor.options import UpOptions
from dgmem.ops.supervisor.progress import Progress
from dgmem.ops.supervisor.restart import Restarter, StackFailed
from dgmem.ops.supervisor.shutdown import stop_all, stop_in_order
from dgmem.ops.supervisor.startup import (
    check_identities,
    resolve_endpoint,
    start_actors,
    start_router,
    start_services,
)
from dgmem.ops.supervisor.status import StatusLine
from dgmem.ops.supervisor.summary import write_outputs

log = logging.getLogger("dgmem.up")

TICK_S = 0.1
FINAL_METRICS_S = 0.3
"""After the ordered stop, how long to let the last metrics (the learner's and memory's
final values) arrive before the summary."""


class _Stop:
    """Set by SIGINT/SIGTERM (and by giving up); the loops check it between ticks."""

    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, *_: object) -> None:
        self.requested = True

    def __call__(self) -> bool:
        return self.requested


def up(cfg: FullConfig, opts: UpOptions) -> dict[str, object]:
    """Run the stack until ``opts.steps`` env steps (0: until Ctrl-C or SIGTERM) and return
    the summary (also in ``run_dir/summary.json``).

    Raises :class:`~dgmem.common.errors.TransportError` (no router to join, port taken) or
    :class:`~dgmem.common.errors.StackError` (a child did not come up) before supervising, and
    :class:`StackFailed` after the stack was stopped because a child kept crashing (the
    summary is written first). Every child is stopped whatever happens."""
    run_dir = opts.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    endpoint, roles = resolve_endpoint(cfg, opts)
    save_config(cfg, run_dir / "config.toml")
    kids = build_children(cfg, opts, endpoint, roles)
    check_identities(cfg, kids, roles)
    stop = _Stop()
    stop_wait = cfg.stack.stop_deadline_s + cfg.stack.stop_kill_grace_s
    progress = Progress(own=frozenset(k.name for k in kids if k.role == "actor"),
                        max_step_rate=cfg.stack.max_actor_step_rate,
                        max_senders=cfg.stack.max_metrics_senders)
    restarter = Restarter(heartbeat_deadline_s=cfg.stack.heartbeat_deadline_s)
    t0 = time.time()
    status = StatusLine(t0, total=opts.steps)
    scalars = StackScalars(run_dir)             # TensorBoard: tensorboard/stack/
    failed: str | None = None
    try:
        groups = by_kind(kids)
        start_router(groups["router"], endpoint)
        ns = cfg.transport.namespace
        with open_client(cfg.transport, local_endpoint(endpoint),
                         identity="supervisor") as session:
            metrics = session.declare_subscriber(keys.metrics_all(ns),
                                                 zenoh.handlers.FifoChannel(4096))
            alive = session.liveliness().declare_subscriber(
                keys.alive_all(ns), zenoh.handlers.FifoChannel(1024), history=True)
            start_services(groups["recorder"] + groups["live"] + groups["memory"]
                           + groups["learner"], kids,
                           alive, roles, stop)
            start_actors(groups["actor"])
            if opts.live is not None:
                where = (f"ws://{cfg.live.host}:{opts.live}" if opts.live
                         else f"a free port (see {run_dir / 'logs' / 'live.log'})")
                print(f"live view on {where}: in Foxglove, Open connection -> Foxglove "
                      f"WebSocket; layout deploy/tools/live/foxglove_layout.json", file=sys.stderr,
                      flush=True)
            failed = _supervise(kids, metrics, alive, progress, restarter, status, stop,
                                opts.steps, scalars)
            status.close()
            stop_in_order(groups, stop_wait)
            time.sleep(FINAL_METRICS_S)
            progress.drain(metrics)
            take_verified_counts(kids, progress)
            scalars.update(progress, time.time(), restarter.restarts, force=True)
    finally:
        stop_all(kids, stop_wait)
        scalars.close()
    summary = write_outputs(run_dir, progress, restarter.restarts, time.time() - t0,
                            stop_counts(kids))
    if failed:
        raise StackFailed(failed)
    return summary


def _supervise(kids: list[Child], metrics: zenoh.Subscriber, alive: zenoh.Subscriber,
               progress: Progress, restarter: Restarter, status: StatusLine, stop: _Stop,
               max_steps: int, scalars: StackScalars | None = None) -> str | None:
    """Tick until stopped or ``max_steps`` env steps: take metrics, log who left the
    network, restart exited children, show the status line. Returns the give-up message
    when a child failed too often."""
    live: set[str] = set()
    failed: str | None = None
    while not stop():
        progress.drain(metrics)
        take_verified_counts(kids, progress)
        _track_liveliness(alive, live)
        now = time.time()
        gave_up = restarter.tend(kids, now)
        if gave_up:
            failed = gave_up
            stop.requested = True
        status.update(progress, now, restarter.restarts)
        if scalars is not None:
            scalars.update(progress, now, restarter.restarts)
        if max_steps and progress.env_steps() >= max_steps:
            break
        quotas = [k for k in kids if k.quota]
        if quotas and all(k.done for k in quotas):
            progress.drain(metrics)              # their final metrics
            take_verified_counts(kids, progress)
            break
        time.sleep(TICK_S)
    return failed


def stop_counts(kids: list[Child]) -> dict[str, int]:
    """How many stops missed their deadline: children the supervisor killed with SIGKILL,
    and children their own deadline ended (the summary's ``stop_kills`` / ``stop_overruns``)."""
    return {"stop_kills": sum(k.stop_kills for k in kids),
            "stop_overruns": sum(k.stop_overruns for k in kids)}


def take_verified_counts(kids: list[Child], progress: Progress) -> None:
    """The env steps of this supervisor's own actors, from their heartbeat files (what ends
    the run; a metrics message claiming steps for them is not trusted)."""
    for k in kids:
        if k.role == "actor":
            steps = k.counters().get("env_steps")
            if steps is not None:
                progress.verified(k.name, steps)


def _track_liveliness(alive: zenoh.Subscriber, live: set[str]) -> None:
    """Keep ``live`` (liveliness keys seen) current; log each token that went away."""
    ev = alive.try_recv()
    while ev is not None:
        who = str(ev.key_expr)
        if ev.kind == zenoh.SampleKind.PUT:
            live.add(who)
        elif who in live:
            live.discard(who)
            log.info("gone from the network: %s", who)
        ev = alive.try_recv()
