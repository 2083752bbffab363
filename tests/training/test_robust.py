"""The robust stage: what its observers see, what its followers see, and its hiding penalty."""

import math

import pytest
import torch

from sim.display import leader_slots, to_display
from sim.env import LeaderFollowerEnv
from sim.scenario import LeaderFollowerConfig
from training.team.policy import TeamPolicy
from training.team.ppo import PPOConfig, collect, train_ppo
from training.team.robust import ObserverPopulation, RobustConfig, hiding_penalty


def _rollout(n_envs: int = 64, seed: int = 0):
    env = LeaderFollowerEnv(LeaderFollowerConfig(top_goal_share=0.5), n_envs)
    torch.manual_seed(seed)
    return collect(TeamPolicy(), env, torch.Generator().manual_seed(seed))


def test_observers_see_the_leader_only_in_a_shuffled_slot():
    ro = _rollout()
    seen: list[torch.Tensor] = []

    class Spy(torch.nn.Module):
        def forward(self, positions):
            seen.append(positions.clone())
            return torch.zeros(positions.shape[:3])

    pop = ObserverPopulation(RobustConfig(observers=("scalable_lstm",), reset_every=0))
    pop.members[0].model = Spy()
    pop(ro)
    (x,) = seen
    slots = leader_slots(ro.display_order)
    # What the observer got is the display order: slot `leader` holds internal agent 0's track ...
    internal = ro.positions.transpose(0, 1)  # (B, T+1, n, 2)
    torch.testing.assert_close(x[torch.arange(len(slots)), :, slots], internal[:, :, 0])
    torch.testing.assert_close(x, to_display(ro.positions, ro.display_order))
    # ... and that slot is spread over every slot, not the internal index 0.
    counts = torch.bincount(slots, minlength=6)
    assert (counts > 0).all() and counts[0] < len(slots) / 2
    # The replay that trains the observers holds the same display-order tracks and labels.
    torch.testing.assert_close(pop._replay_x[0], x)
    assert torch.equal(pop._replay_y[0], slots)


def test_followers_inputs_carry_no_goal_information():
    """The followers' observations hold zeros where the leader has goal − position, and their action
    distributions do not change when only the goal does (the leader's do)."""
    ro = _rollout()
    assert torch.all(ro.obs[..., 1:, 4:6] == 0)
    assert torch.any(ro.obs[..., 0, 4:6] != 0)
    policy = TeamPolicy().eval()
    env = LeaderFollowerEnv(LeaderFollowerConfig(), 8)
    env.reset(3)
    obs_a = env.observation()
    env.goal = env.goal + torch.tensor([0.4, -0.3])
    obs_b = env.observation()
    with torch.no_grad():
        logits_a, _ = policy(obs_a)
        logits_b, _ = policy(obs_b)
    torch.testing.assert_close(logits_a[:, 1:], logits_b[:, 1:])
    assert not torch.allclose(logits_a[:, 0], logits_b[:, 0])


@pytest.mark.parametrize("reward", ["prob", "logprob", "indicator"])
def test_hiding_penalty_is_zero_at_chance_and_one_when_sure(reward):
    leader = torch.tensor([2, 4])
    flat = torch.zeros(2, 5, 6)
    sure = torch.full((2, 5, 6), -30.0)
    sure[0, :, 2] = sure[1, :, 4] = 30.0
    wrong = torch.full((2, 5, 6), -30.0)
    wrong[:, :, 0] = 30.0
    torch.testing.assert_close(hiding_penalty(sure, leader, reward), torch.ones(2, 5))
    torch.testing.assert_close(hiding_penalty(wrong, leader, reward), torch.zeros(2, 5))
    if reward != "indicator":  # argmax of a flat row is slot 0, so the indicator is left out here
        torch.testing.assert_close(hiding_penalty(flat, leader, reward), torch.zeros(2, 5))
    half = torch.zeros(1, 1, 6)
    half[0, 0, 2] = math.log(5.0)  # p(leader) = 5 / 10 = 0.5
    expected = {"prob": (0.5 - 1 / 6) * 6 / 5, "logprob": (math.log(0.5) + math.log(6)) / math.log(6), "indicator": 1.0}
    assert hiding_penalty(half, torch.tensor([2]), reward).item() == pytest.approx(expected[reward], abs=1e-5)


def test_population_learns_a_planted_leader_and_penalises_the_team():
    """Rollouts in which the leader alone moves: after a few updates on them the population names it,
    the reward turns negative, and the maximum over the population is at least the mean."""
    ro = _rollout(n_envs=128)
    lead = ro.positions.clone()
    steps = torch.arange(lead.shape[0], dtype=lead.dtype).view(-1, 1) * 0.02
    lead[:, :, 1:] = lead[:1, :, 1:]  # followers stand still at their start
    lead[:, :, 0, 1] = lead[0, :, 0, 1] + steps  # the leader walks up
    planted = type(ro)(**{**ro.__dict__, "positions": lead})
    cfg = dict(observers=("scalable_lstm", "scalable_lstm"), observer_steps=10, observer_batch=64, reset_every=0)
    pop_max = ObserverPopulation(RobustConfig(**cfg, aggregate="max"))
    first = pop_max(planted)
    for update in range(8):
        pop_max.on_update(update, planted)
        reward = pop_max(planted)
    assert reward.mean() < first.mean() - 0.3
    assert pop_max.history[-1]["observer0_scalable_lstm/final_accuracy"] > 0.9
    pop_mean = ObserverPopulation(RobustConfig(**cfg, aggregate="mean"))
    pop_mean.members = pop_max.members
    assert pop_mean(planted).mean() >= reward.mean() - 1e-6


def test_reset_reinitialises_round_robin_and_warms_up():
    ro = _rollout()
    pop = ObserverPopulation(RobustConfig(reset_every=2, warmup_steps=1, observer_steps=1, observer_batch=8))
    before = [m.model for m in pop.members]
    for update in range(5):
        pop(ro)
        pop.on_update(update, ro)
    assert [m.resets for m in pop.members] == [1, 1]  # update 2: observer 0, update 4: observer 1
    assert all(m.model is not b for m, b in zip(pop.members, before, strict=True))


def test_config_errors_name_the_setting():
    with pytest.raises(ValueError, match="reward must be one of"):
        RobustConfig(reward="entropy!")
    with pytest.raises(ValueError, match="observers must be"):
        RobustConfig(observers=("cnn",))
    with pytest.raises(ValueError, match="unknown robust setting"):
        RobustConfig.from_dict({"hiding_wieght": 1.0})


def test_robust_ppo_smoke_runs_through_the_hooks():
    pop = ObserverPopulation(RobustConfig(observers=("scalable_lstm",), observer_steps=1, observer_batch=16,
                                          reset_every=1, warmup_steps=1))
    res = train_ppo(PPOConfig(frames=2 * 32 * 50, n_envs=32), extra_reward=pop, on_update=pop.on_update, progress=False)
    assert len(pop.history) == 2 and pop.members[0].resets == 1
    assert res.history[-1]["charts/extra_return"] <= 0.0


def test_robust_stage_trains_the_blind_follower_variant_when_asked(tmp_path):
    """A sweep point's ``blind_followers = true`` reaches the policy: its checkpoint is the variant
    whose followers are not told who leads, and its config records it; by default the paper's."""
    from training.checkpoint import load_checkpoint
    from training.pipeline.train_all import BUDGETS, stage_robust

    settings = {"observers": ["scalable_lstm"], "observer_steps": 1, "observer_batch": 8, "replay": 1}
    for blind in (True, False):
        run = tmp_path / f"blind{blind}"
        info = stage_robust(run, BUDGETS["smoke"], 0, 1, robust={**settings, "blind_followers": blind})
        policy = load_checkpoint(run / "robust" / "checkpoint.pt")["config"]["policy"]
        assert policy["followers_know_leader"] is (not blind) and info["robust"]["blind_followers"] is blind
    with pytest.raises(ValueError, match="blind_followers must be true or false"):
        RobustConfig(blind_followers="yes")


def test_replay_of_several_team_sizes_gives_batches_of_one_size():
    """Training that cycles team sizes: the replay holds rollouts of 4 and 6 agents; every observer
    batch is one size, and both sizes are drawn."""
    pop = ObserverPopulation(RobustConfig(observers=("scalable_lstm",), observer_steps=1, observer_batch=16, reset_every=0))
    for n in (4, 6, 4):
        env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=n), 8)
        pop(collect(TeamPolicy(), env, torch.Generator().manual_seed(n)))
    shapes = set()
    for _ in range(30):
        x, y = pop._batch()
        assert x.shape[0] == y.shape[0] and 0 <= int(y.max()) < x.shape[2]
        shapes.add(tuple(x.shape[2:]))
    assert shapes == {(4, 2), (6, 2)}
    train_ppo(PPOConfig(frames=2 * 16 * 50, n_envs=16, team_sizes=[3, 5]), extra_reward=pop, on_update=pop.on_update,
              progress=False)
    assert len(pop.history) == 2


def test_train_robust_command_writes_a_run_folder_with_its_population(tmp_path, capsys):
    from app.cli import main
    from training.checkpoint import load_checkpoint

    out = tmp_path / "run"
    assert main(["train", "robust", "--frames", "2000", "--n-envs", "20", "--observers", "scalable_lstm",
                 "--hiding-weight", "3", "--eval-episodes", "10", "--out", str(out)]) == 0
    assert "observers on the last rollouts" in capsys.readouterr().out
    assert load_checkpoint(out / "checkpoint.pt")["config"]["algo"] == "robust"
    assert (out / "observers" / "observer0_scalable_lstm.pt").is_file()
    assert "observer0_scalable_lstm/final_accuracy" in (out / "scalars.csv").read_text().splitlines()[0]


def test_bundled_robust_is_a_controller_everywhere(tmp_path, capsys):
    """`robust` is usable by name like the paper's controllers: evaluate, episodes, stimuli, study files."""
    import json as _json

    from app.cli import main
    from app.study.definition import load_study_definition
    from sim.episodes import load_episodes
    from training.controllers import available_controllers, load_controller
    from training.render.stimuli import build_stimulus_set

    assert "robust" in available_controllers()
    assert load_controller("robust").name == "robust"
    assert main(["evaluate", "--controller", "robust", "--episodes", "20", "--json"]) == 0
    metrics = _json.loads(capsys.readouterr().out)
    assert metrics["episodes"] == 20 and 0.0 <= metrics["success_rate"] <= 1.0
    assert main(["episodes", "--controller", "robust", "--episodes", "3", "--out", str(tmp_path / "e.npz")]) == 0
    assert load_episodes(tmp_path / "e.npz").controller == "robust"
    manifest = build_stimulus_set(tmp_path / "set", ["robust"], demos=0, trials=1, size=96, seconds=1.0, fps=10,
                                  formats=("mp4",), workers=1, progress=False)
    assert "robust" in manifest.read_text()
    import re
    from pathlib import Path

    default = (Path(__file__).resolve().parents[2] / "app" / "studies" / "default.toml").read_text()
    text = re.sub(r'(?m)^conditions = "auto".*$', 'conditions = ["naive", "robust"]', default)
    (tmp_path / "study.toml").write_text(text)
    assert load_study_definition(tmp_path / "study.toml").conditions == ("naive", "robust")
