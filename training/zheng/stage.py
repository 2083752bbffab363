"""The Zheng stage (``leaderid train zheng``, the pipeline's ``zheng``): the GA, its CNN and the genome into a run folder."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from training.figures import pyplot, save_figure
from training.zheng.cnn import CNNObserver
from training.zheng.flocking import save_genome
from training.zheng.ga import GAConfig, GAResult, run_ga

__all__ = ["make_observer", "plot_history", "train_zheng", "run_zheng_stage"]


def plot_history(history: list[dict[str, float]], path: Path) -> Path:
    """Best and mean fitness, and the best genome's success, privacy and task objective, per generation."""
    plt = pyplot()
    g = [r["generation"] for r in history]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax1.plot(g, [r["best_fitness"] for r in history], label="best fitness")
    ax1.plot(g, [r["mean_fitness"] for r in history], label="mean fitness", alpha=0.7)
    ax1.axhline(1.0, color="grey", lw=0.6, ls=":")
    ax1.set_xlabel("generation")
    ax1.set_ylabel("fitness (lower is better; > 1: task poor)")
    ax1.legend()
    ax2.plot(g, [r["best_success"] for r in history], label="team success (best genome)")
    ax2.plot(g, [r["best_privacy"] for r in history], label="privacy 1/(CE+1) (best genome)")
    ax2.plot(g, [r["best_task"] for r in history], label="task objective (best genome)")
    ax2.set_xlabel("generation")
    ax2.set_ylim(0, 1.05)
    ax2.legend(fontsize=8, loc="center right")
    fig.suptitle("Zheng et al. GA: fitness per generation")
    return save_figure(fig, path, 110)


def make_observer(cfg: GAConfig) -> CNNObserver:
    """A fresh Zheng CNN (seeded by ``cfg.seed``) for the GA to co-optimise against."""
    from training.adversary.networks import ZhengCNN

    torch.manual_seed(cfg.seed)
    model = ZhengCNN(n_agents=cfg.n_agents, steps=cfg.scenario().steps + 1)
    return CNNObserver(model, lr=cfg.cnn_lr, steps=cfg.cnn_steps, batch=cfg.cnn_batch, seed=cfg.seed)


def train_zheng(cfg: GAConfig, run_dir: Path, *, progress: bool = True) -> GAResult:
    """The whole stage into ``run_dir``: config.json, fitness.csv/png, genome.json, cnn.pt, train.log."""
    from training.adversary.networks import save_adversary
    from training.provenance import provenance
    from training.runs import run_logger, write_config

    cfg.validate()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_config(run_dir, cfg)
    log = run_logger(run_dir)
    log.info("zheng GA start: %s", json.dumps(asdict(cfg)))
    observer = make_observer(cfg)
    result = run_ga(cfg, observer, run_dir=run_dir, progress=progress, log=log)
    if result.history:
        plot_history(result.history, run_dir / "fitness.png")
    save_adversary(run_dir / "cnn.pt", observer.model, metrics={"co_optimised_with": "zheng", **result.metrics},
                   train_config={"lr": cfg.cnn_lr, "steps_per_generation": cfg.cnn_steps, "batch": cfg.cnn_batch,
                                 "generations": cfg.generations})
    save_genome(run_dir / "genome.json", result.best_genome, position_gain=cfg.position_gain,
                arrival_gain=cfg.arrival_gain, deadband=cfg.deadband, metrics=result.metrics, ga=asdict(cfg), provenance=provenance())
    log.info("zheng GA done: %s", json.dumps(result.metrics))
    return result


def run_zheng_stage(out_dir: str | Path, generations: int | None = None, seed: int = 0, **overrides: Any) -> dict[str, Any]:
    """The pipeline's entry point: the default configuration, optionally fewer generations."""
    if generations is not None:
        overrides["generations"] = generations
    cfg = GAConfig(seed=seed, **overrides)
    result = train_zheng(cfg, Path(out_dir), progress=True)
    return {"genome": "genome.json", "cnn": "cnn.pt", "metrics": result.metrics}

