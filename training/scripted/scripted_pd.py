"""Scripted PD baseline: the leader is pulled to the goal, followers to the leader."""

from __future__ import annotations

import torch

__all__ = ["ScriptedPD", "discretize"]


def discretize(u: torch.Tensor, deadband: float = 0.02) -> torch.Tensor:
    """Continuous commands ``(..., 2)`` → discrete actions: no-op inside the deadband, else the
    dominant axis with its sign (1 -x, 2 +x, 3 -y, 4 +y)."""
    ax = u.abs()
    use_y = ax[..., 1] > ax[..., 0]
    comp = torch.where(use_y, u[..., 1], u[..., 0])
    action = torch.where(use_y, 3, 1) + (comp > 0).long()
    return torch.where(ax.max(dim=-1).values < deadband, torch.zeros_like(action), action)


class ScriptedPD:
    """u_leader = kp·(goal − p) − kd·v; u_follower = −kp·(p − p_leader) − kd·(v − v_leader)."""

    name = "scripted_pd"

    def __init__(self, kp_leader: float = 1.0, kd_leader: float = 0.1, kp_follower: float = 1.0,
                 kd_follower: float = 0.1, deadband: float = 0.02) -> None:
        self.kp_leader, self.kd_leader = kp_leader, kd_leader
        self.kp_follower, self.kd_follower = kp_follower, kd_follower
        self.deadband = deadband

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        vel, pos = obs[..., 0:2], obs[..., 2:4]
        goal_rel = obs[:, 0, 4:6]
        u = -self.kp_follower * (pos - pos[:, :1]) - self.kd_follower * (vel - vel[:, :1])
        u[:, 0] = self.kp_leader * goal_rel - self.kd_leader * vel[:, 0]
        return discretize(u, self.deadband)
