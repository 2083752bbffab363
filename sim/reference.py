"""A per-agent, per-environment Python loop of the same physics, as the authors' MPE fork runs it.

Only the benchmark uses it, as the baseline that the batched step is compared with in the same run.
"""

from __future__ import annotations

import math

from sim.physics import ACTION_VECTORS, PhysicsParams


def _softplus_k(x: float, k: float) -> float:
    z = x / k
    return k * (z + math.log1p(math.exp(-z)) if z > 0 else math.log1p(math.exp(z)))


def reference_step(pos: list[list[float]], vel: list[list[float]], actions: list[int],
                   p: PhysicsParams) -> tuple[list[list[float]], list[list[float]]]:
    n = len(pos)
    force = [[ACTION_VECTORS[a][0] * p.accel, ACTION_VECTORS[a][1] * p.accel] for a in actions]
    for a in range(n):
        for b in range(a + 1, n):
            dx, dy = pos[a][0] - pos[b][0], pos[a][1] - pos[b][1]
            dist = math.hypot(dx, dy)
            if dist == 0.0:
                continue
            pen = _softplus_k(2 * p.radius - dist, p.contact_margin)
            fx, fy = p.contact_force * dx / dist * pen, p.contact_force * dy / dist * pen
            force[a][0] += fx
            force[a][1] += fy
            force[b][0] -= fx
            force[b][1] -= fy
    new_pos, new_vel = [], []
    for a in range(n):
        v = []
        for d in range(2):
            f = force[a][d]
            f += p.wall_force * _softplus_k(-(pos[a][d] + p.wall - p.radius), p.contact_margin)
            f -= p.wall_force * _softplus_k(-(p.wall - pos[a][d] - p.radius), p.contact_margin)
            v.append(vel[a][d] * (1 - p.damping) + f / p.mass * p.dt)
        speed = math.hypot(v[0], v[1])
        if speed > p.max_speed:
            v = [v[0] / speed * p.max_speed, v[1] / speed * p.max_speed]
        new_vel.append(v)
        new_pos.append([pos[a][0] + v[0] * p.dt, pos[a][1] + v[1] * p.dt])
    return new_pos, new_vel
