"""The one module through which the study site reads training artifacts (controllers, adversary).

Everything the site needs from ``sim`` and ``training`` goes through here, imported inside the
functions so that the site starts without torch until a researcher asks for the AI comparison:

- ``reroll_episode(algorithm, n_agents, seed)``: the episode a stimulus was rendered from, rolled out
  again exactly as the stimulus builder did (``leaderid episodes --controller ALGO --episodes 1
  --goal-at-top --seed SEED --n-agents N``);
- ``scalable_lstm_probabilities(positions)``: the bundled Scalable-LSTM's probability of each agent
  being the leader at every frame, from the frames seen so far;
- ``observer_seeds()``: every seed's stage-2 Scalable-LSTM of the bundled chain (the seed store's),
  which ``scalable_lstm_probabilities(positions, observer=PATH)`` runs in place of the bundled one;
- ``team_controller(algorithm)``: a team's controller, for the probe trials that run it live;
- ``bundled_metrics_file()``: where the bundled artifacts' ``metrics.json`` is (for the study
  bundle of ``leaderid export --bundle``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ADVERSARY", "RolledEpisode", "bundled_metrics_file", "check_team_controllers",
           "observer_seeds", "reroll_episode", "scalable_lstm_probabilities", "team_controller"]

ADVERSARY = "scalable_lstm"


@dataclass(frozen=True)
class RolledEpisode:
    """One re-rolled episode, in display order (as the videos show it)."""

    algorithm: str
    seed: int
    positions: np.ndarray   # (T+1, n, 2) float32
    labels: tuple[int, ...]  # the rollout's numbering of the display slots (1..n in slot order)
    leader_label: int
    leader_slot: int         # the display slot of the leader (the stimulus numbers it by its labels)
    goal: tuple[float, float]
    success: bool

    @property
    def steps(self) -> int:
        return int(self.positions.shape[0]) - 1


@lru_cache(maxsize=8)
def _controller(algorithm: str) -> Any:
    from training.controllers import load_controller

    return load_controller(algorithm)


def check_team_controllers(names: tuple[str, ...]) -> None:
    """Load (and so check: ``training.custom_controllers``) a study's own controllers, so that a
    wrong one stops the start with its reason instead of failing a participant's trial later."""
    for name in names:
        _controller(name)


def team_controller(algorithm: str) -> Any:
    """The team's controller by name (``training.controllers.load_controller``; loaded once per
    process): what the probe trials run live (``app.probe``)."""
    return _controller(algorithm)


@lru_cache(maxsize=16)
def _adversary(observer: str = ADVERSARY) -> Any:
    from training.adversary.networks import load_adversary

    return load_adversary(observer)


def observer_seeds() -> dict[int, Path]:
    """``{seed: checkpoint}``: the Scalable-LSTM of every seed of the bundled chain that the seed store
    keeps (``training.report.seeds.observer_files``; the bundled seed's is the bundled checkpoint)."""
    from training.report.seeds import observer_files  # the standard library only, no torch

    return observer_files()


@lru_cache(maxsize=4096)
def reroll_episode(algorithm: str, n_agents: int, seed: int) -> RolledEpisode:
    """The stimulus episode of ``algorithm`` with ``seed`` (goal at the top), rolled out again."""
    import torch

    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig

    controller = _controller(algorithm)
    # Batch-1 rollouts are fastest on one thread (as the stimulus builder runs them).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        episode = rollout(controller, LeaderFollowerConfig(n_agents=n_agents, goal_at_top=True), 1,
                          int(seed))
    finally:
        torch.set_num_threads(threads)
    return RolledEpisode(
        algorithm=algorithm, seed=int(seed), positions=episode.positions[0].copy(),
        labels=tuple(int(v) for v in episode.labels[0]),
        leader_label=int(episode.leader_label()[0]), leader_slot=int(episode.leader[0]),
        goal=(float(episode.goal[0, 0]), float(episode.goal[0, 1])),
        success=bool(episode.success()[0]))


def scalable_lstm_probabilities(positions: np.ndarray, observer: str | Path = ADVERSARY) -> np.ndarray:
    """``(T+1, n)``: at frame t, the bundled Scalable-LSTM's (or the checkpoint ``observer``'s)
    probability that each display slot is the leader, from frames 0..t (it predicts at every frame
    from the trajectory so far)."""
    import torch

    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(f"positions must be (frames, agents, 2), got {positions.shape}")
    model = _adversary(str(observer))
    with torch.no_grad():
        probs = model.predict_proba(torch.from_numpy(np.ascontiguousarray(positions, np.float32))[None])
    return probs[0].double().numpy()


def bundled_metrics_file() -> Path:
    """``training/bundled/metrics.json``: the evaluation and provenance of the bundled artifacts."""
    from training.pipeline.bundle import BUNDLED  # the standard library only, no torch

    return BUNDLED / "metrics.json"
