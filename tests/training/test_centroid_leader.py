"""The hand-made team under the information constraints: only its leader's actions depend on the goal."""

import torch

from sim import LeaderFollowerEnv
from training.goals import training_scenario
from training.scripted.centroid_leader import CentroidLeader, tune_centroid_leader

GAINS = {"k_l": 2.0, "d_l": 0.5, "k_v": 1.0, "k_c": 0.5, "d": 1.0, "k_p": 0.5, "deadband": 0.02}


def test_followers_actions_do_not_depend_on_the_goal():
    env = LeaderFollowerEnv(training_scenario(6), 64)
    obs = env.reset(3)
    rule = CentroidLeader(**GAINS)
    for _ in range(10):
        obs = env.step(rule.act(obs)).obs
    moved = obs.clone()
    moved[:, 0, 4:6] = -obs[:, 0, 4:6]  # the goal mirrored through the leader: only the leader's row says where
    a, b = rule.act(obs), rule.act(moved)
    assert torch.equal(a[:, 1:], b[:, 1:])
    assert not torch.equal(a[:, 0], b[:, 0])


def test_tuning_ranks_the_grid_by_success():
    grid = {**{k: (v,) for k, v in GAINS.items()}, "k_p": (0.0, 0.5)}
    rows = tune_centroid_leader(6, grid, episodes=64)
    assert len(rows) == 2 and rows[0]["success_rate"] >= rows[1]["success_rate"]
    assert {r["k_p"] for r in rows} == {0.0, 0.5}
