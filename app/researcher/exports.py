"""A study's data as tidy CSV files, a data dictionary and the human-study figure.

``collect(session, study, secret, now)`` reads the database once and builds:

- ``trials.csv``: one row per stored answer (demo and scored);
- ``participants.csv``: one row per participant (withdrawn ones keep a row without research data);
- ``summary.csv``: per sample and condition, n, accuracy (Wilson 95 %), mean score and mean
  confidence (t 95 %);
- ``condition-tests.csv``: the tests between conditions (see ``app.researcher.stats``);
- ``repeated-measures.csv`` (within-subjects studies only): a GEE logistic model of correctness on
  condition with participants as clusters, one row per pair of conditions (``app.researcher.gee``);
- ``catch.csv`` (studies with catch trials): the attention checks' results per condition;
- ``data-dictionary.csv``: every column of every file, its type, unit and meaning.

Wherever a condition appears, its name (the algorithm, or with the study's ``[factors]`` the
algorithm and the factors' levels) comes with its algorithm, n_agents, clutter and seconds in
columns of their own. A study with an exclusion rule (catch trials) has every result twice:
``exclusions = none`` (every participant) and ``catch`` (without those the rule excludes) --
summary.csv, condition-tests.csv and repeated-measures.csv alike.

``write_export`` writes them (and ``human-study.png``) into a folder; the researcher pages serve the
same bytes. Participants appear under a pseudonym (a keyed hash of their public id under the site's
secret), never a platform id. Every file has a header. A text cell that a spreadsheet would run as
a formula (starting with ``= + - @``, tab or CR) gets a leading apostrophe.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.participant.assignment import order_of
from app.researcher.gee import GEE_MODEL, GeeContrast, gee_contrasts
from app.researcher.stats import (
    Estimate,
    TestResult,
    chi_square,
    compare_conditions,
    t_interval,
    wilson,
)
from app.security import pseudonym
from app.storage.models import Answer, Condition, Participant, ParticipantStatus, Stimulus, Trial
from app.study.store import StudyContext

__all__ = [
    "ABANDONED",
    "Column",
    "ConditionSummary",
    "MS_NOTE",
    "S_NOTE",
    "StudyExport",
    "Table",
    "collect",
    "data_dictionary",
    "derived_status",
    "neutralise",
    "answer_rows",
    "binomial_tail",
    "is_blind",
    "table_csv",
    "write_export",
]

ABANDONED = "abandoned"
# Before this much video (by the server's clock or the browser's) nothing has moved that could
# show the leader: answers given so early are guesses for an honest viewer.
BLIND_SECONDS = 0.3
# A participant whose blind answers are right this improbably often is flagged.
FLAG_P_VALUE = 0.001
SAMPLES = ("completed", "all")
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
MEASURES = (("accuracy", "accuracy (share of scored answers correct)"),
            ("mean_score", "mean points per scored video"),
            ("mean_confidence", "mean confidence per scored video"))


@dataclass(frozen=True)
class Column:
    name: str
    type: str
    unit: str
    description: str
    # Decimal places a float is written with (0: a whole number); None: as it is (repr).
    digits: int | None = None


@dataclass
class Table:
    name: str
    columns: list[Column]
    rows: list[list[Any]] = field(default_factory=list)

    @property
    def header(self) -> list[str]:
        return [c.name for c in self.columns]

    def dicts(self) -> list[dict[str, Any]]:
        return [dict(zip(self.header, row, strict=True)) for row in self.rows]


@dataclass(frozen=True)
class ConditionSummary:
    sample: str
    condition: str
    participants: int
    completed: int
    answers: int
    correct: int
    accuracy: Estimate
    score: Estimate
    confidence: Estimate
    total_score: Estimate
    exclusions: str = "none"   # "none": everyone; "catch": the study's catch-trial rule applied


@dataclass
class StudyExport:
    study: StudyContext
    created_at: datetime
    trials: Table
    participants: Table
    summary: Table
    tests: Table
    summaries: list[ConditionSummary]
    test_results: dict[str, list[TestResult]]
    # Within subjects: the GEE table and its rows (None between subjects).
    repeated: Table | None = None
    contrasts: list[GeeContrast] | None = None
    # Studies with catch trials: their results per condition (``catch.csv``).
    catch: Table | None = None

    def tables(self) -> list[Table]:
        tables = [self.trials, self.participants, self.summary, self.tests]
        tables += [self.repeated] if self.repeated is not None else []
        return tables + [self.catch] if self.catch is not None else tables

    def summary_for(self, sample: str, exclusions: str = "none") -> list[ConditionSummary]:
        return [s for s in self.summaries if s.sample == sample and s.exclusions == exclusions]

    @property
    def has_exclusions(self) -> bool:
        return any(s.exclusions != "none" for s in self.summaries)


# ----------------------------------------------------------------------------------- cells

def neutralise(text: str) -> str:
    """A text cell a spreadsheet would evaluate as a formula gets a leading apostrophe."""
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def _cell(value: Any, digits: int | None = None) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        if digits == 0:
            return str(int(round(value)))
        if digits is not None:
            return f"{value:.{digits}f}"
        return repr(value)
    if isinstance(value, datetime):
        return value.isoformat()
    return neutralise(str(value))


def table_csv(table: Table) -> str:
    """The table as CSV text: a header row, then one line per row (``\\n`` line ends, UTF-8)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(table.header)
    digits = [c.digits for c in table.columns]
    for row in table.rows:
        writer.writerow([_cell(v, d) for v, d in zip(row, digits, strict=True)])
    return out.getvalue()


# ------------------------------------------------------------------------------ columns

def _c(name: str, type_: str, unit: str, description: str) -> Column:
    return Column(name, type_, unit, description)


MS_NOTE = " Whole milliseconds (rounded to the nearest)."
S_NOTE = " In seconds to the millisecond (3 decimals, rounded to the nearest)."


def _ms(name: str, description: str) -> Column:
    """A duration or clock reading in milliseconds, written as a whole number."""
    return Column(name, "integer", "ms", description + MS_NOTE, digits=0)


def _s(name: str, description: str) -> Column:
    """A time in seconds, written to the millisecond."""
    return Column(name, "float", "s", description + S_NOTE, digits=3)


TIME = ("datetime", "ISO 8601, UTC")


def _factor_columns(what: str, agents: bool = True) -> list[Column]:
    """What a condition shows, beside its name (``what``: whose condition it is)."""
    columns = [_c("algorithm", "string", "", f"The algorithm of {what} (a condition is an algorithm, "
                  "or with the study's [factors] an algorithm with a team size, clutter and video "
                  "length).")]
    if agents:
        columns.append(_c("n_agents", "integer", "agents", f"Team size of {what}."))
    columns += [_c("clutter", "string", "", f"Distractor level (none, medium, high) of {what}."),
                _s("seconds", f"Video length of {what}; the countdown of the score runs over it.")]
    return columns


TRIAL_COLUMNS = [
    _c("participant_id", "string", "", "Pseudonymous participant id: a keyed hash (HMAC-SHA256 under "
       "the site's secret key) of the participant's random public id; never a platform id."),
    _c("condition", "string", "", "The condition this answer is in: the participant's condition "
       "(between subjects), or the condition of this block (within subjects, catch trials "
       "included). Its name is the algorithm's, or with the study's [factors] the algorithm and "
       "the factors' levels, e.g. 'ours/high-clutter' (see algorithm, n_agents, clutter, seconds)."),
    _c("algorithm", "string", "", "The algorithm (controller) of the video: the condition's, or "
       "leader_only for a catch trial (only the leader moves)."),
    _c("clutter", "string", "", "Distractor level (none, medium, high) of the video, its condition's."),
    _s("seconds", "Length of the video (its condition's); the countdown of the score runs over it."),
    _c("stimulus_id", "string", "", "Id of the stimulus (video pair) in the stimulus set's manifest."),
    _c("stimulus_seed", "integer", "", "Seed of the stimulus's episode: `leaderid episodes "
       "--controller CONDITION --episodes 1 --goal-at-top --seed SEED` reproduces it."),
    _c("n_agents", "integer", "agents", "Number of agents in the video."),
    _c("trial_index", "integer", "", "Position of the video in the participant's sequence, 1-based, "
       "demos first (scored videos are shuffled per participant)."),
    _c("trial_number", "integer", "", "Number of the video within its phase (1..demos or 1..trials)."),
    _c("phase", "string", "", "'demo' (practice, not scored into totals), 'scored', or 'catch' (an "
       "attention check: a video in which only the leader moves, mixed in among the scored ones "
       "and scored like them, but left out of the condition results and reported in catch.csv; "
       "its condition is the participant's, within subjects that of the block it is shown in)."),
    _c("block", "integer", "", "0 for the practice videos; else the scored block, 1-based, in the "
       "order the participant saw them (between subjects every scored video is in block 1; within "
       "subjects one block per condition, in the participant's condition_order)."),
    _c("true_leader", "integer", "agent number", "Number drawn on the leader in the video."),
    _c("choice", "integer", "agent number", "Number of the agent the participant chose."),
    _c("correct", "0/1", "", "1 if choice equals true_leader, else 0."),
    _c("confidence", "integer", "slider 0-100", "Confidence slider at submission (starts at 50)."),
    _c("score", "integer", "points", "Points the server gave: 0 if wrong, else from the time left "
       "on the countdown (the study's score rule)."),
    _c("issued_at", *TIME, "Server time the video was first issued to the participant."),
    _c("stopped_at", *TIME, "Server time the space press (stop) was received; empty if none was "
       "sent before the answer."),
    _c("answered_at", *TIME, "Server time the answer was received and stored."),
    _c("issue_count", "integer", "", "How many times the video was issued (more than 1 after reloads; "
       "the clock keeps the first issue)."),
    _ms("server_stop_ms", "Server clock: issued_at to stopped_at (what the score's check of the "
        "browser's time used)."),
    _ms("server_answer_ms", "Server clock: issued_at to answered_at."),
    _s("video_time_at_stop_s", "Browser: the video's currentTime at the space press."),
    _s("time_left_at_stop_s", "Browser: video time left at the space press (video length minus "
       "video_time_at_stop_s)."),
    _s("time_left_scored_s", "Time left the score was computed from (the browser's, or the "
       "server's clock where the browser's ran ahead by more than the grace period)."),
    _c("clamped", "0/1", "", "1 if the server's clock replaced the browser's time for the score."),
    _c("too_fast", "0/1", "", "1 if the answer came sooner than the video could have been seen."),
    _ms("space_to_click_ms", "Browser: latency from the space press to the click on an agent "
        "(performance.now())."),
    _ms("browser_loaded_ms", "Browser performance.now() when the video was loaded."),
    _ms("browser_play_ms", "Browser performance.now() when the video started playing."),
    _ms("browser_space_ms", "Browser performance.now() at the space press."),
    _ms("browser_click_ms", "Browser performance.now() at the click on an agent."),
    _ms("browser_submit_ms", "Browser performance.now() at submission."),
    _c("replays", "integer", "", "Times the participant replayed the question video."),
    _c("confidence_moved", "0/1", "", "1 if the participant moved the confidence slider before "
       "submitting, 0 if it was left where it started (the study's confidence.require_move = true "
       "accepts only moved ones); empty for answers stored before this was recorded."),
]

PARTICIPANT_COLUMNS = [
    _c("participant_id", "string", "", TRIAL_COLUMNS[0].description),
    _c("condition", "string", "", "Assigned condition (between subjects; what it shows is in the "
       "next four columns); empty if the participant never consented, and within subjects, where every participant sees every condition (see "
       "condition_order)."),
    *_factor_columns("the assigned condition (between subjects; empty within subjects and "
                     "before consent)"),
    _c("order_row", "integer", "", "Within subjects: the row (0-based) of the counterbalancing "
       "square (a Williams balanced Latin square; 2n rows for an odd number n of conditions) that "
       "the participant's blocks follow, assigned to the least filled row; empty between "
       "subjects."),
    _c("condition_order", "string", "", "The conditions of the participant's blocks, first "
       "block first, joined by '>' (between subjects: the one condition); empty before consent."),
    _c("status", "string", "", "started (entered, not consented), in_progress, completed, withdrawn, "
       "or abandoned (started or in progress and inactive for longer than the study's "
       "assignment.active_minutes at export time)."),
    _c("stored_status", "string", "", "Status as stored (started, in_progress, completed, withdrawn)."),
    _c("platform", "string", "", "mturk, prolific or direct (a plain link)."),
    _c("mode", "string", "", "live or sandbox (MTurk), live (Prolific), direct."),
    _c("created_at", *TIME, "Server time the participant entered the study."),
    _c("consented_at", *TIME, "Server time consent was given."),
    _c("consent_version", "string", "", "Version of the consent text agreed to."),
    _c("assigned_at", *TIME, "Server time the condition was assigned."),
    _c("comprehension_attempts", "integer", "", "Attempts at the comprehension check."),
    _c("comprehension_passed_at", *TIME, "Server time the comprehension check was passed."),
    _c("trials_finished_at", *TIME, "Server time the last video was answered."),
    _c("completed_at", *TIME, "Server time the questionnaire was submitted (study completed)."),
    _c("withdrawn_at", *TIME, "Server time of withdrawal (answers deleted)."),
    _c("last_seen_at", *TIME, "Server time of the last request (to about 15 s)."),
    _s("duration_s", "created_at to completed_at."),
    _c("answers", "integer", "answers", "Stored answers (demo + scored)."),
    _c("demo_answers", "integer", "answers", "Stored demo answers."),
    _c("scored_answers", "integer", "answers", "Stored scored answers."),
    _c("correct", "integer", "answers", "Correct scored answers."),
    _c("accuracy", "float", "proportion 0-1", "correct / scored_answers."),
    _c("total_score", "integer", "points", "Sum of the scored answers' points."),
    _c("mean_score", "float", "points", "total_score / scored_answers."),
    _c("mean_confidence", "float", "slider 0-100", "Mean confidence over scored answers."),
    _c("too_fast_answers", "integer", "answers", "Answers flagged too_fast (demo + scored)."),
    _c("blind_answers", "integer", "answers", "Scored answers given before the video could show "
       "any motion: the space press (or, without one, the answer) reached the server less than "
       "0.3 s after the video was issued, or the browser reported stopping it before 0.3 s of video. "
       "An honest viewer can only guess these (chance: 1 / n_agents)."),
    _c("blind_correct", "integer", "answers", "Of the blind_answers, how many were correct."),
    _c("blind_p_value", "float", "probability 0-1", "Probability of at least blind_correct right "
       "among blind_answers by guessing (binomial, chance 1 / n_agents); empty without blind "
       "answers."),
    _c("flagged", "0/1", "", "1 if the answers show a pattern no honest viewer produces (see "
       "flag_reason); check such a participant before using or paying for the data."),
    _c("flag_reason", "string", "", "Why the participant is flagged: 'correct_before_video' = "
       "blind_p_value below 0.001 (right more often than guessing allows before the video showed "
       "anything: the answers came from elsewhere, e.g. another participant's list). Empty if not "
       "flagged."),
    _c("catch_answers", "integer", "answers", "Catch trials answered (attention checks; not in "
       "scored_answers)."),
    _c("catch_failed", "integer", "answers", "Catch trials answered wrongly."),
    _c("excluded", "0/1", "", "1 if the study's exclusion rule (exclude_if_catch_failed = N: at "
       "least N catch trials failed) excludes the participant from the results with exclusions."),
    _c("exclusion_reason", "string", "", "Why the participant is excluded, e.g. 'failed 2 of 2 "
       "catch trials (exclude_if_catch_failed = 1)'; empty if not excluded."),
]

CATCH_COLUMNS = [
    _c("sample", "string", "", "'completed' or 'all' (see summary.csv)."),
    _c("condition", "string", "", "The condition: between subjects the participants', within "
       "subjects that of the block each catch trial was shown in; 'all' for every condition "
       "together (each participant once)."),
    *_factor_columns("the condition (empty for 'all')"),
    _c("participants", "integer", "participants", "Participants with at least one catch answer."),
    _c("catch_answers", "integer", "answers", "Catch answers (attention checks)."),
    _c("catch_correct", "integer", "answers", "Correct catch answers."),
    _c("catch_accuracy", "float", "proportion 0-1", "catch_correct / catch_answers."),
    *[_c(f"catch_accuracy_ci_{side}", "float", "proportion 0-1",
         f"{'Lower' if side == 'low' else 'Upper'} bound of the 95% Wilson score interval of "
         f"catch_accuracy.") for side in ("low", "high")],
    _c("excluded", "integer", "participants", "Of the participants, how many the study's rule "
       "(exclude_if_catch_failed) excludes."),
    _c("rule", "string", "", "The exclusion rule, e.g. 'exclude_if_catch_failed = 1 of 2'."),
]


def _ci(name: str, what: str, unit: str, method: str) -> list[Column]:
    return [_c(f"{name}_ci_low", "float", unit, f"Lower bound of the 95% {method} interval of {what}."),
            _c(f"{name}_ci_high", "float", unit, f"Upper bound of the 95% {method} interval of {what}.")]


EXCLUSIONS = _c("exclusions", "string", "", "'none': every participant of the sample; 'catch': "
                "without the participants the study's catch-trial rule excludes (participants.csv "
                "excluded = 1). Studies with catch trials have both; catch answers are never in "
                "these figures (see catch.csv).")

SUMMARY_COLUMNS = [
    _c("sample", "string", "", "'completed': answers of participants who completed the study (the "
       "analysis sample, also used for the tests and the figure); 'all': every stored answer, "
       "including participants still in progress or who abandoned (the live monitor's figures)."),
    EXCLUSIONS,
    _c("condition", "string", "", "The condition: its algorithm, or with the study's [factors] the "
       "algorithm and the factors' levels (e.g. 'ours/high-clutter')."),
    *_factor_columns("the condition"),
    _c("participants", "integer", "participants", "Participants with at least one scored answer in "
       "the sample."),
    _c("participants_completed", "integer", "participants", "Of those, how many completed."),
    _c("answers", "integer", "answers", "Scored answers in the sample (demos excluded)."),
    _c("correct", "integer", "answers", "Correct scored answers."),
    _c("accuracy", "float", "proportion 0-1", "correct / answers (all scored answers pooled)."),
    *_ci("accuracy", "accuracy", "proportion 0-1", "Wilson score"),
    _c("mean_score", "float", "points", "Mean points per scored answer."),
    _c("score_sd", "float", "points", "Standard deviation of the points per scored answer."),
    *_ci("score", "mean_score", "points", "t (answers as units)"),
    _c("mean_confidence", "float", "slider 0-100", "Mean confidence per scored answer."),
    _c("confidence_sd", "float", "slider 0-100", "Standard deviation of the confidence."),
    *_ci("confidence", "mean_confidence", "slider 0-100", "t (answers as units)"),
    _c("mean_total_score", "float", "points", "Mean over participants of their total scored points "
       "(in the 'all' sample, totals so far)."),
    *_ci("total_score", "mean_total_score", "points", "t (participants as units)"),
]

TEST_COLUMNS = [
    _c("sample", "string", "", "Participants the test uses: 'completed' (see summary.csv)."),
    EXCLUSIONS,
    _c("measure", "string", "", "accuracy, mean_score or mean_confidence: per-participant value over "
       "their scored answers; 'correct' for the chi-square test on pooled answers."),
    _c("test", "string", "", "kruskal-wallis: the omnibus test between all conditions, on one value "
       "per participant (participants are the independent units of a between-subjects design; "
       "per-participant accuracy, mean score and mean confidence are bounded, skewed and tied, so a "
       "rank test rather than ANOVA). mann-whitney-u: two-sided, every pair of conditions, "
       "Holm-corrected (p_holm). chi-square: condition x correct/wrong over all scored answers; "
       "secondary, as it treats a person's answers as independent. These are the tests of a "
       "between-subjects study; a within-subjects study (design = \"within\") has rows that "
       "say they are not computed, and its model is in repeated-measures.csv."),
    _c("comparison", "string", "", "The conditions compared."),
    _c("statistic", "float", "", "H (Kruskal-Wallis), U (Mann-Whitney, of the first condition), or "
       "chi-square."),
    _c("df", "float", "", "Degrees of freedom (Kruskal-Wallis, chi-square)."),
    _c("p_value", "float", "", "Two-sided p-value, uncorrected."),
    _c("p_holm", "float", "", "Holm-adjusted p-value over the pairwise tests of the same measure."),
    _c("n_units", "integer", "", "Participants (or answers, for chi-square) in the test."),
    _c("unit", "string", "", "participant or answer."),
    _c("note", "string", "", "Why a test could not be computed, or conditions left out."),
]

GEE_COLUMNS = [
    _c("sample", "string", "", "Answers the model uses: 'completed' (the scored answers of "
       "participants who completed the study)."),
    EXCLUSIONS,
    _c("model", "string", "", "The model: " + GEE_MODEL + ". Only within-subjects studies "
       "(design = \"within\") have this file: every participant answers in every condition, so "
       "the answers are clustered by participant; a between-subjects study keeps the tests of "
       "condition-tests.csv."),
    _c("comparison", "string", "", "'CONDITION vs REFERENCE': the contrast of this row."),
    _c("condition", "string", "", "The condition whose odds of a correct answer are compared."),
    _c("reference", "string", "", "The condition it is compared with."),
    _c("estimate", "float", "log odds ratio", "Difference in log odds of a correct answer, "
       "condition minus reference (the GEE coefficient or the difference of two)."),
    _c("std_error", "float", "log odds ratio", "Robust (sandwich) standard error of the estimate."),
    _c("odds_ratio", "float", "ratio", "exp(estimate): odds of a correct answer in the condition "
       "over those in the reference; below 1 the condition hides the leader better."),
    _c("or_ci_low", "float", "ratio", "Lower bound of the 95% Wald interval of the odds ratio."),
    _c("or_ci_high", "float", "ratio", "Upper bound of the 95% Wald interval of the odds ratio."),
    _c("p_value", "float", "", "Two-sided p-value of the contrast (Wald z test), uncorrected."),
    _c("n_answers", "integer", "answers", "Scored answers in the model."),
    _c("n_participants", "integer", "participants", "Clusters (completed participants) in the "
       "model."),
    _c("working_correlation", "float", "", "The estimated exchangeable correlation between two "
       "answers of one participant."),
    _c("note", "string", "", "Why the model could not be fitted, or a warning from the fit."),
]


DICTIONARY_COLUMNS = [
    _c("file", "string", "", "The exported file the column is in."),
    _c("column", "string", "", "Column name (the file's header)."),
    _c("type", "string", "", "string, integer, float, 0/1 or datetime; empty cell = no value. "
       "Times in milliseconds (unit ms) are whole numbers, rounded to the nearest; times in "
       "seconds (unit s) have 3 decimals (the millisecond); other floats are written in full."),
    _c("unit", "string", "", "Unit or scale."),
    _c("description", "string", "", "What the column holds."),
]


def _questionnaire_columns(study: StudyContext) -> list[Column]:
    return [_c(f"q_{q.key}", "string", "free text", f"Answer to the end questionnaire: {q.question}")
            for q in study.definition.questionnaire]


def data_dictionary(tables: Iterable[Table]) -> Table:
    """``data-dictionary.csv``: a row for every column of every table, and of itself."""
    rows = [[t.name, c.name, c.type, c.unit, c.description] for t in tables for c in t.columns]
    rows += [["data-dictionary.csv", c.name, c.type, c.unit, c.description] for c in DICTIONARY_COLUMNS]
    return Table("data-dictionary.csv", DICTIONARY_COLUMNS, rows)


# ---------------------------------------------------------------------------------- reading

def derived_status(status: str, last_seen_at: datetime, now: datetime, active_minutes: float) -> str:
    """Stored status, or ``abandoned`` for one started / in progress and inactive too long."""
    if status in (ParticipantStatus.STARTED, ParticipantStatus.IN_PROGRESS) and \
            last_seen_at < now - timedelta(minutes=active_minutes):
        return ABANDONED
    return status


def is_blind(answer: Any) -> bool:
    """Whether an answer row came before its video could show any motion (see ``blind_answers``)."""
    if answer.reported_video_time is not None and answer.reported_video_time < BLIND_SECONDS:
        return True
    elapsed = (answer.server_stop_elapsed_ms if answer.server_stop_elapsed_ms is not None
               else answer.server_elapsed_ms)
    return elapsed is not None and elapsed < BLIND_SECONDS * 1000.0


def binomial_tail(k: int, n: int, p: float) -> float:
    """P(X >= k) for X ~ Binomial(n, p) (scipy's survival function)."""
    if k <= 0:
        return 1.0
    from scipy.stats import binom

    return min(1.0, float(binom.sf(k - 1, n, p)))


def _mean(values: Sequence[float]) -> float | None:
    return math.fsum(values) / len(values) if values else None


def answer_rows(session: Session, study: StudyContext) -> list[Any]:
    """Every stored answer of the study as a plain row (no ORM objects: a full study reads in a
    fraction of the time): the ``answers`` columns by name, plus ``trial_position``,
    ``trial_issued_at``, ``trial_stopped_at``, ``trial_issue_count``, ``stimulus_id``, ``trial_block``,
    ``stimulus_key``, ``stimulus_seed``, ``n_agents``, ``public_id`` and ``algorithm``; in
    condition, participant and trial order (within subjects: participant and trial order, each
    participant's blocks together)."""
    order = ((Participant.id, Trial.position) if study.within
             else (Condition.position, Participant.id, Trial.position))
    # A catch trial's stimulus hangs on the first condition; between subjects its answer counts
    # under the participant's condition (within subjects every stimulus has its block's).
    condition_id = (Stimulus.condition_id if study.within
                    else func.coalesce(Participant.condition_id, Stimulus.condition_id))
    return session.execute(
        select(*Answer.__table__.columns, Trial.position.label("trial_position"),
               Trial.issued_at.label("trial_issued_at"), Trial.stopped_at.label("trial_stopped_at"),
               Trial.issue_count.label("trial_issue_count"), Trial.stimulus_id.label("stimulus_id"),
               Trial.block.label("trial_block"), Stimulus.role.label("stimulus_role"),
               Stimulus.stimulus_key, Stimulus.seed.label("stimulus_seed"), Stimulus.n_agents,
               Participant.public_id, Participant.order_row, Condition.algorithm)
        .join(Trial, Answer.trial_id == Trial.id)
        .join(Stimulus, Trial.stimulus_id == Stimulus.id)
        .join(Participant, Answer.participant_id == Participant.id)
        .join(Condition, condition_id == Condition.id)
        .where(Participant.study_id == study.id)
        .order_by(*order)).all()


def collect(session: Session, study: StudyContext, secret: str, now: datetime) -> StudyExport:
    """Everything of one study, read in one transaction."""
    demos = study.definition.demos
    pid_of: dict[str, str] = {}

    def pid(public_id: str) -> str:
        if public_id not in pid_of:
            pid_of[public_id] = pseudonym(secret, public_id)
        return pid_of[public_id]

    trials = Table("trials.csv", list(TRIAL_COLUMNS))
    per_person: dict[int, list[Any]] = defaultdict(list)  # answer rows by participant pk
    for a in answer_rows(session, study):
        per_person[a.participant_id].append(a)
        position = a.trial_position
        number = position + 1 if a.is_demo else position - demos + 1
        phase = "demo" if a.is_demo else ("catch" if is_catch(a) else "scored")
        name = condition_of(study, a)
        spec = study.spec_named(name)
        trials.rows.append([
            pid(a.public_id), name, CATCH_ALGORITHM if is_catch(a) else (spec and spec.algorithm),
            spec and spec.clutter, spec and spec.seconds, a.stimulus_key, a.stimulus_seed, a.n_agents, position + 1,
            number, phase, a.trial_block, a.leader_label, a.choice_label, a.correct,
            a.confidence, a.score, a.trial_issued_at, a.trial_stopped_at, a.received_at,
            a.trial_issue_count, a.server_stop_elapsed_ms,
            a.server_elapsed_ms, a.reported_video_time, a.reported_time_left, a.time_left_used,
            a.clamped, a.too_fast, a.space_to_click_ms, a.client_loaded_ms, a.client_play_ms,
            a.client_space_ms, a.client_click_ms, a.client_submit_ms, a.replays,
            a.confidence_moved])

    questions = _questionnaire_columns(study)
    participants = Table("participants.csv", PARTICIPANT_COLUMNS + questions)
    algorithms = dict(study.conditions)
    active = study.definition.assignment.active_minutes
    people = session.scalars(select(Participant).where(Participant.study_id == study.id)
                             .order_by(Participant.id)).all()
    status_of: dict[int, str] = {}
    rule, n_catch = study.definition.catch_rule, study.definition.catch_trials
    excluded: set[int] = set()
    for p in people:
        answers = per_person.get(p.id, [])
        scored = [a for a in answers if is_scored(a)]
        caught = [a for a in answers if is_catch(a)]
        failed = sum(not a.correct for a in caught)
        exclusion = (f"failed {failed} of {n_catch} catch trials (exclude_if_catch_failed = {rule})"
                     if rule and failed >= rule else "")
        if exclusion:
            excluded.add(p.id)
        total = sum(a.score for a in scored)
        blind = [a for a in scored if is_blind(a)]
        blind_correct = sum(a.correct for a in blind)
        chance = 1.0 / scored[0].n_agents if scored else 0.0
        blind_p = binomial_tail(blind_correct, len(blind), chance) if blind else None
        reasons = ["correct_before_video"] if blind_p is not None and blind_p < FLAG_P_VALUE else []
        status_of[p.id] = derived_status(p.status, p.last_seen_at, now, active)
        q = p.questionnaire or {}
        order = _condition_order(study, p, algorithms)
        participants.rows.append([
            pid(p.public_id), algorithms.get(p.condition_id),
            *_factors(study, algorithms.get(p.condition_id) or ""), p.order_row, order,
            status_of[p.id], p.status, p.platform,
            p.mode, p.created_at, p.consented_at, p.consent_version, p.assigned_at,
            p.comprehension_attempts, p.comprehension_passed_at, p.trials_finished_at, p.completed_at,
            p.withdrawn_at, p.last_seen_at,
            (p.completed_at - p.created_at).total_seconds() if p.completed_at else None,
            len(answers), len(answers) - len(scored), len(scored), sum(a.correct for a in scored),
            sum(a.correct for a in scored) / len(scored) if scored else None, total,
            total / len(scored) if scored else None, _mean([a.confidence for a in scored]),
            sum(a.too_fast for a in answers), len(blind), blind_correct, blind_p, bool(reasons),
            ";".join(reasons), len(caught), failed, bool(exclusion), exclusion,
            *[q.get(c.name[2:]) for c in questions]])

    by_condition: dict[str, list[Participant]] = defaultdict(list)
    # The answers of a participant in a condition: all of theirs between subjects, those of the
    # condition's block within subjects (every participant is a member of every condition).
    answers_in: dict[str, dict[int, list[Any]]] = {a: {} for _, a in study.conditions}
    for p in people:
        if study.within and p.order_row is not None:
            for _, algorithm in study.conditions:
                by_condition[algorithm].append(p)
                answers_in[algorithm][p.id] = [a for a in per_person.get(p.id, [])
                                               if condition_of(study, a) == algorithm]
        elif p.condition_id in algorithms:
            by_condition[algorithms[p.condition_id]].append(p)
            answers_in[algorithms[p.condition_id]][p.id] = per_person.get(p.id, [])
    # Without exclusions, and (studies with catch trials) with the rule's exclusions applied.
    variants = {"none": by_condition}
    if n_catch:
        variants["catch"] = {a: [p for p in members if p.id not in excluded]
                             for a, members in by_condition.items()}
    summaries = []
    for exclusions, groups in variants.items():
        for sample in SAMPLES:
            for _, algorithm in study.conditions:
                members = [p for p in groups.get(algorithm, [])
                           if sample == "all" or p.status == ParticipantStatus.COMPLETED]
                summaries.append(_summarise(sample, algorithm, members, answers_in[algorithm],
                                            exclusions))
    summary = Table("summary.csv", list(SUMMARY_COLUMNS),
                    [_summary_row(s, study) for s in summaries])
    catch = _catch_table(study, by_condition, per_person, excluded) if n_catch else None
    if study.within:
        tests, results = _within_tests()
        contrasts = _gee(study, people, per_person, pid)
        if n_catch:  # the same model without the participants the catch rule excludes
            contrasts += _gee(study, [p for p in people if p.id not in excluded], per_person, pid,
                              "catch")
        repeated = Table("repeated-measures.csv", list(GEE_COLUMNS),
                         [c.row() for c in contrasts])
    else:
        tests, results = _tests(study, by_condition, per_person)
        if n_catch:
            applied, _ = _tests(study, variants["catch"], per_person, "catch")
            tests.rows += applied.rows
        contrasts, repeated = None, None
    return StudyExport(study=study, created_at=now, trials=trials, participants=participants,
                       summary=summary, tests=tests, summaries=summaries, test_results=results,
                       repeated=repeated, contrasts=contrasts, catch=catch)


CATCH_ALGORITHM = "leader_only"


def condition_of(study: StudyContext, answer: Any) -> str:
    """The condition an answer row counts in: within subjects a catch trial's is that of the
    block it was shown in (a plain set's catch stimuli hang on the first condition)."""
    if (study.within and is_catch(answer) and answer.order_row is not None
            and answer.trial_block >= 1):
        return order_of(study, answer.order_row)[answer.trial_block - 1][1]
    return answer.algorithm


def _factors(study: StudyContext, name: str, agents: bool = True) -> list[Any]:
    spec = study.spec_named(name)
    if spec is None:
        return [None] * (4 if agents else 3)
    return ([spec.algorithm] + ([spec.n_agents] if agents else []) + [spec.clutter, spec.seconds])


def is_catch(answer: Any) -> bool:
    """Whether an answer row is to a catch trial (an attention check)."""
    return getattr(answer, "stimulus_role", None) == "catch"


def is_scored(answer: Any) -> bool:
    """Whether an answer row counts in the condition results: scored, neither demo nor catch."""
    return not answer.is_demo and not is_catch(answer)


def _catch_table(study: StudyContext, by_condition: dict[str, list[Participant]],
                 per_person: dict[int, list[Any]], excluded: set[int]) -> Table:
    table = Table("catch.csv", list(CATCH_COLUMNS))
    rule = (f"exclude_if_catch_failed = {study.definition.catch_rule} of "
            f"{study.definition.catch_trials}" if study.definition.catch_rule else "no exclusion")
    groups = [(a, by_condition.get(a, [])) for _, a in study.conditions]
    # Every participant once (within subjects each is a member of every condition).
    everyone = list({p.id: p for _, members in groups for p in members}.values())
    groups.append(("all", everyone))
    for sample in SAMPLES:
        for name, members in groups:
            members = [p for p in members if sample == "all" or p.status == ParticipantStatus.COMPLETED]
            # Within subjects a condition's catch answers are those shown in its block.
            caught = {p.id: [a for a in per_person.get(p.id, []) if is_catch(a) and (
                name == "all" or not study.within or condition_of(study, a) == name)]
                for p in members}
            with_answers = [p for p in members if caught[p.id]]
            answers = [a for p in with_answers for a in caught[p.id]]
            correct = sum(a.correct for a in answers)
            ci = wilson(correct, len(answers))
            table.rows.append([sample, name, *_factors(study, name), len(with_answers),
                               len(answers), correct, ci.value, ci.low, ci.high,
                               sum(p.id in excluded for p in with_answers), rule])
    return table


def _condition_order(study: StudyContext, p: Participant, algorithms: dict[int, str]) -> str | None:
    if p.order_row is not None:
        return ">".join(name for _, name in order_of(study, p.order_row))
    return algorithms.get(p.condition_id)


def _gee(study: StudyContext, people: Sequence[Participant], per_person: dict[int, list[Any]],
         pid: Any, exclusions: str = "none") -> list[GeeContrast]:
    """The GEE contrasts on the completed participants' scored answers (``people``: those the
    exclusions leave)."""
    done = [p for p in people if p.status == ParticipantStatus.COMPLETED]
    rows = [(pid(p.public_id), a.algorithm, bool(a.correct))
            for p in done for a in per_person.get(p.id, []) if is_scored(a)]
    return [replace(c, exclusions=exclusions)
            for c in gee_contrasts(rows, [name for _, name in study.conditions])]


WITHIN_NOTE = ("not computed: a within-subjects study's conditions share their participants, so "
               "the between-subjects tests do not apply; see repeated-measures.csv (GEE)")


def _within_tests() -> tuple[Table, dict[str, list[TestResult]]]:
    table = Table("condition-tests.csv", list(TEST_COLUMNS))
    results: dict[str, list[TestResult]] = {}
    for measure, test, unit in (*((m, "kruskal-wallis", "participant") for m, _ in MEASURES),
                                ("correct", "chi-square", "answer")):
        results[measure] = [TestResult(test, "all conditions", None, None, None, 0, WITHIN_NOTE)]
        table.rows.append(["completed", "none", measure, test, "all conditions", None, None, None, None,
                           0, unit, WITHIN_NOTE])
    return table, results


def _summarise(sample: str, algorithm: str, members: list[Participant],
               per_person: dict[int, list[Any]], exclusions: str = "none") -> ConditionSummary:
    """``per_person``: each member's answers in this condition."""
    scored_by = {p.id: [a for a in per_person.get(p.id, []) if is_scored(a)] for p in members}
    with_answers = [p for p in members if scored_by[p.id]]
    answers = [a for p in with_answers for a in scored_by[p.id]]
    correct = sum(a.correct for a in answers)
    return ConditionSummary(
        sample=sample, condition=algorithm, participants=len(with_answers),
        completed=sum(p.status == ParticipantStatus.COMPLETED for p in with_answers),
        answers=len(answers), correct=correct, accuracy=wilson(correct, len(answers)),
        score=t_interval([float(a.score) for a in answers]),
        confidence=t_interval([float(a.confidence) for a in answers]),
        total_score=t_interval([float(sum(a.score for a in scored_by[p.id])) for p in with_answers]),
        exclusions=exclusions)


def _summary_row(s: ConditionSummary, study: StudyContext) -> list[Any]:
    return [s.sample, s.exclusions, s.condition, *_factors(study, s.condition), s.participants, s.completed, s.answers, s.correct,
            s.accuracy.value, s.accuracy.low, s.accuracy.high,
            s.score.value, s.score.sd, s.score.low, s.score.high,
            s.confidence.value, s.confidence.sd, s.confidence.low, s.confidence.high,
            s.total_score.value, s.total_score.low, s.total_score.high]


def _tests(study: StudyContext, by_condition: dict[str, list[Participant]],
           per_person: dict[int, list[Any]], exclusions: str = "none"
           ) -> tuple[Table, dict[str, list[TestResult]]]:
    table = Table("condition-tests.csv", list(TEST_COLUMNS))
    values: dict[str, dict[str, list[float]]] = {m: {} for m, _ in MEASURES}
    pooled: dict[str, tuple[int, int]] = {}
    for _, algorithm in study.conditions:
        done = [p for p in by_condition.get(algorithm, []) if p.status == ParticipantStatus.COMPLETED]
        scored = [[a for a in per_person.get(p.id, []) if is_scored(a)] for p in done]
        scored = [s for s in scored if s]
        values["accuracy"][algorithm] = [sum(a.correct for a in s) / len(s) for s in scored]
        values["mean_score"][algorithm] = [sum(a.score for a in s) / len(s) for s in scored]
        values["mean_confidence"][algorithm] = [sum(a.confidence for a in s) / len(s) for s in scored]
        k = sum(a.correct for s in scored for a in s)
        pooled[algorithm] = (k, sum(len(s) for s in scored) - k)
    results: dict[str, list[TestResult]] = {}
    for measure, _ in MEASURES:
        results[measure] = compare_conditions(values[measure])
    results["correct"] = [chi_square(pooled)]
    for measure, found in results.items():
        for r in found:
            table.rows.append(["completed", exclusions, measure, r.test, r.comparison, r.statistic, r.df,
                               r.p_value, r.p_holm, r.n_units,
                               "answer" if r.test == "chi-square" else "participant", r.note])
    return table, results


# ---------------------------------------------------------------------------------- writing

def write_export(export: StudyExport, out_dir: str | Path, *, extra: Sequence[Table] = (),
                 plots: bool = True) -> list[Path]:
    """Write every table, the data dictionary and the figure into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = export.tables() + list(extra)
    written = []
    for table in [*tables, data_dictionary(tables)]:
        path = out / table.name
        path.write_text(table_csv(table), encoding="utf-8")
        written.append(path)
    if plots:
        from app.researcher.plots import human_study_png

        path = out / "human-study.png"
        path.write_bytes(human_study_png(export))
        written.append(path)
    return written
