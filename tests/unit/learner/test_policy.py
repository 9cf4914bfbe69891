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


def _step_by_step(net: PolicyNet, obs, goal, h0, starts):  # noqa: ANN001, ANN202
    """The reference: one GRU step at a time, the state zeroed before every reset."""
    x = net.fusion(torch.cat([obs, goal], dim=-1))
    h, ys = h0, []
    for t in range(x.shape[1]):
        h = h * (~starts[:, t]).to(x.dtype).unsqueeze(-1)
        y, hn = net.gru(x[:, t:t + 1], h.unsqueeze(0).contiguous())
        h = hn[0]
        ys.append(y)
    y = torch.cat(ys, 1)
    return net.pi(y), net.v(y).squeeze(-1), h


def test_the_packed_stretches_equal_stepping_with_resets_values_and_gradients():
    """Sequences reset at their own times (one never, one at step 0, one at its last step,
    one at every step): the one packed GRU call gives the step-by-step outputs, final states
    and parameter gradients."""
    torch.manual_seed(1)
    net = PolicyNet(12, 3, (16, 8), 8)
    B, T = 5, 9
    obs, goal, h0 = torch.randn(B, T, 12), torch.randn(B, T, 12), torch.randn(B, 8)
    starts = torch.zeros(B, T, dtype=torch.bool)
    starts[1, 0] = True
    starts[2, T - 1] = True
    starts[3, :] = True
    starts[4, [2, 3, 6]] = True
    got, want = net(obs, goal, h0, starts), _step_by_step(net, obs, goal, h0, starts)
    for g, w in zip(got, want):
        assert g.shape == w.shape and torch.allclose(g, w, atol=1e-5)
    grads = []
    for out in (got, want):
        net.zero_grad()
        (out[0].pow(2).sum() + out[1].sum() + out[2].sum()).backward()
        grads.append([p.grad.clone() for p in net.parameters()])
    for g, w in zip(*grads):
        assert torch.allclose(g, w, atol=1e-4)
    # without resets: one plain GRU call over each sequence, the same as stepping
    none = net(obs, goal, h0, None)
    ref = _step_by_step(net, obs, goal, h0, torch.zeros(B, T, dtype=torch.bool))
    assert torch.allclose(none[0], ref[0], atol=1e-5) and torch.allclose(none[2], ref[2],
                                                                         atol=1e-5)
