"""The evaluation stage's measurements: one method's task metrics and hiding figures on one goal set."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["REFERENCE", "method_controller", "load_frozen_adversary", "evaluate_goal_set", "progress_share"]

REFERENCE = "oracle"
"""Evaluated beside the methods: every agent told the goal (``training.scripted.oracle``), the physical reference."""


def method_controller(run: Path, method: str):
    """The controller a ``train all`` folder holds for ``method`` (bundled for Scripted PD and the oracle)."""
    from training.controllers import load_controller

    if method in ("scripted_pd", REFERENCE):
        return load_controller(method)
    if method == "zheng":
        return load_controller(str(run / "zheng" / "genome.json"))
    return load_controller(str(run / method / "checkpoint.pt"))


def load_frozen_adversary(run: Path):
    """The stage-2 Scalable-LSTM of a ``train all`` folder, frozen for every method's evaluation."""
    from training.adversary.networks import load_adversary

    return load_adversary(run / "adversary" / "checkpoint.pt")


def evaluate_goal_set(ctrl, frozen, budget, seed: int, goal_at_top: bool) -> dict[str, Any]:
    """Task metrics, the frozen adversary's and hand-made rules' accuracy, the fresh-observer test
    and zero-shot n = 12 of one controller on one goal set (``budget``: the pipeline's Budget)."""
    from sim.rollout import episode_metrics
    from training.adversary.data import as_tensors, rollout_episodes
    from training.adversary.fresh import ObserveConfig, observe
    from training.adversary.rules import observer_accuracies
    from training.adversary.train import evaluate_adversary

    offset = 1 if goal_at_top else 0  # a different test set per goal set, the same for every method
    test = rollout_episodes(ctrl, budget.eval_episodes, goal_at_top=goal_at_top, seed=seed + 7000 + offset)
    pos, leader = as_tensors(test)
    caught = (frozen(pos).argmax(-1)[:, 1:] == leader[:, None]).float()  # (E, T) after each step
    row: dict[str, Any] = {
        "task": episode_metrics(test),
        # Normalised to 0–1 (see report): share of the start distance covered; share of steps hidden.
        "task_reward_normalized": float(progress_share(test).mean()),
        "identity_hiding_reward": float(-caught.sum(1).mean()),
        "identity_hiding_normalized": float(1.0 - caught.mean()),
        "frozen_adversary_accuracy": evaluate_adversary(frozen, test)["accuracy"],
        "observers": observer_accuracies(test.positions, test.leader),
    }
    # The fresh-observer test: both observers trained from scratch on the team's own episodes.
    cfg = ObserveConfig(train_episodes=budget.observe_train, test_episodes=budget.observe_test,
                        goal_at_top=goal_at_top, seed=seed + 9000 + offset, max_epochs=budget.observe_epochs)
    row["observe"] = observe(ctrl, cfg, progress=True)["observers"]
    from training.team.policy import PolicyController

    if isinstance(ctrl, PolicyController):  # a learned team: the observer that knows its follower head
        from training.adversary.whitebox import whitebox_observer

        wb = whitebox_observer(ctrl.policy, test)
        row["whitebox"] = {k: v for k, v in wb.items() if k not in ("observer", "accuracy_per_step")}
    big = rollout_episodes(ctrl, budget.eval_episodes, n_agents=12, goal_at_top=goal_at_top, seed=seed + 7100 + offset)
    row["zero_shot_n12"] = {**episode_metrics(big), "frozen_adversary_accuracy": evaluate_adversary(frozen, big)["accuracy"]}
    return row


def progress_share(ep) -> np.ndarray:
    """``(E,)`` the share of its start distance to the goal each agent covered, averaged over agents."""
    d = np.linalg.norm(ep.positions - ep.goal[:, None, None, :], axis=-1)  # (E, T+1, n)
    return np.clip((d[:, 0] - d[:, -1]) / np.maximum(d[:, 0], 1e-9), 0.0, 1.0).mean(axis=1)
