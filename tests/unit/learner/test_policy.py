"""The policy network's paths agree with each other."""

from __future__ import annotations

import torch

from dgmem.models.policy import PolicyNet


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


def test_explore_eps_mixes_in_uniform_actions_and_reports_the_mixtures_logp():
    import math

    net = PolicyNet(12, 3, (16, 8), 8)
    with torch.no_grad():
        net.pi.bias.copy_(torch.tensor([20.0, 0.0, 0.0]))        # always action 0
    obs, goal = torch.randn(4000, 12), torch.randn(4000, 12)
    gen = torch.Generator().manual_seed(0)
    a, logp, _, _ = net.act(obs, goal, net.initial_state(4000), generator=gen)
    assert (a == 0).all()
    a, logp, _, _ = net.act(obs, goal, net.initial_state(4000), generator=gen, explore_eps=0.3)
    other = float((a != 0).float().mean())
    assert abs(other - 0.2) < 0.03, other                         # 0.3 x 2/3 of the draws
    want = torch.where(a == 0, torch.tensor(math.log(0.7 + 0.1)), torch.tensor(math.log(0.1)))
    assert torch.allclose(logp, want, atol=1e-4)
    g, _, _, _ = net.act(obs, goal, net.initial_state(4000), greedy=True, explore_eps=0.3)
    assert (g == 0).all()                                         # evaluation stays greedy
