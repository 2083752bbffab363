"""Supervised training and evaluation of the adversaries, and the paper's Table I with its figures.

Training (``train_adversary``): cross-entropy against the leader's display slot at every step the
model predicts (the final step only for the CNN), a seeded 20 % validation split, Adam (lr 5e-3)
with the learning rate multiplied by 0.99 after every epoch, batches of 20 episodes, early
stopping on the validation loss (the best epoch's weights are kept), a tqdm bar, and a run folder
with the checkpoint (config + metrics), ``config.json``, ``metrics.json``, ``scalars.csv`` and
TensorBoard events, ``train.log`` and the data (``train.npz``, ``test.npz``).

Evaluation (``evaluate_adversary``): accuracy at the final step, accuracy and confidence at every
step, parameter count. ``write_table`` trains the three adversaries on Naive MARL and Scripted PD
episodes and writes Table I (CSV + markdown), the team-size figure and the temporal figures.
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
from training.adversaries import Adversary, RandomGuess, build_adversary, save_adversary
from training.adversary_data import AdversaryData, as_tensors, split_indices

__all__ = ["TrainConfig", "TrainResult", "TableConfig", "train_adversary", "evaluate_adversary", "adversary_loss", "write_table", "shuffle_slots",
           "run_training"]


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
            best_state = copy.deepcopy(model.state_dict())
        bar.set_postfix(loss=f"{row['losses/train']:.3f}", val_acc=f"{val['accuracy']:.3f}", best=best["epoch"])
        if epoch - best["epoch"] >= cfg.patience:
            break
    model.load_state_dict(best_state)
    model.eval()
    metrics: dict[str, Any] = {
        "model": cfg.model, "params": model.num_params(), "epochs_run": len(history), "best_epoch": best["epoch"],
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(ep, [h["losses/train"] for h in history], label="train")
    ax[0].plot(ep, [h["losses/val"] for h in history], label="validation")
    ax[0].set(xlabel="epoch", ylabel="cross-entropy (all steps)")
    ax[0].legend()
    ax[1].plot(ep, [h["charts/val_accuracy"] for h in history])
    ax[1].set(xlabel="epoch", ylabel="validation accuracy (final step)", ylim=(0, 1.02))
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# --- Table I and the figures ----------------------------------------------------------------------

TABLE_MODELS = ("random", "lstm", "cnn", "scalable_lstm")
DISPLAY_NAMES = {"random": "Random guess", "lstm": "LSTM", "cnn": "Zheng et al. (CNN)", "scalable_lstm": "Scalable-LSTM"}
PAPER_TABLE = {"random": (0.20, 0), "lstm": (0.95, 2574), "cnn": (0.97, 109286), "scalable_lstm": (0.99, 936)}
"""Table I of the paper (accuracy on Naive MARL, n = 6; parameter count)."""
CONTROLLER_NAMES = {"naive": "Naive MARL", "scripted_pd": "Scripted PD", "random": "random actions",
                    "zheng": "Zheng et al.", "ours": "Ours", "cotrained": "Co-trained"}


TABLE_SETTINGS = ("paper", "improved")
"""``paper``: the authors' settings (1000 episodes, 200 epochs, batch 20, lr 5e-3 × 0.99 per epoch, the
leader swapped into a random slot with the followers in order, no early stopping: the best validation
epoch is kept). ``improved``: this project's (4000 episodes, batch 50, early stopping with patience 20,
every slot shuffled, x-mirroring, and slot shuffling for the fixed-slot models)."""


@dataclass
class TableConfig:
    """Settings of ``leaderid adversary table``."""

    controllers: tuple[str, ...] = ("naive", "scripted_pd")
    """Teams the adversaries are trained and tested on (the first one also gets the temporal figure)."""
    settings: tuple[str, ...] = TABLE_SETTINGS
    """Training settings, each a column block of the table (see ``TABLE_SETTINGS``)."""
    test_episodes: int = 500
    """Held-out episodes per goal set (the paper's region; the goal at the top)."""
    n_agents: int = 6
    seed: int = 0
    epochs: int = 200
    """At most this many epochs in every setting."""
    team_sizes: tuple[int, ...] = (3, 4, 5, 6, 7, 8, 9, 10)
    scale: float = 1.0
    """Multiplies every training-set size (tests and smoke runs use a small value)."""


def setting_config(setting: str, model: str, cfg: TableConfig) -> tuple[TrainConfig, int, str]:
    """(training settings, training episodes, display layout) of one table setting."""
    if setting == "paper":
        return (TrainConfig(model=model, epochs=cfg.epochs, batch_size=20, lr=5e-3, lr_decay=0.99, patience=cfg.epochs,
                            seed=cfg.seed), max(10, int(1000 * cfg.scale)), "swap")
    if setting == "improved":
        return (TrainConfig(model=model, epochs=cfg.epochs, batch_size=50, lr=5e-3, lr_decay=0.99, patience=20,
                            seed=cfg.seed, mirror=True, permute_slots=model in ("lstm", "cnn")),
                max(10, int(4000 * cfg.scale)), "shuffle")
    raise ValueError(f"unknown table setting {setting!r}; choose from {', '.join(TABLE_SETTINGS)}")


def _mark(flag: bool) -> str:
    return "yes" if flag else "no"


def write_table(out_dir: str | Path, cfg: TableConfig, progress: bool = True) -> dict[str, Any]:
    """Train and evaluate every adversary in every setting on every controller; write Table I, figures, CSVs.

    Training data come from the training goal distribution (``training.goals``); the test sets are
    the paper's region and the goal at the top, the same episodes for every model and setting.
    """
    from training.adversaries import RandomGuess as _Random
    from training.adversary_data import TEST_SEED_OFFSET, rollout_episodes
    from training.goals import TRAIN_TOP_GOAL_SHARE

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    team_rows: list[dict[str, Any]] = []
    temporal: dict[str, dict[str, Any]] = {}
    example = None
    for c_i, controller in enumerate(cfg.controllers):
        tests = {gs: rollout_episodes(controller, cfg.test_episodes, n_agents=cfg.n_agents, goal_at_top=top,
                                      seed=cfg.seed + TEST_SEED_OFFSET + int(top))
                 for gs, top in (("region", False), ("top", True))}
        for setting in cfg.settings:
            data_cache: dict[tuple[int, str], Any] = {}
            for name in TABLE_MODELS:
                info: dict[str, Any] = {}
                if name == "random":
                    if setting != cfg.settings[0]:
                        continue
                    model: Adversary = _Random(seed=cfg.seed)
                else:
                    tcfg, n_train, layout = setting_config(setting, name, cfg)
                    key = (n_train, layout)
                    if key not in data_cache:
                        data_cache[key] = rollout_episodes(controller, n_train, n_agents=cfg.n_agents, seed=cfg.seed,
                                                           top_goal_share=TRAIN_TOP_GOAL_SHARE, layout=layout)
                    data = AdversaryData(data_cache[key], tests["region"])
                    res = run_training(data, tcfg, out / "runs" / f"{_slug(controller)}__{setting}__{name}", progress=progress)
                    model, info = res.model, res.metrics
                ev, ev_top = evaluate_adversary(model, tests["region"]), evaluate_adversary(model, tests["top"])
                if c_i == 0 and setting == cfg.settings[-1]:
                    temporal[name] = ev
                rows.append({"controller": controller, "setting": "—" if name == "random" else setting, "model": name,
                             "architecture": DISPLAY_NAMES[name],
                             "accuracy": round(ev["accuracy"], 4), "accuracy_goal_at_top": round(ev_top["accuracy"], 4),
                             "train_accuracy": round(info["train_accuracy"], 4) if info else None,
                             "params": model.num_params(), "temporal": model.temporal, "team_size": model.any_team_size,
                             "paper_accuracy": PAPER_TABLE[name][0], "paper_params": PAPER_TABLE[name][1],
                             "train_episodes": info.get("train_episodes", 0) + info.get("val_episodes", 0),
                             "test_episodes": ev["episodes"], "epochs_run": info.get("epochs_run", 0),
                             "best_epoch": info.get("best_epoch"), "train_seconds": info.get("train_seconds", 0.0)})
                if name == "scalable_lstm":
                    for n in cfg.team_sizes:
                        sized = {gs: rollout_episodes(controller, cfg.test_episodes, n_agents=n, goal_at_top=top,
                                                      seed=cfg.seed + TEST_SEED_OFFSET + int(top))
                                 for gs, top in (("region", False), ("top", True))}
                        team_rows.append({"controller": controller, "model": f"scalable_lstm_{setting}", "n_agents": n,
                                          "accuracy": round(evaluate_adversary(model, sized["region"])["accuracy"], 4),
                                          "accuracy_goal_at_top": round(evaluate_adversary(model, sized["top"])["accuracy"], 4),
                                          "chance": round(1 / n, 4), "episodes": cfg.test_episodes})
                    if c_i == 0 and setting == cfg.settings[-1]:
                        example = (tests["region"], model)
    _write_csv(out / "table.csv", rows)
    _write_csv(out / "team_size.csv", team_rows)
    _write_temporal_csv(out / "temporal.csv", temporal)
    plot_team_size(team_rows, out / "team_size.png", cfg.n_agents)
    plot_temporal(temporal, out / "temporal.png", CONTROLLER_NAMES.get(cfg.controllers[0], cfg.controllers[0]))
    ep_index = plot_example_episode(example[1], example[0], out / "example_episode.png")
    md = table_markdown(rows, team_rows, cfg)
    (out / "table.md").write_text(md)
    from training.provenance import provenance

    summary = {"config": asdict(cfg), "rows": rows, "team_size": team_rows, "example_episode": ep_index,
               "provenance": provenance()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _slug(controller: str) -> str:
    """A folder-safe name for a controller given by name or path."""
    p = Path(controller)
    return p.parent.name if p.suffix in (".pt", ".json") else controller


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _write_temporal_csv(path: Path, temporal: dict[str, dict[str, Any]]) -> None:
    frames = max(len(ev["accuracy_per_step"]) for ev in temporal.values())
    rows = []
    for t in range(frames):
        row: dict[str, Any] = {"step": t}
        for name, ev in temporal.items():
            acc, conf = ev["accuracy_per_step"], ev["confidence_per_step"]
            # A final-step-only model (the CNN) has one value, at the last frame.
            k = t if len(acc) == frames else (0 if t == frames - 1 else None)
            row[f"{name}_accuracy"] = "" if k is None else acc[k]
            row[f"{name}_confidence"] = "" if k is None else conf[k]
        rows.append(row)
    _write_csv(path, rows)


def table_markdown(rows: list[dict[str, Any]], team_rows: list[dict[str, Any]], cfg: TableConfig) -> str:
    lines = ["# Table I: adversary architectures", "",
             f"Final-step accuracy on {cfg.test_episodes} held-out episodes per goal set (n = {cfg.n_agents}; the paper's "
             "region, and the goal at the top), each adversary trained on episodes of the same team from the training "
             f"goal distribution (seed {cfg.seed}) in each setting: `paper` = the authors' settings, `improved` = this "
             "project's (`training/adversary_train.py`, `TABLE_SETTINGS`). *Train* is the accuracy on the model's own "
             "training split (a capacity check). Paper values for Naive MARL in the last two columns.", ""]
    for controller in cfg.controllers:
        lines += [f"## {CONTROLLER_NAMES.get(controller, _slug(controller))}", "",
                  "| Architecture | Setting | Accuracy (region) | Accuracy (goal at top) | Train | Epochs (best) | No. of params "
                  "| Temporal | No. of agents | Paper accuracy | Paper params |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in rows if r["controller"] == controller):
            train = "—" if r["train_accuracy"] is None else f"{r['train_accuracy']:.2f}"
            epochs = "—" if not r["epochs_run"] else f"{r['epochs_run']} ({r['best_epoch']})"
            lines.append(f"| {r['architecture']} | {r['setting']} | {r['accuracy']:.3f} | {r['accuracy_goal_at_top']:.3f} | "
                         f"{train} | {epochs} | {r['params']:,} | {_mark(r['temporal'])} | {_mark(r['team_size'])} | "
                         f"{r['paper_accuracy']:.2f} | {r['paper_params']:,} |")
        lines += ["", f"Scalable-LSTM trained on n = {cfg.n_agents}, tested without fine-tuning "
                  "(accuracy in the paper's region / with the goal at the top):", ""]
        for model in dict.fromkeys(t["model"] for t in team_rows if t["controller"] == controller):
            sizes = [t for t in team_rows if t["controller"] == controller and t["model"] == model]
            lines.append(f"- {model.removeprefix('scalable_lstm_')} setting: " + ", ".join(
                f"n={t['n_agents']}: {t['accuracy']:.2f} / {t['accuracy_goal_at_top']:.2f}" for t in sizes))
        lines.append("")
    lines += ["Figures: `team_size.png`, `temporal.png`, `example_episode.png`, a learning curve per model in "
              "`runs/*/learning_curve.png`; numbers in `table.csv`, `team_size.csv`, `temporal.csv`.", ""]
    return "\n".join(lines)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_team_size(team_rows: list[dict[str, Any]], path: Path, trained_n: int = 6) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    keys = dict.fromkeys((r["controller"], r["model"]) for r in team_rows)
    for i, (controller, model) in enumerate(keys):
        rs = [r for r in team_rows if (r["controller"], r["model"]) == (controller, model)]
        label = f"{CONTROLLER_NAMES.get(controller, _slug(controller))} ({model.removeprefix('scalable_lstm_')})"
        ns = [r["n_agents"] for r in rs]
        ax.plot(ns, [r["accuracy"] for r in rs], "o-", color=f"C{i}", label=f"{label}, paper's region")
        ax.plot(ns, [r["accuracy_goal_at_top"] for r in rs], "s--", color=f"C{i}", ms=4, label=f"{label}, goal at top")
    ns = sorted({r["n_agents"] for r in team_rows})
    ax.plot(ns, [1 / n for n in ns], ":", color="grey", label="chance (1/n)")
    ax.axvline(trained_n, ls="--", color="k", lw=1, label=f"trained on n = {trained_n}")
    ax.set(xlabel="number of agents", ylabel="final-step accuracy", ylim=(0, 1.03), title="Scalable-LSTM, zero-shot team size")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_temporal(temporal: dict[str, dict[str, Any]], path: Path, team: str) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, ev in temporal.items():
        acc, conf = ev["accuracy_per_step"], ev["confidence_per_step"]
        label = f"{DISPLAY_NAMES.get(name, name)} ({ev['params']:,} params)"
        if len(acc) == 1:  # final step only
            last = ev["frames"] - 1
            ax[0].plot([last], acc, "s", label=label)
            ax[1].plot([last], conf, "s", label=label)
        else:
            ax[0].plot(range(len(acc)), acc, label=label)
            ax[1].plot(range(len(conf)), conf, label=label)
    ax[0].set(xlabel="time step t (frames 0..t seen)", ylabel="accuracy", ylim=(0, 1.03), title=f"accuracy over time, {team}")
    ax[1].set(xlabel="time step t", ylabel="mean confidence in own guess", ylim=(0, 1.03), title="confidence over time")
    ax[0].legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


@torch.no_grad()
def plot_example_episode(model: Adversary, episodes: Episodes, path: Path, index: int | None = None) -> int:
    """One episode drawn with the agent the model names at every step (red: right, black: wrong).

    Without ``index``, the first episode whose first guess is wrong and final guess right (the
    paper's example), else episode 0. Returns the index drawn.
    """
    positions, leader = as_tensors(episodes)
    model.eval()
    proba = model.predict_proba(positions)  # (E, T, n)
    guess = proba.argmax(-1)
    if index is None:
        ok = (guess[:, 0] != leader) & (guess[:, -1] == leader)
        index = int(torch.nonzero(ok)[0, 0]) if ok.any() else 0
    pos, g, p, lead = positions[index].numpy(), guess[index].numpy(), proba[index].numpy(), int(leader[index])
    right = g == lead
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    for j in range(pos.shape[1]):
        ax[0].plot(pos[:, j, 0], pos[:, j, 1], color="tab:blue" if j == lead else "0.6", lw=1.2 if j == lead else 0.8, zorder=1)
        ax[0].annotate(str(int(episodes.labels[index, j])), pos[-1, j], fontsize=8, xytext=(3, 3), textcoords="offset points")
    picked = pos[np.arange(len(g)), g]
    ax[0].scatter(picked[right, 0], picked[right, 1], s=12, color="red", label="guess at step t: right", zorder=2)
    ax[0].scatter(picked[~right, 0], picked[~right, 1], s=12, color="black", label="guess at step t: wrong", zorder=2)
    ax[0].plot(*episodes.goal[index], "*", color="gold", ms=12, mec="k", label="goal")
    ax[0].plot([], [], color="tab:blue", label="true leader's path")
    ax[0].set(xlabel="x", ylabel="y", title=f"episode {index}: {model.name}'s guess at every step", aspect="equal",
              xlim=(-1.05, 1.05), ylim=(-1.05, 1.05))  # the whole arena; starts are at the bottom centre
    ax[0].legend(fontsize=7, loc="lower left")
    conf = p[np.arange(len(g)), g]
    t = np.arange(len(g))
    ax[1].scatter(t[right], conf[right], s=12, color="red", label="right")
    ax[1].scatter(t[~right], conf[~right], s=12, color="black", label="wrong")
    ax[1].plot(t, p[:, lead], color="tab:blue", lw=1, label="probability of the true leader")
    ax[1].set(xlabel="time step t", ylabel="confidence in its guess", ylim=(0, 1.03), title="confidence over time")
    ax[1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return index
