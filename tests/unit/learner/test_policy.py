"""The policy network's paths agree with each other."""

from __future__ import annotations

import torch

from services.learner.policy import PolicyNet


def test_one_step_fast_path_equals_the_sequence_path():
    """forward with T == 1 (acting) skips the reset search; it must give the first step of
    the general path, resets included."""
    torch.manual_seed(0)
    net = PolicyNet(12, 3, (16, 8), 8)
    obs, goal, h0 = torch.randn(4, 1, 12), torch.randn(4, 1, 12), torch.randn(4, 8)
    starts = torch.tensor([[True], [False], [True], [False]])
    with torch.no_grad():
        one = net(obs, goal, h0, starts)
        two = net(obs.repeat(1, 2, 1), goal.repeat(1, 2, 1), h0,
                  torch.cat([starts, torch.zeros(4, 1, dtype=torch.bool)], 1))
    assert torch.allclose(one[0][:, 0], two[0][:, 0], atol=1e-6)
    assert torch.allclose(one[1][:, 0], two[1][:, 0], atol=1e-6)
    assert not torch.allclose(one[0][0], net(obs, goal, h0, None)[0][0])   # the reset mattered
