"""``dgmem bench live``: what the live Foxglove view costs the stack.

Four stacks of ``actors`` simulated actors, one after the other in the same run, each on its
own loopback ports for ``seconds`` of steady stepping (``dgmem up``'s ``steady_steps_per_s``,
start-up excluded):

- ``baseline``: ``dgmem up`` without ``--live``;
- ``no_viewer``: with ``--live``, no client connected;
- ``viewer``: with ``--live`` and a client (``dgmem.tools.live.client``) subscribed to every
  channel and reading (decoding) everything;
- ``stalled``: with ``--live`` and a client that subscribed to everything and then stopped
  reading (its outbox fills and drops).

Each is reported as steps/s (the median of ``rounds`` runs, taken in turn forwards and
backwards) and as a ratio to the baseline, with the CPU the view's process used over the
timed span (``view_cores``: 1.0 is one core busy) and the bench's own client
(``client_cores``), the router's (``router_cores``: it forwards every observation to the
view too while a viewer watches) and the whole stack's per env step (``cpu_ms_per_step``):
on a shared machine those vary less than the step rates. On a 2-core
machine the ratios carry the load of the view's own process and of the bench's client (both
share the cores with the actors), and of whatever else runs there: with other jobs on the
machine, two baseline runs have differed by half.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from dgmem.common.config import Config
from dgmem.common.transport import free_port

MODES = ("baseline", "no_viewer", "viewer", "stalled")
WARMUP_S = 8.0
"""Start-up of a stack (router, services, first weights) before the timed span."""


def _one(mode: str, actors: int, seconds: float, sets: list[str]) -> dict[str, Any]:
    port, ws = free_port(), free_port()
    live = [] if mode == "baseline" else ["--live", str(ws)]
    client = None
    with tempfile.TemporaryDirectory(prefix="dgmem-bench-live-") as d:
        proc = subprocess.Popen([sys.executable, "-P", "-m", "dgmem.cli", "up", "--actors",
                                 str(actors), "--steps", "0", "--run-dir", str(Path(d) / "run"),
                                 "--set", f"transport.router=tcp/127.0.0.1:{port}",
                                 "--set", f"transport.namespace=benchlive{port}", *live, *sets],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        received: dict[str, Any] = {}
        cpu: dict[str, float] = {}
        try:
            t0 = time.monotonic()
            if mode in ("viewer", "stalled"):
                client = _connect(f"ws://127.0.0.1:{ws}", stall=mode == "stalled", proc=proc)
            time.sleep(max(0.0, WARMUP_S - (time.monotonic() - t0)))
            # CPU of the stack's processes (the view's, the router's, all) and of this one
            # (the client's thread) over the span: cost figures that the load of other jobs
            # on the machine disturbs less than step rates
            kids = _pids(f"tcp/127.0.0.1:{port}")
            c0 = {p: _cpu(p) for p in kids}
            s0, w0 = time.process_time(), time.monotonic()
            time.sleep(seconds)
            c1 = {p: _cpu(p) for p in kids}
            s1, w1 = time.process_time(), time.monotonic()
            used = {p: (c1[p] or 0.0) - (c0[p] or 0.0) for p in kids
                    if c0[p] is not None and c1[p] is not None}
            span = w1 - w0
            cpu["stack_cores"] = round(sum(used.values()) / span, 3)
            for name, part in (("view_cores", "dgmem.tools.live"),
                               ("router_cores", "dgmem.ops.router")):
                mine = [u for p, u in used.items() if part in kids[p]]
                if mine:
                    cpu[name] = round(sum(mine) / span, 3)
            if client is not None:
                cpu["client_cores"] = round((s1 - s0) / span, 3)
            if client is not None:
                received = {"messages": sum(client.counts.values()), "bytes": client.bytes,
                            "topics": len(client.advertised())}
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=120)
        finally:
            if client is not None:
                client.close()
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        summary = json.loads(out.strip().splitlines()[-1])
        rate = float(summary.get("steady_steps_per_s", summary["steps_per_s"]))
        return {"steps_per_s": round(rate, 1), **({"client": received} if received else {}),
                **cpu}


def _pids(pattern: str) -> dict[int, str]:
    """pid -> command line of the processes whose command line holds ``pattern`` (the
    stack's: its supervisor and children all name its router's port)."""
    out = subprocess.run(["pgrep", "-af", pattern], capture_output=True, text=True).stdout
    found = {}
    for line in out.splitlines():
        pid, _, cmd = line.partition(" ")
        if pid.isdigit() and int(pid) != os.getpid() and "pgrep" not in cmd:
            found[int(pid)] = cmd
    return found


def _cpu(pid: int | None) -> float | None:
    """CPU seconds (user + system) a process has used, from /proc; None if unknown."""
    if pid is None:
        return None
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _connect(url: str, stall: bool, proc: subprocess.Popen) -> Any:
    """A reading or a stalled client, connected once the view advertises the actors'
    cameras (a stalled client subscribes once, to what exists when it connects)."""
    from dgmem.tools.live.client import FoxgloveClient
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and proc.poll() is None:
        probe = FoxgloveClient(url, want=lambda t: False)
        try:
            probe.wait_connected(1.0)
            while time.monotonic() < deadline and proc.poll() is None:
                if any(t.endswith("/camera") for t in probe.advertised()):
                    break
                time.sleep(0.1)
        except TimeoutError:
            continue
        finally:
            probe.close()
        c = FoxgloveClient(url, stall=stall)
        c.wait_connected(5.0)
        return c
    raise RuntimeError(f"the live view never advertised a camera at {url}")


def run(cfg: Config, seconds: float, actors: int = 2, rounds: int = 1,
        overrides: Sequence[str] = (),
        progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    """``rounds`` rounds of the four :data:`MODES`, in turn forwards and backwards (so a load
    that drifts during the run weighs on every mode alike); the median per mode, and its
    ratio to the baseline's median. ``overrides`` go to every stack."""
    sets = [x for s in overrides for x in ("--set", s)]
    runs: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    done = 0
    for r in range(rounds):
        for mode in (MODES if r % 2 == 0 else tuple(reversed(MODES))):
            runs[mode].append(_one(mode, actors, seconds, sets))
            done += 1
            if progress is not None:
                progress(done, rounds * len(MODES))
    rate = {m: round(statistics.median(x["steps_per_s"] for x in runs[m]), 1) for m in MODES}
    base = rate["baseline"] or 1e-9
    return {"bench": "live", "seconds": seconds, "actors": actors, "rounds": rounds,
            "steps_per_s": rate,
            "ratio": {m: round(rate[m] / base, 3) for m in MODES[1:]},
            "runs": {m: [x["steps_per_s"] for x in runs[m]] for m in MODES},
            **{k: {m: round(statistics.median(x[k] for x in runs[m]), 3) for m in MODES
                   if all(k in x for x in runs[m])}
               for k in ("stack_cores", "router_cores", "view_cores")},
            "cpu_ms_per_step": {m: round(1000 * statistics.median(
                x["stack_cores"] / max(1e-9, x["steps_per_s"]) for x in runs[m]), 3)
                for m in MODES if all("stack_cores" in x for x in runs[m])},
            "client_cores": {m: round(statistics.median(x["client_cores"] for x in runs[m]), 3)
                             for m in ("viewer", "stalled")
                             if all("client_cores" in x for x in runs[m])},
            "client": {m: runs[m][-1]["client"] for m in MODES if "client" in runs[m][-1]}}
