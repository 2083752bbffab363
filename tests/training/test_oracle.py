"""The oracle is the physical reference: tuned on a grid, every agent at the goal, and the
evaluate command reports the success test beside the strict one."""

import json

from sim.rollout import episode_metrics, rollout
from training.controllers import load_controller
from training.goals import eval_scenario
from training.scripted.oracle import GAINS, tune_oracle


def test_oracle_gains_are_the_best_of_the_grid():
    rows = tune_oracle(6, episodes=64)
    assert len(rows) == len(GAINS["kp"]) * len(GAINS["kd"])
    keys = [(-r["success_rate"], r["mean_final_distance"]) for r in rows]
    assert keys == sorted(keys)


def test_oracle_reaches_the_goal_where_scripted_pd_does_not():
    oracle = load_controller("oracle")
    pd = load_controller("scripted_pd")
    for gs in ("region", "top"):
        m = episode_metrics(rollout(oracle, eval_scenario(6, gs), 200, 3))
        assert m["success_rate"] >= 0.97, gs
        assert m["success_rate"] > episode_metrics(rollout(pd, eval_scenario(6, gs), 200, 3))["success_rate"] + 0.3


def test_evaluate_json_reports_every_task_metric(capsys):
    from app.cli import main

    assert main(["evaluate", "--controller", "oracle", "--episodes", "50", "--goal-at-top", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("success_rate", "strict_success_rate", "leader_at_goal_rate", "mean_final_distance", "task_reward"):
        assert key in out, key
    assert out["success_rate"] > out["strict_success_rate"]
