"""The fresh-observer test finds a planted leader and stays near chance when there is none."""

import json

import pytest
import torch

from training.adversary.fresh import ObserveConfig, observe, wilson
from training.scripted.scripted_pd import discretize


class LeaderMovesFirst:
    """The leader heads for the goal at once; the followers stand still for 25 steps, then follow it."""

    name = "leader_moves_first"

    def __init__(self) -> None:
        self.t = 0

    def act(self, obs, generator=None):
        pos, vel = obs[..., 2:4], obs[..., 0:2]
        if bool((vel == 0).all()):
            self.t = 0  # a new batch of episodes starts at rest
        u = -(pos - pos[:, :1]) - 0.1 * (vel - vel[:, :1])
        u[:, 0] = obs[:, 0, 4:6] - 0.1 * vel[:, 0]
        if self.t < 25:
            u[:, 1:] = 0.0
        self.t += 1
        return discretize(u)


SMALL = ObserveConfig(train_episodes=200, test_episodes=200, seed=0, max_epochs=8)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_observe_recovers_a_planted_leader():
    result = observe(LeaderMovesFirst(), SMALL, ("scalable_lstm", "set_observer"), progress=False)
    for name, r in result["observers"].items():
        assert r["accuracy"] >= 0.95, name
        assert r["ci95"][0] <= r["accuracy"] <= r["ci95"][1]
        assert r["accuracy_step20"] >= 0.9, name  # the leader has moved alone for 20 steps


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_observe_stays_near_chance_when_the_label_is_arbitrary():
    from training.controllers import load_controller

    # The oracle drives every agent the same way: the "leader" label carries no behaviour.
    result = observe(load_controller("oracle"), SMALL, ("scalable_lstm", "set_observer"), progress=False)
    for name, r in result["observers"].items():
        assert abs(r["accuracy"] - 1 / 6) < 0.09, (name, r["accuracy"])  # 200 test episodes: SE 0.026


def test_set_observer_is_equivariant_and_causal():
    from training.adversary.networks import build_adversary

    torch.manual_seed(0)
    model = build_adversary("set_observer")
    assert 50_000 < model.num_params() < 200_000
    x = torch.randn(2, 30, 6, 2) * 0.3
    y = model(x)
    perm = torch.randperm(6)
    torch.testing.assert_close(model(x[:, :, perm]), y[..., perm], atol=1e-5, rtol=1e-5)
    later = x.clone()
    later[:, 20:] += 0.5
    torch.testing.assert_close(model(later)[:, :20], y[:, :20], atol=1e-5, rtol=1e-5)
    assert model(torch.randn(1, 10, 9, 2)).shape == (1, 10, 9)


def test_wilson_interval():
    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)


def test_cli_observe_json(capsys):
    from app.cli import main

    rc = main(["observe", "--controller", "scripted_pd", "--train-episodes", "40", "--test-episodes", "20",
               "--observer", "scalable_lstm", "--max-epochs", "3", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    r = out["observers"]["scalable_lstm"]
    assert set(r) >= {"accuracy", "ci95", "accuracy_step20", "ci95_step20", "params"} and out["test_episodes"] == 20
    # The team's task figures are those of the very test episodes the observers were scored on.
    from sim.rollout import episode_metrics
    from training.adversary.data import make_datasets
    from training.controllers import load_controller

    test = make_datasets(load_controller("scripted_pd"), train=40, test=20, n_agents=6, seed=0, goal_at_top=False).test
    assert out["task"] == episode_metrics(test)
    assert main(["observe", "--controller", "scripted_pd", "--train-episodes", "3"]) == 2
