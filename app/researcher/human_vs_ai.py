"""Human vs AI: the bundled Scalable-LSTM on the very stimuli the participants saw, answer by answer.

Every stimulus's episode is rolled out again from its manifest entry (controller = the condition,
``goal_at_top``, the entry's seed and team size; ``app.study.artifacts.reroll_episode``). Before anything
is exported the re-rolled episode must match what the participants saw: the stimulus's own display
numbers (``labels``, slot by slot; the stimulus builder draws them per stimulus) put on the re-rolled
leader's slot give the leader label stored for scoring and in the manifest, and, where the manifest
has them, the goal and success are the same. A mismatch (a controller retrained since the videos were built, a
different seed) is refused with the list of stimuli concerned, since the AI would be judging other
motion than the people did.

For each answer, the model's guess is taken twice: at the frame the participant had seen when they
pressed space (the time the score counted), and at the end of the video. ``human_vs_ai_tables`` adds
``human-vs-ai-seeds.csv`` (``app.researcher.ai_seeds``): every seed's Scalable-LSTM of the bundled
chain on each condition's stimuli, so that a human-vs-AI difference can be told from seed noise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.researcher.columns import TRIAL_COLUMNS
from app.researcher.records import (
    CATCH_ALGORITHM,
    answer_rows,
    condition_of,
    manifest_path_of,
    phase_of,
)
from app.researcher.stats import Estimate, wilson
from app.researcher.tables import Column, Table, seconds_column
from app.security import pseudonym
from app.storage.models import Stimulus
from app.study.store import StudyContext

__all__ = ["COLUMNS", "AIPrediction", "human_vs_ai_png", "human_vs_ai_table", "human_vs_ai_tables",
           "predict_stimuli"]

GOAL_TOLERANCE = 1e-4

_TRIAL = {c.name: c for c in TRIAL_COLUMNS}
COLUMNS = [
    _TRIAL["participant_id"], _TRIAL["condition"], _TRIAL["stimulus_id"], _TRIAL["stimulus_seed"],
    _TRIAL["trial_index"], _TRIAL["phase"], _TRIAL["mode"], _TRIAL["true_leader"],
    Column("human_choice", "integer", "agent number", "The participant's choice (trials.csv choice)."),
    Column("human_correct", "0/1", "", "1 if the participant was right."),
    Column("human_confidence", "integer", "slider 0-100", "The participant's confidence."),
    Column("human_score", "integer", "points", "The participant's points."),
    seconds_column("watched_s", "Video time the participant had seen at the space press "
                   "(video length minus time_left_scored_s); in a probe trial, the time the run "
                   "ran until the participant stopped it (or until it ended)."),
    Column("ai_frames_at_stop", "integer", "frames", "Simulation frames (10 Hz, of 51) the participant "
           "had seen at the space press; the AI guess at stop uses exactly these. In a probe trial the "
           "AI reads the trial's own record (the run the participant pushed), up to the stop."),
    Column("ai_choice_at_stop", "integer", "agent number", "The bundled Scalable-LSTM's guess from the "
           "frames the participant had seen."),
    Column("ai_correct_at_stop", "0/1", "", "1 if ai_choice_at_stop is the leader."),
    Column("ai_confidence_at_stop", "float", "0-100", "100 x the model's probability of its own guess "
           "(chance level is 100 / n_agents)."),
    Column("ai_p_leader_at_stop", "float", "probability 0-1", "The model's probability of the true leader."),
    Column("ai_choice_full", "integer", "agent number", "The model's guess from the whole video (a "
           "probe trial: its whole record, which ends at the stop, so the same as at stop)."),
    Column("ai_correct_full", "0/1", "", "1 if ai_choice_full is the leader."),
    Column("ai_confidence_full", "float", "0-100", "100 x the model's probability of its guess, whole video."),
    Column("ai_p_leader_full", "float", "probability 0-1", "Probability of the true leader, whole video."),
    Column("agree_at_stop", "0/1", "", "1 if the participant and the model (at stop) chose the same agent."),
    Column("ai_push_choice", "integer", "agent number", "Probe trials: the push-response reader's guess "
           "from the participant's own pushes (training.adversary.probing: the robot whose shoves the "
           "others follow); empty for watch trials and for a probe that touched no robot."),
    Column("ai_push_correct", "0/1", "", "1 if ai_push_choice is the leader (empty where it is)."),
]


@dataclass(frozen=True)
class AIPrediction:
    """The model's probabilities for one stimulus, frame by frame, in display order."""

    stimulus_key: str
    labels: tuple[int, ...]
    leader_label: int
    probs: np.ndarray  # (T+1, n)

    @property
    def steps(self) -> int:
        return int(self.probs.shape[0]) - 1

    def at(self, frame: int) -> tuple[int, float, float]:
        """(guessed label, 100 x its probability, probability of the leader) at ``frame``."""
        row = self.probs[min(max(frame, 0), self.steps)]
        slot = int(np.argmax(row))
        leader_slot = self.labels.index(self.leader_label)
        return self.labels[slot], 100.0 * float(row[slot]), float(row[leader_slot])


def _manifest_entries(path: str | Path | None) -> dict[str, dict[str, Any]] | None:
    if not path or not Path(path).is_file():
        return None
    raw = json.loads(Path(path).read_text(encoding="utf-8"))
    return {str(s.get("id")): s for s in raw.get("stimuli", [])}


@lru_cache(maxsize=4096)
def _rolled(algorithm: str, n_agents: int, seed: int) -> tuple[Any, np.ndarray]:
    """The re-rolled episode and the model's probabilities, kept for the process (the monitor's
    downloads do not roll the same stimuli out again)."""
    from app.study.artifacts import reroll_episode, scalable_lstm_probabilities

    episode = reroll_episode(algorithm, n_agents, seed)
    return episode, scalable_lstm_probabilities(episode.positions)


def predict_stimuli(stimuli: Iterable[Stimulus], algorithm_of: dict[int, str],
                    manifest_path: str | Path | None = None, progress: bool = False) -> dict[str, AIPrediction]:
    """Re-roll, check and predict every stimulus; ``ValueError`` lists the ones that do not match."""
    stimuli = list(stimuli)
    manifest = _manifest_entries(manifest_path)
    found: dict[str, AIPrediction] = {}
    problems: list[str] = []
    iterator: Iterable[Stimulus] = stimuli
    if progress:
        from tqdm import tqdm

        iterator = tqdm(stimuli, desc="re-rolling stimuli for the AI", unit="stimulus")
    for s in iterator:
        # A catch stimulus is an episode of the catch team, whichever condition its row hangs on.
        algorithm = CATCH_ALGORITHM if s.role == "catch" else algorithm_of[s.condition_id]
        where = f"stimulus {s.stimulus_key} ({algorithm} {s.role} {s.index}, seed {s.seed})"
        if s.seed is None:
            problems.append(f"{where}: the manifest has no seed, it cannot be rolled out again")
            continue
        episode, probs = _rolled(algorithm, int(s.n_agents), int(s.seed))
        entry = (manifest or {}).get(s.stimulus_key)
        if manifest is not None and entry is None:
            problems.append(f"{where}: not in the manifest {manifest_path}")
            continue
        labels = tuple(int(v) for v in s.labels)
        if sorted(labels) != sorted(episode.labels):
            problems.append(f"{where}: display numbers {list(labels)} are not a numbering of the "
                            f"re-rolled episode's {len(episode.labels)} agents")
            continue
        leader = labels[episode.leader_slot]
        expected = {"leader label (stored)": (s.leader_label, leader)}
        if entry is not None:
            expected["leader label (manifest)"] = (int(entry["leader_label"]), leader)
            expected["display numbers (manifest)"] = (tuple(entry.get("labels", ())), labels)
            if entry.get("success") is not None:
                expected["team success"] = (bool(entry["success"]), episode.success)
        wrong = [f"{what} {want} vs re-rolled {got}" for what, (want, got) in expected.items()
                 if want != got]
        goal = (entry or {}).get("goal")
        if goal is not None and max(abs(float(a) - b) for a, b in zip(goal, episode.goal, strict=True)) > GOAL_TOLERANCE:
            wrong.append(f"goal {list(goal)} vs re-rolled {[round(v, 6) for v in episode.goal]}")
        if wrong:
            problems.append(f"{where}: {'; '.join(wrong)}")
            continue
        found[s.stimulus_key] = AIPrediction(s.stimulus_key, labels, leader, probs)
    if problems:
        shown = "\n  ".join(problems[:10])
        more = f"\n  ... and {len(problems) - 10} more" if len(problems) > 10 else ""
        raise ValueError(
            f"the AI comparison is refused: {len(problems)} of {len(stimuli)} stimuli do not "
            f"re-roll into the episodes the participants saw (a controller changed since the "
            f"videos were built?):\n  {shown}{more}")
    return found


def human_vs_ai_table(session: Session, study: StudyContext, secret: str,
                      progress: bool = False) -> Table:
    """``human-vs-ai.csv``: every stored answer beside the Scalable-LSTM's guesses."""
    return _answers_table(session, study, secret, progress)[0]


def human_vs_ai_tables(session: Session, study: StudyContext, secret: str,
                       progress: bool = False) -> tuple[Table, Table]:
    """``human-vs-ai.csv`` and ``human-vs-ai-seeds.csv`` (every kept seed's Scalable-LSTM)."""
    from app.researcher.ai_seeds import seed_accuracy_table, seed_predictions

    table, stimuli, algorithm_of, predictions, runs = _answers_table(session, study, secret, progress)
    by_seed = seed_predictions(stimuli, algorithm_of, predictions, runs=runs)
    return table, seed_accuracy_table(table, [a for _, a in study.conditions], by_seed)


def _answers_table(session: Session, study: StudyContext, secret: str,
                   progress: bool) -> tuple[Table, list[Stimulus], dict[int, str], dict[str, AIPrediction],
                                            dict[str, np.ndarray]]:
    from app.probe.loop import DT
    from app.researcher.human_vs_ai_probe import probe_key, probe_readings
    from app.study.artifacts import scalable_lstm_probabilities

    rows = answer_rows(session, study)
    specs = {a.algorithm: study.spec_named(a.algorithm) for a in rows}
    probing = {name for name, spec in specs.items() if spec is not None and spec.mode == "probe"}
    # Watch answers are judged on their stimulus's episode, probe answers on their own record.
    ids = sorted({a.stimulus_id for a in rows if a.algorithm not in probing})
    stimuli = session.scalars(select(Stimulus).where(Stimulus.id.in_(ids))).all() if ids else []
    manifest_path = manifest_path_of(session, study)
    # A condition's controller is its algorithm (with [factors] the name says more than that).
    algorithm_of = {cid: spec.algorithm for (cid, _), spec in zip(study.conditions, study.specs,
                                                                  strict=True)}
    predictions = predict_stimuli(stimuli, algorithm_of, manifest_path, progress)
    keys = {id(a): probe_key(pseudonym(secret, a.public_id), a.trial_position + 1)
            for a in rows if a.algorithm in probing}
    readings = probe_readings(((keys[id(a)], a, specs[a.algorithm].algorithm) for a in rows if id(a) in keys),
                              study.probe_dir, study.slug)
    for key, r in readings.items():
        predictions[key] = AIPrediction(key, r.labels, r.leader_label, scalable_lstm_probabilities(r.positions))
    table = Table("human-vs-ai.csv", list(COLUMNS))
    for a in rows:
        spec = specs[a.algorithm]
        if id(a) in keys:
            ai = predictions[keys[id(a)]]
            frame, push = ai.steps, readings[keys[id(a)]].push_choice
            watched = frame * DT
        else:
            seconds = spec.seconds if spec is not None else study.seconds  # the video's own length
            ai, push = predictions[a.stimulus_key], None
            watched = min(max(seconds - a.time_left_used, 0.0), seconds)
            frame = min(ai.steps, math.floor(watched / seconds * ai.steps + 1e-9))
        stop_choice, stop_conf, stop_p = ai.at(frame)
        full_choice, full_conf, full_p = ai.at(ai.steps)
        table.rows.append([
            pseudonym(secret, a.public_id), condition_of(study, a), a.stimulus_key, a.stimulus_seed,
            a.trial_position + 1, phase_of(a), "probe" if id(a) in keys else "watch",
            a.leader_label,
            a.choice_label, a.correct, a.confidence, a.score, watched, frame + 1,
            stop_choice, stop_choice == a.leader_label, stop_conf, stop_p,
            full_choice, full_choice == a.leader_label, full_conf, full_p,
            a.choice_label == stop_choice, push, None if push is None else push == a.leader_label])
    return table, list(stimuli), algorithm_of, predictions, {k: r.positions for k, r in readings.items()}


def human_vs_ai_png(table: Table, conditions: Iterable[str], seeds: Table | None = None) -> bytes:
    """Accuracy per algorithm over scored answers: people, the AI at their stop, the AI at the end;
    with ``seeds`` (``human-vs-ai-seeds.csv``) of two seeds or more, the mean over the seeds' models
    with its t interval beside each AI bar."""
    from app.researcher.ai_seeds import seed_estimates
    from app.researcher.plots import bar_panel_png

    names = list(conditions)
    rows = [r for r in table.dicts() if r["phase"] == "scored"]

    def acc(column: str) -> list[Estimate]:
        out = []
        for name in names:
            mine = [bool(r[column]) for r in rows if r["condition"] == name]
            out.append(wilson(sum(mine), len(mine)))
        return out

    series = {"people": acc("human_correct"), "AI at the participant's stop": acc("ai_correct_at_stop"),
              "AI, whole video": acc("ai_correct_full")}
    title = "Who finds the leader: people vs the Scalable-LSTM\n(all scored answers, 95% Wilson intervals)"
    spread = {m: seed_estimates(seeds, names, m) for m in ("at_stop", "full")} if seeds is not None else {}
    if all(spread.get(m) for m in ("at_stop", "full")):
        n = seeds.rows[0][seeds.header.index("n_seeds")]
        series[f"AI at stop, mean of {n} seeds"] = spread["at_stop"]
        series[f"AI whole video, mean of {n} seeds"] = spread["full"]
        title = ("Who finds the leader: people vs the Scalable-LSTM\n(scored answers, 95% Wilson intervals;\n"
                 "seed means: 95% t intervals over the seeds)")
    return bar_panel_png(title, names, series, "correct answers (%)", 100.0, 100.0)
