"""Datasets for the adversaries: trajectories of a controller, positions only, leader slot as label.

Episodes come from ``sim.rollout.rollout`` and are already in display order with the leader in a
random slot (``Episodes.leader``), so an adversary sees what an outside observer sees. Train and
test sets use different rollout seeds (``seed`` and ``seed + TEST_SEED_OFFSET``), are kept in
memory, and can be saved in the episode format (``train.npz``, ``test.npz``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sim.episodes import Episodes, load_episodes, save_episodes
from sim.rollout import Controller, rollout
from sim.scenario import LeaderFollowerConfig

__all__ = ["AdversaryData", "TEST_SEED_OFFSET", "rollout_episodes", "concat_episodes", "make_datasets", "load_datasets",
           "as_tensors", "split_indices", "synthetic_episodes"]

TEST_SEED_OFFSET = 1_000_000
"""Test episodes are rolled out with seed + this, so that they never repeat a training episode."""


@dataclass
class AdversaryData:
    train: Episodes
    test: Episodes

    def save(self, out_dir: str | Path) -> tuple[Path, Path]:
        out_dir = Path(out_dir)
        return save_episodes(self.train, out_dir / "train.npz"), save_episodes(self.test, out_dir / "test.npz")


def _controller(controller: str | Controller) -> Controller:
    if isinstance(controller, str):
        from training.controllers import load_controller

        return load_controller(controller)
    return controller


def rollout_episodes(controller: str | Controller, n_episodes: int, *, n_agents: int = 6, seed: int = 0,
                     goal_at_top: bool = False, top_goal_share: float = 0.0, layout: str = "shuffle",
                     chunk: int = 2000) -> Episodes:
    """``n_episodes`` of a controller (name, checkpoint path or object), rolled out in batches of ``chunk``.

    Goals: the paper's region, with ``top_goal_share`` of them at the top (the training distribution
    is ``training.goals.TRAIN_TOP_GOAL_SHARE``), or all at the top with ``goal_at_top``. ``layout``:
    see ``LeaderFollowerConfig.display_layout``."""
    if n_episodes < 1:
        raise ValueError(f"need at least one episode, got {n_episodes}")
    ctrl = _controller(controller)
    cfg = LeaderFollowerConfig(n_agents=n_agents, goal_at_top=goal_at_top, top_goal_share=top_goal_share,
                               display_layout=layout)
    if n_episodes <= chunk:
        return rollout(ctrl, cfg, n_episodes, seed)
    parts = [rollout(ctrl, cfg, min(chunk, n_episodes - start), seed + start) for start in range(0, n_episodes, chunk)]
    return concat_episodes(parts)


def concat_episodes(parts: list[Episodes]) -> Episodes:
    first = parts[0]
    return Episodes(*(np.concatenate([getattr(p, k) for p in parts]) for k in
                      ("positions", "velocities", "actions", "goal", "leader", "labels")),
                    first.controller, first.seed, first.config_json)


def make_datasets(controller: str | Controller, *, train: int = 1000, test: int = 100, n_agents: int = 6,
                  seed: int = 0, goal_at_top: bool = False, top_goal_share: float = 0.0, layout: str = "shuffle",
                  out_dir: str | Path | None = None) -> AdversaryData:
    """Train and test episodes of one controller; written to ``out_dir`` when given."""
    ctrl = _controller(controller)
    goals = {"goal_at_top": goal_at_top, "top_goal_share": top_goal_share, "layout": layout}
    data = AdversaryData(
        rollout_episodes(ctrl, train, n_agents=n_agents, seed=seed, **goals),
        rollout_episodes(ctrl, test, n_agents=n_agents, seed=seed + TEST_SEED_OFFSET, **goals),
    )
    if out_dir is not None:
        data.save(out_dir)
    return data


def load_datasets(data_dir: str | Path) -> AdversaryData:
    """``train.npz`` and ``test.npz`` of a folder written by ``make_datasets`` (or a training run)."""
    data_dir = Path(data_dir)
    return AdversaryData(load_episodes(data_dir / "train.npz"), load_episodes(data_dir / "test.npz"))


def as_tensors(episodes: Episodes) -> tuple[torch.Tensor, torch.Tensor]:
    """``positions (E, T+1, n, 2)`` float32 and ``leader (E,)`` int64 slots."""
    return (torch.as_tensor(np.ascontiguousarray(episodes.positions), dtype=torch.float32),
            torch.as_tensor(episodes.leader, dtype=torch.long))


def split_indices(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded shuffle of ``range(n)`` cut into (train, validation); at least one of each when n >= 2."""
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"validation fraction must be in [0, 1), got {val_fraction}")
    order = np.random.default_rng(seed).permutation(n)
    n_val = int(round(n * val_fraction))
    if val_fraction > 0 and n >= 2:
        n_val = min(max(n_val, 1), n - 1)
    return order[n_val:], order[:n_val]


def synthetic_episodes(n_episodes: int, n_agents: int = 6, steps: int = 50, seed: int = 0,
                       leader_speed: float = 0.03, noise: float = 0.01) -> Episodes:
    """Episodes where the leader is easy to spot: it walks straight to a goal, followers random-walk.

    For tests and sanity checks of the training loop; the leader is in a random slot.
    """
    rng = np.random.default_rng(seed)
    e, n, t1 = n_episodes, n_agents, steps + 1
    start = np.stack([rng.uniform(-0.25, 0.25, (e, n)), rng.uniform(-1.0, -0.9, (e, n))], -1)
    goal = np.stack([rng.uniform(-1, 1, e), rng.uniform(0, 0.9, e)], -1)
    steps_ = rng.normal(0.0, noise, (e, t1, n, 2))
    steps_[:, 0] = 0.0
    leader = rng.integers(0, n, e)
    heading = goal - start[np.arange(e), leader]
    heading /= np.linalg.norm(heading, axis=-1, keepdims=True)
    steps_[np.arange(e), 1:, leader] += leader_speed * heading[:, None, :]
    pos = (start[:, None] + np.cumsum(steps_, axis=1)).astype(np.float32)
    vel = np.zeros_like(pos)
    vel[:, 1:] = (pos[:, 1:] - pos[:, :-1]) / 0.1
    labels = np.tile(np.arange(1, n + 1), (e, 1))
    cfg = LeaderFollowerConfig(n_agents=n, steps=steps)
    return Episodes(pos, vel, np.zeros((e, steps, n), np.int8), goal.astype(np.float32), leader.astype(np.int64),
                    labels, "synthetic", seed, cfg.to_json())
