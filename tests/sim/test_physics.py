"""Physics against an independent per-agent loop, and its invariants."""

import math

import pytest
import torch

from sim.physics import PhysicsParams, contact_forces, step

P = PhysicsParams()
ACTIONS = [(0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)]


def softplus_k(x, k):
    # k * log(1 + exp(x / k)), computed stably
    z = x / k
    return k * (max(z, 0.0) + math.log1p(math.exp(-abs(z))))


def loop_step(pos, vel, acts):
    """The fork's semantics, one agent at a time: forces, damping, integrate v, clamp, integrate p."""
    n = len(pos)
    out_p, out_v = [], []
    for a in range(n):
        f = [ACTIONS[acts[a]][0] * P.accel, ACTIONS[acts[a]][1] * P.accel]
        for b in range(n):
            if b == a:
                continue
            dx, dy = pos[a][0] - pos[b][0], pos[a][1] - pos[b][1]
            dist = math.sqrt(dx * dx + dy * dy)
            pen = softplus_k(-(dist - 2 * P.radius), P.contact_margin)
            f[0] += P.contact_force * dx / dist * pen
            f[1] += P.contact_force * dy / dist * pen
        for d in range(2):
            f[d] += P.wall_force * softplus_k(-((pos[a][d] - (-P.wall)) - P.radius), P.contact_margin)
            f[d] -= P.wall_force * softplus_k(-((P.wall - pos[a][d]) - P.radius), P.contact_margin)
        v = [vel[a][d] * (1 - P.damping) + f[d] / P.mass * P.dt for d in range(2)]
        s = math.sqrt(v[0] ** 2 + v[1] ** 2)
        if s > P.max_speed:
            v = [v[0] / s * P.max_speed, v[1] / s * P.max_speed]
        out_v.append(v)
        out_p.append([pos[a][d] + v[d] * P.dt for d in range(2)])
    return out_p, out_v


def test_matches_independent_loop_with_collisions_and_walls():
    gen = torch.Generator().manual_seed(3)
    b, n = 4, 6
    # Crowded starts near a corner so that contacts and walls both act.
    pos = 0.85 + 0.12 * torch.rand(b, n, 2, generator=gen, dtype=torch.float64)
    pos[1] = -0.9 + 0.1 * torch.rand(n, 2, generator=gen, dtype=torch.float64)
    vel = torch.zeros(b, n, 2, dtype=torch.float64)
    ref_p, ref_v = pos.tolist(), vel.tolist()
    saw_contact = saw_wall = False
    for _ in range(50):
        acts = torch.randint(0, 5, (b, n), generator=gen)
        acts[0] = 2  # push into the +x wall
        saw_contact |= bool((contact_forces(pos, P).abs() > 1e-3).any())
        saw_wall |= bool((pos.abs() > P.wall - P.radius - 0.01).any())
        pos, vel = step(pos, vel, acts, P)
        for e in range(b):
            ref_p[e], ref_v[e] = loop_step(ref_p[e], ref_v[e], acts[e].tolist())
    assert saw_contact and saw_wall
    assert torch.allclose(pos, torch.tensor(ref_p, dtype=torch.float64), atol=1e-6, rtol=0)
    assert torch.allclose(vel, torch.tensor(ref_v, dtype=torch.float64), atol=1e-6, rtol=0)


def test_contact_forces_equal_and_opposite():
    gen = torch.Generator().manual_seed(0)
    pos = 0.2 * torch.rand(16, 7, 2, generator=gen, dtype=torch.float64)
    f = contact_forces(pos, P)
    assert f.abs().max() > 1.0  # the agents do overlap
    assert torch.allclose(f.sum(dim=1), torch.zeros(16, 2, dtype=torch.float64), atol=1e-9)
    # Pairwise: two agents alone get exactly opposite forces along their separation.
    two = torch.tensor([[[0.0, 0.0], [0.06, 0.02]]], dtype=torch.float64)
    f2 = contact_forces(two, P)[0]
    assert torch.allclose(f2[0], -f2[1])
    assert torch.allclose(torch.linalg.det(torch.stack([f2[0], two[0, 0] - two[0, 1]])), torch.tensor(0.0, dtype=torch.float64))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_speed_never_exceeds_clamp_and_no_nan_on_coincident_agents(dtype):
    pos = torch.zeros(3, 5, 2, dtype=dtype)  # every agent at the same point
    pos[2, 1:] = 0.5
    vel = torch.full((3, 5, 2), 10.0, dtype=dtype)
    gen = torch.Generator().manual_seed(1)
    for _ in range(50):
        pos, vel = step(pos, vel, torch.randint(0, 5, (3, 5), generator=gen), P)
        assert torch.isfinite(pos).all() and torch.isfinite(vel).all()
        assert (vel.norm(dim=-1) <= P.max_speed + 1e-5).all()
    # The coincident agents were pushed apart.
    d = (pos[0].unsqueeze(0) - pos[0].unsqueeze(1)).norm(dim=-1)
    assert d[~torch.eye(5, dtype=torch.bool)].min() > 1e-3


def test_coincident_pair_forces_are_finite_and_opposite():
    f = contact_forces(torch.zeros(1, 2, 2), P)[0]
    assert torch.isfinite(f).all() and f.abs().sum() > 0
    assert torch.allclose(f[0], -f[1])


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("device", DEVICES)
def test_float32_on_every_device_matches_a_float64_reference(device):
    """The step on each device present (CUDA where there is one: the project never needs it) agrees
    with a float64 CPU reference over many steps, so no device or precision drifts apart."""
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(64, 6, 2, generator=gen) * 2 - 1
    vel = torch.zeros_like(pos)
    acts = torch.randint(0, 5, (20, 64, 6), generator=gen)
    ref_p, ref_v = pos.double(), vel.double()
    p, v = pos.to(device), vel.to(device)
    for a in acts:
        ref_p, ref_v = step(ref_p, ref_v, a, P)
        p, v = step(p, v, a.to(device), P)
    assert torch.allclose(p.cpu().double(), ref_p, atol=1e-4)
    assert torch.allclose(v.cpu().double(), ref_v, atol=1e-3)
