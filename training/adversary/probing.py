"""An AI prober: push each robot in turn with the probe disc and read the leader from how the
team's motion answers (the observer side of issue 45's probe trials).

``probe_rollout`` runs a team with the probe of ``sim.probe`` steered by a scripted policy: the
robots in display order (a random order that does not depend on who leads), each for an equal
share of the episode, the probe's target a little beyond the robot so that it runs into it and
shoves it. ``parked_rollout`` is the same episode with the probe left where it starts (the
watch-only baseline: the same physics, no pushing).

``push_response_scores``: robot i's score is how far the others' mean velocity, ``RESPONSE_LAG``
steps later, turns towards robot i's motion relative to them while robot i is being pushed
(against the others' mean over the episode); if the others follow whoever is shoved, with a
delay, that robot leads. The slot with the highest score is the guess. The lag (6 steps) was
chosen on seeds 91000-91099 (scripted_pd, naive, zheng; lags 0 to 12), apart from the seeds the
results use. The Scalable-LSTM (``load_adversary("scalable_lstm")``) reads the same trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sim.display import leader_slots
from sim.probe import PROBE_START, probe_start, step_worlds, team_observation
from sim.scenario import LeaderFollowerConfig

__all__ = ["OVERSHOOT", "RESPONSE_LAG", "ProbedEpisodes", "parked_rollout", "probe_rollout",
           "push_response_scores"]

OVERSHOOT = 0.15
"""How far beyond the pushed robot's centre the probe aims (world units)."""
RESPONSE_LAG = 6
"""Steps after a push at which the others' answer is read."""


@dataclass(frozen=True)
class ProbedEpisodes:
    positions: np.ndarray   # (E, T + 1, n, 2) the team in display order
    probe: np.ndarray       # (E, T + 1, 2)
    pushed: np.ndarray      # (E, T) display slot the probe was after at each step (-1: none)
    leader: np.ndarray      # (E,) display slot of the leader


@torch.no_grad()
def _rollout(controller, cfg: LeaderFollowerConfig, seeds: list[int], probing: bool) -> ProbedEpisodes:  # noqa: ANN001
    starts = [probe_start(cfg, s) for s in seeds]
    pos = torch.stack([s[0] for s in starts])
    goal = torch.stack([s[1] for s in starts])
    order = torch.stack([s[2] for s in starts])  # (E, n): slot j shows internal agent order[:, j]
    vel = torch.zeros_like(pos)
    e, n, steps = len(seeds), cfg.n_agents, cfg.steps
    share = max(1, steps // n)
    rows = torch.arange(e)
    frames, pushed = [pos.clone()], []
    for t in range(steps):
        slot = min(t // share, n - 1)
        if probing:
            robot = pos[rows, order[:, slot]]
            away = robot - pos[:, -1]
            direction = away / away.norm(dim=-1, keepdim=True).clamp_min(1e-6)
            targets = robot + OVERSHOOT * direction
        else:
            targets = torch.tensor([PROBE_START], dtype=pos.dtype).expand(e, 2)
        actions = controller.act(team_observation(pos, vel, goal))
        pos, vel = step_worlds(pos, vel, actions, targets, cfg.physics)
        frames.append(pos.clone())
        pushed.append(slot if probing else -1)
    bodies = torch.stack(frames, dim=1)  # (E, T + 1, n + 1, 2)
    team = torch.gather(bodies[:, :, :n], 2, order[:, None, :, None].expand(e, steps + 1, n, 2))
    return ProbedEpisodes(team.numpy(), bodies[:, :, -1].numpy(),
                          np.tile(np.asarray(pushed, np.int64), (e, 1)), leader_slots(order).numpy())


def probe_rollout(controller, config: LeaderFollowerConfig, seeds: list[int]) -> ProbedEpisodes:  # noqa: ANN001
    """Episodes of ``seeds`` (goal at the top: the study's episodes) with the scripted prober."""
    return _rollout(controller, config, seeds, probing=True)


def parked_rollout(controller, config: LeaderFollowerConfig, seeds: list[int]) -> ProbedEpisodes:  # noqa: ANN001
    """The same episodes with the probe parked at its start (nobody pushes)."""
    return _rollout(controller, config, seeds, probing=False)


def push_response_scores(episodes: ProbedEpisodes, lag: int = RESPONSE_LAG) -> np.ndarray:
    """``(E, n)``: per robot, the others' velocity ``lag`` steps later turning towards the pushed
    robot's motion relative to them, over the steps it is pushed."""
    vel = np.diff(episodes.positions.astype(np.float64), axis=1)  # (E, T, n, 2)
    e, steps, n, _ = vel.shape
    scores = np.zeros((e, n))
    for i in range(n):
        window = np.flatnonzero(episodes.pushed[0] == i)
        window = window[window + lag < steps]
        if not window.size:
            continue
        others = np.delete(vel, i, axis=2).mean(axis=2)  # (E, T, 2)
        shift = others[:, window + lag] - others.mean(axis=1, keepdims=True)
        own = vel[:, window, i] - others[:, window]
        scores[:, i] = (shift * own).sum(axis=-1).mean(axis=1)
    return scores
