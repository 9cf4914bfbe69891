"""Returns and advantages for PPO (GAE, Schulman et al. 2016) over DGMem segments."""

from __future__ import annotations

import numpy as np

from dgmem.common.messages import Segment


def gae(seg: Segment, discount: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates and returns for one segment.

    A goal episode that ends by arrival is terminal (no bootstrap). One that the memory ends
    without arrival (time-out) is *truncated*: the value of the next observation under the old
    goal was never computed, so we bootstrap with the last step's own value (documented
    approximation; goal episodes last tens to hundreds of steps). A GRU reset alone
    (``starts``, e.g. a new subgoal within the same goal episode) does not cut the returns.
    """
    T = len(seg)
    adv = np.zeros(T, np.float32)
    last = 0.0
    for t in reversed(range(T)):
        if seg.dones[t]:                              # arrived: terminal
            next_v, boundary = 0.0, True
        elif seg.truncs[t]:                           # goal abandoned: truncated
            next_v, boundary = float(seg.values[t]), True
        else:
            next_v = float(seg.values[t + 1]) if t + 1 < T else float(seg.bootstrap)
            boundary = False
        delta = float(seg.rewards[t]) + discount * next_v - float(seg.values[t])
        last = delta + (0.0 if boundary else discount * lam * last)
        adv[t] = last
    return adv, adv + seg.values.astype(np.float32)
