"""The goal-conditioned policy pi(a | o, g) and value V(o, g) (paper, Implementation Details).

Frozen-encoder features of the observation and of the (sub)goal are concatenated, pass two
fully connected layers (512, 256), a GRU of 256 units, then an action head and a value head.
The GRU state is reset at the first step of every goal episode (``starts``), so one network
serves the endless training episode and the navigator's subgoal switches alike.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class PolicyNet(nn.Module):
    """pi_theta(a | o, g) and V(o, g) over frozen visual features."""

    def __init__(self, feature_dim: int, n_actions: int = 3,
                 fc_sizes: tuple[int, ...] | list[int] = (512, 256), gru_size: int = 256,
                 input_norm: bool = False) -> None:
        super().__init__()
        self.input_norm = bool(input_norm)
        self.feature_dim = int(feature_dim)
        self.n_actions = int(n_actions)
        self.gru_size = int(gru_size)
        layers: list[nn.Module] = []
        width = 2 * self.feature_dim
        for size in fc_sizes:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        self.fusion = nn.Sequential(*layers)
        self.gru = nn.GRU(width, self.gru_size, batch_first=True)
        self.pi = nn.Linear(self.gru_size, self.n_actions)
        self.v = nn.Linear(self.gru_size, 1)
        nn.init.orthogonal_(self.pi.weight, gain=0.01)   # near-uniform initial policy
        nn.init.zeros_(self.pi.bias)
        nn.init.orthogonal_(self.v.weight, gain=1.0)
        nn.init.zeros_(self.v.bias)

    def initial_state(self, batch: int = 1, device: torch.device | str = "cpu") -> torch.Tensor:
        return torch.zeros(batch, self.gru_size, device=device)

    def forward(self, obs: torch.Tensor, goal: torch.Tensor, h0: torch.Tensor,
                starts: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sequences: obs, goal [B, T, D]; h0 [B, H]; starts [B, T] bool (reset before step t).

        Returns logits [B, T, A], values [B, T] and the final state [B, H].
        """
        if self.input_norm:
            # the encoders' features are unit rows (|x| ~ 1/sqrt(D) each): standardise each
            # feature vector so the first layer sees inputs of unit scale (no learned weights,
            # so the state dict and the weights format are unchanged)
            obs = nn.functional.layer_norm(obs, obs.shape[-1:])
            goal = nn.functional.layer_norm(goal, goal.shape[-1:])
        x = self.fusion(torch.cat([obs, goal], dim=-1))
        B, T, _ = x.shape
        if T == 1:      # acting: one step, no search for reset stretches (~0.1 ms of 0.4)
            h = h0 if starts is None else h0 * (~starts[:, 0]).to(x.dtype).unsqueeze(-1)
            y, hn = self.gru(x, h.unsqueeze(0).contiguous())
            return self.pi(y), self.v(y).squeeze(-1), hn[0]
        if starts is None:
            return self._heads(*self.gru(x, h0.unsqueeze(0).contiguous()))
        y, h = self._stretches(x, h0, starts)
        return self.pi(y), self.v(y).squeeze(-1), h

    def _heads(self, y: torch.Tensor, hn: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.pi(y), self.v(y).squeeze(-1), hn[0]

    def _stretches(self, x: torch.Tensor, h0: torch.Tensor, starts: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """The GRU over every sequence's stretches between its own resets, all in one packed
        call: each stretch starts from zeros (a reset) or, the first, from the sequence's
        ``h0``. Resets come every few steps (subgoal changes) at different times in different
        sequences, so cutting all sequences at the union of their resets made about one GRU
        call per step; here the stretches are the batch and the steps run inside the GRU."""
        B, T, W = x.shape
        st = starts.detach().cpu().numpy().astype(bool)
        st[:, 0] = True                       # every sequence's first stretch starts at 0
        seq, first = np.nonzero(st)           # row-major: by sequence, then by time
        ends = np.empty_like(first)
        ends[:-1] = first[1:]
        last = np.r_[seq[1:] != seq[:-1], True]          # the last stretch of each sequence
        ends[last] = T
        lengths = ends - first
        S, longest = len(first), int(lengths.max())
        steps = np.arange(longest)
        flat = seq[:, None] * T + np.minimum(first[:, None] + steps, T - 1)    # [S, longest]
        valid = steps[None, :] < lengths[:, None]
        xs = x.reshape(B * T, W)[torch.from_numpy(flat.reshape(-1))].reshape(S, longest, W)
        h_init = torch.zeros(S, h0.shape[1], dtype=x.dtype, device=x.device)
        at0 = first == 0
        keep = (~starts[:, 0]).to(x.dtype).unsqueeze(-1)      # a reset at step 0 zeroes h0
        h_init[torch.from_numpy(np.nonzero(at0)[0])] = (h0 * keep)[torch.from_numpy(seq[at0])]
        packed = nn.utils.rnn.pack_padded_sequence(xs, torch.from_numpy(lengths),
                                                   batch_first=True, enforce_sorted=False)
        out, hn = self.gru(packed, h_init.unsqueeze(0))
        ys, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True, total_length=longest)
        sel = torch.from_numpy(valid.reshape(-1))
        y = torch.empty(B * T, ys.shape[-1], dtype=ys.dtype, device=ys.device)
        y[torch.from_numpy(flat.reshape(-1)[valid.reshape(-1)])] = ys.reshape(S * longest, -1)[sel]
        h = hn[0][torch.from_numpy(np.nonzero(last)[0])]          # sequences in order 0..B-1
        return y.reshape(B, T, -1), h

    @torch.inference_mode()
    def act(self, obs: torch.Tensor, goal: torch.Tensor, h: torch.Tensor,
            start: torch.Tensor | None = None, greedy: bool = False,
            generator: torch.Generator | None = None, explore_eps: float = 0.0
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One step for a batch: obs, goal [B, D]; returns action, log-prob, value, new state.

        ``explore_eps`` > 0 (sampling only) acts from (1 - eps) * pi + eps * uniform and
        returns that mixture's log-probability: the behaviour policy PPO's ratio divides by.
        A policy that imitation made confident then still explores."""
        st = None if start is None else start.view(-1, 1)
        logits, value, h2 = self.forward(obs.unsqueeze(1), goal.unsqueeze(1), h, st)
        logits, value = logits[:, 0], value[:, 0]
        probs = torch.softmax(logits, -1)
        if explore_eps > 0 and not greedy:
            probs = (1.0 - explore_eps) * probs + explore_eps / probs.shape[-1]
        if greedy:
            action = logits.argmax(-1)
        else:
            action = torch.multinomial(probs, 1, generator=generator)[:, 0]
        if explore_eps > 0 and not greedy:
            logp = torch.log(probs.gather(-1, action.unsqueeze(-1))[:, 0])
        else:
            logp = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1))[:, 0]
        return action, logp, value, h2


def build_policy(feature_dim: int, n_actions: int, fc_sizes, gru_size: int,
                 device: str = "cpu", input_norm: bool = False) -> PolicyNet:
    """A :class:`PolicyNet` on ``device``; ``cuda`` is refused clearly when unavailable."""
    if device.startswith("cuda") and not torch.cuda.is_available():
        from dgmem.common.errors import ConfigError
        raise ConfigError(f"learner.device={device!r} but CUDA is not available here")
    return PolicyNet(feature_dim, n_actions, tuple(fc_sizes), gru_size, input_norm).to(device)


def policy_for(lc, feature_dim: int, n_actions: int,  # noqa: ANN001 - a LearnerConfig
               device: str = "cpu") -> PolicyNet:
    """The policy network a ``[learner]`` config describes (``dgmem.common.config.LearnerConfig``):
    the one constructor of the actors', the learner's and the evaluators' networks, so that
    they never disagree on a shape or on ``input_norm``."""
    return build_policy(feature_dim, n_actions, lc.fc_sizes, lc.gru_size, device,
                        lc.input_norm)
