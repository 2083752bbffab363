"""A study's export: its tables read from the database once, and written into a folder.

``write_export`` writes the tables, the data dictionary and the human-study figure.

``collect(session, study, secret, now)`` builds:

- ``trials.csv``: one row per stored answer (demo and scored);
- ``participants.csv``: one row per participant (withdrawn ones keep a row without research data);
- ``summary.csv``: per sample and condition, n, accuracy (Wilson 95 %), mean score and mean
  confidence (t 95 %);
- ``condition-tests.csv``: the tests between conditions (see ``app.researcher.stats``);
- ``repeated-measures.csv`` (within-subjects studies only): a GEE logistic model of correctness on
  condition with participants as clusters, one row per pair of conditions (``app.researcher.gee``);
- ``catch.csv`` (studies with catch trials): the attention checks' results per condition;
- ``data-dictionary.csv``: every column of every file, its type, unit and meaning
  (``app.researcher.columns``).

Wherever a condition appears, its name (the algorithm, or with the study's ``[factors]`` the
algorithm and the factors' levels) comes with its algorithm, n_agents, clutter and seconds in
columns of their own. A study with an exclusion rule (catch trials) has every result twice:
``exclusions = none`` (every participant) and ``catch`` (without those the rule excludes) --
summary.csv, condition-tests.csv and repeated-measures.csv alike (``app.researcher.results``).

The researcher pages serve the same bytes. Participants appear under a pseudonym (a keyed hash of
their public id under the site's secret), never a platform id. Every file has a header; a text
cell a spreadsheet would run as a formula gets a leading apostrophe (``app.researcher.tables``).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.participant.assignment import order_of
from app.participant.scoring import counts_for_pay
from app.researcher.columns import (
    PARTICIPANT_COLUMNS,
    TRIAL_COLUMNS,
    factor_values,
    questionnaire_columns,
)
from app.researcher.plots import human_study_png
from app.researcher.records import (
    CATCH_ALGORITHM,
    answer_rows,
    binomial_tail,
    condition_of,
    derived_status,
    excluded_by_catch,
    is_blind,
    is_catch,
    is_scored,
    phase_of,
)
from app.researcher.results import (
    PerPerson,
    StudyExport,
    catch_table,
    condition_summaries,
    condition_tests,
    repeated_measures,
    summary_table,
)
from app.researcher.tables import Table, csv_files
from app.security import pseudonym
from app.storage.models import Participant
from app.study.store import StudyContext

__all__ = ["collect", "write_export"]

# A participant whose blind answers are right this improbably often is flagged.
FLAG_P_VALUE = 0.001


def _mean(values: Sequence[float]) -> float | None:
    return math.fsum(values) / len(values) if values else None


def _trials_table(study: StudyContext, rows: Sequence[Any], pid: Callable[[str], str]) -> Table:
    """``trials.csv``: a row per answer row."""
    demos = study.definition.demos
    trials = Table("trials.csv", list(TRIAL_COLUMNS))
    for a in rows:
        position = a.trial_position
        number = position + 1 if a.is_demo else position - demos + 1
        name = condition_of(study, a)
        spec = study.spec_named(name)
        trials.rows.append([
            pid(a.public_id), name, CATCH_ALGORITHM if is_catch(a) else (spec and spec.algorithm),
            spec and spec.clutter, spec and spec.seconds, a.stimulus_key, a.stimulus_seed, a.n_agents, position + 1,
            number, phase_of(a), a.trial_block, a.leader_label, a.choice_label, a.correct,
            a.confidence, a.score, a.trial_issued_at, a.trial_stopped_at, a.received_at,
            a.trial_issue_count, a.server_stop_elapsed_ms,
            a.server_elapsed_ms, a.reported_video_time, a.reported_time_left, a.time_left_used,
            a.clamped, a.too_fast, a.space_to_click_ms, a.client_loaded_ms, a.client_play_ms,
            a.client_space_ms, a.client_click_ms, a.client_submit_ms, a.replays,
            a.confidence_moved, *probe_values(study, spec, a.trial_token, a.public_id, position + 1, pid)])
    return trials


def probe_values(study: StudyContext, spec: Any, token: str, public_id: str, index: int,
                 pid: Callable[[str], str]) -> list[Any]:
    """The ``PROBE_COLUMNS`` of one answer: its mode, and a probe trial's record summarised."""
    mode = spec.mode if spec is not None else "watch"
    if mode != "probe":
        return [mode] + [None] * 6
    from app.probe.storage import load_record, study_record, summary

    path = study_record(study.probe_dir, token)
    values = summary(load_record(path) if path is not None else None)
    url = f"/researcher/studies/{study.slug}/probe/{pid(public_id)}/{index}.npz"
    return [mode, values["probe_steps"], values["probe_path_length"], values["probe_contacts"],
            values["probe_touched"], values["probe_pauses"], url]


def _condition_order(study: StudyContext, p: Participant, algorithms: dict[int, str]) -> str | None:
    if p.order_row is not None:
        return ">".join(name for _, name in order_of(study, p.order_row))
    return algorithms.get(p.condition_id)


def _participants_table(study: StudyContext, people: Sequence[Participant], per_person: PerPerson,
                        pid: Callable[[str], str], now: datetime,
                        bonuses: dict[int, tuple[float, float]] | None = None) -> tuple[Table, set[int]]:
    """``participants.csv``, and the pks of the participants the catch-trial rule excludes."""
    questions = questionnaire_columns(study)
    participants = Table("participants.csv", PARTICIPANT_COLUMNS + questions)
    algorithms = dict(study.conditions)
    active = study.definition.assignment.active_minutes
    rule, n_catch = study.definition.catch_rule, study.definition.catch_trials
    excluded: set[int] = set()
    for p in people:
        answers = per_person.get(p.id, [])
        scored = [a for a in answers if is_scored(a)]
        caught = [a for a in answers if is_catch(a)]
        failed = sum(not a.correct for a in caught)
        exclusion = (f"failed {failed} of {n_catch} catch trials (exclude_if_catch_failed = {rule})"
                     if excluded_by_catch(failed, rule) else "")
        if exclusion:
            excluded.add(p.id)
        total = sum(a.score for a in scored)
        correct = sum(a.correct for a in scored)
        blind = [a for a in scored if is_blind(a)]
        blind_correct = sum(a.correct for a in blind)
        chance = 1.0 / scored[0].n_agents if scored else 0.0
        blind_p = binomial_tail(blind_correct, len(blind), chance) if blind else None
        reasons = ["correct_before_video"] if blind_p is not None and blind_p < FLAG_P_VALUE else []
        q = p.questionnaire or {}
        participants.rows.append([
            pid(p.public_id), algorithms.get(p.condition_id),
            *factor_values(study, algorithms.get(p.condition_id) or ""), p.order_row,
            _condition_order(study, p, algorithms),
            derived_status(p.status, p.last_seen_at, now, active), p.status, p.platform,
            p.mode, p.created_at, p.consented_at, p.consent_version, p.assigned_at,
            p.comprehension_attempts, p.comprehension_passed_at, p.trials_finished_at, p.completed_at,
            p.withdrawn_at, p.last_seen_at,
            (p.completed_at - p.created_at).total_seconds() if p.completed_at else None,
            len(answers), len(answers) - len(scored), len(scored), correct,
            correct / len(scored) if scored else None, total,
            total / len(scored) if scored else None,
            sum(a.score for a in answers if counts_for_pay(a.is_demo)),
            *(bonuses or {}).get(p.id, (0.0, 0.0)),
            _mean([a.confidence for a in scored]),
            sum(a.too_fast for a in answers), len(blind), blind_correct, blind_p, bool(reasons),
            ";".join(reasons), len(caught), failed, bool(exclusion), exclusion,
            *[q.get(c.name[2:]) for c in questions]])
    return participants, excluded


def _by_condition(study: StudyContext, people: Sequence[Participant], per_person: PerPerson
                  ) -> tuple[dict[str, list[Participant]], dict[str, PerPerson]]:
    """The members of each condition, and per condition each member's answers in it: all of
    theirs between subjects, those of the condition's block within subjects (every participant
    is a member of every condition)."""
    algorithms = dict(study.conditions)
    by_condition: dict[str, list[Participant]] = defaultdict(list)
    answers_in: dict[str, PerPerson] = {a: {} for _, a in study.conditions}
    for p in people:
        if study.within and p.order_row is not None:
            for _, algorithm in study.conditions:
                by_condition[algorithm].append(p)
                answers_in[algorithm][p.id] = [a for a in per_person.get(p.id, [])
                                               if condition_of(study, a) == algorithm]
        elif p.condition_id in algorithms:
            by_condition[algorithms[p.condition_id]].append(p)
            answers_in[algorithms[p.condition_id]][p.id] = per_person.get(p.id, [])
    return by_condition, answers_in


def collect(session: Session, study: StudyContext, secret: str, now: datetime) -> StudyExport:
    """Everything of one study, read in one transaction."""
    pid_of: dict[str, str] = {}

    def pid(public_id: str) -> str:
        if public_id not in pid_of:
            pid_of[public_id] = pseudonym(secret, public_id)
        return pid_of[public_id]

    rows = answer_rows(session, study)
    per_person: PerPerson = defaultdict(list)  # answer rows by participant pk
    for a in rows:
        per_person[a.participant_id].append(a)
    trials = _trials_table(study, rows, pid)
    people = session.scalars(select(Participant).where(Participant.study_id == study.id)
                             .order_by(Participant.id)).all()
    from app.researcher.ledger import bonus_sums

    participants, excluded = _participants_table(study, people, per_person, pid, now,
                                                 bonus_sums(session, study))
    by_condition, answers_in = _by_condition(study, people, per_person)
    # Without exclusions, and (studies with catch trials) with the rule's exclusions applied.
    n_catch = study.definition.catch_trials
    variants = {"none": by_condition}
    if n_catch:
        variants["catch"] = {a: [p for p in members if p.id not in excluded]
                             for a, members in by_condition.items()}
    summaries = condition_summaries(study, variants, answers_in)
    tests, results = condition_tests(study, variants, per_person)
    repeated, contrasts = (repeated_measures(study, people, per_person, pid,
                                             excluded if n_catch else None)
                           if study.within else (None, None))
    return StudyExport(study=study, created_at=now, trials=trials, participants=participants,
                       summary=summary_table(study, summaries), tests=tests, summaries=summaries,
                       test_results=results, repeated=repeated, contrasts=contrasts,
                       catch=catch_table(study, by_condition, per_person, excluded) if n_catch else None)


def write_export(export: StudyExport, out_dir: str | Path, *, extra: Sequence[Table] = (),
                 plots: bool = True) -> list[Path]:
    """Write every table, the data dictionary and the figure into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = export.tables() + list(extra)
    written = []
    for name, text in csv_files(tables).items():
        path = out / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    if plots:
        path = out / "human-study.png"
        path.write_bytes(human_study_png(export))
        written.append(path)
    return written
