"""The Zheng et al. baseline: a genetic algorithm co-optimising the 13 flocking genes against a CNN.

Each generation rolls the whole population out as **one** batch of ``P·B`` episodes (environment e
uses genome e // B), scores every genome with the fitness below, updates the CNN observer on the good
genomes' trajectories, then breeds the next population.

Fitness (minimised), per genome over its B episodes (the formulas the tests check):

- ``M`` = mean over episodes of the largest final agent–goal distance; ``S`` = team success rate.
- task objective ``task = ½·(1 − S) + ½·min(1, M / TASK_DISTANCE)`` ∈ [0, 1], lower is better.
- ``CE`` = mean over the genome's episodes of the CNN's cross-entropy of the true leader at the final
  step (display order, the leader in a random slot), measured *before* the CNN learns from them.
- ``privacy = 1 / (CE + 1)`` ∈ (0, 1]: 1 for an observer that is sure and right, smaller as the
  observer gets it wrong or unsure, so minimising it rewards hiding the leader.
- while the task is poor (``task > task_poor``): ``fitness = 1 + task`` — the task objective alone; the
  offset ranks every poor genome behind every good one (a good genome's fitness is < 1), which the
  facts' wording leaves open and which keeps selection from preferring a poor task;
- otherwise: ``fitness = β·task + (1 − β)·privacy`` with β = 0.5.

The GA (our own short implementation; see :class:`GAConfig`): truncation selection (the best
``truncation·P`` genomes are the parents, the best one is kept unchanged), blend crossover with
probability ``crossover`` per child, and per-gene mutation with probability ``mutation`` (a fresh
uniform draw inside the search bounds). Genes stay inside the bounds by clipping.

The population's batched rollout: ``training.zheng.rollout``; the CNN: ``training.zheng.cnn``;
the stage into a run folder (``leaderid train zheng``): ``training.zheng.stage``.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from sim.scenario import LeaderFollowerConfig
from training.goals import EVAL_GOAL_SETS, TRAIN_TOP_GOAL_SHARE, eval_scenario
from training.zheng.flocking import (
    ARRIVAL_GAIN,
    DEADBAND,
    GENE_BOUNDS,
    GENE_NAMES,
    N_GENES,
    POSITION_GAIN,
    ZhengFlocking,
    check_genes,
)
from training.zheng.rollout import PopulationRollout, rollout_population

__all__ = ["GAConfig", "TASK_DISTANCE", "task_objective", "privacy_term", "fitness", "next_generation",
           "initial_population", "Observer", "score_population", "run_ga", "evaluate_genome", "GAResult"]

TASK_DISTANCE = 1.0
"""M is divided by this (the arena's half-width) so that the distance part of the task lies in [0, 1]."""

# The search box the GA samples from and clips to. It lies inside the facts' bounds (GENE_BOUNDS);
# separation cut-offs are kept short because a team that must fit in a disc of radius 0.12 cannot
# hold its members 2 apart.
DEFAULT_SEARCH_BOUNDS: tuple[tuple[float, float], ...] = tuple(
    (lo, min(hi, 0.3)) if name.endswith("r_sep") else (lo, hi) for name, (lo, hi) in zip(GENE_NAMES, GENE_BOUNDS, strict=True)
)


@dataclass
class GAConfig:
    """Settings of ``leaderid train zheng`` (saved as config.json in the run folder)."""

    generations: int = 300
    """GA generations (about 4 minutes on a 2-core laptop at the defaults)."""
    population: int = 10
    """Genomes per generation (facts: 10)."""
    episodes: int = 128
    """Episodes per genome and generation (B); the population runs as one batch of P·B."""
    crossover: float = 0.9
    """Probability that a child is a blend of two parents rather than a copy of one (facts: 0.9)."""
    mutation: float = 0.02
    """Probability that a gene is redrawn uniformly inside the search bounds (facts: 0.02)."""
    truncation: float = 0.5
    """Share of the population kept as parents (truncation selection)."""
    elite: int = 1
    """Best genomes copied unchanged into the next generation."""
    blend: float = 0.25
    """Blend crossover reaches this far beyond the parents (BLX-α)."""
    beta: float = 0.5
    """Weight of the task objective once the task is good (facts: 0.5)."""
    task_poor: float = 0.12
    """The task is poor while the task objective is above this: 0.12 is a success rate below about 0.9
    at the usual worst-agent distance of 0.15 (the facts leave "poor" open). Measured at seed 0 (goal
    sets region / top, 1000 test episodes): 0.55 gave success 0.81 / 0.70 (the bundled genome before), 0.16 gave 0.94 / 0.88,
    0.12 gives 0.97 / 0.93, 0.08 gives 0.99 / 0.99 and the task alone 0.995 / 0.984 (with the CNN at
    chance, as it never trains then)."""
    n_agents: int = 6
    top_goal_share: float = TRAIN_TOP_GOAL_SHARE
    """Share of episodes with the goal at the top; the rest in the paper's region. The default is every
    method's training distribution (``training.goals``)."""
    seed: int = 0
    search_bounds: list[list[float]] = field(default_factory=lambda: [list(b) for b in DEFAULT_SEARCH_BOUNDS])
    """Per gene [low, high] the GA samples from and clips to; inside the facts' bounds."""
    initial: dict[str, float] | None = None
    """A genome (by gene name) to seed the first population with; None = all random."""
    cnn_lr: float = 1e-3
    """Adam learning rate of the CNN observer."""
    cnn_steps: int = 10
    """CNN gradient steps per generation on the good trajectories."""
    cnn_batch: int = 64
    """Episodes per CNN gradient step."""
    final_episodes: int = 200
    """Episodes per genome when the last population is scored again to pick the best genome."""
    eval_episodes: int = 1000
    """Test episodes (fresh seeds) of the best genome for the reported metrics."""
    position_gain: float = POSITION_GAIN
    """Controller constant (not a gene): speed asked per unit of position error in cohesion/separation."""
    arrival_gain: float = ARRIVAL_GAIN
    """Controller constant (not a gene): the leader slows down inside v_leader / arrival_gain of the goal."""
    deadband: float = DEADBAND
    """Controller constant (not a gene): velocity-error improvement below which an agent does not thrust."""
    threads: int = 0
    """torch CPU threads (0: leave torch's default)."""

    def scenario(self) -> LeaderFollowerConfig:
        """The training scenario the GA rolls its population out on."""
        return LeaderFollowerConfig(n_agents=self.n_agents, top_goal_share=self.top_goal_share)

    def validate(self) -> None:
        checks = [
            (self.generations >= 0, f"generations must be >= 0, got {self.generations}"),
            (self.population >= 2, f"population must be >= 2, got {self.population}"),
            (self.episodes >= 1, f"episodes must be >= 1, got {self.episodes}"),
            (0.0 <= self.crossover <= 1.0, f"crossover must be a probability in [0, 1], got {self.crossover}"),
            (0.0 <= self.mutation <= 1.0, f"mutation must be a probability in [0, 1], got {self.mutation}"),
            (0.0 < self.truncation <= 1.0, f"truncation must be in (0, 1], got {self.truncation}"),
            (0 <= self.elite < self.population, f"elite must be in [0, population), got {self.elite}"),
            (0.0 <= self.beta <= 1.0, f"beta must be in [0, 1], got {self.beta}"),
            (self.final_episodes >= 1 and self.eval_episodes >= 1, "final_episodes and eval_episodes must be >= 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        bounds = torch.tensor(self.search_bounds, dtype=torch.float64)
        if bounds.shape != (N_GENES, 2) or bool((bounds[:, 0] > bounds[:, 1]).any()):
            raise ValueError(f"search_bounds must be {N_GENES} pairs [low, high] with low <= high")
        check_genes(bounds[:, 0])
        check_genes(bounds[:, 1])


# ----------------------------------------------------------------------------------------- fitness

def task_objective(success: torch.Tensor, worst_distance: torch.Tensor) -> torch.Tensor:
    """Task objective ``(P,)`` from team success ``(P, B)`` (bool/0-1) and the largest final distance ``(P, B)``.

    ``½·(1 − S) + ½·min(1, M / TASK_DISTANCE)`` with S and M the means over the B episodes; 0 is
    every agent on the goal in every episode, 1 is no success and the team a whole arena away.
    """
    s = success.to(torch.float64).mean(-1)
    m = worst_distance.to(torch.float64).mean(-1)
    return 0.5 * (1.0 - s) + 0.5 * torch.clamp(m / TASK_DISTANCE, max=1.0)


def privacy_term(cross_entropy: torch.Tensor) -> torch.Tensor:
    """``1 / (CE + 1)``: high when the observer names the leader confidently, low when it is fooled."""
    if bool((cross_entropy < 0).any()):
        raise ValueError("cross-entropy cannot be negative")
    return 1.0 / (cross_entropy + 1.0)


def fitness(task: torch.Tensor, cross_entropy: torch.Tensor, beta: float = 0.5, task_poor: float = 0.12) -> torch.Tensor:
    """Fitness to minimise ``(P,)``: ``1 + task`` while the task is poor, else ``β·task + (1 − β)·privacy``."""
    good = beta * task + (1.0 - beta) * privacy_term(cross_entropy)
    return torch.where(task > task_poor, 1.0 + task, good)


# --------------------------------------------------------------------------------------- operators

def _bounds(cfg: GAConfig) -> tuple[torch.Tensor, torch.Tensor]:
    b = torch.tensor(cfg.search_bounds, dtype=torch.float64)
    return b[:, 0], b[:, 1]


def initial_population(cfg: GAConfig, gen: torch.Generator) -> torch.Tensor:
    """``(P, 13)`` uniform inside the search bounds; the first genome is ``cfg.initial`` when given."""
    lo, hi = _bounds(cfg)
    pop = lo + (hi - lo) * torch.rand((cfg.population, N_GENES), generator=gen, dtype=torch.float64)
    if cfg.initial is not None:
        from training.zheng.flocking import genes_from_dict

        pop[0] = torch.minimum(torch.maximum(genes_from_dict(cfg.initial), lo), hi)
    return pop


def next_generation(pop: torch.Tensor, fit: torch.Tensor, cfg: GAConfig, gen: torch.Generator) -> torch.Tensor:
    """Truncation selection, elitism, blend crossover and uniform-reset mutation; all vectorised."""
    p = pop.shape[0]
    lo, hi = _bounds(cfg)
    order = torch.argsort(fit)
    n_parents = max(2, int(round(cfg.truncation * p)))
    parents = pop[order[:n_parents]]
    n_children = p - cfg.elite
    i = torch.randint(n_parents, (n_children,), generator=gen)
    j = torch.randint(n_parents, (n_children,), generator=gen)
    a, b = parents[i], parents[j]
    alpha = (1.0 + 2.0 * cfg.blend) * torch.rand((n_children, N_GENES), generator=gen, dtype=pop.dtype) - cfg.blend
    cross = torch.rand((n_children, 1), generator=gen, dtype=pop.dtype) < cfg.crossover
    children = torch.where(cross, a + alpha * (b - a), a)
    mutate = torch.rand((n_children, N_GENES), generator=gen, dtype=pop.dtype) < cfg.mutation
    fresh = lo + (hi - lo) * torch.rand((n_children, N_GENES), generator=gen, dtype=pop.dtype)
    children = torch.where(mutate, fresh, children)
    children = torch.minimum(torch.maximum(children, lo), hi)
    return torch.cat([pop[order[:cfg.elite]], children])


# ------------------------------------------------------------------------------- observer interface

class Observer(Protocol):
    """What the GA needs of an adversary: per-episode cross-entropy and an online update."""

    def cross_entropy(self, positions: torch.Tensor, leader: torch.Tensor) -> torch.Tensor:
        """``(E,)`` cross-entropy of the true leader slot ``leader (E,)`` from ``positions (E, T+1, n, 2)``."""
        ...

    def update(self, positions: torch.Tensor, leader: torch.Tensor) -> float:
        """Learn from these episodes; returns the last training loss."""
        ...


# --------------------------------------------------------------------------------------------- GA

@dataclass
class GAResult:
    best_genome: torch.Tensor
    history: list[dict[str, float]]
    metrics: dict[str, Any]
    run_dir: Path | None = None


def score_population(pop: torch.Tensor, cfg: GAConfig, observer: Observer, episodes: int, seed: int
                     ) -> tuple[PopulationRollout, dict[str, torch.Tensor]]:
    """Roll the population out as one batch and compute task, CE, privacy and fitness per genome."""
    ro = rollout_population(pop, episodes, cfg.scenario(), seed, cfg.position_gain, cfg.arrival_gain, cfg.deadband)
    task = task_objective(ro.success, ro.worst_distance)
    ce = observer.cross_entropy(ro.positions, ro.leader).view(pop.shape[0], episodes).mean(-1)
    fit = fitness(task, ce, cfg.beta, cfg.task_poor)
    return ro, {"task": task, "ce": ce, "privacy": privacy_term(ce), "fitness": fit,
                "success": ro.success.double().mean(-1), "worst_distance": ro.worst_distance.double().mean(-1)}


def run_ga(cfg: GAConfig, observer: Observer, *, run_dir: Path | None = None, progress: bool = True,
           log=None) -> GAResult:
    """The co-optimisation loop; writes fitness.csv into ``run_dir`` as it goes."""
    cfg.validate()
    gen = torch.Generator().manual_seed(cfg.seed)
    pop = initial_population(cfg, gen)
    history: list[dict[str, float]] = []
    bar = _progress(cfg.generations, progress)
    t0 = time.perf_counter()
    for g in range(cfg.generations):
        ro, s = score_population(pop, cfg, observer, cfg.episodes, seed=cfg.seed * 1_000_003 + g)
        good = s["task"] <= cfg.task_poor
        cnn_loss = float("nan")
        if bool(good.any()):
            env_good = good.repeat_interleave(cfg.episodes)
            cnn_loss = observer.update(ro.positions[env_good], ro.leader[env_good])
        b = int(torch.argmin(s["fitness"]))
        row = {"generation": g, "best_fitness": float(s["fitness"][b]), "mean_fitness": float(s["fitness"].mean()),
               "best_task": float(s["task"][b]), "best_success": float(s["success"][b]),
               "best_worst_distance": float(s["worst_distance"][b]), "best_cross_entropy": float(s["ce"][b]),
               "best_privacy": float(s["privacy"][b]), "mean_success": float(s["success"].mean()),
               "good_genomes": int(good.sum()), "cnn_loss": cnn_loss, "seconds": round(time.perf_counter() - t0, 2)}
        history.append(row)
        if log is not None:
            log.info(json.dumps(row))
        if run_dir is not None:
            write_history(run_dir, history)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(fit=f"{row['best_fitness']:.3f}", succ=f"{row['best_success']:.2f}", ce=f"{row['best_cross_entropy']:.2f}")
        pop = next_generation(pop, s["fitness"], cfg, gen)
    if bar is not None:
        bar.close()
    # The last population, scored again on more episodes against the final CNN, names the best genome.
    _, final = score_population(pop, cfg, observer, cfg.final_episodes, seed=cfg.seed * 1_000_003 + 900_000)
    best = pop[int(torch.argmin(final["fitness"]))].clone()
    metrics = evaluate_genome(best, cfg, observer)
    metrics["train_seconds"] = round(time.perf_counter() - t0, 1)
    return GAResult(best, history, metrics, run_dir)


@torch.no_grad()
def evaluate_genome(genome: torch.Tensor, cfg: GAConfig, observer: Observer | None = None) -> dict[str, Any]:
    """Task metrics of one genome on fresh test seeds and, given one, the observer's accuracy and CE."""
    from sim.rollout import episode_metrics, rollout

    controller = ZhengFlocking(genome, physics=cfg.scenario().physics, position_gain=cfg.position_gain,
                               arrival_gain=cfg.arrival_gain, deadband=cfg.deadband)
    out: dict[str, Any] = {"eval_episodes": cfg.eval_episodes, "eval_seed": cfg.seed + 5_000_000,
                           "top_goal_share": cfg.top_goal_share, "n_agents": cfg.n_agents}
    for goal_set in EVAL_GOAL_SETS:
        ep = rollout(controller, eval_scenario(cfg.n_agents, goal_set), cfg.eval_episodes, seed=cfg.seed + 5_000_000)
        m = episode_metrics(ep)
        out[goal_set] = {"success_rate": m["success_rate"], "task_reward": m["task_reward"],
                         "mean_worst_distance": float(ep.final_distance().max(axis=1).mean())}
        if observer is not None and hasattr(observer, "accuracy"):
            pos = torch.as_tensor(np.ascontiguousarray(ep.positions), dtype=torch.float32)
            leader = torch.as_tensor(ep.leader, dtype=torch.long)
            out[goal_set]["cnn_accuracy"] = observer.accuracy(pos, leader)
            out[goal_set]["cnn_cross_entropy"] = float(observer.cross_entropy(pos, leader).mean())
    return out


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="zheng GA", unit="gen", file=sys.stderr, dynamic_ncols=True)


# ------------------------------------------------------------------------------------- run folder

HISTORY_FIELDS = ("generation", "best_fitness", "mean_fitness", "best_task", "best_success", "best_worst_distance",
                  "best_cross_entropy", "best_privacy", "mean_success", "good_genomes", "cnn_loss", "seconds")


def write_history(run_dir: Path, history: list[dict[str, float]]) -> Path:
    path = run_dir / "fitness.csv"
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=HISTORY_FIELDS)
        w.writeheader()
        w.writerows(history)
    return path
