"""Episode records and their file format (``.npz`` with a schema version).

Arrays are stored in *display order*: slot j of every per-agent array is the agent an observer sees
as number ``labels[e, j]``; ``leader[e]`` is the slot of the leader. The internal leader index (0)
is never written.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.scenario import LeaderFollowerConfig, team_success

__all__ = ["Episodes", "EpisodeFormatError", "SCHEMA_VERSION", "save_episodes", "load_episodes"]

SCHEMA_VERSION = 1
_FORMAT = "leaderid-episodes"


class EpisodeFormatError(ValueError):
    """An episode file is missing, truncated, of another format or of an unknown schema version."""


@dataclass
class Episodes:
    positions: np.ndarray
    """(E, T+1, n, 2) float32, display order."""
    velocities: np.ndarray
    """(E, T+1, n, 2) float32, display order."""
    actions: np.ndarray
    """(E, T, n) int8, display order."""
    goal: np.ndarray
    """(E, 2) float32."""
    leader: np.ndarray
    """(E,) int64: display slot of the leader."""
    labels: np.ndarray
    """(E, n) int64: the number drawn on each slot's agent (1..n)."""
    controller: str
    seed: int
    config_json: str = "{}"
    """The scenario config the episodes were rolled out under (LeaderFollowerConfig.to_json())."""

    def __post_init__(self) -> None:
        e, t1, n, two = self.positions.shape
        if two != 2 or self.velocities.shape != self.positions.shape:
            raise EpisodeFormatError(f"positions/velocities must be (E, T+1, n, 2), got {self.positions.shape} and {self.velocities.shape}")
        if self.actions.shape != (e, t1 - 1, n) or self.goal.shape != (e, 2) or self.leader.shape != (e,) or self.labels.shape != (e, n):
            raise EpisodeFormatError(
                f"inconsistent shapes: positions {self.positions.shape}, actions {self.actions.shape} (want {(e, t1 - 1, n)}), "
                f"goal {self.goal.shape} (want {(e, 2)}), leader {self.leader.shape} (want {(e,)}), labels {self.labels.shape} (want {(e, n)})"
            )
        if e and (self.leader.min() < 0 or self.leader.max() >= n):
            raise EpisodeFormatError(f"leader slots must be in 0..{n - 1}")

    @property
    def n_episodes(self) -> int:
        return self.positions.shape[0]

    @property
    def n_agents(self) -> int:
        return self.positions.shape[2]

    @property
    def steps(self) -> int:
        return self.positions.shape[1] - 1

    @property
    def success_threshold(self) -> float:
        return float(json.loads(self.config_json).get("success_threshold", 0.12))

    def scenario(self):
        """The scenario these episodes were recorded under (defaults for a file without one)."""
        if self.config_json in ("", "{}"):
            return LeaderFollowerConfig(n_agents=self.n_agents)
        return LeaderFollowerConfig.from_json(self.config_json)

    def final_distance(self) -> np.ndarray:
        """(E, n) distance of each agent to the goal at the last step."""
        return np.linalg.norm(self.positions[:, -1] - self.goal[:, None, :], axis=-1)

    def success(self) -> np.ndarray:
        """(E,) the success test at the last step (``sim.scenario.team_success``)."""
        return team_success(self.positions[:, -1].astype(np.float64), self.goal.astype(np.float64), self.scenario())

    def strict_success(self) -> np.ndarray:
        """(E,) every agent within the reference's 0.12 bonus radius at the last step."""
        return (self.final_distance() < self.success_threshold).all(axis=-1)

    def leader_label(self) -> np.ndarray:
        """(E,) the display number of the leader."""
        return self.labels[np.arange(self.n_episodes), self.leader]

    def subset(self, index) -> Episodes:
        index = np.atleast_1d(np.asarray(index))
        return Episodes(self.positions[index], self.velocities[index], self.actions[index], self.goal[index],
                        self.leader[index], self.labels[index], self.controller, self.seed, self.config_json)


def save_episodes(episodes: Episodes, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": _FORMAT, "schema_version": SCHEMA_VERSION, "controller": episodes.controller,
            "seed": int(episodes.seed), "n_agents": episodes.n_agents, "config": episodes.config_json}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez_compressed(
            fh, meta=np.array(json.dumps(meta)), positions=episodes.positions.astype(np.float32),
            velocities=episodes.velocities.astype(np.float32), actions=episodes.actions.astype(np.int8),
            goal=episodes.goal.astype(np.float32), leader=episodes.leader.astype(np.int64),
            labels=episodes.labels.astype(np.int64),
        )
    tmp.replace(path)  # never leave a half-written file under the real name
    return path


def load_episodes(path: str | Path) -> Episodes:
    """Read an episode file; raises EpisodeFormatError saying what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise EpisodeFormatError(f"{path}: no such episode file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as exc:
        raise EpisodeFormatError(f"{path}: not a readable episode file (truncated or corrupt?): {exc}") from exc
    if "meta" not in arrays:
        raise EpisodeFormatError(f"{path}: no 'meta' entry; not a leaderid episode file")
    try:
        meta = json.loads(str(arrays["meta"]))
    except json.JSONDecodeError as exc:
        raise EpisodeFormatError(f"{path}: corrupt metadata: {exc}") from exc
    if meta.get("format") != _FORMAT:
        raise EpisodeFormatError(f"{path}: format {meta.get('format')!r}, expected {_FORMAT!r}")
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise EpisodeFormatError(
            f"{path}: schema version {meta.get('schema_version')!r}; this leaderid reads version {SCHEMA_VERSION}")
    missing = {"positions", "velocities", "actions", "goal", "leader", "labels"} - arrays.keys()
    if missing:
        raise EpisodeFormatError(f"{path}: missing arrays {sorted(missing)}")
    return Episodes(arrays["positions"], arrays["velocities"], arrays["actions"], arrays["goal"],
                    arrays["leader"], arrays["labels"], meta["controller"], int(meta["seed"]), meta.get("config", "{}"))
