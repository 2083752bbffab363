"""A PPO stage of ``leaderid train all`` as a chain of segments, each from the previous one's kept weights.

A budget with one learning rate per segment (``Budget.lrs``) trains each learned method in segments of
``Budget.frames`` frames: ``RUN/<stage>/segment1/``, ``segment2/``, ... Each segment is a complete PPO
run (its own learning-rate anneal, checkpoint selection, metrics and learning curve) that starts from
the previous segment's checkpoint, or from the imitation stage's for the first one. A segment that
finished wrote ``segment.json``; an interrupted stage skips those and clears the unfinished one, so a
long stage picks up at the segment it was in. Each finished segment's kept weights are then measured
once more, greedy, on segment-choice episodes of their own (``CHOICE_EPISODES`` per goal set, seed
``CHOICE_SEED``: neither the checkpoint selection inside a segment nor any test uses them). When the
chain is done, the checkpoint and metrics of the segment whose worse goal set succeeds best there
(``choice_rank``: its mean, then the later segment, breaks a tie) are copied to ``RUN/<stage>/``
(where every later stage reads them) with the learning curve of the whole chain. Comparing the segments on the checkpoint selection's own best
validation instead would favour the segment whose validations were noisiest (its maximum is biased
upwards; a fresh measurement of each segment's choice is not). The worse goal set, not the mean,
decides because every target asks for success on each goal set: a mean lets one set's gain hide the
other's loss. The test episodes take no part in either: each segment's stage test is only reported.

A budget without ``lrs`` trains one run directly into ``RUN/<stage>/``, as before segments existed.
"""

from __future__ import annotations

import copy
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from training.team.ppo import PPOConfig

__all__ = ["INIT_VALUE_WARMUP", "choice_rank", "choice_success", "run_segments", "segment_dirs"]

INIT_VALUE_WARMUP = 10
"""Updates that train only the value heads when a segment starts from other weights (as in the
measured chains of ``benchmarks/adaptive_hiding.py``: an imitated policy has no value heads, and a
later segment's fresh optimiser should not move the policy on a stale value estimate)."""

TrainOne = Callable[[Path, PPOConfig, Any, Path | None], dict]
"""(segment folder, its PPO config, the policy to start from or None, the previous segment or None) → metrics."""
Score = Callable[[Path], dict[str, float]]
"""A finished segment's folder → its success on the segment-choice episodes (``region``, ``top``, ``mean``)."""


def segment_dirs(stage_dir: Path, lrs: tuple[float, ...]) -> list[tuple[Path, float | None]]:
    """The folders and learning rates of a stage's segments. No ``lrs``: one run in ``stage_dir`` at
    the PPO config's own learning rate."""
    if not lrs:
        return [(stage_dir, None)]
    return [(stage_dir / f"segment{i}", lr) for i, lr in enumerate(lrs, 1)]


def validated(folder: Path) -> float | None:
    """A finished segment's best validation success (its checkpoint selection's ``kept_mean_success``,
    reported beside the choice; None for a segment trained without checkpoint selection)."""
    selection = json.loads((folder / "metrics.json").read_text()).get("selection")
    return float(selection["kept_mean_success"]) if selection else None


def choice_success(folder: Path, n_agents: int) -> dict[str, float]:
    """Greedy success of a finished segment's checkpoint on the segment-choice episodes."""
    from training.team.selection import CHOICE_EPISODES, CHOICE_SEED, success_on
    from training.team.stage import initial_policy

    checkpoint = folder / "checkpoint.pt"
    if not checkpoint.is_file():
        raise ValueError(f"{folder}: the segment saved no checkpoint.pt, so it cannot be compared with the others; "
                         "train it again (delete its segment.json and run the same command)")
    success = success_on(initial_policy(str(checkpoint)), n_agents, CHOICE_EPISODES, CHOICE_SEED)
    return {**success, "mean": sum(success.values()) / len(success), "episodes_per_goal_set": CHOICE_EPISODES,
            "seed": CHOICE_SEED}


def choice_rank(choice: dict[str, float]) -> tuple[float, float]:
    """How a segment's choice ranks: its worse goal set's success, then its mean."""
    from training.goals import EVAL_GOAL_SETS

    return min(choice[gs] for gs in EVAL_GOAL_SETS), choice["mean"]


def run_segments(stage_dir: Path, cfg: PPOConfig, lrs: tuple[float, ...], init: Path | None,
                 train_one: TrainOne, score: Score | None = None) -> dict[str, Any]:
    """Train the stage's segments that are not finished and return the stage's metrics (the kept
    segment's, with every segment's summary under ``segments``, the kept one's number under
    ``kept_segment``, and ``frames`` / ``train_seconds`` of the whole chain). ``score`` measures a
    finished segment for the choice (default: ``choice_success`` at the config's team size)."""
    from training.team.stage import initial_policy, plot_learning_curve

    score = score or (lambda folder: choice_success(folder, cfg.n_agents))

    segments = segment_dirs(stage_dir, lrs)
    if len(segments) == 1 and segments[0][0] == stage_dir:  # no segments: one run, as always
        warm = INIT_VALUE_WARMUP if init is not None else cfg.value_warmup
        return train_one(stage_dir, replace(cfg, value_warmup=warm), initial_policy(None if init is None else str(init)), None)
    previous: Path | None = None
    infos: list[dict[str, Any]] = []
    for i, (folder, lr) in enumerate(segments, 1):
        marker = folder / "segment.json"
        if marker.is_file():
            info = json.loads(marker.read_text())
        else:
            if folder.exists():  # an interrupted segment: start it again
                shutil.rmtree(folder)
            start = previous / "checkpoint.pt" if previous is not None else init
            seg_cfg = replace(cfg, lr=lr, value_warmup=INIT_VALUE_WARMUP if start is not None else cfg.value_warmup)
            print(f"  {stage_dir.name}: segment {i}/{len(segments)} (lr {lr:g}, from {start or 'fresh weights'})", flush=True)
            t0 = time.perf_counter()
            metrics = train_one(folder, seg_cfg, initial_policy(None if start is None else str(start)), previous)
            info = {"segment": i, "lr": lr, "start": None if start is None else str(start),
                    "seconds": round(time.perf_counter() - t0, 1), "frames": metrics["frames"], "eval": metrics.get("eval")}
            hiding = folder / "hiding.json"
            if hiding.is_file():
                info["hiding"] = json.loads(hiding.read_text())
            marker.write_text(json.dumps(info, indent=2, default=float))  # the training is kept if what follows is cut short
        if "choice" not in info:  # measured once, after the segment (a chain from before the choice: now)
            info["choice"] = score(folder)
            marker.write_text(json.dumps(info, indent=2, default=float))
        infos.append({**info, "validation": validated(folder)})
        previous = folder
    kept = max(range(len(segments)), key=lambda i: (*choice_rank(infos[i]["choice"]), i))
    chosen = segments[kept][0]
    for name in ("checkpoint.pt", "metrics.json", "hiding.json", "adversary.pt"):  # λ_μ, adversary: the kept one's
        if (chosen / name).is_file():
            shutil.copy(chosen / name, stage_dir / name)
    history, offset = [], 0
    for folder, _ in segments:
        rows = json.loads((folder / "history.json").read_text())
        history += [{**row, "frames": row["frames"] + offset} for row in rows]
        offset += rows[-1]["frames"] if rows else 0
    metrics = json.loads((chosen / "metrics.json").read_text())
    metrics.update(frames=sum(s["frames"] for s in infos), train_seconds=round(sum(s["seconds"] for s in infos), 1),
                   segments=infos, kept_segment=kept + 1)
    plot_learning_curve(history, stage_dir / "learning_curve.png",
                        f"{stage_dir.name}: PPO, {metrics['frames']:,} frames in {len(segments)} segments")
    return metrics


def _start(run: Path, budget) -> Path | None:
    return run / "imitation" / "checkpoint.pt" if budget.imitation is not None else None


def stage_imitation(run: Path, budget, seed: int, threads: int) -> dict[str, Any]:
    """The weights every PPO method of the run starts from: the followers fitted to a teacher
    (``training.team.imitation``, ``clone = "followers"`` unless the budget says otherwise)."""
    from training.team.imitation import ImitationConfig, run_imitation

    cfg = ImitationConfig(**{"clone": "followers", **budget.imitation, "seed": seed, "threads": threads})
    _, metrics = run_imitation(cfg, str(run / "imitation"), budget.eval_episodes)
    return {"checkpoint": "imitation/checkpoint.pt", "metrics": metrics}


def stage_naive(run: Path, budget, cfg: PPOConfig) -> dict[str, Any]:
    from training.team.stage import run_ppo_stage

    def train_one(folder, seg_cfg, policy, previous):
        return run_ppo_stage("naive", seg_cfg, str(folder), budget.eval_episodes, policy=policy)[1]

    metrics = run_segments(run / "naive", cfg, budget.naive_lrs or budget.lrs, _start(run, budget), train_one)
    return {"checkpoint": "naive/checkpoint.pt", "metrics": metrics}


def _hiding_target(budget):
    from training.team.hiding import HidingTarget

    return None if budget.ours_hiding_target is None else HidingTarget(budget.ours_hiding_target)


def stage_ours(run: Path, budget, cfg: PPOConfig, lam: float | None = None) -> dict[str, Any]:
    """PPO on task reward + λ_μ·μ_t from the frozen stage-2 adversary (λ_μ: ``lam``, else the budget's);
    with ``Budget.ours_hiding_target`` λ_μ adapts (``training.team.hiding.HidingTarget``), each segment
    starting from the last one's λ_μ."""
    from training.adversary.networks import load_adversary
    from training.team.hiding import IdentityHidingReward
    from training.team.stage import run_ppo_stage

    adversary = load_adversary(run / "adversary" / "checkpoint.pt")
    target = _hiding_target(budget)
    first_lam = budget.ours_hiding_weight if lam is None else lam

    def train_one(folder, seg_cfg, policy, previous):
        lam = first_lam
        if previous is not None and target is not None:
            lam = json.loads((previous / "hiding.json").read_text())["lambda_final"]
        hiding = IdentityHidingReward(adversary, lam=lam, target=target)
        metrics = run_ppo_stage("ours", seg_cfg, str(folder), budget.eval_episodes, extra_reward=hiding,
                                on_update=hiding.on_update, policy=policy)[1]
        (folder / "hiding.json").write_text(json.dumps({"lambda_start": lam, "lambda_final": hiding.lam,
                                                        "target": budget.ours_hiding_target}, indent=2))
        return metrics

    metrics = run_segments(run / "ours", cfg, budget.lrs, _start(run, budget), train_one)
    hiding = json.loads((run / "ours" / "hiding.json").read_text())
    return {"checkpoint": "ours/checkpoint.pt", "hiding_weight": hiding["lambda_final"], "hiding": hiding,
            "metrics": metrics}


def stage_cotrained(run: Path, budget, cfg: PPOConfig, lam: float | None = None) -> dict[str, Any]:
    """As Ours at a fixed λ_μ (``lam``, else the budget's) while the adversary takes Adam steps after every
    PPO update; each segment goes on with the adversary the previous one ended with (its optimiser state
    starts afresh)."""
    from training.adversary.networks import load_adversary, save_adversary
    from training.team.hiding import AdversaryCoTrainer, IdentityHidingReward
    from training.team.stage import run_ppo_stage

    lam = budget.cotrained_hiding_weight if lam is None else lam
    histories: list[list] = []

    def train_one(folder, seg_cfg, policy, previous):
        source = previous / "adversary.pt" if previous is not None else run / "adversary" / "checkpoint.pt"
        adversary = copy.deepcopy(load_adversary(source))  # it learns: never the cached object
        cotrainer = AdversaryCoTrainer(adversary, seed=seg_cfg.seed)
        hiding = IdentityHidingReward(adversary, lam=lam)

        def on_update(update, ro):
            cotrainer(update, ro)
            return hiding.on_update(update, ro)

        metrics = run_ppo_stage("cotrained", seg_cfg, str(folder), budget.eval_episodes, extra_reward=hiding,
                                on_update=on_update, policy=policy)[1]
        save_adversary(folder / "adversary.pt", adversary, metrics={"history": cotrainer.history[-5:]})
        (folder / "adversary_history.json").write_text(json.dumps(cotrainer.history))
        return metrics

    stage_dir = run / "cotrained"
    metrics = run_segments(stage_dir, cfg, budget.lrs, _start(run, budget), train_one)
    for folder, _ in segment_dirs(stage_dir, budget.lrs):
        histories += json.loads((folder / "adversary_history.json").read_text())
    if budget.lrs:
        (stage_dir / "adversary_history.json").write_text(json.dumps(histories))
    return {"checkpoint": "cotrained/checkpoint.pt", "adversary": "cotrained/adversary.pt", "hiding_weight": lam,
            "metrics": metrics}
