"""The probe's physics: the simulator's contact law, no teleporting, pushes, batch invariance."""

from __future__ import annotations

import torch

from sim.physics import PhysicsParams, contact_forces
from sim.probe import (
    PROBE_START,
    pair_contact_forces,
    probe_start,
    resimulate,
    step_worlds,
    team_observation,
)
from sim.scenario import LeaderFollowerConfig
from training.controllers import load_controller

P = PhysicsParams()


def test_pair_forces_are_the_simulators_contact_forces() -> None:
    pos = torch.randn(32, 7, 2, generator=torch.Generator().manual_seed(1)) * 0.08
    pos[0, 1] = pos[0, 0]  # a coincident pair takes the simulator's tie rule
    assert torch.allclose(pair_contact_forces(pos, P), contact_forces(pos, P), atol=1e-4)


def test_pair_forces_do_not_depend_on_the_batch() -> None:
    pos = torch.randn(64, 7, 2, generator=torch.Generator().manual_seed(2)) * 0.1
    whole = pair_contact_forces(pos, P)
    for i in range(64):
        assert torch.equal(pair_contact_forces(pos[i:i + 1], P), whole[i:i + 1])


def test_the_probe_accelerates_within_the_limits_and_cannot_jump() -> None:
    pos = torch.zeros(1, 2, 2)
    pos[0, 0] = torch.tensor([-0.8, -0.8])  # the one robot far away
    vel = torch.zeros_like(pos)
    target = torch.tensor([[0.9, 0.9]])
    speeds = []
    for _ in range(30):
        before = vel[0, 1].clone()
        pos, vel = step_worlds(pos, vel, torch.zeros(1, 1, dtype=torch.int64), target, P)
        change = vel[0, 1] - before * (1 - P.damping)
        assert change.norm() <= P.accel * P.dt / P.mass + 1e-6  # never more than an agent's push
        speeds.append(float(vel[0, 1].norm()))
    assert max(speeds) <= P.max_speed
    assert speeds[0] < speeds[5]  # it speeds up over steps, not at once
    assert float(pos[0, 1].norm()) > 0.5  # and does get going


def test_the_probe_pushes_a_robot_through_contact() -> None:
    pos = torch.tensor([[[0.2, 0.0], [0.0, 0.0]]])  # robot at x = 0.2, probe at 0
    vel = torch.zeros_like(pos)
    for _ in range(20):
        pos, vel = step_worlds(pos, vel, torch.zeros(1, 1, dtype=torch.int64), torch.tensor([[0.6, 0.0]]), P)
    assert float(pos[0, 0, 0]) > 0.3  # pushed to the right by the probe (a no-op robot)
    assert float(pos[0, 0, 0]) > float(pos[0, 1, 0])  # ahead of the probe: pushed, not passed through


def test_start_follows_the_episode_seed_and_the_team_sees_only_itself() -> None:
    cfg = LeaderFollowerConfig(goal_at_top=True)
    a, goal, order = probe_start(cfg, 11)
    b, goal2, order2 = probe_start(cfg, 11)
    assert torch.equal(a, b) and torch.equal(goal, goal2) and torch.equal(order, order2)
    assert a.shape == (7, 2) and tuple(a[-1].tolist()) == PROBE_START
    obs = team_observation(a[None], torch.zeros(1, 7, 2), goal[None])
    assert obs.shape == (1, 6, 6)


def test_resimulate_repeats_a_batched_run() -> None:
    torch.set_num_threads(1)
    cfg = LeaderFollowerConfig(goal_at_top=True)
    ctrl = load_controller("ours")
    seeds = [3, 4, 5, 6]
    starts = [probe_start(cfg, s) for s in seeds]
    pos = torch.stack([s[0] for s in starts])
    goal = torch.stack([s[1] for s in starts])
    vel = torch.zeros_like(pos)
    gen = torch.Generator().manual_seed(0)
    targets = torch.rand(30, 4, 2, generator=gen) * 2 - 1
    frames = [pos]
    with torch.no_grad():
        for t in range(30):
            acts = ctrl.act(team_observation(pos, vel, goal))
            pos, vel = step_worlds(pos, vel, acts, targets[t], cfg.physics)
            frames.append(pos)
    batched = torch.stack(frames)
    for i, seed in enumerate(seeds):
        alone, _, _ = resimulate(ctrl, cfg, seed, targets[:, i])
        assert torch.equal(alone, batched[:, i])


def test_wall_forces_are_the_simulators() -> None:
    from sim.physics import wall_forces
    from sim.probe import _wall_forces

    pos = (torch.rand(16, 7, 2, generator=torch.Generator().manual_seed(3)) * 2 - 1) * 1.02
    assert torch.allclose(_wall_forces(pos, P), wall_forces(pos, P), atol=1e-5)
