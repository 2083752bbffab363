"""How reachable is "every agent within 0.12 of the goal at step 50"? An oracle check.

Every agent (followers too) is told the goal and driven to it by a PD law with the same
discretisation as Scripted PD. No follower-side inference is needed, so this is an easy upper
reference for a controller that heads straight for the goal; it prints team success (all agents),
agent success (share of agents) and the median of the worst agent's final distance.

    python benchmarks/team_success_feasibility.py
"""

from __future__ import annotations

import numpy as np
import torch

from sim import LeaderFollowerConfig, rollout
from training.scripted_pd import discretize


class GoalOracle:
    name = "goal_oracle"

    def __init__(self, kp: float, kd: float) -> None:
        self.kp, self.kd = kp, kd

    def act(self, obs: torch.Tensor, generator=None) -> torch.Tensor:
        vel, pos = obs[..., 0:2], obs[..., 2:4]
        goal = (obs[:, 0, 2:4] + obs[:, 0, 4:6]).unsqueeze(1)  # the leader's pos + (goal - pos)
        return discretize(self.kp * (goal - pos) - self.kd * vel)


def main() -> None:
    print("| n | kp | kd | team success | agent success | median worst final distance |")
    print("|---|---|---|---|---|---|")
    for n in (6, 12):
        for kp, kd in ((1.0, 0.1), (1.0, 0.5), (2.0, 1.5)):
            ep = rollout(GoalOracle(kp, kd), LeaderFollowerConfig(n_agents=n, goal_at_top=True), 1000, 0)
            d = ep.final_distance()
            print(f"| {n} | {kp} | {kd} | {ep.success().mean():.3f} | {(d < 0.12).mean():.3f} | {np.median(d.max(1)):.3f} |")


if __name__ == "__main__":
    main()
