"""The white-box observer: actions and velocities come back from positions exactly; it finds a learned
team's leader from its follower head, greedy or sampled; with the labels shuffled it is at chance."""

import numpy as np
import pytest
import torch

from sim.rollout import RandomController, rollout
from sim.scenario import LeaderFollowerConfig
from training.adversary.data import rollout_episodes
from training.adversary.fresh import ObserveConfig, observe
from training.adversary.whitebox import recover_actions, recover_velocities, whitebox_observer


def test_actions_and_velocities_come_back_from_positions():
    # Random actions push agents into each other and into the walls: contacts and walls included.
    cfg = LeaderFollowerConfig(n_agents=6)
    ep = rollout(RandomController(), cfg, 60, seed=3)
    pos = torch.as_tensor(ep.positions)
    assert torch.allclose(recover_velocities(pos, cfg.physics), torch.as_tensor(ep.velocities), atol=1e-4)
    assert torch.equal(recover_actions(pos, cfg.physics), torch.as_tensor(ep.actions).long())


@pytest.mark.parametrize("execution", ["greedy", "sampled"])
def test_whitebox_finds_the_leader_of_a_learned_team(execution):
    from training.controllers import load_controller
    from training.team.policy import PolicyController

    team = load_controller("naive")
    if execution == "sampled":
        team = PolicyController(team.policy, greedy=False, name="naive")
    ep = rollout_episodes(team, 150, seed=11, goal_at_top=True)
    r = whitebox_observer(team.policy, ep, execution)
    assert r["action_recovery"] == 1.0
    if execution == "greedy":  # the true hypothesis explains every action; every wrong one leaves some
        from training.adversary.whitebox import leak_decomposition

        leak = leak_decomposition(team.policy, ep)
        assert leak["true_hypothesis_unexplained_mean"] == 0.0 and leak["wrong_hypotheses"] == 150 * 5
        assert leak["leader_unexplained_share"] > 0.9 and leak["followers_unexplained_share"] > 0.9
    assert r["accuracy"] >= 0.95 and r["ci95"][0] <= r["accuracy"] <= r["ci95"][1]
    assert len(r["accuracy_per_step"]) == ep.actions.shape[1]
    # The labels shuffled: the behaviour no longer points at the label, so the pick is right by chance.
    rng = np.random.default_rng(0)
    ep.leader = rng.integers(0, 6, size=len(ep.leader))
    shuffled = whitebox_observer(team.policy, ep, execution)
    assert abs(shuffled["accuracy"] - 1 / 6) < 0.1


def test_observe_takes_the_whitebox_observer_only_for_learned_teams():
    cfg = ObserveConfig(test_episodes=40, seed=1)
    out = observe("robust", cfg, ("whitebox",), progress=False)
    assert set(out["observers"]) == {"whitebox"} and out["observers"]["whitebox"]["episodes"] == 40
    with pytest.raises(ValueError, match="needs a learned team"):
        observe("scripted_pd", cfg, ("whitebox",), progress=False)
    with pytest.raises(ValueError, match="sampled execution needs a learned team"):
        observe("oracle", ObserveConfig(test_episodes=10, execution="sampled"), ("scalable_lstm",), progress=False)
    with pytest.raises(ValueError, match="execution must be one of"):
        ObserveConfig(execution="random")
    with pytest.raises(ValueError, match="unknown observer"):
        observe("naive", cfg, ("oracle_eye",), progress=False)


def test_blind_followers_leave_only_the_leaders_own_actions():
    """A team whose followers are not told who leads (``followers_know_leader=False``): every wrong
    hypothesis still explains the followers' actions (they act the same whoever leads), so only the
    real leader's own actions can give it away; the paper's followers give it away too."""
    from training.adversary.whitebox import leak_decomposition
    from training.team.policy import PolicyController, TeamPolicy

    for know in (False, True):
        torch.manual_seed(0)
        team = PolicyController(TeamPolicy(followers_know_leader=know), name="random-weights")
        ep = rollout_episodes(team, 60, seed=4)
        leak = leak_decomposition(team.policy, ep)
        assert leak["true_hypothesis_unexplained_mean"] == 0.0
        if know:
            assert leak["followers_unexplained_mean"] > 1.0
        else:
            assert leak["followers_unexplained_mean"] < 0.05


def test_goal_search_observer_knows_both_heads():
    """The observer that also knows the leader head, marginalised over a grid of goals, finds a sampling
    team's leader; the grids cover each goal set; shuffled labels bring it to chance."""
    from sim.scenario import LeaderFollowerConfig
    from training.adversary.whitebox import goal_grid, goal_search_observer
    from training.controllers import load_controller
    from training.team.policy import PolicyController

    top = goal_grid(LeaderFollowerConfig(goal_at_top=True), 21)
    assert top.shape == (21, 2) and torch.all(top[:, 1] == 0.9) and top[0, 0] == -1.0 and top[-1, 0] == 1.0
    region = goal_grid(LeaderFollowerConfig(), 11)
    assert region.shape == (55, 2) and region[:, 1].min() == 0.0 and abs(float(region[:, 1].max()) - 0.9) < 1e-6
    team = load_controller("naive")
    ep = rollout_episodes(PolicyController(team.policy, greedy=False), 80, seed=5, goal_at_top=True)
    r = goal_search_observer(team.policy, ep)
    assert r["accuracy"] >= 0.95 and r["goals"] == 21 and r["ci95"][0] <= r["accuracy"] <= r["ci95"][1]
    rng = np.random.default_rng(1)
    ep.leader = rng.integers(0, 6, size=len(ep.leader))
    assert abs(goal_search_observer(team.policy, ep)["accuracy"] - 1 / 6) < 0.12
