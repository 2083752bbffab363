"""A hand-made team under the paper's information constraints: the leader steers the team's centroid.

Only the leader knows the goal; the followers see every agent's position and velocity and know which
one leads (as the paper's followers do); nobody communicates:

- the leader steers the team's centroid, not itself, to the goal: u = k_l·(goal − c) − d_l·v_c;
- each follower copies the leader's velocity, keeps to the team and closes on the leader:
  u = k_v·v_leader − d·v + k_c·(c − p) + k_p·(p_leader − p);

discretised like Scripted PD (no-op inside ``deadband``). The gains are the best of a grid (``GRID``)
by success rate, then mean final distance, on tuning episodes of the training goal distribution at
n = 6 (seed ``TUNE_SEED``, the oracle's, apart from every test seed), tuned once and cached. It is
what ``benchmarks/constrained_rule.py`` measures and the teacher of ``training.team.imitation``.
"""

from __future__ import annotations

import functools
import itertools

import torch

from training.scripted.scripted_pd import discretize

__all__ = ["CentroidLeader", "GRID", "tune_centroid_leader", "load_centroid_leader"]

GRID = {"k_l": (1.0, 2.0), "d_l": (0.5,), "k_v": (1.0, 2.0), "k_c": (0.5, 1.0, 2.0), "d": (0.5, 1.0), "k_p": (0.0, 0.5, 1.0),
        "deadband": (0.02, 0.1)}
TUNE_SEED, TUNE_EPISODES = 424242, 256


class CentroidLeader:
    """The rule above with given gains; ``act`` is the common controller call (observations ``(B, n, 6)``)."""

    name = "centroid_leader"

    def __init__(self, k_l: float, d_l: float, k_v: float, k_c: float, d: float, k_p: float, deadband: float) -> None:
        self.gains = {"k_l": k_l, "d_l": d_l, "k_v": k_v, "k_c": k_c, "d": d, "k_p": k_p, "deadband": deadband}

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        g = self.gains
        vel, pos = obs[..., 0:2], obs[..., 2:4]
        goal = obs[:, 0, 2:4] + obs[:, 0, 4:6]  # the leader's own observation: only it holds the goal
        centroid, v_centroid = pos.mean(1), vel.mean(1)
        u = (g["k_v"] * vel[:, :1] - g["d"] * vel + g["k_c"] * (centroid.unsqueeze(1) - pos)
             + g["k_p"] * (pos[:, :1] - pos))
        u[:, 0] = g["k_l"] * (goal - centroid) - g["d_l"] * v_centroid
        return discretize(u, g["deadband"])


def tune_centroid_leader(n_agents: int = 6, grid: dict[str, tuple[float, ...]] | None = None,
                         episodes: int = TUNE_EPISODES, seed: int = TUNE_SEED) -> list[dict]:
    """Every grid point's gains, success rate and mean final distance on the tuning episodes, best first."""
    from sim.rollout import episode_metrics, rollout
    from training.goals import training_scenario

    grid = grid or GRID
    rows = []
    for values in itertools.product(*grid.values()):
        gains = dict(zip(grid, values, strict=True))
        m = episode_metrics(rollout(CentroidLeader(**gains), training_scenario(n_agents), episodes, seed))
        rows.append({**gains, "success_rate": m["success_rate"], "mean_final_distance": m["mean_final_distance"]})
    return sorted(rows, key=lambda r: (-r["success_rate"], r["mean_final_distance"]))


@functools.cache
def _best_gains() -> tuple[tuple[str, float], ...]:
    best = tune_centroid_leader(6)[0]
    return tuple((k, best[k]) for k in GRID)


def load_centroid_leader() -> CentroidLeader:
    """The rule with the gains tuned at n = 6 (about 10 s the first time in a process)."""
    return CentroidLeader(**dict(_best_gains()))
