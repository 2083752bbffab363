"""Batched 2-D particle physics with the semantics of the authors' MPE fork.

Everything here is a pure function over ``(batch, n_agents, 2)`` tensors: no state, no Python loop
over agents or environments. The integration order is the old MPE one (velocity first, then
position), which gives different trajectories from PettingZoo's newer MPE.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = ["PhysicsParams", "ACTION_VECTORS", "action_forces", "contact_forces", "wall_forces", "step"]

# Discrete actions of the fork: 0 no-op, 1 -x, 2 +x, 3 -y, 4 +y.
ACTION_VECTORS = ((0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0))
N_ACTIONS = len(ACTION_VECTORS)


@dataclass(frozen=True)
class PhysicsParams:
    """Physical constants of the world (the MPE fork's values by default)."""

    dt: float = 0.1
    damping: float = 0.25
    contact_force: float = 100.0
    contact_margin: float = 1e-3
    radius: float = 0.05
    mass: float = 1.0
    accel: float = 2.0
    max_speed: float = 3.0
    wall: float = 1.0
    wall_force: float = 100.0


def _action_table(like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(ACTION_VECTORS, dtype=like.dtype, device=like.device)


def action_forces(actions: torch.Tensor, params: PhysicsParams, like: torch.Tensor) -> torch.Tensor:
    """Map integer actions ``(B, n)`` to forces ``(B, n, 2)``."""
    return _action_table(like)[actions] * params.accel


@functools.lru_cache(maxsize=64)
def _pair_matrix(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(2n, 2P) matrix D with (pos.view(B, 2n) @ D) = p_i - p_j for every pair i < j, per axis."""
    i, j = torch.triu_indices(n, n, 1)
    pairs = i.numel()
    d = torch.zeros(n, 2, pairs, 2, dtype=dtype)
    for axis in range(2):
        d[i, axis, torch.arange(pairs), axis] = 1.0
        d[j, axis, torch.arange(pairs), axis] = -1.0
    return d.reshape(2 * n, 2 * pairs).to(device)


def contact_forces(pos: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """All-pairs soft contact forces, equal and opposite, no distance cut-off.

    Each unordered pair is computed once; a constant ±1 matrix gathers the pair differences and
    scatters the forces back (two small dense matmuls instead of (B, n, n, 2) broadcasting).
    Two agents at exactly the same point are pushed apart along x (the lower index towards −x)
    instead of the fork's 0/0 = NaN.
    """
    b, n, _ = pos.shape
    if n < 2:
        return torch.zeros_like(pos)
    d_mat = _pair_matrix(n, pos.dtype, pos.device)
    delta = (pos.reshape(b, 2 * n) @ d_mat).view(b, -1, 2)  # (B, P, 2): p_i - p_j
    dist = delta.norm(dim=-1)  # (B, P)
    coincident = dist == 0
    # k * softplus(-(dist - dmin) / k), the fork's logaddexp form.
    penetration = F.softplus(2 * params.radius - dist, beta=1.0 / params.contact_margin, threshold=20.0)
    scale = params.contact_force * penetration
    force = delta * (scale / torch.where(coincident, torch.ones_like(dist), dist)).unsqueeze(-1)
    force[..., 0] -= scale * coincident
    return (force.reshape(b, -1) @ d_mat.T).view(b, n, 2)


def wall_forces(pos: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """Soft walls at ±wall on both axes: each side pushes inwards with wall_force·k·softplus(-d/k)."""
    k = params.contact_margin
    beta = 1.0 / k
    d_low = pos + params.wall - params.radius  # distance to the -wall side minus the radius
    d_high = params.wall - pos - params.radius
    push_low = F.softplus(-d_low, beta=beta, threshold=20.0)
    push_high = F.softplus(-d_high, beta=beta, threshold=20.0)
    return params.wall_force * (push_low - push_high)


def step(
    pos: torch.Tensor, vel: torch.Tensor, actions: torch.Tensor, params: PhysicsParams
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advance positions and velocities ``(B, n, 2)`` by one dt under integer actions ``(B, n)``."""
    force = action_forces(actions, params, pos) + contact_forces(pos, params) + wall_forces(pos, params)
    vel = vel * (1.0 - params.damping) + force * (params.dt / params.mass)
    speed = vel.norm(dim=-1, keepdim=True)
    vel = vel * torch.clamp(params.max_speed / speed.clamp_min(1e-12), max=1.0)
    pos = pos + vel * params.dt
    return pos, vel
