"""The attention-check (catch) team: only the leader moves, straight for the goal; the followers
stand still. Its leader is unmistakable, so a participant who misses it was not watching.

It answers the common controller call like every other team (``load_controller("leader_only")``),
so catch episodes are rolled out and rendered exactly like the study's other videos.
"""

from __future__ import annotations

import torch

from training.scripted.scripted_pd import discretize

__all__ = ["LeaderOnly"]


class LeaderOnly:
    """u_leader = kp·(goal − p) − kd·v (the scripted PD leader); every follower takes the no-op."""

    name = "leader_only"

    def __init__(self, kp: float = 1.0, kd: float = 0.1, deadband: float = 0.02) -> None:
        self.kp, self.kd, self.deadband = kp, kd, deadband

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        vel, goal_rel = obs[:, 0, 0:2], obs[:, 0, 4:6]
        actions = torch.zeros(obs.shape[:2], dtype=torch.int64, device=obs.device)
        actions[:, 0] = discretize(self.kp * goal_rel - self.kd * vel, self.deadband)
        return actions
