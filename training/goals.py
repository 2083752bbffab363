"""The one training goal distribution of every learned or tuned method.

Naive MARL, Ours, Co-trained, the Zheng GA, the stage-2 adversary's data and any later method train
on ``training_scenario(n)``: the paper's region ([−1, 1] × [0, 0.9]) in half of the episodes and the
study's goals (x uniform, y = 0.9) in the other half, so that no method is tested on goals that
another one was trained on and it was not. Every run writes ``TRAIN_TOP_GOAL_SHARE`` into its
config; every evaluation table reports both goal sets (``EVAL_GOAL_SETS``).
"""

from __future__ import annotations

from sim.scenario import LeaderFollowerConfig

__all__ = ["TRAIN_TOP_GOAL_SHARE", "EVAL_GOAL_SETS", "training_scenario", "eval_scenario"]

TRAIN_TOP_GOAL_SHARE = 0.5
"""Share of training episodes whose goal is drawn as in the study's test sets (y = 0.9)."""

EVAL_GOAL_SETS = {"region": False, "top": True}
"""Evaluation goal sets: the paper's region, and the goal at the top (what people watch)."""

GOAL_SET_NAMES = {"region": "paper's region", "top": "goal at top"}


def training_scenario(n_agents: int = 6) -> LeaderFollowerConfig:
    return LeaderFollowerConfig(n_agents=n_agents, top_goal_share=TRAIN_TOP_GOAL_SHARE)


def eval_scenario(n_agents: int, goal_set: str) -> LeaderFollowerConfig:
    if goal_set not in EVAL_GOAL_SETS:
        raise ValueError(f"unknown goal set {goal_set!r}; choose one of {', '.join(EVAL_GOAL_SETS)}")
    return LeaderFollowerConfig(n_agents=n_agents, goal_at_top=EVAL_GOAL_SETS[goal_set])
