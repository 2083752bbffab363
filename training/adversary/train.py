"""Supervised training and evaluation of the adversaries (Table I: ``training.adversary.table``).

Training (``train_adversary``): cross-entropy against the leader's display slot at every step the
model predicts (the final step only for the CNN), a seeded 20 % validation split, Adam (lr 5e-3)
with the learning rate multiplied by 0.99 after every epoch, batches of 20 episodes, early
stopping on the validation loss (the best epoch's weights are kept), a tqdm bar, and a run folder
with the checkpoint (config + metrics), ``config.json``, ``metrics.json``, ``scalars.csv`` and
TensorBoard events, ``train.log`` and the data (``train.npz``, ``test.npz``).

Evaluation (``evaluate_adversary``): accuracy at the final step, accuracy and confidence at every
step, parameter count.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from sim.episodes import Episodes
from training.adversary.data import AdversaryData, as_tensors, split_indices
from training.adversary.networks import Adversary, RandomGuess, build_adversary, save_adversary
from training.figures import pyplot, save_figure

__all__ = ["TrainConfig", "TrainResult", "train_adversary", "evaluate_adversary", "adversary_loss", "shuffle_slots",
           "run_training", "plot_history"]


@dataclass
class TrainConfig:
    """Settings of one adversary training run (defaults: the paper's, see method-facts.md)."""

    model: str = "scalable_lstm"
    """scalable_lstm, lstm or cnn."""
    model_kwargs: dict[str, Any] = field(default_factory=dict)
    """Constructor arguments; n_agents (and steps for the CNN) are filled in from the data."""
    epochs: int = 200
    """At most this many passes over the training split."""
    batch_size: int = 20
    """Episodes per gradient step."""
    lr: float = 5e-3
    """Adam learning rate at the first epoch."""
    lr_decay: float = 0.99
    """Learning rate factor applied after every epoch."""
    val_fraction: float = 0.2
    """Share of the training episodes held out for validation and early stopping."""
    patience: int = 20
    """Stop after this many epochs without a lower validation loss."""
    seed: int = 0
    """Seeds the weights, the split and the batch order."""
    grad_clip: float = 1.0
    """Gradient-norm clip (LSTMs on raw positions can spike early on)."""
    mirror: bool = False
    """Augment: flip x of a random half of every batch (the task is symmetric about x = 0)."""
    permute_slots: bool = False
    """Augment: shuffle the agent slots of every episode (labels follow); slot order carries no
    information, so this only helps the fixed-slot models (LSTM, CNN); Scalable-LSTM is equivariant."""
    keep: str = "val_loss"
    """Which epoch's weights training returns: ``val_loss`` (the lowest validation loss, every step
    counted), ``val_accuracy`` (the highest final-step validation accuracy) or ``last`` (the last epoch
    run). ``benchmarks/table1_gaps.py`` measures what the choice does to Table I."""
    step_weights: str = "uniform"
    """Cross-entropy weight of each predicted step: ``uniform`` (the paper) or ``linear`` (step t
    weighs t, mean 1: the late steps, where the leader can be told apart, count more). Early
    stopping uses the same weights."""


@dataclass
class TrainResult:
    model: Adversary
    history: list[dict[str, float]]
    metrics: dict[str, Any]
    run_dir: Path | None = None


STEP_WEIGHTS = ("uniform", "linear")
KEEP = ("val_loss", "val_accuracy", "last")


def adversary_loss(logits: torch.Tensor, leader: torch.Tensor, step_weights: str = "uniform") -> torch.Tensor:
    """Mean cross-entropy over every predicted step; logits ``(B, T', n)``, leader ``(B,)`` slots.

    ``step_weights="linear"`` weighs step t (1-based) by t / mean(1..T') instead of 1.
    """
    b, t, n = logits.shape
    if step_weights == "uniform":
        return nn.functional.cross_entropy(logits.reshape(b * t, n), leader.repeat_interleave(t))
    if step_weights != "linear":
        raise ValueError(f"step_weights must be one of {', '.join(STEP_WEIGHTS)}, got {step_weights!r}")
    ce = nn.functional.cross_entropy(logits.reshape(b * t, n), leader.repeat_interleave(t), reduction="none")
    w = torch.arange(1, t + 1, dtype=ce.dtype, device=ce.device)
    return (ce.view(b, t) * (w / w.mean())).mean()


def shuffle_slots(positions: torch.Tensor, leader: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Each episode's agents in a fresh random slot order, and the leader's new slot."""
    b, _, n, _ = positions.shape
    perm = torch.argsort(torch.rand(b, n, generator=gen), dim=1)  # new slot j shows old slot perm[:, j]
    shuffled = torch.gather(positions, 2, perm[:, None, :, None].expand_as(positions))
    return shuffled, torch.argmax((perm == leader[:, None]).long(), dim=1)


def _fill_kwargs(cfg: TrainConfig, positions: torch.Tensor) -> dict[str, Any]:
    kwargs = dict(cfg.model_kwargs)
    if cfg.model in ("lstm", "cnn"):
        kwargs.setdefault("n_agents", int(positions.shape[2]))
    if cfg.model == "cnn":
        kwargs.setdefault("steps", int(positions.shape[1]))
    return kwargs


@torch.no_grad()
def _batched_logits(model: Adversary, positions: torch.Tensor, batch: int = 2000) -> torch.Tensor:
    return torch.cat([model(positions[i:i + batch]) for i in range(0, positions.shape[0], batch)])


@torch.no_grad()
def evaluate_adversary(model: Adversary, episodes: Episodes | tuple[torch.Tensor, torch.Tensor]) -> dict[str, Any]:
    """Final-step accuracy, accuracy / confidence / true-leader probability per step, params.

    ``accuracy_per_step[t]`` is the accuracy from frames ``0..t`` (one entry only for a model that
    predicts at the final step). Confidence is the probability the model gives its own guess.
    """
    positions, leader = as_tensors(episodes) if isinstance(episodes, Episodes) else episodes
    was_training = model.training
    model.eval()
    try:
        logits = _batched_logits(model, positions)
        # RandomGuess's belief is exactly uniform; its logits are only there to draw the guess.
        proba = model.predict_proba(positions) if isinstance(model, RandomGuess) else torch.softmax(logits, -1)
    finally:
        model.train(was_training)
    guess = logits.argmax(-1)  # (E, T')
    correct = (guess == leader[:, None]).float()
    confidence = proba.gather(-1, guess.unsqueeze(-1)).squeeze(-1)
    leader_p = proba.gather(-1, leader.view(-1, 1, 1).expand(-1, proba.shape[1], 1)).squeeze(-1)
    return {
        "accuracy": float(correct[:, -1].mean()),
        "accuracy_per_step": [round(float(a), 4) for a in correct.mean(0)],
        "confidence_per_step": [round(float(c), 4) for c in confidence.mean(0)],
        "leader_probability_per_step": [round(float(p), 4) for p in leader_p.mean(0)],
        "loss": float(adversary_loss(logits, leader)) if model.num_params() else float(np.log(positions.shape[2])),
        "params": model.num_params(),
        "episodes": int(positions.shape[0]),
        "n_agents": int(positions.shape[2]),
        "frames": int(positions.shape[1]),
    }


def train_adversary(train: Episodes, cfg: TrainConfig, *, run_dir: Path | None = None, progress: bool = True,
                    test: Episodes | None = None, extra_tests: dict[str, Episodes] | None = None) -> TrainResult:
    """Train ``cfg.model`` on ``train`` (its validation split is carved out here); see the module doc.

    ``test`` gives ``test_accuracy`` in the metrics; every ``extra_tests[name]`` (another team size,
    goals at the top) gives ``test_accuracy_{name}``, where the model can take those episodes.
    """
    if cfg.model not in ("scalable_lstm", "lstm", "cnn", "set_observer"):
        raise ValueError(f"cannot train adversary {cfg.model!r}; choose scalable_lstm, lstm, cnn or set_observer")
    if cfg.epochs < 1 or cfg.batch_size < 1:
        raise ValueError(f"epochs and batch size must be >= 1, got {cfg.epochs} and {cfg.batch_size}")
    if cfg.keep not in KEEP:
        raise ValueError(f"keep must be one of {', '.join(KEEP)}, got {cfg.keep!r}")
    if cfg.step_weights not in STEP_WEIGHTS:
        raise ValueError(f"step_weights must be one of {', '.join(STEP_WEIGHTS)}, got {cfg.step_weights!r}")
    positions, leader = as_tensors(train)
    train_idx, val_idx = split_indices(positions.shape[0], cfg.val_fraction, cfg.seed)
    if len(val_idx) == 0:
        raise ValueError("early stopping needs a validation split: use val_fraction > 0 and at least 2 episodes")
    tr_x, tr_y = positions[train_idx], leader[train_idx]
    va = (positions[val_idx], leader[val_idx])

    torch.manual_seed(cfg.seed)
    model = build_adversary(cfg.model, **_fill_kwargs(cfg, positions))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay)
    gen = torch.Generator().manual_seed(cfg.seed)

    logger = scalars = None
    if run_dir is not None:
        from training.runs import ScalarLogger, run_logger, write_config

        write_config(run_dir, cfg)
        logger, scalars = run_logger(run_dir), ScalarLogger(run_dir)
        logger.info("training %s (%d params) on %d episodes of %s, %d validation", cfg.model, model.num_params(),
                    len(train_idx), train.controller, len(val_idx))

    best = {"val_loss": float("inf"), "epoch": -1}
    best_state = copy.deepcopy(model.state_dict())
    kept_accuracy, kept_epoch = -1.0, -1
    history: list[dict[str, float]] = []
    t0 = time.perf_counter()
    bar = tqdm(range(cfg.epochs), desc=f"adversary {cfg.model}", disable=not progress, unit="epoch")
    for epoch in bar:
        model.train()
        order = torch.randperm(len(train_idx), generator=gen)
        total = 0.0
        for start in range(0, len(order), cfg.batch_size):
            mb = order[start:start + cfg.batch_size]
            x = tr_x[mb]
            if cfg.mirror:
                flip = torch.rand(len(mb), generator=gen) < 0.5
                x = x.clone()
                x[flip, ..., 0] *= -1.0
            y = tr_y[mb]
            if cfg.permute_slots:
                x, y = shuffle_slots(x, y, gen)
            loss = adversary_loss(model(x), y, cfg.step_weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            total += float(loss.detach()) * len(mb)
        sched.step()
        val = evaluate_adversary(model, va)
        if cfg.step_weights != "uniform":
            model.eval()
            val["loss"] = float(adversary_loss(_batched_logits(model, va[0]), va[1], cfg.step_weights))
        row = {"epoch": epoch, "losses/train": total / len(order), "losses/val": val["loss"],
               "charts/val_accuracy": val["accuracy"], "charts/lr": opt.param_groups[0]["lr"]}
        history.append(row)
        if scalars is not None:
            scalars.log(epoch, {k: v for k, v in row.items() if k != "epoch"})
        if val["loss"] < best["val_loss"] - 1e-5:
            best = {"val_loss": val["loss"], "val_accuracy": val["accuracy"], "epoch": epoch}
            if cfg.keep == "val_loss":
                best_state = copy.deepcopy(model.state_dict())
        if cfg.keep == "val_accuracy" and val["accuracy"] > kept_accuracy:
            kept_accuracy, kept_epoch = val["accuracy"], epoch
            best_state = copy.deepcopy(model.state_dict())
        bar.set_postfix(loss=f"{row['losses/train']:.3f}", val_acc=f"{val['accuracy']:.3f}", best=best["epoch"])
        if epoch - best["epoch"] >= cfg.patience:
            break
    if cfg.keep == "last":
        best_state, kept_epoch = model.state_dict(), len(history) - 1
    elif cfg.keep == "val_loss":
        kept_epoch = best["epoch"]
    model.load_state_dict(best_state)
    model.eval()
    metrics: dict[str, Any] = {
        "model": cfg.model, "params": model.num_params(), "epochs_run": len(history), "best_epoch": best["epoch"],
        "kept_epoch": kept_epoch,
        # Capacity check: a model that cannot fit its own training split is short of capacity or
        # optimisation, not of data.
        "train_accuracy": evaluate_adversary(model, (tr_x, tr_y))["accuracy"],
        "val_loss": best["val_loss"], "val_accuracy": best.get("val_accuracy"), "train_seconds": round(time.perf_counter() - t0, 1),
        "train_episodes": len(train_idx), "val_episodes": len(val_idx), "controller": train.controller,
        "n_agents": train.n_agents, "data_seed": train.seed,
    }
    if test is not None:
        ev = evaluate_adversary(model, test)
        metrics.update({"test_accuracy": ev["accuracy"], "test_episodes": ev["episodes"],
                        "test_accuracy_per_step": ev["accuracy_per_step"]})
    for name, episodes in (extra_tests or {}).items():
        try:
            metrics[f"test_accuracy_{name}"] = evaluate_adversary(model, episodes)["accuracy"]
        except ValueError as exc:  # a fixed-size model shown another team size or length
            metrics[f"test_accuracy_{name}"] = None
            if logger is not None:
                logger.info("no %s accuracy: %s", name, exc)
    if run_dir is not None:
        save_adversary(run_dir / "checkpoint.pt", model, metrics=metrics, train_config=asdict(cfg))
        (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
        logger.info("done: %s", json.dumps({k: v for k, v in metrics.items() if k != "test_accuracy_per_step"}))
        scalars.close()
    return TrainResult(model, history, metrics, run_dir)


def run_training(data: AdversaryData, cfg: TrainConfig, run_dir: Path, progress: bool = True,
                 extra_tests: dict[str, Episodes] | None = None) -> TrainResult:
    """Save the data into the run folder, train, and write the learning-curve plot."""
    data.save(run_dir)
    result = train_adversary(data.train, cfg, run_dir=run_dir, progress=progress, test=data.test, extra_tests=extra_tests)
    plot_history(result.history, run_dir / "learning_curve.png", title=f"{cfg.model} on {data.train.controller}")
    return result


def plot_history(history: list[dict[str, float]], path: Path, title: str = "") -> Path:
    """The learning curve: training and validation loss, validation accuracy, per epoch."""
    plt = pyplot()
    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(ep, [h["losses/train"] for h in history], label="train")
    ax[0].plot(ep, [h["losses/val"] for h in history], label="validation")
    ax[0].set(xlabel="epoch", ylabel="cross-entropy (all steps)")
    ax[0].legend()
    ax[1].plot(ep, [h["charts/val_accuracy"] for h in history])
    ax[1].set(xlabel="epoch", ylabel="validation accuracy (final step)", ylim=(0, 1.02))
    fig.suptitle(title)
    return save_figure(fig, path, 120)
