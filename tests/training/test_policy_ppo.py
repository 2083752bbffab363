"""The team policy's structure, GAE by hand, a short PPO run that learns, checkpoints."""

import pytest
import torch

from sim import LeaderFollowerConfig, LeaderFollowerEnv, rollout
from sim.rollout import episode_metrics
from training.checkpoint import CheckpointError, save_checkpoint
from training.team.policy import PolicyController, TeamPolicy
from training.team.ppo import PPOConfig, compute_gae, save_policy, train_ppo


def test_gae_by_hand_with_and_without_time_limit_bootstrap():
    rewards = torch.tensor([[[1.0]], [[2.0]]])  # (T=2, B=1, n=1)
    values = torch.tensor([[[0.5]], [[1.0]], [[3.0]]])
    adv, ret = compute_gae(rewards, values, gamma=0.9, lam=0.8, bootstrap=True)
    torch.testing.assert_close(adv.flatten(), torch.tensor([4.064, 3.7]))
    torch.testing.assert_close(ret.flatten(), torch.tensor([4.564, 4.7]))
    adv, ret = compute_gae(rewards, values, gamma=0.9, lam=0.8, bootstrap=False)
    torch.testing.assert_close(adv.flatten(), torch.tensor([2.12, 1.0]))
    torch.testing.assert_close(ret.flatten(), torch.tensor([2.62, 2.0]))


def _obs(n, seed=0, b=4):
    env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=n), b)
    return env.reset(seed)


def test_paper_size_and_param_count_independent_of_n():
    policy = TeamPolicy()
    assert policy.num_params() == 93_004  # the paper's network, counted layer by layer
    for n in (2, 3, 6, 12):
        logits, values = policy(_obs(n))
        assert logits.shape == (4, n, 5) and values.shape == (4, n)
        assert torch.isfinite(logits).all()


def test_followers_do_not_attend_to_the_leader_or_themselves():
    """The leader's column (and each agent's own) is masked out of the attention: changing the
    leader's value vector changes no follower's message, and a follower's own value is not read."""
    torch.manual_seed(0)
    policy = TeamPolicy()
    obs = _obs(6)
    captured = {}
    policy.o.register_forward_hook(lambda mod, inp, out: captured.__setitem__("msg_in", inp[0].detach().clone()))
    policy(obs)
    base = captured["msg_in"]
    hook = policy.v.register_forward_hook(lambda mod, inp, out: out + torch.eye(6)[0].view(1, 6, 1) * 100.0)
    policy(obs)
    hook.remove()
    assert torch.allclose(captured["msg_in"], base)  # 100 added to the leader's value: nobody reads it
    own = torch.zeros(1, 6, 1)
    own[0, 3] = 100.0
    hook = policy.v.register_forward_hook(lambda mod, inp, out: out + own)
    policy(obs)
    hook.remove()
    changed = (captured["msg_in"] - base).abs().amax(dim=-1)[0]  # (n,) per receiving agent, batch 0
    assert changed[3] == 0 and changed[1] > 0  # agent 3 ignores its own value, follower 1 reads it


def test_followers_ignore_the_goal():
    torch.manual_seed(0)
    policy = TeamPolicy()
    obs = _obs(6)
    moved = obs.clone()
    moved[:, 0, 4:6] += torch.tensor([0.7, -0.3])  # only the goal changes
    a, va = policy(obs)
    b, vb = policy(moved)
    torch.testing.assert_close(a[:, 1:], b[:, 1:])
    torch.testing.assert_close(va[:, 1:], vb[:, 1:])
    assert not torch.allclose(a[:, 0], b[:, 0])


def test_permuting_followers_permutes_outputs():
    torch.manual_seed(1)
    policy = TeamPolicy()
    obs = _obs(6, seed=3)
    perm = torch.tensor([0, 4, 2, 5, 1, 3])  # leader stays first
    a, va = policy(obs)
    b, vb = policy(obs[:, perm])
    torch.testing.assert_close(a[:, perm], b, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(va[:, perm], vb, atol=1e-5, rtol=1e-5)


def _swap_leader(obs: torch.Tensor, k: int) -> torch.Tensor:
    """The same team with follower k in the leader's place (and the goal in its row)."""
    order = list(range(obs.shape[1]))
    order[0], order[k] = k, 0
    out = obs.clone()
    out[..., :4] = obs[:, order, :4]
    return out


@pytest.mark.parametrize("know", [True, False])
def test_blind_followers_act_the_same_whoever_leads(know, tmp_path):
    """The blind-follower variant: a follower's outputs do not change when another agent leads (the
    followers not swapped see the same team); the paper's followers follow the leader, so theirs do.
    Same shapes and parameters either way."""
    torch.manual_seed(0)
    policy = TeamPolicy(followers_know_leader=know)
    assert policy.num_params() == 93_004
    obs = _obs(6, seed=5)
    a, va = policy(obs)
    b, vb = policy(_swap_leader(obs, 2))
    rest = [1, 3, 4, 5]  # followers in both teams, in the same rows
    same = torch.allclose(a[:, rest], b[:, rest], atol=1e-5) and torch.allclose(va[:, rest], vb[:, rest], atol=1e-5)
    assert same is (not know)
    assert not torch.allclose(a[:, 0], b[:, 0])  # the leader's row does change
    restored = PolicyController.from_checkpoint(save_policy(tmp_path / "p.pt", policy, PPOConfig(), "x", {})).policy
    assert restored.followers_know_leader is know


def test_mimic_logits_are_a_follower_in_the_leaders_place():
    """For blind followers, the follower head at the leader's place is what the follower head gives the
    same agent when another leads; training with mimic_coef pulls the leader's policy towards it."""
    torch.manual_seed(0)
    policy = TeamPolicy(followers_know_leader=False)
    obs = _obs(6, seed=2)
    _, _, mimic = policy.forward_mimic(obs)
    swapped, _ = policy(_swap_leader(obs, 3))  # the old leader now sits in follower row 3
    torch.testing.assert_close(mimic, swapped[:, 3], atol=1e-5, rtol=1e-5)

    def leader_kl(cfg):
        res = train_ppo(cfg, progress=False)
        with torch.no_grad():
            logits, _, m = res.policy.forward_mimic(_obs(6, seed=9, b=64))
        lead = torch.log_softmax(logits[:, 0], -1)
        return float((lead.exp() * (lead - torch.log_softmax(m, -1))).sum(-1).mean())

    base = dict(frames=6 * 50 * 40, n_envs=40, followers_know_leader=False, select_episodes=0, seed=1, lr=3e-3)
    assert leader_kl(PPOConfig(**base, mimic_coef=5.0)) < 0.5 * leader_kl(PPOConfig(**base))


def test_blind_followers_need_a_blind_starting_policy():
    with pytest.raises(ValueError, match="only with blind followers"):
        PPOConfig(mimic_coef=1.0)
    with pytest.raises(ValueError, match="followers_know_leader"):
        train_ppo(PPOConfig(frames=100, n_envs=2, followers_know_leader=False, select_episodes=0), policy=TeamPolicy(),
                  progress=False)


def test_greedy_and_stochastic_modes():
    policy = TeamPolicy()
    obs = _obs(3)
    greedy = PolicyController(policy)
    assert torch.equal(greedy.act(obs), greedy.act(obs))
    sto = PolicyController(policy, greedy=False)
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    assert torch.equal(sto.act(obs, g1), sto.act(obs, g2))


@pytest.mark.slow
def test_short_training_improves_progress_and_is_reproducible(tmp_path):
    cfg = PPOConfig(frames=40_000, n_envs=100, n_agents=3, seed=0, minibatch_teams=1000)
    before = episode_metrics(rollout(PolicyController(TeamPolicy()), LeaderFollowerConfig(n_agents=3), 200, 1))
    first = train_ppo(cfg, progress=False)
    after = episode_metrics(rollout(PolicyController(first.policy), LeaderFollowerConfig(n_agents=3), 200, 1))
    assert after["task_reward"] > before["task_reward"] + 30
    again = train_ppo(cfg, progress=False)
    for p, q in zip(first.policy.parameters(), again.policy.parameters(), strict=True):
        assert torch.equal(p, q)
    # Checkpoint round trip is exact.
    path = save_policy(tmp_path / "c.pt", first.policy, cfg, "naive", {"x": 1})
    loaded = PolicyController.from_checkpoint(path)
    for p, q in zip(first.policy.parameters(), loaded.policy.parameters(), strict=True):
        assert torch.equal(p, q)
    assert loaded.name == "naive"


def test_team_sizes_cycle_over_the_updates():
    """``team_sizes``: each update's rollout is one size, in turn; the frames per update stay the same."""
    seen = []
    cfg = PPOConfig(frames=4 * 20 * 50, n_envs=20, team_sizes=[3, 5], seed=0, minibatch_teams=500)
    train_ppo(cfg, progress=False, on_update=lambda update, ro: seen.append((update, ro.positions.shape)))
    assert [(u, tuple(s)) for u, s in seen] == [(u, (51, 20, 3 if u % 2 == 0 else 5, 2)) for u in range(4)]
    with pytest.raises(ValueError, match="at least 2"):
        PPOConfig(team_sizes=[1, 6]).sizes()


def test_team_progress_mixes_each_reward_toward_the_teams_mean():
    from training.team.ppo import mix_team_progress

    r = torch.tensor([[[4.0, 0.0, 2.0]], [[50.0, 50.0, 50.0]]])  # (T, B, n): progress, then a bonus step
    assert torch.equal(mix_team_progress(r, 0.0), r)
    assert torch.allclose(mix_team_progress(r, 1.0), torch.tensor([[[2.0, 2.0, 2.0]], [[50.0, 50.0, 50.0]]]))
    assert torch.allclose(mix_team_progress(r, 0.5)[0, 0], torch.tensor([3.0, 1.0, 2.0]))
    assert torch.allclose(mix_team_progress(r, 0.5).sum(-1), r.sum(-1))
    with pytest.raises(ValueError, match="team_progress must be in"):
        PPOConfig(team_progress=1.5)
    cfg = dict(frames=20 * 50, n_envs=20, n_agents=3, seed=0, minibatch_teams=500, select_episodes=0)
    own, shared = (train_ppo(PPOConfig(**cfg, team_progress=w), progress=False).policy for w in (0.0, 1.0))
    assert not all(torch.equal(p, q) for p, q in zip(own.parameters(), shared.parameters(), strict=True))


def test_a_tighter_bonus_centroid_is_for_training_only():
    """``bonus_centroid_radius`` changes when the training bonus fires, not the success test that
    validation and the tests use: a team stopped 0.1 beside the goal passes the test, earns no bonus."""
    from sim.scenario import team_success
    from training.goals import eval_scenario
    from training.team.ppo import ppo_scenario

    tight = ppo_scenario(PPOConfig(bonus_centroid_radius=0.075), 6)
    assert tight.centroid_radius == 0.075 and ppo_scenario(PPOConfig(), 6).centroid_radius == 0.15
    assert ppo_scenario(PPOConfig(), 12).n_agents == 12
    goal = torch.zeros(1, 2)
    pos = torch.tensor([[[0.1 + dx, dy] for dx, dy in ((0.05, 0), (-0.05, 0), (0, 0.05), (0, -0.05), (0.02, 0.02), (-0.02, -0.02))]])
    assert team_success(pos, goal, eval_scenario(6, "top")) and team_success(pos, goal, ppo_scenario(PPOConfig(), 6))
    assert not team_success(pos, goal, tight)
    with pytest.raises(ValueError, match="bonus_centroid_radius must be > 0"):
        PPOConfig(bonus_centroid_radius=0.0)


def test_checkpoint_selection_keeps_the_best_validated_weights():
    """The weights kept are those of the validation with the best mean success (ties: the later),
    validated on seeds of their own; with selection off the last update's weights stay."""
    from training.team.selection import validate as _validate

    cfg = PPOConfig(frames=8 * 40 * 50, n_envs=40, n_agents=3, seed=0, minibatch_teams=1000, select_episodes=60,
                    select_every=2, select_from=0.5)
    res = train_ppo(cfg, progress=False)
    rows = res.selection["validations"]
    assert [r["update"] for r in rows] == [4, 6, 7]  # from update 4 every 2 updates, and the last one
    best = max(rows, key=lambda r: (r["mean"], r["update"]))
    assert res.selection["kept_update"] == best["update"]
    again = _validate(res.policy, cfg)
    assert sum(again.values()) / 2 == pytest.approx(best["mean"])
    off = train_ppo(PPOConfig(**{**cfg.__dict__, "select_episodes": 0}), progress=False)
    assert off.selection is None
    with pytest.raises(ValueError, match="select_every >= 1"):
        PPOConfig(select_every=0)
    same = all(torch.equal(p, q) for p, q in zip(res.policy.parameters(), off.policy.parameters(), strict=True))
    assert same == (best["update"] == 7)  # validating leaves training as it was; only the kept weights differ


def test_wrong_checkpoints_are_refused(tmp_path):
    other = save_checkpoint(tmp_path / "adv.pt", kind="adversary", config={}, state_dict={})
    with pytest.raises(CheckpointError, match="expected 'policy'"):
        PolicyController.from_checkpoint(other)
    small = TeamPolicy(embed=32)
    wrong = save_checkpoint(tmp_path / "w.pt", kind="policy", config={"policy": {"embed": 64, "hidden": 128}},
                            state_dict=small.state_dict())
    with pytest.raises(CheckpointError, match="wrong shape"):
        PolicyController.from_checkpoint(wrong)
    broken = tmp_path / "b.pt"
    broken.write_bytes(wrong.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        PolicyController.from_checkpoint(broken)
