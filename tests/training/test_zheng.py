"""Zheng et al. baseline: every gene acts, population batching is exact, fitness, bounds, GA, run folder."""

import json

import pytest
import torch

from sim.env import LeaderFollowerEnv
from sim.scenario import LeaderFollowerConfig
from training.zheng.flocking import (
    GENE_BOUNDS,
    GENE_NAMES,
    N_GENES,
    ZhengFlocking,
    check_genes,
    clip_genes,
    genes_to_dict,
    load_genome_controller,
    save_genome,
)
from training.zheng.ga import GAConfig, fitness, next_generation, privacy_term, task_objective
from training.zheng.rollout import rollout_population
from training.zheng.stage import train_zheng

LOW = torch.tensor([b[0] for b in GENE_BOUNDS], dtype=torch.float64)
HIGH = torch.tensor([b[1] for b in GENE_BOUNDS], dtype=torch.float64)
MID = (LOW + HIGH) / 2


def random_states(batch: int = 256, n: int = 6, seed: int = 0) -> torch.Tensor:
    """Observations (B, n, 6) with agents 0.05–2.5 apart and assorted velocities: every rule gets tested."""
    gen = torch.Generator().manual_seed(seed)
    scale = torch.rand(batch, 1, 1, generator=gen) * 0.8 + 0.05
    pos = (torch.rand(batch, n, 2, generator=gen) * 2 - 1) * scale
    vel = (torch.rand(batch, n, 2, generator=gen) * 2 - 1) * 0.8
    goal = torch.rand(batch, 2, generator=gen) * 2 - 1
    obs = torch.cat([vel, pos, torch.zeros_like(pos)], dim=-1)
    obs[:, 0, 4:6] = goal - pos[:, 0]
    return obs


@pytest.mark.parametrize("k", range(N_GENES), ids=list(GENE_NAMES))
def test_each_gene_changes_the_actions(k):
    obs = random_states()
    base = ZhengFlocking(MID).act(obs)
    for target in (LOW[k], HIGH[k]):
        genes = MID.clone()
        genes[k] = target
        if bool((ZhengFlocking(genes).act(obs) != base).any()):
            return
    pytest.fail(f"gene {GENE_NAMES[k]} has no effect on the actions")


def test_followers_do_not_use_the_goal():
    obs = random_states()
    moved = obs.clone()
    moved[:, 0, 4:6] += 0.5
    a, b = ZhengFlocking(MID).act(obs), ZhengFlocking(MID).act(moved)
    assert torch.equal(a[:, 1:], b[:, 1:])
    assert bool((a[:, 0] != b[:, 0]).any())


def test_followers_are_equivariant_to_reordering_followers():
    obs = random_states()
    perm = torch.tensor([0, 3, 1, 5, 2, 4])
    a = ZhengFlocking(MID).act(obs)
    b = ZhengFlocking(MID).act(obs[:, perm])
    assert torch.equal(a[:, perm], b)


def _genomes(p: int, seed: int = 1) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return LOW + (HIGH - LOW) * torch.rand(p, N_GENES, generator=gen, dtype=torch.float64)


def test_population_batch_equals_separate_runs():
    p, b = 3, 5
    genes = _genomes(p)
    cfg = LeaderFollowerConfig(n_agents=6)
    env = LeaderFollowerEnv(cfg, p * b, dtype=torch.float64)
    obs = env.reset(3)
    start = (env.pos.clone(), env.vel.clone(), env.goal.clone())
    together = ZhengFlocking(genes)
    batched = []
    for _ in range(cfg.steps):
        a = together.act(obs)
        batched.append(a)
        obs = env.step(a).obs
    batched = torch.stack(batched)  # (T, P·B, n)
    for i in range(p):
        sl = slice(i * b, (i + 1) * b)
        alone_env = LeaderFollowerEnv(cfg, b, dtype=torch.float64)
        obs = alone_env.set_state(start[0][sl], start[1][sl], start[2][sl])
        alone = ZhengFlocking(genes[i])
        for t in range(cfg.steps):
            a = alone.act(obs)
            assert torch.equal(a, batched[t, sl]), f"genome {i} differs at step {t}"
            obs = alone_env.step(a).obs


def test_batch_must_be_a_multiple_of_the_population():
    with pytest.raises(ValueError, match="multiple of the population"):
        ZhengFlocking(_genomes(3)).act(random_states(batch=4))


def test_rollout_population_shapes_and_display_order():
    ro = rollout_population(_genomes(2), 4, LeaderFollowerConfig(n_agents=6, steps=5), seed=0)
    assert ro.positions.shape == (8, 6, 6, 2) and ro.leader.shape == (8,)
    assert ro.success.shape == (2, 4) and ro.worst_distance.shape == (2, 4)
    assert int(ro.leader.min()) >= 0 and int(ro.leader.max()) < 6


# ------------------------------------------------------------------------------------------ bounds

def test_out_of_bounds_genes_are_refused_with_the_gene_name():
    genes = MID.clone()
    genes[GENE_NAMES.index("follower_r_coh")] = 2.5
    with pytest.raises(ValueError, match="follower_r_coh"):
        ZhengFlocking(genes)
    genes = MID.clone()
    genes[0] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        check_genes(genes)
    with pytest.raises(ValueError, match=r"shape \(P, 13\)"):
        check_genes(torch.zeros(12))


def test_clip_genes_puts_every_gene_inside_its_bounds():
    wild = torch.stack([LOW - 1, HIGH + 1, MID])
    clipped = clip_genes(wild)
    assert torch.equal(clipped[0], LOW) and torch.equal(clipped[1], HIGH) and torch.equal(clipped[2], MID)
    check_genes(clipped)


def test_genome_json_round_trip_and_bad_files(tmp_path):
    path = save_genome(tmp_path / "g.json", MID, position_gain=2.5, metrics={"success_rate": 0.5})
    ctrl = load_genome_controller(path)
    assert torch.equal(ctrl.genes[0], MID) and ctrl.position_gain == 2.5 and ctrl.name == "zheng"
    data = json.loads(path.read_text())
    data["genes"]["leader_w_coh"] = 3.0
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="leader_w_coh"):
        load_genome_controller(path)
    del data["genes"]["v_leader"]
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="missing: v_leader"):
        load_genome_controller(path)
    path.write_text("not json")
    with pytest.raises(ValueError, match="not a genome JSON"):
        load_genome_controller(path)
    with pytest.raises(FileNotFoundError):
        load_genome_controller(tmp_path / "missing.json")


# ----------------------------------------------------------------------------------------- fitness

def test_task_objective_on_hand_made_inputs():
    success = torch.tensor([[1, 1, 1, 1], [1, 0, 0, 0], [0, 0, 0, 0]], dtype=torch.bool)
    worst = torch.tensor([[0.1] * 4, [0.2, 0.4, 0.4, 0.2], [3.0] * 4])
    task = task_objective(success, worst)
    # ½(1 − S) + ½·min(1, M): S = 1, M = 0.1 | S = 0.25, M = 0.3 | S = 0, M = 3 → clipped to 1.
    torch.testing.assert_close(task, torch.tensor([0.05, 0.525, 1.0], dtype=torch.float64))


def test_privacy_rewards_a_fooled_observer():
    ce = torch.tensor([0.0, 1.0, 3.0], dtype=torch.float64)
    torch.testing.assert_close(privacy_term(ce), torch.tensor([1.0, 0.5, 0.25], dtype=torch.float64))
    with pytest.raises(ValueError):
        privacy_term(torch.tensor([-0.1]))


def test_fitness_on_hand_made_inputs():
    task = torch.tensor([0.8, 0.7, 0.3, 0.3, 0.5], dtype=torch.float64)
    ce = torch.tensor([5.0, 0.0, 0.0, 3.0, 1.0], dtype=torch.float64)
    fit = fitness(task, ce, beta=0.5, task_poor=0.6)
    # Poor (task > 0.6): 1 + task, whatever the observer does. Good: 0.5·task + 0.5/(CE + 1).
    torch.testing.assert_close(fit, torch.tensor([1.8, 1.7, 0.65, 0.275, 0.5], dtype=torch.float64))
    order = torch.argsort(fit).tolist()
    assert order == [3, 4, 2, 1, 0]  # a fooled observer wins among good genomes; poor ones come last


# --------------------------------------------------------------------------------------------- GA

def test_next_generation_truncation_elitism_and_bounds():
    cfg = GAConfig(population=10, crossover=0.0, mutation=0.0, truncation=0.3)
    lo, hi = torch.tensor(cfg.search_bounds, dtype=torch.float64).unbind(-1)
    pop = lo + (hi - lo) * torch.rand(10, N_GENES, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    fit = torch.arange(10, dtype=torch.float64).flip(0)  # genome 9 is the best
    nxt = next_generation(pop, fit, cfg, torch.Generator().manual_seed(0))
    assert nxt.shape == pop.shape
    assert torch.equal(nxt[0], pop[9])  # the elite survives unchanged
    parents = {tuple(pop[i].tolist()) for i in (9, 8, 7)}
    assert all(tuple(row.tolist()) in parents for row in nxt)  # no crossover/mutation: copies of the top 30%
    cfg = GAConfig(population=10, crossover=1.0, mutation=0.5)
    nxt = next_generation(pop, fit, cfg, torch.Generator().manual_seed(0))
    assert bool(((nxt >= lo) & (nxt <= hi)).all())
    assert not torch.equal(nxt[1:], pop[[9] * 9])


def test_ga_config_refuses_bad_settings():
    for bad in ({"population": 1}, {"crossover": 1.5}, {"mutation": -0.1}, {"beta": 2.0},
                {"search_bounds": [[0.0, 3.0]] * N_GENES}):
        with pytest.raises(ValueError):
            GAConfig(**bad).validate()


class ConstantObserver:
    """A stand-in observer: fixed cross-entropy, counts updates."""

    def __init__(self):
        self.updated = 0

    def cross_entropy(self, positions, leader):
        return torch.full((positions.shape[0],), 1.0, dtype=torch.float64)

    def update(self, positions, leader):
        self.updated += positions.shape[0]
        return 0.0


def test_run_ga_with_a_stand_in_observer():
    from training.zheng.ga import run_ga

    cfg = GAConfig(generations=2, population=4, episodes=3, final_episodes=3, eval_episodes=5, task_poor=1.0)
    obs = ConstantObserver()
    result = run_ga(cfg, obs, progress=False)
    assert len(result.history) == 2 and obs.updated == 2 * 4 * 3  # task_poor = 1: every genome is good
    check_genes(result.best_genome)
    for goal_set in ("region", "top"):
        assert 0.0 <= result.metrics[goal_set]["success_rate"] <= 1.0


def test_train_zheng_writes_a_usable_run_folder(tmp_path):
    from training.adversary.networks import load_adversary
    from training.controllers import load_controller

    cfg = GAConfig(generations=2, population=4, episodes=4, final_episodes=4, eval_episodes=8, cnn_steps=1,
                   initial=genes_to_dict(MID))
    run = tmp_path / "run"
    train_zheng(cfg, run, progress=False)
    for name in ("genome.json", "cnn.pt", "fitness.csv", "fitness.png", "config.json", "train.log"):
        assert (run / name).is_file(), name
    genome = json.loads((run / "genome.json").read_text())
    assert genome["provenance"]["command"] and genome["provenance"]["packages"]["torch"]
    assert set(genome["metrics"]["top"]) >= {"success_rate", "cnn_accuracy"}
    assert genome["ga"]["top_goal_share"] == 0.5
    assert len((run / "fitness.csv").read_text().splitlines()) == 3
    ctrl = load_controller(str(run / "genome.json"))
    assert ctrl.act(random_states(batch=2)).shape == (2, 6)
    assert load_adversary(run / "cnn.pt").num_params() > 0


def test_cli_train_zheng(tmp_path, capsys):
    from app.cli import main

    out = tmp_path / "cli"
    rc = main(["train", "zheng", "--generations", "1", "--population", "2", "--episodes", "2", "--eval-episodes", "4",
               "--out", str(out), "--no-progress"])
    assert rc == 0 and (out / "genome.json").is_file()
    out_text = capsys.readouterr().out
    assert "region: success" in out_text and "top: success" in out_text
    assert main(["train", "zheng", "--population", "1", "--out", str(tmp_path / "bad")]) == 2
