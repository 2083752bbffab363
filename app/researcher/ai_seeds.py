"""``human-vs-ai-seeds.csv``: the Scalable-LSTM's accuracy on each condition's stimuli, over the seeds
of the bundled chain.

The answer-by-answer guesses of ``human-vs-ai.csv`` are the bundled seed's model. Another seed of the
same chain trains another Scalable-LSTM, whose accuracy on the same stimuli differs by a few points;
a human-vs-AI difference smaller than that is not one the comparison can claim. So every seed's
stage-2 Scalable-LSTM that the seed store keeps (``app.study.artifacts.observer_seeds``) is run on
the very episodes the people saw (already re-rolled and checked by ``predict_stimuli``) and scored on
the same scored answers, at the end of the video and at each participant's stop; the table gives the
mean over seeds with a 95 % t interval (``training.intervals.mean_t_interval``) and each seed's figure,
or with one seed its figure alone.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.researcher.columns import AI_SEED_COLUMNS
from app.researcher.human_vs_ai_probe import prediction_key
from app.researcher.records import CATCH_ALGORITHM
from app.researcher.stats import Estimate
from app.researcher.tables import Table
from app.storage.models import Stimulus

__all__ = ["FILE", "MEASURES", "seed_accuracy_table", "seed_estimates", "seed_predictions"]

FILE = "human-vs-ai-seeds.csv"
MEASURES = ("full", "at_stop")


@lru_cache(maxsize=8192)
def _probabilities(algorithm: str, n_agents: int, seed: int, observer: str) -> np.ndarray:
    from app.study.artifacts import reroll_episode, scalable_lstm_probabilities

    return scalable_lstm_probabilities(reroll_episode(algorithm, n_agents, seed).positions, observer)


def seed_predictions(stimuli: Iterable[Stimulus], algorithm_of: dict[int, str], checked: dict,
                     observers: dict[int, Path] | None = None, runs: dict | None = None) -> dict[int, dict]:
    """``{seed: {stimulus key: AIPrediction}}`` for every seed's observer, on the stimuli of ``checked``
    (``predict_stimuli``'s answer: only episodes proven to be the ones the people saw), and on the
    probe trials' records of ``runs`` (``{probe key: positions}``, keyed as in ``checked``)."""
    from app.study.artifacts import observer_seeds, scalable_lstm_probabilities

    observers = observer_seeds() if observers is None else observers
    stimuli = [s for s in stimuli if s.stimulus_key in checked]
    out: dict[int, dict] = {}
    for seed, path in observers.items():
        mine = {}
        for s in stimuli:
            algorithm = CATCH_ALGORITHM if s.role == "catch" else algorithm_of[s.condition_id]
            # The checked prediction with this seed's probabilities (the numbering and leader are the episode's).
            mine[s.stimulus_key] = replace(checked[s.stimulus_key], probs=_probabilities(
                algorithm, int(s.n_agents), int(s.seed), str(path)))
        for key, positions in (runs or {}).items():
            mine[key] = replace(checked[key], probs=scalable_lstm_probabilities(positions, path))
        out[int(seed)] = mine
    return out


def _accuracy(rows: Sequence[dict], predictions: dict, measure: str) -> float:
    right = 0
    for r in rows:
        ai = predictions[prediction_key(r)]
        frame = ai.steps if measure == "full" else int(r["ai_frames_at_stop"]) - 1
        right += ai.at(frame)[0] == r["true_leader"]
    return right / len(rows)


def seed_accuracy_table(ai_table: Table, conditions: Sequence[str], by_seed: dict[int, dict]) -> Table:
    """One row per condition and measure, from ``human-vs-ai.csv``'s scored answers."""
    from training.intervals import mean_t_interval

    seeds = sorted(by_seed)
    rows = [r for r in ai_table.dicts() if r["phase"] == "scored"]
    table = Table(FILE, list(AI_SEED_COLUMNS))
    for condition in conditions:
        mine = [r for r in rows if r["condition"] == condition]
        human = sum(bool(r["human_correct"]) for r in mine) / len(mine) if mine else None
        for measure in MEASURES:
            figures = [_accuracy(mine, by_seed[s], measure) for s in seeds] if mine else []
            mean = sd = low = high = None
            if len(figures) >= 2:
                mean, sd, half = mean_t_interval(figures)
                low, high = mean - half, mean + half  # the t interval as it is (not clipped to 0..1)
            elif figures:
                mean = figures[0]
            table.rows.append([
                condition, measure, len(mine), len({r["stimulus_id"] for r in mine}), human,
                " ".join(map(str, seeds)), len(seeds), mean, sd, low, high,
                f"95% t over {len(seeds)} seeds" if len(seeds) >= 2 else f"{len(seeds)} seed",
                # A condition without scored answers here (none assigned yet) has no figures.
                "; ".join(f"seed {s}: {v:.4f}" for s, v in zip(seeds, figures, strict=True)) if figures else "",
                None if mean is None or human is None else human - mean])
    return table


def seed_estimates(table: Table, conditions: Sequence[str], measure: str) -> list[Estimate] | None:
    """The seed means with their t intervals, per condition, for the figure's error bars (None with
    fewer than two seeds: then there is no spread to show)."""
    rows = {r["condition"]: r for r in table.dicts() if r["measure"] == measure}
    if not rows or min(r["n_seeds"] for r in rows.values()) < 2:
        return None
    return [Estimate(rows[c]["ai_accuracy_mean"], rows[c]["ai_accuracy_ci_low"], rows[c]["ai_accuracy_ci_high"],
                     rows[c]["answers"]) if c in rows else Estimate(None, None, None, 0) for c in conditions]
