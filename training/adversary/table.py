"""The paper's Table I: every adversary trained and tested on each team, with its figures.

``write_table`` trains the adversaries (``training.adversary.train``) on Naive MARL and Scripted PD
episodes in each setting of ``TABLE_SETTINGS`` and writes Table I (CSV + markdown), the zero-shot
team-size figure, the temporal figures and an example episode.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sim.episodes import Episodes
from training.adversary.data import TEST_SEED_OFFSET, AdversaryData, as_tensors, rollout_episodes
from training.adversary.networks import Adversary, RandomGuess
from training.adversary.train import TrainConfig, evaluate_adversary, run_training
from training.figures import pyplot, save_figure
from training.goals import TRAIN_TOP_GOAL_SHARE

__all__ = ["TABLE_SETTINGS", "TableConfig", "setting_config", "write_table", "table_markdown", "plot_team_size",
           "plot_temporal", "plot_example_episode"]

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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    team_rows: list[dict[str, Any]] = []
    temporal: dict[str, dict[str, Any]] = {}
    example = None
    for c_i, controller in enumerate(cfg.controllers):
        tests = _test_sets(controller, cfg, cfg.n_agents)
        for setting in cfg.settings:
            data_cache: dict[tuple[int, str], Any] = {}
            for name in TABLE_MODELS:
                info: dict[str, Any] = {}
                if name == "random":
                    if setting != cfg.settings[0]:
                        continue
                    model: Adversary = RandomGuess(seed=cfg.seed)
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
                        sized = _test_sets(controller, cfg, n)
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


def _test_sets(controller: str, cfg: TableConfig, n_agents: int) -> dict[str, Episodes]:
    """The held-out episodes of one team size: the paper's region and the goal at the top."""
    return {gs: rollout_episodes(controller, cfg.test_episodes, n_agents=n_agents, goal_at_top=top,
                                 seed=cfg.seed + TEST_SEED_OFFSET + int(top))
            for gs, top in (("region", False), ("top", True))}


def _slug(controller: str) -> str:
    """A folder-safe name for a controller given by name or path."""
    p = Path(controller)
    return p.parent.name if p.suffix in (".pt", ".json") else controller


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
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
             "project's (`training/adversary/table.py`, `TABLE_SETTINGS`). *Train* is the accuracy on the model's own "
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


def plot_team_size(team_rows: list[dict[str, Any]], path: Path, trained_n: int = 6) -> Path:
    plt = pyplot()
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
    return save_figure(fig, path, 130)


def plot_temporal(temporal: dict[str, dict[str, Any]], path: Path, team: str) -> Path:
    plt = pyplot()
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
    return save_figure(fig, path, 130)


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
    plt = pyplot()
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
    save_figure(fig, path, 130)
    return index
