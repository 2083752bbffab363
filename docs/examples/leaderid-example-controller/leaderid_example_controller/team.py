"""A hand-made team: the leader steers for the goal; each follower steers for a point between the
team's centre and the leader, so the leader sits inside a moving huddle.

leaderid calls ``act(obs, generator)`` with observations ``(B, n, 6)`` per agent: velocity (2),
position (2), and the goal relative to the agent (2), which only the leader (agent 0) is given
(zeros for the others). It wants one discrete action per agent, ``(B, n)`` integers in 0..4:
0 stay, 1 push -x, 2 push +x, 3 push -y, 4 push +y.

Randomness comes only from ``generator``: leaderid re-rolls a stimulus's episode from its seed (for
the AI comparison and the live probe trials), which needs the same actions every time.
"""

from __future__ import annotations

import torch

__all__ = ["HuddleTeam"]


def _discrete(u: torch.Tensor, deadband: float) -> torch.Tensor:
    """Continuous pushes ``(..., 2)`` to actions: the stronger axis, with its sign."""
    size = u.abs()
    along_y = size[..., 1] > size[..., 0]
    component = torch.where(along_y, u[..., 1], u[..., 0])
    action = torch.where(along_y, 3, 1) + (component > 0).long()
    return torch.where(size.max(dim=-1).values < deadband, torch.zeros_like(action), action)


class HuddleTeam:
    """Leader: goal-seeking with damping. Followers: to ``pull`` of the way from the centre to the
    leader, damped, plus a little noise (``jitter``) so no follower moves like a machine."""

    name = "example-huddle"

    def __init__(self, pull: float = 0.5, damping: float = 0.3, jitter: float = 0.05,
                 deadband: float = 0.02) -> None:
        self.pull, self.damping, self.jitter, self.deadband = pull, damping, jitter, deadband

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        vel, pos = obs[..., 0:2], obs[..., 2:4]
        goal_offset = obs[:, 0, 4:6]
        centre = pos.mean(dim=1, keepdim=True)
        target = centre + self.pull * (pos[:, :1] - centre)
        u = (target - pos) - self.damping * vel
        noise = torch.randn(u.shape, generator=generator, dtype=u.dtype, device=u.device)
        u = u + self.jitter * noise
        u[:, 0] = goal_offset - self.damping * vel[:, 0]
        return _discrete(u, self.deadband)
