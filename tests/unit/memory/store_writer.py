"""A process that keeps writing a graph until it is killed (tests/unit/memory/test_store.py).

Usage: python -m tests.unit.memory.store_writer DB_PATH. Every 20 ms it prints
``<monotonic time> <nodes> <edges>``; the test kills it with SIGKILL mid-stream.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from dgmem.common.config import load_config
from dgmem.services.memory import DGMem, SqliteStore

DIM = 32


class _Features:
    name, dim = "writer-test", DIM

    def encode(self, images):  # pragma: no cover
        raise AssertionError


def main(path: str) -> None:
    cfg = load_config()
    mem = DGMem(cfg.memory, _Features(),
                store=SqliteStore(path, _Features.name, DIM, cfg.memory.commit_interval_s))
    rng = np.random.default_rng(0)
    x = 0.0
    last = 0.0
    while True:
        x += 0.4                                    # walk on: a new place every few steps
        f = rng.standard_normal(DIM).astype(np.float32)
        mem.observe(mem.check("w", f / np.linalg.norm(f), (x, 0.0, 0.0), 0))
        now = time.monotonic()
        if now - last > 0.02:
            print(f"{now:.4f} {mem.graph.n} {len(mem.graph.edges)}", flush=True)
            last = now
        time.sleep(0.002)


if __name__ == "__main__":
    main(sys.argv[1])
