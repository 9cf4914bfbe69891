#!/usr/bin/env python3
"""The policy GRU over segments with resets: the previous way (cut every sequence at the
union of all their resets: about one GRU call per step) against the packed stretches of
``PolicyNet._stretches``, forward + backward, alternating in one process.

    python deploy/research/ablations/gru_stretches.py > results/local_policy/gru_stretches.jsonl

"""
from __future__ import annotations

import json
import time

import torch

from dgmem.models.policy import build_policy

torch.set_num_threads(1)
torch.manual_seed(0)
net = build_policy(693, 3, [512, 256], 256, "cpu")

def old_forward(obs, goal, h0, starts):  # noqa: ANN001, ANN201 - the removed code
    x = net.fusion(torch.cat([obs, goal], dim=-1))
    B, T, _ = x.shape
    cuts = torch.nonzero(starts.any(dim=0)).flatten().tolist()
    bounds = sorted(set([0] + cuts)) + [T]
    h, outs = h0, []
    for a, b in zip(bounds[:-1], bounds[1:]):
        keep = (~starts[:, a]).to(x.dtype).unsqueeze(-1)
        out, hn = net.gru(x[:, a:b], (h * keep).unsqueeze(0).contiguous())
        h = hn[0]
        outs.append(out)
    y = torch.cat(outs, dim=1)
    return net.pi(y), net.v(y).squeeze(-1), h

rows = []
for B, T, every in ((2, 256, 8), (2, 256, 32), (8, 64, 8)):
    obs, goal, h0 = torch.randn(B, T, 693), torch.randn(B, T, 693), torch.zeros(B, 256)
    starts = torch.rand(B, T, generator=torch.Generator().manual_seed(1)) < 1 / every
    starts[:, 0] = True
    t = {"old": 0.0, "new": 0.0}
    for r in range(8):
        for name, f in (("old", old_forward), ("new", net.forward)):
            t0 = time.perf_counter()
            logits, v, _ = f(obs, goal, h0, starts)
            (logits.sum() + v.sum()).backward()
            net.zero_grad(set_to_none=True)
            if r:                         # the first round warms up
                t[name] += time.perf_counter() - t0
    row = {"segments": B, "nsteps": T, "reset_every": every,
           "old_ms_per_env_step": round(t["old"] / 7 / (B * T) * 1000, 4),
           "new_ms_per_env_step": round(t["new"] / 7 / (B * T) * 1000, 4)}
    row["new_over_old_time"] = round(row["new_ms_per_env_step"] / row["old_ms_per_env_step"], 3)
    rows.append(row)
    print(json.dumps(row))
