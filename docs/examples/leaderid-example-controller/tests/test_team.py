"""The example team answers leaderid's controller call and passes the checks leaderid runs on it."""

from __future__ import annotations

import torch
from leaderid_example_controller import HuddleTeam


def test_one_action_per_agent_in_range() -> None:
    obs = torch.rand(5, 7, 6)
    actions = HuddleTeam().act(obs, torch.Generator().manual_seed(0))
    assert actions.shape == (5, 7) and actions.dtype == torch.int64
    assert int(actions.min()) >= 0 and int(actions.max()) <= 4


def test_the_same_seed_gives_the_same_actions() -> None:
    obs = torch.rand(3, 6, 6)
    first = HuddleTeam().act(obs, torch.Generator().manual_seed(4))
    second = HuddleTeam().act(obs, torch.Generator().manual_seed(4))
    assert torch.equal(first, second)


def test_leaderid_accepts_it() -> None:
    """What leaderid checks when a study or `leaderid evaluate` loads the team (needs leaderid)."""
    from training.custom_controllers import check_controller

    check_controller(HuddleTeam(), "leaderid_example_controller.team:HuddleTeam")


def test_the_leader_heads_for_the_goal() -> None:
    from sim.rollout import episode_metrics, rollout
    from sim.scenario import LeaderFollowerConfig

    episodes = rollout(HuddleTeam(), LeaderFollowerConfig(n_agents=6), 16, seed=3)
    start = episodes.positions[:, 0] - episodes.goal[:, None]
    end = episodes.positions[:, -1] - episodes.goal[:, None]
    leader = episodes.leader
    rows = range(len(leader))
    assert all(
        (end[i, leader[i]] ** 2).sum() < (start[i, leader[i]] ** 2).sum() for i in rows)
    assert episode_metrics(episodes)["episodes"] == 16
