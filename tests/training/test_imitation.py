"""Behaviour cloning into the paper's policy network, and PPO's value warm-up for a start from it."""

import pytest
import torch

from training.team.imitation import ImitationConfig, imitate, run_imitation
from training.team.policy import PolicyController, TeamPolicy
from training.team.ppo import PPOConfig, train_ppo
from training.team.stage import initial_policy


def _agreement(policy, teacher, seed):
    from sim import LeaderFollowerEnv
    from training.goals import training_scenario

    env = LeaderFollowerEnv(training_scenario(6), 50)
    obs, hits = env.reset(seed), []
    for _ in range(20):
        hits.append(PolicyController(policy).act(obs) == teacher.act(obs))
        obs = env.step(teacher.act(obs)).obs
    return float(torch.stack(hits).float().mean())


def test_imitation_learns_the_teachers_actions_and_gathers_dagger_rounds(tmp_path):
    from training.controllers import load_controller

    cfg = ImitationConfig(teacher="scripted_pd", episodes=60, rounds=1, round_episodes=20, epochs=8, batch=500)
    policy, m = imitate(cfg, progress=False)
    assert [r["samples"] for r in m["rounds"]] == [60 * 50, 80 * 50]  # the DAgger round added the learner's states
    teacher = load_controller("scripted_pd")
    assert _agreement(policy, teacher, 99) > 0.8 > _agreement(TeamPolicy(), teacher, 99) + 0.3
    run_dir, metrics = run_imitation(cfg, str(tmp_path / "imitate"), eval_episodes=20)
    assert set(metrics["eval"]) == {"n6_region", "n6_top", "n12_region", "n12_top"}
    start = initial_policy(str(run_dir / "checkpoint.pt"))  # a PPO stage can start from it
    assert start.num_params() == 93_004
    with pytest.raises(ValueError, match="rounds >= 0"):
        ImitationConfig(rounds=-1)
    with pytest.raises(ValueError, match="unknown controller"):
        run_imitation(ImitationConfig(teacher="nobody", episodes=2), str(tmp_path / "nobody"))
    assert not (tmp_path / "nobody").exists()


def test_value_warmup_moves_only_the_value_heads():
    policy = TeamPolicy()
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    cfg = PPOConfig(frames=2 * 20 * 50, n_envs=20, n_agents=3, seed=0, minibatch_teams=500, select_episodes=0, value_warmup=2)
    after = train_ppo(cfg, policy=policy, progress=False).policy.state_dict()
    moved = {k for k in before if not torch.equal(before[k], after[k])}
    assert moved and all(k.startswith(("leader_v.", "follower_v.")) for k in moved)
    # After the warm-up, PPO trains the policy as usual.
    fresh = TeamPolicy()
    start = fresh.state_dict()["f_agent.weight"].clone()
    train_ppo(PPOConfig(**{**cfg.__dict__, "frames": 3 * 20 * 50}), policy=fresh, progress=False)
    assert not torch.equal(fresh.state_dict()["f_agent.weight"], start)
    with pytest.raises(ValueError, match="value_warmup counts updates"):
        PPOConfig(value_warmup=-1)


def test_cloning_only_the_followers_leaves_the_leader_head_as_initialised():
    cfg = ImitationConfig(teacher="scripted_pd", episodes=20, rounds=1, round_episodes=10, epochs=2, batch=500,
                          clone="followers", seed=3)
    policy, m = imitate(cfg, progress=False)
    torch.manual_seed(3)
    fresh = TeamPolicy().state_dict()
    trained = policy.state_dict()
    leader = [k for k in fresh if k.startswith("leader_pi.")]
    assert leader and all(torch.equal(fresh[k], trained[k]) for k in leader)  # no gradient reached the leader's head
    assert not torch.equal(fresh["follower_pi.0.weight"], trained["follower_pi.0.weight"])
    whole, _ = imitate(ImitationConfig(**{**cfg.__dict__, "clone": "all"}), progress=False)
    assert not torch.equal(fresh["leader_pi.0.weight"], whole.state_dict()["leader_pi.0.weight"])
    with pytest.raises(ValueError, match="clone must be one of all, followers"):
        ImitationConfig(clone="leader")
