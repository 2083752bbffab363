"""What the physics allows in 50 steps: the oracle (every agent told the goal) on the gain grid.

Prints, for n = 6 and 12 and both goal sets, each grid point's success rate (the success test),
strict success (every agent within 0.12, the reference's bonus radius) and the median worst final
distance; the first row of each block is the gain pair the `oracle` controller uses.

    python benchmarks/team_success_feasibility.py [--episodes 1000]
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from sim.rollout import episode_metrics, rollout
from training.goals import EVAL_GOAL_SETS, eval_scenario
from training.scripted.oracle import GAINS, GoalOracle, tune_oracle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args()
    print("| n | goal set | kp | kd | success | strict success | median worst final distance |")
    print("|---|---|---|---|---|---|---|")
    for n in (6, 12):
        best = tune_oracle(n)[0]
        for gs in EVAL_GOAL_SETS:
            grid = sorted(itertools.product(GAINS["kp"], GAINS["kd"]), key=lambda g: g != (best["kp"], best["kd"]))
            for kp, kd in grid:
                ep = rollout(GoalOracle(kp, kd), eval_scenario(n, gs), args.episodes, 0)
                m = episode_metrics(ep)
                mark = " (oracle)" if (kp, kd) == (best["kp"], best["kd"]) else ""
                print(f"| {n} | {gs} | {kp}{mark} | {kd} | {m['success_rate']:.3f} | {m['strict_success_rate']:.3f} | "
                      f"{np.median(ep.final_distance().max(1)):.3f} |")


if __name__ == "__main__":
    main()
