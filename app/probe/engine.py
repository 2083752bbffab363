"""The batched world of every running probe trial in this process (no web, no database).

A ``ProbeRun`` is one trial: its team (controller, seed, display numbers), its bodies and its
record (every step's bodies, the probe's target and the team's actions). ``ProbeEngine.step``
advances every run that is ``running`` by one dt as one batch per team size: the team's
observations of all of them are evaluated together, grouped by controller, and the physics
(``sim.probe.step_worlds``) steps them at once.

The display: robots are kept and sent in the order of their numbers (the smallest first), which
says nothing about who leads; the leader's number is known to the run (to store it) but never sent.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from app.study.artifacts import team_controller

if TYPE_CHECKING:  # torch is loaded with the first run, not with the site
    import torch

__all__ = ["ProbeRun", "ProbeEngine", "RUNNING", "PAUSED", "STOPPED", "ENDED", "new_run"]

RUNNING, PAUSED, STOPPED, ENDED = "running", "paused", "stopped", "ended"


@dataclass
class ProbeRun:
    token: str
    algorithm: str
    n_agents: int
    seed: int
    steps: int                 # the trial's length in steps
    labels: list[int]          # display numbers, smallest first (the order robots are sent in)
    order: np.ndarray          # (n,) internal index of each robot in ``labels`` order
    leader_label: int
    goal: np.ndarray           # (2,)
    pos: np.ndarray            # (n + 1, 2) float32, internal order, probe last
    vel: np.ndarray
    frames: np.ndarray         # (steps + 1, n + 1, 2) float32, internal order
    targets: np.ndarray        # (steps, 2) float32: the target each step was stepped with
    actions: np.ndarray        # (steps, n) int8, internal order
    step: int = 0
    target: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.float32))
    state: str = PAUSED
    stopped_step: int | None = None
    pauses: list[dict[str, Any]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.state in (STOPPED, ENDED)

    def frame(self, step: int | None = None) -> tuple[list[list[float]], list[float]]:
        """Robots (in ``labels`` order) and probe at ``step`` (default: now), rounded to 1e-4."""
        bodies = self.frames[self.step if step is None else step]
        robots = np.round(bodies[self.order].astype(np.float64), 4).tolist()
        return robots, np.round(bodies[-1].astype(np.float64), 4).tolist()


def _display(order_env: torch.Tensor, labels_by_slot: list[int], leader_label: int) -> np.ndarray:
    """Internal index shown in each display slot: the episode's own display order, with the
    leader (internal 0) moved to the slot the stimulus gives the leader's number (the same slot in
    a real stimulus set; in a made-up one the stimulus's numbering is what counts)."""
    perm = order_env.numpy().astype(np.int64).copy()
    want = labels_by_slot.index(leader_label)
    have = int(np.argmin(perm))
    perm[[have, want]] = perm[[want, have]]
    return perm


def new_run(token: str, algorithm: str, n_agents: int, seed: int, steps: int,
            labels_by_slot: list[int], leader_label: int) -> ProbeRun:
    """A run at step 0 from the stimulus's episode seed (``sim.probe.probe_start``)."""
    import torch

    from sim.probe import probe_start
    from sim.scenario import LeaderFollowerConfig

    torch.set_num_threads(1)  # small batches: one thread is fastest and leaves the web its core
    cfg = LeaderFollowerConfig(n_agents=n_agents, goal_at_top=True)
    pos, goal, order_env = probe_start(cfg, seed)
    perm = _display(order_env, list(labels_by_slot), leader_label)
    by_label = sorted(range(n_agents), key=lambda slot: labels_by_slot[slot])
    frames = np.zeros((steps + 1, n_agents + 1, 2), dtype=np.float32)
    frames[0] = pos.numpy()
    run = ProbeRun(token=token, algorithm=algorithm, n_agents=n_agents, seed=int(seed), steps=steps,
                   labels=sorted(labels_by_slot), order=perm[by_label], leader_label=leader_label,
                   goal=goal.numpy().astype(np.float32), pos=pos.numpy().copy(),
                   vel=np.zeros_like(pos.numpy()),
                   frames=frames, targets=np.zeros((steps, 2), dtype=np.float32),
                   actions=np.zeros((steps, n_agents), dtype=np.int8))
    run.target = frames[0, -1].copy()
    return run


def replay_into(run: ProbeRun, targets: np.ndarray) -> None:
    """Bring a fresh run to ``len(targets)`` steps by re-simulating its stored targets (a restart
    or another process picking the trial up)."""
    import torch

    from sim.probe import resimulate
    from sim.scenario import LeaderFollowerConfig

    k = int(targets.shape[0])
    if not k:
        return
    cfg = LeaderFollowerConfig(n_agents=run.n_agents, goal_at_top=True)
    frames, actions, vel = resimulate(team_controller(run.algorithm), cfg, run.seed,
                                      torch.from_numpy(np.ascontiguousarray(targets, np.float32)))
    run.frames[:k + 1] = frames.numpy()
    run.actions[:k] = actions.numpy()
    run.targets[:k] = targets
    run.pos, run.vel = frames[-1].numpy().copy(), vel.numpy().copy()
    run.step = k
    run.target = targets[-1].copy()


class ProbeEngine:
    """Every probe run of this process, and the batched step over the running ones."""

    def __init__(self) -> None:
        self.runs: dict[str, ProbeRun] = {}

    def add(self, run: ProbeRun) -> ProbeRun:
        self.runs[run.token] = run
        return run

    def get(self, token: str) -> ProbeRun | None:
        return self.runs.get(token)

    def drop(self, token: str) -> None:
        self.runs.pop(token, None)

    def running(self) -> list[ProbeRun]:
        return [r for r in self.runs.values() if r.state == RUNNING]

    def step(self) -> list[ProbeRun]:
        """One dt for every running run; returns them (those that reach their length end)."""
        import torch

        with torch.no_grad():
            return self._step(torch)

    def _step(self, torch) -> list[ProbeRun]:  # noqa: ANN001
        from sim.probe import clamp_target, step_worlds, team_observation
        from sim.scenario import LeaderFollowerConfig

        runs = self.running()
        by_size: dict[int, list[ProbeRun]] = defaultdict(list)
        for run in runs:
            by_size[run.n_agents].append(run)
        for n, group in by_size.items():
            params = LeaderFollowerConfig(n_agents=n).physics
            pos = torch.from_numpy(np.stack([r.pos for r in group]))
            vel = torch.from_numpy(np.stack([r.vel for r in group]))
            goal = torch.from_numpy(np.stack([r.goal for r in group]))
            targets = clamp_target(torch.from_numpy(np.stack([r.target for r in group])), params)
            obs = team_observation(pos, vel, goal)
            actions = torch.zeros((len(group), n), dtype=torch.int64)
            by_controller: dict[str, list[int]] = defaultdict(list)
            for i, run in enumerate(group):
                by_controller[run.algorithm].append(i)
            for algorithm, rows in by_controller.items():
                index = torch.tensor(rows)
                actions[index] = team_controller(algorithm).act(obs[index]).to(torch.int64)
            pos, vel = step_worlds(pos, vel, actions, targets, params)
            pos_np, vel_np = pos.numpy(), vel.numpy()  # fresh arrays: rows can be kept as they are
            acts_np, targets_np = actions.numpy(), targets.numpy()
            for i, run in enumerate(group):
                k = run.step
                run.targets[k] = targets_np[i]
                run.actions[k] = acts_np[i]
                run.frames[k + 1] = run.pos = pos_np[i]
                run.vel = vel_np[i]
                run.step = k + 1
                if k + 1 >= run.steps:
                    run.state = ENDED
        return runs
