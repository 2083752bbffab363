"""Human vs AI on probe trials: the observers read the very run the participant pushed.

A probe trial has no video: the team ran live and the participant's probe pushed it, so the motion
the participant judged is the trial's stored record (``app.probe.storage``), not the stimulus's
episode. For each probe answer the bundled Scalable-LSTM reads the record's trajectory (robots in
the order of their numbers, as the record stores them), at the step the participant stopped at and
over the whole record (which ends at the stop, or at the trial's end when nobody stopped). The
push-response reader of ``training.adversary.probing`` reads the same record with the participant's
own pushes: at each step the robot the probe touches (the nearest within ``CONTACT_DISTANCE``) is
the one being pushed, and the robot whose shoves the others follow is its guess (none when the
probe touched nobody).

Before anything is exported each record must be the trial's: the stimulus's seed, the team's
controller and the stored leader number. A missing or mismatched record refuses the comparison with
the list of trials concerned, as a stimulus that does not re-roll does for the watch trials.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.probe.storage import CONTACT_DISTANCE, load_record, study_record

__all__ = ["ProbeReading", "prediction_key", "probe_key", "probe_readings", "pushed_slots"]


@dataclass(frozen=True)
class ProbeReading:
    """A probe trial's record and what the push-response reader made of it."""

    key: str
    positions: np.ndarray           # (T + 1, n, 2) robots by number, smallest first
    labels: tuple[int, ...]         # the numbers, in that order
    leader_label: int
    push_choice: int | None         # the push-response reader's guess (None: no robot pushed)


def probe_key(participant_id: str, trial_index: int) -> str:
    """The key of a probe answer's reading: its row of ``human-vs-ai.csv`` (pseudonymous participant
    and trial number), since every probe trial is a run of its own."""
    return f"probe {participant_id} {int(trial_index)}"


def prediction_key(row: dict[str, Any]) -> str:
    """The key of a ``human-vs-ai.csv`` row's prediction: its stimulus (watch) or its own run (probe)."""
    return probe_key(row["participant_id"], row["trial_index"]) if row.get("mode") == "probe" else row["stimulus_id"]


def pushed_slots(positions: np.ndarray, probe: np.ndarray) -> np.ndarray:
    """``(T,)``: at each step, the slot of the robot the probe touches at its start (the nearest
    one within ``CONTACT_DISTANCE``), -1 where it touches none."""
    gaps = np.linalg.norm(positions[:-1].astype(np.float64) - probe[:-1, None, :], axis=-1)
    nearest = gaps.argmin(axis=1)
    touching = gaps[np.arange(len(gaps)), nearest] < CONTACT_DISTANCE
    return np.where(touching, nearest, -1).astype(np.int64)


def _push_choice(record: dict[str, Any]) -> int | None:
    from training.adversary.probing import ProbedEpisodes, push_response_scores

    positions = record["positions"].astype(np.float64)
    pushed = pushed_slots(positions, record["probe"].astype(np.float64))
    slots = np.unique(pushed[pushed >= 0])
    if not slots.size:
        return None
    episodes = ProbedEpisodes(positions[None], record["probe"][None], pushed[None],
                              np.zeros(1, np.int64))
    scores = push_response_scores(episodes)[0]
    return int(record["labels"][slots[int(np.argmax(scores[slots]))]])


def probe_readings(answers: Iterable[tuple[str, Any, str]], probe_dir: Path | None, slug: str) -> dict[str, ProbeReading]:
    """``{probe_key: ProbeReading}`` for ``(key, answer row, controller)`` of every probe answer;
    ``ValueError`` lists the trials whose record is missing or is not the trial's."""
    found: dict[str, ProbeReading] = {}
    problems: list[str] = []
    for key, a, algorithm in answers:
        where = f"trial {a.trial_position + 1} of participant {a.public_id} ({algorithm}, seed {a.stimulus_seed})"
        path = study_record(probe_dir, a.trial_token)
        record = load_record(path) if path is not None else None
        if record is None:
            problems.append(f"{where}: no probe record (the data folder's probe/{slug}/ lost it?)")
            continue
        expected = {"seed": (a.stimulus_seed, record["seed"]), "controller": (algorithm, record["algorithm"]),
                    "leader number": (a.leader_label, record["leader_label"])}
        wrong = [f"{what} {want} vs the record's {got}" for what, (want, got) in expected.items() if want != got]
        if wrong:
            problems.append(f"{where}: {'; '.join(wrong)}")
            continue
        found[key] = ProbeReading(key, record["positions"].astype(np.float32),
                                  tuple(int(v) for v in record["labels"]), int(record["leader_label"]),
                                  _push_choice(record))
    if problems:
        shown = "\n  ".join(problems[:10])
        more = f"\n  ... and {len(problems) - 10} more" if len(problems) > 10 else ""
        raise ValueError(f"the AI comparison is refused: {len(problems)} probe trials have no record "
                         f"that is theirs:\n  {shown}{more}")
    return found
