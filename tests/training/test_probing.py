"""The scripted prober: it does push the robots (unlike the parked probe), its record has the
team in display order, and the push-response score ranks a leader that the others follow."""

from __future__ import annotations

import numpy as np
import torch

from sim.scenario import LeaderFollowerConfig
from training.adversary.probing import (
    ProbedEpisodes,
    parked_rollout,
    probe_rollout,
    push_response_scores,
)
from training.controllers import load_controller


def test_the_prober_pushes_and_the_parked_probe_does_not_move() -> None:
    torch.set_num_threads(1)
    cfg = LeaderFollowerConfig(goal_at_top=True)
    ctrl = load_controller("scripted_pd")
    probed = probe_rollout(ctrl, cfg, [5, 6, 7])
    parked = parked_rollout(ctrl, cfg, [5, 6, 7])
    assert probed.positions.shape == (3, 51, 6, 2) and probed.leader.shape == (3,)
    assert np.abs(parked.probe).max() < np.abs(probed.probe).max()  # parked: only nudged by the team
    assert np.abs(probed.positions - parked.positions).max() > 0.05  # the pushes moved robots
    assert set(probed.pushed[0]) == set(range(6))


def test_push_response_picks_the_robot_the_others_follow() -> None:
    steps, n, lag = 60, 3, 6
    pushed = np.repeat(np.arange(n), steps // n)[None]
    vel = np.zeros((steps, n, 2))
    for t in range(steps):
        vel[t, pushed[0, t]] = (0.01 * (1 if t % 2 else -1), 0.0)  # the pushed robot jiggles
        if t >= lag and pushed[0, t - lag] == 2:  # the others follow robot 2, a little later
            vel[t, :2] += vel[t - lag, 2]
    pos = np.concatenate([np.zeros((1, n, 2)), np.cumsum(vel, axis=0)])[None]
    episodes = ProbedEpisodes(pos, np.zeros((1, steps + 1, 2)), pushed, np.array([2]))
    assert push_response_scores(episodes, lag=lag)[0].argmax() == 2
