"""The oracle: the physical reference row of every table.

Every agent, followers included, is told the goal and steers to it with a PD law discretised as in
Scripted PD. No follower has to infer anything, so it shows what the physics allows a team to reach
in 50 steps; it hides nothing (it is not a leader–follower controller, only a yardstick).

The gains are the best of a small grid (``GAINS``), chosen by success rate and then by mean final
distance on tuning episodes of the training goal distribution (seed ``TUNE_SEED``, apart from every
test seed), once per team size and cached.
"""

from __future__ import annotations

import functools
import itertools

import torch

from training.scripted.scripted_pd import discretize

__all__ = ["GoalOracle", "GAINS", "tune_oracle", "load_oracle"]

GAINS = {"kp": (1.0, 2.0, 4.0), "kd": (0.1, 0.5, 1.0, 1.5)}
TUNE_SEED = 424242
TUNE_EPISODES = 256


class GoalOracle:
    """u = kp·(goal − p) − kd·v for every agent; the goal is read from the leader's observation."""

    name = "oracle"

    def __init__(self, kp: float, kd: float) -> None:
        self.kp, self.kd = float(kp), float(kd)

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        vel, pos = obs[..., 0:2], obs[..., 2:4]
        goal = (obs[:, 0, 2:4] + obs[:, 0, 4:6]).unsqueeze(1)  # the leader's pos + (goal − pos)
        return discretize(self.kp * (goal - pos) - self.kd * vel)


def tune_oracle(n_agents: int, episodes: int = TUNE_EPISODES, seed: int = TUNE_SEED) -> list[dict]:
    """Every grid point's success rate and final distance, best first."""
    from sim.rollout import episode_metrics, rollout
    from training.goals import training_scenario

    cfg = training_scenario(n_agents)
    rows = []
    for kp, kd in itertools.product(GAINS["kp"], GAINS["kd"]):
        m = episode_metrics(rollout(GoalOracle(kp, kd), cfg, episodes, seed))
        rows.append({"kp": kp, "kd": kd, "success_rate": m["success_rate"],
                     "mean_final_distance": m["mean_final_distance"]})
    return sorted(rows, key=lambda r: (-r["success_rate"], r["mean_final_distance"]))


@functools.cache
def _best_gains(n_agents: int) -> tuple[float, float]:
    best = tune_oracle(n_agents)[0]
    return best["kp"], best["kd"]


class TunedOracle:
    """The oracle with the best grid gains for the team size it is asked to act for."""

    name = "oracle"

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        kp, kd = _best_gains(int(obs.shape[1]))
        return GoalOracle(kp, kd).act(obs, generator)


def load_oracle() -> TunedOracle:
    return TunedOracle()
