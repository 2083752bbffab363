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


def test_a_hiding_target_raises_lambda_while_the_leader_is_found_and_lowers_it_while_it_hides():
    from types import SimpleNamespace

    from training.team.hiding import HidingTarget, IdentityHidingReward

    t_len, b, n = 5, 3, 4
    gen = torch.Generator().manual_seed(0)
    order = torch.stack([torch.randperm(n, generator=gen) for _ in range(b)])
    ro = SimpleNamespace(positions=torch.randn(t_len + 1, b, n, 2, generator=gen), display_order=order)
    found = ScriptedAdversary([0] * (t_len + 1), order)  # names the leader at every step: accuracy 1
    hidden = ScriptedAdversary([0] * t_len + [3], order)  # misses it at the last step: accuracy 0
    target = HidingTarget(0.25, rate=0.5, low=1.0, high=8.0)

    hook = IdentityHidingReward(found, lam=4.0, target=target)
    mu = hook(ro)
    torch.testing.assert_close(mu, torch.full((t_len, b), -4.0))  # this rollout is paid at the λ it was collected under
    assert hook.on_update(0, ro) == {"hiding/lambda": 4.0, "hiding_adversary/final_accuracy": 1.0}
    assert hook.lam == pytest.approx(4.0 * math.exp(0.5 * 0.75))  # found: λ grows
    hook(ro)
    assert hook.lam == 8.0  # ... up to the range's top
    hook.adversary = hidden
    hook(ro)
    assert hook.lam == pytest.approx(8.0 * math.exp(-0.5 * 0.25))  # hidden: λ shrinks
    for _ in range(50):
        hook(ro)
    assert hook.lam == 1.0  # ... down to the range's bottom
    fixed = IdentityHidingReward(found, lam=4.0)
    fixed(ro)
    assert fixed.lam == 4.0 and fixed.on_update(0, ro)["hiding_adversary/final_accuracy"] == 1.0  # no target: λ stays
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        HidingTarget(1.5)
    with pytest.raises(ValueError, match="outside the hiding target's range"):
        IdentityHidingReward(found, lam=30.0, target=target)


@pytest.mark.parametrize(("argv", "message"), [
    (["--lambda-range", "5,1"], "expected LOW,HIGH with 0 < LOW <= HIGH"),
    (["--hiding-target", "1.5"], "strictly between 0 and 1"),
    (["--hiding-target", "0.2", "--lambda-mu", "30"], "outside the hiding target's range"),
])
def test_a_bad_hiding_target_on_the_command_line_is_a_clear_error_before_training(argv, message, capsys, tmp_path):
    from app import cli

    try:  # argparse's checks exit, the stage's raise ValueError that the CLI prints: rc 2 either way
        rc = cli.main(["train", "ours", "--out", str(tmp_path / "run"), *argv])
    except SystemExit as stop:
        rc = stop.code
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # nothing was started
