"""One stimulus of a set: its seeds, id and file tokens, and the task a worker runs to roll it out and render it.

Everything random follows from the set's seed through numpy SeedSequences keyed by the
stimulus's place (algorithm or condition, role, index); ``training.render.stimuli`` says what
depends on what.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from training.render.clip import CLUTTER_LEVELS
from training.render.manifest import ROLES

__all__ = ["ID_DOMAIN", "StimulusTask", "display_labels", "episode_seed_of", "init_worker", "name_key",
           "run_task", "seeded_token"]

# Domain tags keep the different streams drawn from one seed apart.
_EPISODE, ID_DOMAIN, _QUESTION, _REVIEW, _POSTER, _LABELS, _CLUTTER, _CONDITION = 1, 2, 3, 4, 5, 6, 7, 8


def name_key(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "big")


def seeded_token(seed: int, *key: int) -> str:
    """16 hex digits from a generator seeded by ``seed`` and the place ``key``."""
    rng = np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=key))
    return rng.bytes(8).hex()


def episode_seed_of(seed: int, role: str, index: int) -> int:
    ss = np.random.SeedSequence(entropy=seed, spawn_key=(_EPISODE, ROLES.index(role), index))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _clutter_seed(seed: int, role: str, index: int) -> int:
    ss = np.random.SeedSequence(entropy=seed, spawn_key=(_CLUTTER, ROLES.index(role), index))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def display_labels(seed: int, algorithm: str, role: str, index: int, n_agents: int) -> np.ndarray:
    """The numbers drawn on the display slots of one stimulus: a permutation of 1..n of its own."""
    rng = np.random.default_rng(np.random.SeedSequence(
        entropy=seed, spawn_key=(_LABELS, name_key(algorithm), ROLES.index(role), index)))
    return (rng.permutation(n_agents) + 1).astype(np.int64)


def _digest(ep) -> int:
    h = hashlib.sha256()
    for array in (ep.positions.astype(np.float32), ep.goal.astype(np.float32), ep.leader.astype(np.int64),
                  ep.labels.astype(np.int64)):
        h.update(np.ascontiguousarray(array).tobytes())
    return int.from_bytes(h.digest()[:16], "big")


# ----------------------------------------------------------------------------------------- tasks

@dataclass(frozen=True)
class StimulusTask:
    """What a worker needs to roll out and render one stimulus (picklable, for the process pool)."""

    algorithm: str
    role: str
    index: int
    seed: int
    episode_seed: int
    n_agents: int
    size: int
    fps: int
    seconds: float
    formats: tuple[str, ...]
    media: str
    clutter: str = "none"
    condition: str | None = None  # the condition's name in a set with factors; None: plain set

    @property
    def place_name(self) -> str:
        """What ids and display numbers are keyed by: the condition, else the algorithm."""
        return self.condition if self.condition is not None else self.algorithm


_CONTROLLERS: dict[str, Any] = {}


def init_worker() -> None:
    import torch

    torch.set_num_threads(1)  # the pool already uses every core; ffmpeg has its own threads


def run_task(task: StimulusTask) -> dict[str, Any]:
    """Roll out one episode, render the files it lacks, return its manifest entry (less the id)."""
    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig
    from training.controllers import load_controller
    from training.render.clip import QUESTION, RENDER_VERSION, REVIEW, VideoSpec
    from training.render.video import write_poster, write_video

    if task.algorithm not in _CONTROLLERS:
        _CONTROLLERS[task.algorithm] = load_controller(task.algorithm)
    cfg = LeaderFollowerConfig(n_agents=task.n_agents, goal_at_top=True)
    ep = rollout(_CONTROLLERS[task.algorithm], cfg, 1, task.episode_seed)
    ep.labels = display_labels(task.seed, task.place_name, task.role, task.index, task.n_agents)[None]
    spec = VideoSpec(task.size, task.fps, task.seconds, clutter=task.clutter,
                     clutter_seed=_clutter_seed(task.seed, task.role, task.index))
    place = (name_key(task.algorithm), ROLES.index(task.role), task.index, task.size, task.fps,
             int(round(task.seconds * 1000)), RENDER_VERSION, task.n_agents, _digest(ep))
    if task.clutter != "none":  # sets without clutter keep the names they always had
        place += (_CLUTTER, CLUTTER_LEVELS.index(task.clutter))
    if task.condition is not None:  # two conditions never share a file
        place += (_CONDITION, name_key(task.condition))
    media = Path(task.media)
    files: dict[str, Any] = {}
    written = kept = 0
    for version, tag in ((QUESTION, _QUESTION), (REVIEW, _REVIEW)):
        token = seeded_token(task.seed, tag, *place)
        names = {fmt: f"{token}.{fmt}" for fmt in task.formats}
        missing = {fmt: media / name for fmt, name in names.items() if not (media / name).is_file()}
        if missing:
            write_video(ep, 0, version, missing, spec)
        written += len(missing)
        kept += len(names) - len(missing)
        files[version] = names
    poster = f"{seeded_token(task.seed, _POSTER, *place)}.png"
    if (media / poster).is_file():
        kept += 1
    else:
        write_poster(ep, 0, media / poster, spec)
        written += 1
    files["poster"] = poster
    return {
        "leader_label": int(ep.leader_label()[0]),
        "labels": [int(v) for v in ep.labels[0]],
        "goal": [round(float(v), 6) for v in ep.goal[0]],
        "success": bool(ep.success()[0]),
        "files": files,
        "written": written,
        "kept": kept,
    }
