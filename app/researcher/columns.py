"""The columns of every export file: name, type, unit and meaning (the data dictionary's rows).

Also the values of the columns that say what a condition shows.
"""

from __future__ import annotations

from typing import Any

from app.participant.scoring import PAID_SCORE
from app.researcher.gee import GEE_MODEL
from app.researcher.tables import Column, ms_column, seconds_column
from app.study.store import StudyContext

__all__ = ["AI_SEED_COLUMNS", "CATCH_COLUMNS", "GEE_COLUMNS", "PARTICIPANT_COLUMNS", "SUMMARY_COLUMNS", "TEST_COLUMNS",
           "TRIAL_COLUMNS", "PROBE_COLUMNS", "factor_values", "questionnaire_columns"]

TIME = ("datetime", "ISO 8601, UTC")


def _factor_columns(what: str, agents: bool = True) -> list[Column]:
    """What a condition shows, beside its name (``what``: whose condition it is)."""
    columns = [Column("algorithm", "string", "", f"The algorithm of {what} (a condition is an algorithm, "
                      "or with the study's [factors] an algorithm with a team size, clutter and video "
                      "length).")]
    if agents:
        columns.append(Column("n_agents", "integer", "agents", f"Team size of {what}."))
    columns += [Column("clutter", "string", "", f"Distractor level (none, medium, high) of {what}."),
                seconds_column("seconds", f"Video length of {what}; the countdown of the score runs over it.")]
    return columns


def factor_values(study: StudyContext, name: str, agents: bool = True) -> list[Any]:
    """The values of ``_factor_columns`` for the condition ``name`` (empty for no condition)."""
    spec = study.spec_named(name)
    if spec is None:
        return [None] * (4 if agents else 3)
    return ([spec.algorithm] + ([spec.n_agents] if agents else []) + [spec.clutter, spec.seconds])


PROBE_COLUMNS = [
    Column("mode", "string", "", "watch (a video) or probe (the team ran live and the participant "
           "pushed it with a probe disc; the probe_ columns describe that run, empty for watch)."),
    Column("probe_steps", "integer", "steps", "Simulation steps (0.1 s each) the probe trial ran "
           "before the stop, or to its end."),
    Column("probe_path_length", "float", "world units", "Distance the probe travelled (the arena "
           "is 2 units wide).", digits=4),
    Column("probe_contacts", "integer", "", "Times the probe came to touch a robot (centres "
           "within two radii and 5 mm) that it was not touching the step before."),
    Column("probe_touched", "string", "agent numbers", "The robots the probe touched, by number, "
           "ascending, separated by spaces."),
    Column("probe_pauses", "integer", "", "Times the probe trial paused because the browser's "
           "connection dropped (each resumed at the same step)."),
    Column("probe_record", "string", "", "The researcher's download of the trial's record "
           "(.npz: every step's positions, the probe's targets, the team's actions)."),
]

TRIAL_COLUMNS = [
    Column("participant_id", "string", "", "Pseudonymous participant id: a keyed hash (HMAC-SHA256 under "
           "the site's secret key) of the participant's random public id; never a platform id."),
    Column("condition", "string", "", "The condition this answer is in: the participant's condition "
           "(between subjects), or the condition of this block (within subjects, catch trials "
           "included). Its name is the algorithm's, or with the study's [factors] the algorithm and "
           "the factors' levels, e.g. 'ours/high-clutter' (see algorithm, n_agents, clutter, seconds)."),
    Column("algorithm", "string", "", "The algorithm (controller) of the video: the condition's, or "
           "leader_only for a catch trial (only the leader moves)."),
    Column("clutter", "string", "", "Distractor level (none, medium, high) of the video, its condition's."),
    seconds_column("seconds", "Length of the video (its condition's); the countdown of the score runs over it."),
    Column("stimulus_id", "string", "", "Id of the stimulus (video pair) in the stimulus set's manifest."),
    Column("stimulus_seed", "integer", "", "Seed of the stimulus's episode: `leaderid episodes "
           "--controller CONDITION --episodes 1 --goal-at-top --seed SEED` reproduces it."),
    Column("n_agents", "integer", "agents", "Number of agents in the video."),
    Column("trial_index", "integer", "", "Position of the video in the participant's sequence, 1-based, "
           "demos first (scored videos are shuffled per participant)."),
    Column("trial_number", "integer", "", "Number of the video within its phase (1..demos or 1..trials)."),
    Column("phase", "string", "", "'demo' (practice, not scored into totals), 'scored', or 'catch' (an "
           "attention check: a video in which only the leader moves, mixed in among the scored ones "
           "and scored like them, but left out of the condition results and reported in catch.csv; "
           "its condition is the participant's, within subjects that of the block it is shown in)."),
    Column("block", "integer", "", "0 for the practice videos; else the scored block, 1-based, in the "
           "order the participant saw them (between subjects every scored video is in block 1; within "
           "subjects one block per condition, in the participant's condition_order)."),
    Column("true_leader", "integer", "agent number", "Number drawn on the leader in the video."),
    Column("choice", "integer", "agent number", "Number of the agent the participant chose."),
    Column("correct", "0/1", "", "1 if choice equals true_leader, else 0."),
    Column("confidence", "integer", "slider 0-100", "Confidence slider at submission (starts at 50)."),
    Column("score", "integer", "points", "Points the server gave: 0 if wrong, else from the time left "
           "on the countdown (the study's score rule)."),
    Column("issued_at", *TIME, "Server time the video was first issued to the participant."),
    Column("stopped_at", *TIME, "Server time the space press (stop) was received; empty if none was "
           "sent before the answer."),
    Column("answered_at", *TIME, "Server time the answer was received and stored."),
    Column("issue_count", "integer", "", "How many times the video was issued (more than 1 after reloads; "
           "the clock keeps the first issue)."),
    ms_column("server_stop_ms", "Server clock: issued_at to stopped_at (what the score's check of the "
              "browser's time used)."),
    ms_column("server_answer_ms", "Server clock: issued_at to answered_at."),
    seconds_column("video_time_at_stop_s", "Browser: the video's currentTime at the space press."),
    seconds_column("time_left_at_stop_s", "Browser: video time left at the space press (video length minus "
                   "video_time_at_stop_s)."),
    seconds_column("time_left_scored_s", "Time left the score was computed from (the browser's, or the "
                   "server's clock where the browser's ran ahead by more than the grace period)."),
    Column("clamped", "0/1", "", "1 if the server's clock replaced the browser's time for the score."),
    Column("too_fast", "0/1", "", "1 if the answer came sooner than the video could have been seen."),
    ms_column("space_to_click_ms", "Browser: latency from the space press to the click on an agent "
              "(performance.now())."),
    ms_column("browser_loaded_ms", "Browser performance.now() when the video was loaded."),
    ms_column("browser_play_ms", "Browser performance.now() when the video started playing."),
    ms_column("browser_space_ms", "Browser performance.now() at the space press."),
    ms_column("browser_click_ms", "Browser performance.now() at the click on an agent."),
    ms_column("browser_submit_ms", "Browser performance.now() at submission."),
    Column("replays", "integer", "", "Times the participant replayed the question video."),
    Column("confidence_moved", "0/1", "", "1 if the participant moved the confidence slider before "
           "submitting, 0 if it was left where it started (the study's confidence.require_move = true "
           "accepts only moved ones); empty for answers stored before this was recorded."),
    *PROBE_COLUMNS,
]

PARTICIPANT_COLUMNS = [
    Column("participant_id", "string", "", TRIAL_COLUMNS[0].description),
    Column("condition", "string", "", "Assigned condition (between subjects; what it shows is in the "
           "next four columns); empty if the participant never consented, and within subjects, where every participant sees every condition (see "
           "condition_order)."),
    *_factor_columns("the assigned condition (between subjects; empty within subjects and "
                     "before consent)"),
    Column("order_row", "integer", "", "Within subjects: the row (0-based) of the counterbalancing "
           "square (a Williams balanced Latin square; 2n rows for an odd number n of conditions) that "
           "the participant's blocks follow, assigned to the least filled row; empty between "
           "subjects."),
    Column("condition_order", "string", "", "The conditions of the participant's blocks, first "
           "block first, joined by '>' (between subjects: the one condition); empty before consent."),
    Column("status", "string", "", "started (entered, not consented), in_progress, completed, withdrawn, "
           "or abandoned (started or in progress and inactive for longer than the study's "
           "assignment.active_minutes at export time)."),
    Column("stored_status", "string", "", "Status as stored (started, in_progress, completed, withdrawn)."),
    Column("platform", "string", "", "mturk, prolific or direct (a plain link)."),
    Column("mode", "string", "", "live or sandbox (MTurk), live (Prolific), direct."),
    Column("created_at", *TIME, "Server time the participant entered the study."),
    Column("consented_at", *TIME, "Server time consent was given."),
    Column("consent_version", "string", "", "Version of the consent text agreed to."),
    Column("assigned_at", *TIME, "Server time the condition was assigned."),
    Column("comprehension_attempts", "integer", "", "Attempts at the comprehension check."),
    Column("comprehension_passed_at", *TIME, "Server time the comprehension check was passed."),
    Column("trials_finished_at", *TIME, "Server time the last video was answered."),
    Column("completed_at", *TIME, "Server time the questionnaire was submitted (study completed)."),
    Column("withdrawn_at", *TIME, "Server time of withdrawal (answers deleted)."),
    Column("last_seen_at", *TIME, "Server time of the last request (to about 15 s)."),
    seconds_column("duration_s", "created_at to completed_at."),
    Column("answers", "integer", "answers", "Stored answers (demo + scored)."),
    Column("demo_answers", "integer", "answers", "Stored demo answers."),
    Column("scored_answers", "integer", "answers", "Stored scored answers."),
    Column("correct", "integer", "answers", "Correct scored answers."),
    Column("accuracy", "float", "proportion 0-1", "correct / scored_answers."),
    Column("total_score", "integer", "points", "Sum of the scored answers' points, catch trials "
           "left out (the research measure; summary.csv's mean_total_score). What is paid is "
           "paid_score."),
    Column("mean_score", "float", "points", "total_score / scored_answers."),
    Column("paid_score", "integer", "points", "The paid score: " + PAID_SCORE),
    Column("bonus_paid", "float", "platform currency", "Bonuses paid to the participant, from the "
           "bonus ledger (`leaderid prolific bonus` / `leaderid mturk bonus` with --pay): Prolific "
           "pays in the study's currency, MTurk in dollars; 0 if none."),
    Column("bonus_unpaid", "float", "platform currency", "Bonuses recorded in a batch that is not "
           "paid yet (a run stopped between its steps, or a payment Prolific does not show yet; "
           "the next --pay run finishes it, never pays it twice); 0 if none."),
    Column("mean_confidence", "float", "slider 0-100", "Mean confidence over scored answers."),
    Column("too_fast_answers", "integer", "answers", "Answers flagged too_fast (demo + scored)."),
    Column("blind_answers", "integer", "answers", "Scored answers given before the video could show "
           "any motion: the space press (or, without one, the answer) reached the server less than "
           "0.3 s after the video was issued, or the browser reported stopping it before 0.3 s of video. "
           "An honest viewer can only guess these (chance: 1 / n_agents)."),
    Column("blind_correct", "integer", "answers", "Of the blind_answers, how many were correct."),
    Column("blind_p_value", "float", "probability 0-1", "Probability of at least blind_correct right "
           "among blind_answers by guessing (binomial, chance 1 / n_agents); empty without blind "
           "answers."),
    Column("flagged", "0/1", "", "1 if the answers show a pattern no honest viewer produces (see "
           "flag_reason); check such a participant before using or paying for the data."),
    Column("flag_reason", "string", "", "Why the participant is flagged: 'correct_before_video' = "
           "blind_p_value below 0.001 (right more often than guessing allows before the video showed "
           "anything: the answers came from elsewhere, e.g. another participant's list). Empty if not "
           "flagged."),
    Column("catch_answers", "integer", "answers", "Catch trials answered (attention checks; not in "
           "scored_answers)."),
    Column("catch_failed", "integer", "answers", "Catch trials answered wrongly."),
    Column("excluded", "0/1", "", "1 if the study's exclusion rule (exclude_if_catch_failed = N: at "
           "least N catch trials failed) excludes the participant from the results with exclusions."),
    Column("exclusion_reason", "string", "", "Why the participant is excluded, e.g. 'failed 2 of 2 "
           "catch trials (exclude_if_catch_failed = 1)'; empty if not excluded."),
]

CATCH_COLUMNS = [
    Column("sample", "string", "", "'completed' or 'all' (see summary.csv)."),
    Column("condition", "string", "", "The condition: between subjects the participants', within "
           "subjects that of the block each catch trial was shown in; 'all' for every condition "
           "together (each participant once)."),
    *_factor_columns("the condition (empty for 'all')"),
    Column("participants", "integer", "participants", "Participants with at least one catch answer."),
    Column("catch_answers", "integer", "answers", "Catch answers (attention checks)."),
    Column("catch_correct", "integer", "answers", "Correct catch answers."),
    Column("catch_accuracy", "float", "proportion 0-1", "catch_correct / catch_answers."),
    *[Column(f"catch_accuracy_ci_{side}", "float", "proportion 0-1",
             f"{'Lower' if side == 'low' else 'Upper'} bound of the 95% Wilson score interval of "
             f"catch_accuracy.") for side in ("low", "high")],
    Column("excluded", "integer", "participants", "Of the participants, how many the study's rule "
           "(exclude_if_catch_failed) excludes."),
    Column("rule", "string", "", "The exclusion rule, e.g. 'exclude_if_catch_failed = 1 of 2'."),
]


def _ci(name: str, what: str, unit: str, method: str) -> list[Column]:
    return [Column(f"{name}_ci_low", "float", unit, f"Lower bound of the 95% {method} interval of {what}."),
            Column(f"{name}_ci_high", "float", unit, f"Upper bound of the 95% {method} interval of {what}.")]


EXCLUSIONS = Column("exclusions", "string", "", "'none': every participant of the sample; 'catch': "
                    "without the participants the study's catch-trial rule excludes (participants.csv "
                    "excluded = 1). Studies with catch trials have both; catch answers are never in "
                    "these figures (see catch.csv).")

SUMMARY_COLUMNS = [
    Column("sample", "string", "", "'completed': answers of participants who completed the study (the "
           "analysis sample, also used for the tests and the figure); 'all': every stored answer, "
           "including participants still in progress or who abandoned (the live monitor's figures)."),
    EXCLUSIONS,
    Column("condition", "string", "", "The condition: its algorithm, or with the study's [factors] the "
           "algorithm and the factors' levels (e.g. 'ours/high-clutter')."),
    *_factor_columns("the condition"),
    Column("participants", "integer", "participants", "Participants with at least one scored answer in "
           "the sample."),
    Column("participants_completed", "integer", "participants", "Of those, how many completed."),
    Column("answers", "integer", "answers", "Scored answers in the sample (demos excluded)."),
    Column("correct", "integer", "answers", "Correct scored answers."),
    Column("accuracy", "float", "proportion 0-1", "correct / answers (all scored answers pooled)."),
    *_ci("accuracy", "accuracy", "proportion 0-1", "Wilson score"),
    Column("mean_score", "float", "points", "Mean points per scored answer."),
    Column("score_sd", "float", "points", "Standard deviation of the points per scored answer."),
    *_ci("score", "mean_score", "points", "t (answers as units)"),
    Column("mean_confidence", "float", "slider 0-100", "Mean confidence per scored answer."),
    Column("confidence_sd", "float", "slider 0-100", "Standard deviation of the confidence."),
    *_ci("confidence", "mean_confidence", "slider 0-100", "t (answers as units)"),
    Column("mean_total_score", "float", "points", "Mean over participants of their total scored points "
           "(in the 'all' sample, totals so far)."),
    *_ci("total_score", "mean_total_score", "points", "t (participants as units)"),
]

TEST_COLUMNS = [
    Column("sample", "string", "", "Participants the test uses: 'completed' (see summary.csv)."),
    EXCLUSIONS,
    Column("measure", "string", "", "accuracy, mean_score or mean_confidence: per-participant value over "
           "their scored answers; 'correct' for the chi-square test on pooled answers."),
    Column("test", "string", "", "kruskal-wallis: the omnibus test between all conditions, on one value "
           "per participant (participants are the independent units of a between-subjects design; "
           "per-participant accuracy, mean score and mean confidence are bounded, skewed and tied, so a "
           "rank test rather than ANOVA). mann-whitney-u: two-sided, every pair of conditions, "
           "Holm-corrected (p_holm). chi-square: condition x correct/wrong over all scored answers; "
           "secondary, as it treats a person's answers as independent. These are the tests of a "
           "between-subjects study; a within-subjects study (design = \"within\") has rows that "
           "say they are not computed, and its model is in repeated-measures.csv."),
    Column("comparison", "string", "", "The conditions compared."),
    Column("statistic", "float", "", "H (Kruskal-Wallis), U (Mann-Whitney, of the first condition), or "
           "chi-square."),
    Column("df", "float", "", "Degrees of freedom (Kruskal-Wallis, chi-square)."),
    Column("p_value", "float", "", "Two-sided p-value, uncorrected."),
    Column("p_holm", "float", "", "Holm-adjusted p-value over the pairwise tests of the same measure."),
    Column("n_units", "integer", "", "Participants (or answers, for chi-square) in the test."),
    Column("unit", "string", "", "participant or answer."),
    Column("note", "string", "", "Why a test could not be computed, or conditions left out."),
]

GEE_COLUMNS = [
    Column("sample", "string", "", "Answers the model uses: 'completed' (the scored answers of "
           "participants who completed the study)."),
    EXCLUSIONS,
    Column("model", "string", "", "The model: " + GEE_MODEL + ". Only within-subjects studies "
           "(design = \"within\") have this file: every participant answers in every condition, so "
           "the answers are clustered by participant; a between-subjects study keeps the tests of "
           "condition-tests.csv."),
    Column("comparison", "string", "", "'CONDITION vs REFERENCE': the contrast of this row."),
    Column("condition", "string", "", "The condition whose odds of a correct answer are compared."),
    Column("reference", "string", "", "The condition it is compared with."),
    Column("estimate", "float", "log odds ratio", "Difference in log odds of a correct answer, "
           "condition minus reference (the GEE coefficient or the difference of two)."),
    Column("std_error", "float", "log odds ratio", "Robust (sandwich) standard error of the estimate."),
    Column("odds_ratio", "float", "ratio", "exp(estimate): odds of a correct answer in the condition "
           "over those in the reference; below 1 the condition hides the leader better."),
    Column("or_ci_low", "float", "ratio", "Lower bound of the 95% Wald interval of the odds ratio."),
    Column("or_ci_high", "float", "ratio", "Upper bound of the 95% Wald interval of the odds ratio."),
    Column("p_value", "float", "", "Two-sided p-value of the contrast (Wald z test), uncorrected."),
    Column("n_answers", "integer", "answers", "Scored answers in the model."),
    Column("n_participants", "integer", "participants", "Clusters (completed participants) in the "
           "model."),
    Column("working_correlation", "float", "", "The estimated exchangeable correlation between two "
           "answers of one participant."),
    Column("note", "string", "", "Why the model could not be fitted, or a warning from the fit."),
]


AI_SEED_COLUMNS = [
    Column("condition", "string", "", "The condition (as in summary.csv)."),
    Column("measure", "string", "", "'full': the model's guess from the whole video; 'at_stop': from the "
           "frames each participant had seen at the space press (human-vs-ai.csv ai_frames_at_stop)."),
    Column("answers", "integer", "answers", "Scored answers of the condition in human-vs-ai.csv (every stored "
           "answer, completed participants or not, as human-vs-ai.png counts them; demos and catch trials "
           "left out): the AI is scored on each, so that its accuracy weighs the stimuli as the people's does."),
    Column("stimuli", "integer", "stimuli", "Distinct stimuli among those answers."),
    Column("human_accuracy", "float", "proportion 0-1", "The people's accuracy on those answers."),
    Column("seeds", "string", "", "The seeds of the bundled chain (`leaderid train all --seed N`) whose "
           "stage-2 Scalable-LSTM was run, space-separated; the seed store training/bundled/seeds.json "
           "keeps them. The bundled seed's is the model of human-vs-ai.csv."),
    Column("n_seeds", "integer", "seeds", "How many seeds."),
    Column("ai_accuracy_mean", "float", "proportion 0-1", "Mean over the seeds of each seed's Scalable-LSTM "
           "accuracy on those answers (with one seed, its figure)."),
    Column("ai_accuracy_sd", "float", "proportion 0-1", "Sample standard deviation over the seeds (empty "
           "with one seed)."),
    *_ci("ai_accuracy", "ai_accuracy_mean over the seeds (empty with one seed)", "proportion 0-1",
         "t (seeds as units, n_seeds - 1 degrees of freedom)"),
    Column("interval", "string", "", "'95% t over N seeds', or '1 seed' where there is no interval."),
    Column("ai_accuracy_by_seed", "string", "", "Each seed's accuracy, named: 'seed 0: 0.9500; seed 1: "
           "0.9250'."),
    Column("human_minus_ai", "float", "proportion 0-1", "human_accuracy - ai_accuracy_mean: a difference "
           "inside the seeds' spread (ai_accuracy_ci_low..high, or the per-seed figures) is not one the "
           "model's training seed can be told from."),
]


def questionnaire_columns(study: StudyContext) -> list[Column]:
    """A column of ``participants.csv`` for each question of the study's end questionnaire."""
    return [Column(f"q_{q.key}", "string", "free text", f"Answer to the end questionnaire: {q.question}")
            for q in study.definition.questionnaire]

