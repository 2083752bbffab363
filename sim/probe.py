"""Probe trials' physics: the team plus one outside disc, the probe, steered towards a target.

The probe is one more body of the world: it feels and exerts the simulator's soft contact forces
and the walls, and its velocity is integrated, damped and capped exactly like an agent's
(``sim.physics``). What moves it is not a discrete action but a target point: each step it pushes
towards the velocity that would bring it to the target, with a force no larger than an agent's
action force (``params.accel``), so it accelerates, brakes and tops out like a robot and can never
jump. The team's controllers see their usual observations (``observe`` of the team's bodies
only); the probe reaches them only through contact.

Every function is batch-invariant: a world's numbers do not depend on which other worlds are
stepped beside it (the pair forces are broadcast, not gathered through a matrix product whose
rounding depends on the batch), so a trial re-simulated alone from its stored targets repeats the
trajectory it had in a batch of many, bit for bit.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from sim.env import LeaderFollowerEnv
from sim.physics import PhysicsParams, action_forces
from sim.scenario import LeaderFollowerConfig, observe

__all__ = ["PROBE_GAIN", "PROBE_START", "clamp_target", "pair_contact_forces", "probe_force",
           "probe_start", "resimulate", "step_worlds", "team_observation"]

PROBE_START = (0.0, 0.0)
"""Where the probe starts (the middle of the arena; the team starts at the bottom)."""
PROBE_GAIN = 4.0
"""Wanted speed per unit of distance to the target (1/s): the probe slows down as it arrives."""


def pair_contact_forces(pos: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """``sim.physics.contact_forces`` (same softplus law, same tie rule) for ``(B, m, 2)`` bodies,
    broadcast over all ordered pairs so that each world's sum is computed the same at any batch."""
    b, m, _ = pos.shape
    if m < 2:
        return torch.zeros_like(pos)
    delta = pos[:, :, None, :] - pos[:, None, :, :]  # (B, m, m, 2): p_i - p_j
    dist = _length(delta)
    idx = torch.arange(m, device=pos.device)
    self_pair = idx[:, None] == idx[None, :]
    penetration = _softplus_per_world(2 * params.radius - dist, 1.0 / params.contact_margin)
    scale = (params.contact_force * penetration).masked_fill(self_pair, 0.0)
    coincident = (dist == 0) & ~self_pair
    force = delta * (scale / torch.where(dist == 0, torch.ones_like(dist), dist)).unsqueeze(-1)
    # Two bodies at one point: the lower index goes towards -x, as in sim.physics.
    sign = torch.where(idx[:, None] < idx[None, :], -1.0, 1.0).to(pos.dtype)
    force[..., 0] += sign * scale * coincident
    total = force[:, :, 0]
    for j in range(1, m):  # elementwise adds in a fixed order (a reduction kernel's order varies)
        total = total + force[:, :, j]
    return total


def _softplus_per_world(x: torch.Tensor, beta: float) -> torch.Tensor:
    """``F.softplus`` of ``(B, ...)`` with each world's values padded to a multiple of 64: the CPU
    kernels compute a tensor's last partial vector by another (scalar) routine, which rounds
    differently, so without the padding a world's forces would depend on the batch around it."""
    b = x.shape[0]
    flat = x.reshape(b, -1)
    k = flat.shape[1]
    padded = F.pad(flat, (0, (-k) % 64))
    return F.softplus(padded, beta=beta, threshold=20.0)[:, :k].reshape(x.shape)


def _length(v: torch.Tensor) -> torch.Tensor:
    """Euclidean length over the last axis (of size 2) by elementwise operations only."""
    return torch.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


def _wall_forces(pos: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """``sim.physics.wall_forces``, batch-invariant (the softplus padded per world)."""
    beta = 1.0 / params.contact_margin
    low = _softplus_per_world(-(pos + params.wall - params.radius), beta)
    high = _softplus_per_world(-(params.wall - pos - params.radius), beta)
    return params.wall_force * (low - high)


def clamp_target(target: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """Targets inside the walls (where a disc's centre can be)."""
    reach = params.wall - params.radius
    return target.clamp(-reach, reach)


def probe_force(pos: torch.Tensor, vel: torch.Tensor, target: torch.Tensor,
                params: PhysicsParams) -> torch.Tensor:
    """``(B, 2)`` steering force of the probe at ``pos``/``vel`` towards ``target``: the force that
    would give it the wanted velocity (``PROBE_GAIN`` × the distance) after one step, capped at an
    agent's action force ``params.accel``."""
    wanted = (target - pos) * PROBE_GAIN
    needed = (wanted - vel * (1.0 - params.damping)) * (params.mass / params.dt)
    size = _length(needed).unsqueeze(-1)
    return needed * torch.clamp(params.accel / size.clamp_min(1e-12), max=1.0)


def step_worlds(pos: torch.Tensor, vel: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor,
                params: PhysicsParams) -> tuple[torch.Tensor, torch.Tensor]:
    """One dt for ``(B, n + 1, 2)`` bodies (the team, then the probe) under the team's integer
    actions ``(B, n)`` and the probe's targets ``(B, 2)``; the integration of ``sim.physics.step``."""
    steer = probe_force(pos[:, -1], vel[:, -1], clamp_target(targets, params), params)
    force = torch.cat([action_forces(actions, params, pos), steer.unsqueeze(1)], dim=1)
    force = force + pair_contact_forces(pos, params) + _wall_forces(pos, params)
    vel = vel * (1.0 - params.damping) + force * (params.dt / params.mass)
    speed = _length(vel).unsqueeze(-1)
    vel = vel * torch.clamp(params.max_speed / speed.clamp_min(1e-12), max=1.0)
    return pos + vel * params.dt, vel


def team_observation(pos: torch.Tensor, vel: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """The team's usual observations ``(B, n, 6)``: the probe's body is not among them."""
    return observe(pos[:, :-1], vel[:, :-1], goal)


def probe_start(config: LeaderFollowerConfig, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The start of a probe trial from its stimulus's episode seed: bodies ``(n + 1, 2)`` (the
    team's starts as ``LeaderFollowerEnv.reset(seed)`` draws them, then the probe at
    ``PROBE_START``), the goal ``(2,)`` and the display order ``(n,)`` of that episode."""
    env = LeaderFollowerEnv(config, 1)
    env.reset(int(seed))
    probe = torch.tensor([PROBE_START], dtype=env.pos.dtype)
    return torch.cat([env.pos[0], probe], dim=0), env.goal[0], env.display_order[0]


@torch.no_grad()
def resimulate(controller, config: LeaderFollowerConfig, seed: int,  # noqa: ANN001
               targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A probe trial again, alone, from its seed and its stored targets ``(T, 2)``: internal-order
    bodies ``(T + 1, n + 1, 2)``, the team's actions ``(T, n)`` and the last velocities ``(n + 1, 2)``."""
    pos, goal, _ = probe_start(config, seed)
    pos, goal = pos[None], goal[None]
    vel = torch.zeros_like(pos)
    frames, acts = [pos[0]], []
    for t in range(targets.shape[0]):
        a = controller.act(team_observation(pos, vel, goal))
        pos, vel = step_worlds(pos, vel, a, targets[t:t + 1].to(pos.dtype), config.physics)
        frames.append(pos[0])
        acts.append(a[0])
    empty = torch.zeros((0, config.n_agents), dtype=torch.int64)
    return torch.stack(frames), (torch.stack(acts) if acts else empty), vel[0]
