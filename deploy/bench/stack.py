"""``dgmem bench stack``: end-to-end env steps/s of the stack against bare simulator loops.

For 1 and 2 actors: ``dgmem up`` on its own loopback port for ``seconds`` (the rate is taken
from the supervisor's progress samples after start-up, ``steady_steps_per_s``), and the same
number of bare simulator loops (a SimRobot stepping random actions, each in its own process)
for the same time, in the same run. With ``envs`` = K (``--envs-per-actor``, default
``sim.envs_per_actor``) each stack actor steps K robots (``sim.envs_per_actor = K``) and
each bare loop steps K robots in turn, so both run the same number of env instances.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from common.config import Config
from common.transport import free_port

BARE = r'''
import sys, time, numpy as np
from common.config import load_config
from services.actor.sim.world import make_robot
seconds, seed, envs = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
robots = [make_robot(load_config().sim, seed=seed + 100_003 * k) for k in range(envs)]
rng = np.random.default_rng(seed)
n, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < seconds:
    for r in robots:
        r.act(int(rng.choice(3, p=[0.6, 0.2, 0.2])))
    n += envs
print(n / (time.perf_counter() - t0))
'''


def _bare(n: int, seconds: float, envs: int = 1) -> float:
    procs = [subprocess.Popen([sys.executable, "-c", BARE, str(seconds), str(i), str(envs)],
                              stdout=subprocess.PIPE, text=True) for i in range(n)]
    return sum(float(p.communicate(timeout=seconds + 120)[0].strip().splitlines()[-1])
               for p in procs)


def _stack(n: int, seconds: float, sets: list[str]) -> float:
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="dgmem-bench-stack-") as d:
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "up", "--actors", str(n),
                                 "--steps", "0", "--run-dir", str(Path(d) / "run"),
                                 "--set", f"transport.router=tcp/127.0.0.1:{port}",
                                 "--set", f"transport.namespace=bench{port}", *sets],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            time.sleep(seconds + 8.0)          # start-up is excluded by the steady rate
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        summary = json.loads(out.strip().splitlines()[-1])
        return float(summary.get("steady_steps_per_s", summary["steps_per_s"]))


def run(cfg: Config, seconds: float, overrides: Sequence[str] = (),
        progress: Callable[[int, int], None] | None = None, envs: int | None = None
        ) -> dict[str, object]:
    """``overrides`` (``section.key=value``, the CLI's ``--set``) go to each stack run;
    ``envs``: robots per actor (default ``sim.envs_per_actor``); ``progress(done, total)`` is
    called between the four measurements."""
    envs = cfg.sim.envs_per_actor if envs is None else int(envs)
    sets = [x for s in overrides for x in ("--set", s)] + ["--set",
                                                           f"sim.envs_per_actor={envs}"]
    stack, raw = {}, {}
    for n in (1, 2):
        raw[str(n)] = round(_bare(n, seconds, envs), 1)
        if progress is not None:
            progress(2 * n - 1, 4)
        stack[str(n)] = round(_stack(n, seconds, sets), 1)
        if progress is not None:
            progress(2 * n, 4)
    return {"bench": "stack", "seconds": seconds, "envs_per_actor": envs,
            "steps_per_s": stack, "raw_steps_per_s": raw,
            "ratio": {k: round(stack[k] / raw[k], 3) for k in stack}}
