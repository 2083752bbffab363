"""A probe trial's record on disk: one ``.npz`` per trial under the data folder.

``DATA_DIR/probe/<study slug>/<trial token>.npz`` (written under a temporary name and renamed, so
a reader never sees half a file; rewritten at every pause, stop and end). Everything lives in
the data folder, so a copy of that folder (``leaderid backup``, a bundle) carries the records.

What a record holds (robots in the order of their display numbers, smallest first):

- ``positions`` ``(T + 1, n, 2)`` and ``probe`` ``(T + 1, 2)``: every step's bodies, T steps done;
- ``targets`` ``(T, 2)``: the probe's target each step was stepped with (clamped to the arena);
- ``actions`` ``(T, n)``: the team's actions; ``order`` ``(n,)``: each robot's internal index;
- ``labels``, ``leader_label``, ``goal``, ``seed``, ``algorithm``, ``n_agents``, ``steps`` (the
  trial's length), ``state``, ``stopped_step`` (-1: none) and ``pauses`` (JSON: the step and the
  server times of each dropped connection and its return).

``summary`` gives what the exports report: the probe's path length, how many contacts it made
(steps at which it came to touch a robot it was not touching) and which robots it touched.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from app.probe.engine import ProbeRun

__all__ = ["CONTACT_DISTANCE", "load_record", "record_path", "save_run", "study_record", "summary"]

CONTACT_DISTANCE = 0.1 + 0.005
"""Centre distance at which the probe touches a robot: two radii (0.05 each) and a 5-mm margin
for the soft contact's give."""
_TOKEN_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


def record_path(data_dir: Path, slug: str, token: str) -> Path:
    if not token or set(token) - _TOKEN_OK or set(slug) - _TOKEN_OK:
        raise ValueError(f"not a trial token: {token!r}")
    return Path(data_dir) / "probe" / slug / f"{token}.npz"


def study_record(probe_dir: Path | None, token: str) -> Path | None:
    """A trial's record in a study's probe folder (``StudyContext.probe_dir``; None without one)."""
    return None if probe_dir is None else Path(probe_dir) / f"{token}.npz"


def save_run(data_dir: Path, slug: str, run: ProbeRun) -> Path:
    path = record_path(data_dir, slug, run.token)
    path.parent.mkdir(parents=True, exist_ok=True)
    k = run.step
    frames = run.frames[:k + 1]
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, positions=frames[:, run.order], probe=frames[:, -1], targets=run.targets[:k],
                 actions=run.actions[:k][:, run.order], order=run.order.astype(np.int64),
                 labels=np.asarray(run.labels, np.int64), leader_label=np.int64(run.leader_label),
                 goal=run.goal, seed=np.int64(run.seed), algorithm=np.str_(run.algorithm),
                 n_agents=np.int64(run.n_agents), steps=np.int64(run.steps),
                 state=np.str_(run.state),
                 stopped_step=np.int64(-1 if run.stopped_step is None else run.stopped_step),
                 pauses=np.str_(json.dumps(run.pauses)))
    os.replace(tmp, path)
    return path


def load_record(path: Path) -> dict[str, Any] | None:
    """The record as plain values (None when there is none)."""
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        out: dict[str, Any] = {k: data[k] for k in data.files}
    for key in ("leader_label", "seed", "n_agents", "steps", "stopped_step"):
        out[key] = int(out[key])
    for key in ("algorithm", "state"):
        out[key] = str(out[key])
    out["pauses"] = json.loads(str(out["pauses"]))
    return out


def summary(record: dict[str, Any] | None) -> dict[str, Any]:
    """Path length, contacts and touched robots (numbers, ascending, joined by spaces)."""
    if record is None:
        return {"probe_steps": None, "probe_path_length": None, "probe_contacts": None,
                "probe_touched": None, "probe_pauses": None}
    probe = record["probe"].astype(np.float64)
    robots = record["positions"].astype(np.float64)
    path_length = float(np.linalg.norm(np.diff(probe, axis=0), axis=-1).sum()) if len(probe) > 1 else 0.0
    touching = np.linalg.norm(robots - probe[:, None, :], axis=-1) < CONTACT_DISTANCE  # (T+1, n)
    onsets = touching[1:] & ~touching[:-1]
    contacts = int(onsets.sum() + touching[0].sum())
    touched = [int(record["labels"][j]) for j in np.flatnonzero(touching.any(axis=0))]
    return {"probe_steps": int(len(probe) - 1), "probe_path_length": round(path_length, 4),
            "probe_contacts": contacts, "probe_touched": " ".join(map(str, touched)),
            "probe_pauses": len(record["pauses"])}
