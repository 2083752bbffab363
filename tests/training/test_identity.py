"""μ_t is computed with the leader in a shuffled slot and mapped back correctly."""

import math

import pytest
import torch
from torch import nn

from sim.display import leader_slots, to_display
from training.team.hiding import identity_hiding_reward


class ScriptedAdversary(nn.Module):
    """Names, at each step, the slot that shows internal agent ``guess[t]``: right exactly where guess[t] == 0."""

    def __init__(self, guess, display_order):
        super().__init__()
        self.guess = guess
        self.display_order = display_order

    def forward(self, positions):  # (B, T+1, n, 2)
        b, t1, n, _ = positions.shape
        logits = torch.zeros(b, t1, n)
        for e in range(b):
            for t in range(t1):
                slot = int((self.display_order[e] == self.guess[t]).nonzero())
                logits[e, t, slot] = 1.0
        return logits


def test_to_display_and_leader_slot():
    pos = torch.randn(4, 2, 3, 2)
    order = torch.tensor([[2, 0, 1], [0, 1, 2]])
    disp = to_display(pos, order)
    assert disp.shape == (2, 4, 3, 2)
    torch.testing.assert_close(disp[0, :, 1], pos[:, 0, 0])  # slot 1 of env 0 shows internal agent 0
    assert leader_slots(order).tolist() == [1, 0]


def test_mu_is_minus_one_exactly_where_the_adversary_names_the_leader():
    t_len, b, n = 5, 3, 4
    gen = torch.Generator().manual_seed(0)
    order = torch.stack([torch.randperm(n, generator=gen) for _ in range(b)])
    positions = torch.randn(t_len + 1, b, n, 2, generator=gen)
    guess = [0, 2, 0, 0, 3, 0]  # internal agent named at each of the T+1 position frames
    mu = identity_hiding_reward(ScriptedAdversary(guess, order), positions, order, lam=1.0)
    expected = torch.tensor([-1.0 if g == 0 else 0.0 for g in guess[1:]]).unsqueeze(1).expand(t_len, b)
    torch.testing.assert_close(mu, expected)
    mu2 = identity_hiding_reward(ScriptedAdversary(guess, order), positions, order, lam=0.5)
    torch.testing.assert_close(mu2, 0.5 * expected)


def test_the_prob_signal_is_the_leaders_probability_above_chance():
    t_len, b, n = 5, 3, 4
    gen = torch.Generator().manual_seed(0)
    order = torch.stack([torch.randperm(n, generator=gen) for _ in range(b)])
    positions = torch.randn(t_len + 1, b, n, 2, generator=gen)
    guess = [0, 2, 0, 0, 3, 0]
    named = math.e / (math.e + n - 1)  # softmax of logits (1, 0, 0, 0): the named slot's probability
    mu = identity_hiding_reward(ScriptedAdversary(guess, order), positions, order, lam=2.0, signal="prob")
    expected = torch.tensor([-2.0 * (named - 1 / n) if g == 0 else 0.0 for g in guess[1:]]).unsqueeze(1).expand(t_len, b)
    torch.testing.assert_close(mu, expected)  # a leader held below chance (1/(e+3) < 1/4) costs nothing
    with pytest.raises(ValueError, match="hiding signal must be one of"):
        identity_hiding_reward(ScriptedAdversary(guess, order), positions, order, signal="entropy")
