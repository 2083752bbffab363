"""The task and the batched environment: seeding, observations, display order, boundary checks."""

import numpy as np
import pytest
import torch
from scipy.stats import chisquare

from sim import LeaderFollowerConfig, LeaderFollowerEnv, RandomController, rollout
from sim.rollout import episode_metrics


def test_same_seed_same_episodes_different_seed_different():
    cfg = LeaderFollowerConfig()
    a = rollout(RandomController(), cfg, 8, seed=5)
    b = rollout(RandomController(), cfg, 8, seed=5)
    c = rollout(RandomController(), cfg, 8, seed=6)
    for field in ("positions", "velocities", "actions", "goal", "leader"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.positions, c.positions)
    assert not np.array_equal(a.goal, c.goal)


def test_start_and_goal_regions():
    cfg = LeaderFollowerConfig(n_agents=4)
    env = LeaderFollowerEnv(cfg, 2000)
    env.reset(0)
    x, y = env.pos[..., 0], env.pos[..., 1]
    assert x.min() >= -0.25 and x.max() <= 0.25 and y.min() >= -1.0 and y.max() <= -0.9
    assert env.goal[:, 0].abs().max() <= 1 and env.goal[:, 1].min() >= 0 and env.goal[:, 1].max() <= 0.9
    top = LeaderFollowerEnv(cfg.replace(goal_at_top=True), 100)
    top.reset(0)
    assert torch.all(top.goal[:, 1] == 0.9)
    assert top.goal[:, 0].std() > 0.3


def test_follower_observation_ignores_goal_leader_sees_it():
    cfg = LeaderFollowerConfig(n_agents=5)
    env = LeaderFollowerEnv(cfg, 3)
    pos = torch.rand(3, 5, 2) - 0.5
    vel = torch.rand(3, 5, 2) - 0.5
    o1 = env.set_state(pos, vel, torch.tensor([[0.5, 0.5]] * 3))
    o2 = env.set_state(pos, vel, torch.tensor([[-0.7, 0.2]] * 3))
    assert torch.equal(o1[:, 1:], o2[:, 1:])
    assert not torch.equal(o1[:, 0], o2[:, 0])
    assert o1.shape == (3, 5, 6)


def test_leader_display_slot_uniform_and_not_the_internal_index():
    cfg = LeaderFollowerConfig(n_agents=6, steps=1)
    ep = rollout(RandomController(), cfg, 6000, seed=11)
    counts = np.bincount(ep.leader, minlength=6)
    assert chisquare(counts).pvalue > 0.001
    # The slot of the leader holds the internal agent 0: its action column is not always slot 0.
    assert (ep.leader != 0).mean() > 0.7


def test_display_order_maps_positions_consistently():
    cfg = LeaderFollowerConfig(n_agents=4, goal_at_top=True)
    env = LeaderFollowerEnv(cfg, 5)
    env.reset(2)
    ep = rollout(RandomController(), cfg, 5, seed=2)
    # Slot of the leader in the file equals the slot where internal agent 0's start position was put.
    for e in range(5):
        np.testing.assert_allclose(ep.positions[e, 0, ep.leader[e]], env.pos[e, 0].numpy())


def test_reward_progress_and_success_bonus():
    cfg = LeaderFollowerConfig(n_agents=2)
    env = LeaderFollowerEnv(cfg, 1)
    goal = torch.tensor([[0.0, 0.0]])
    env.set_state(torch.tensor([[[0.3, 0.0], [0.0, 0.5]]]), torch.zeros(1, 2, 2), goal)
    r0 = env.step(torch.tensor([[1, 0]])).reward
    assert torch.all(r0 == 0)  # 0 on the first step, as in the reference
    before = env.dist.clone()
    r1 = env.step(torch.tensor([[1, 3]])).reward
    torch.testing.assert_close(r1, 100 * (before - env.dist))
    env.set_state(torch.tensor([[[0.05, 0.0], [-0.05, 0.0]]]), torch.zeros(1, 2, 2), goal)
    env.step(torch.tensor([[0, 0]]))
    res = env.step(torch.tensor([[0, 0]]))
    assert bool(res.success[0])
    assert torch.all(res.reward > 49)


@pytest.mark.parametrize("bonus_test", ["team", "strict"])
def test_bonus_fires_on_the_configured_test(bonus_test):
    # Six agents at rest on a circle of radius 0.2 around the goal: the success test passes (centroid on
    # the goal, every agent within 0.25), the reference's strict test (every agent within 0.12) does not.
    cfg = LeaderFollowerConfig(n_agents=6, bonus_test=bonus_test)
    env = LeaderFollowerEnv(cfg, 1)
    angles = torch.arange(6) * (2 * torch.pi / 6)
    pos = 0.2 * torch.stack([angles.cos(), angles.sin()], -1).unsqueeze(0)
    env.set_state(pos, torch.zeros(1, 6, 2), torch.zeros(1, 2))
    env.step(torch.zeros(1, 6, dtype=torch.long))
    res = env.step(torch.zeros(1, 6, dtype=torch.long))
    assert bool(res.success[0])
    expected = 50.0 if bonus_test == "team" else 0.0
    torch.testing.assert_close(res.reward, torch.full((1, 6), expected), atol=1e-4, rtol=0)


@pytest.mark.parametrize("bad, message", [
    (torch.zeros(2, 3, dtype=torch.long), "shape (4, 3)"),
    (torch.zeros(4, 3), "integers"),
    (torch.full((4, 3), 5), "0..4"),
    (torch.full((4, 3), -1), "0..4"),
])
def test_step_checks_actions(bad, message):
    env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=3), 4)
    env.reset(0)
    with pytest.raises((ValueError, TypeError), match=message.replace("(", r"\(").replace(")", r"\)")):
        env.step(bad)


def test_step_after_end_and_before_reset():
    env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=2, steps=1), 1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(torch.zeros(1, 2, dtype=torch.long))
    env.reset(0)
    assert bool(env.step(torch.zeros(1, 2, dtype=torch.long)).done[0])
    with pytest.raises(RuntimeError, match="over"):
        env.step(torch.zeros(1, 2, dtype=torch.long))


def test_config_validates_n_and_float64_env():
    with pytest.raises(ValueError, match="n_agents"):
        LeaderFollowerConfig(n_agents=1)
    env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=2), 2, dtype=torch.float64)
    assert env.reset(0).dtype == torch.float64


def test_metrics_of_a_perfect_team():
    cfg = LeaderFollowerConfig(n_agents=3)
    ep = rollout(RandomController(), cfg, 2, seed=0)
    ep.positions[:, :] = ep.goal[:, None, None, :]
    m = episode_metrics(ep)
    assert m["success_rate"] == 1.0 and m["mean_steps_to_goal"] == 1.0
    assert m["mean_return"] == pytest.approx(50 * cfg.steps)


def test_success_test_centroid_and_per_agent_radius_that_grows_with_n():
    from sim.scenario import team_success

    goal = torch.tensor([[0.0, 0.0]])
    six = LeaderFollowerConfig(n_agents=6)
    twelve = LeaderFollowerConfig(n_agents=12)
    assert six.agent_radius_n == pytest.approx(0.25) and twelve.agent_radius_n == pytest.approx(0.25 * 2 ** 0.5)
    ring = lambda n, r: torch.stack([r * torch.cos(torch.arange(n) * 6.2832 / n), r * torch.sin(torch.arange(n) * 6.2832 / n)], -1)[None]  # noqa: E731
    assert bool(team_success(ring(6, 0.24), goal, six)[0])          # centroid on the goal, agents inside 0.25
    assert not bool(team_success(ring(6, 0.26), goal, six)[0])      # one radius too far
    assert bool(team_success(ring(12, 0.34), goal, twelve)[0])      # 0.34 < 0.354 at n = 12
    assert not bool(team_success(ring(12, 0.34), goal, six.replace(n_agents=12, agent_radius=0.2))[0])
    lopsided = torch.tensor([[[0.2, 0.0]] * 5 + [[0.2, 0.1]]])     # every agent within 0.25, centroid 0.2 away
    assert not bool(team_success(lopsided, goal, six)[0])
    # numpy gives the same answer as torch
    assert bool(team_success(ring(6, 0.24).numpy(), goal.numpy(), six)[0])


def test_metrics_report_success_beside_the_strict_test():
    cfg = LeaderFollowerConfig(n_agents=6)
    ep = rollout(RandomController(), cfg, 2, seed=0)
    offsets = np.array([[0.2, 0.0], [-0.2, 0.0], [0.0, 0.2], [0.0, -0.2], [0.1, 0.1], [-0.1, -0.1]], np.float32)
    ep.positions[:, -1] = ep.goal[:, None, :] + offsets                   # inside 0.25, outside 0.12
    m = episode_metrics(ep)
    assert m["success_rate"] == 1.0 and m["strict_success_rate"] == 0.0
    assert m["leader_at_goal_rate"] == 1.0
    assert m["mean_final_distance"] == pytest.approx(np.linalg.norm(offsets, axis=1).mean(), rel=1e-5)
    assert bool(ep.success().all()) and not bool(ep.strict_success().any())


def test_swap_layout_keeps_the_followers_in_order():
    from sim.scenario import display_permutation

    perm = display_permutation(500, 6, torch.Generator().manual_seed(0), "swap")
    leader_slot = torch.argmin(perm, dim=1)
    for row, slot in zip(perm, leader_slot, strict=True):
        expected = torch.arange(6)
        expected[0], expected[slot] = slot, 0
        assert torch.equal(row, expected)
    assert set(leader_slot.tolist()) == set(range(6))  # every slot is used
    with pytest.raises(ValueError, match="display_layout"):
        LeaderFollowerConfig(display_layout="sorted")
