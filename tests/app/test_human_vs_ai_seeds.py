"""human-vs-ai-seeds.csv: every kept seed's Scalable-LSTM on each condition's stimuli, the mean over
seeds with its 95 % t interval and each seed's figure; with one seed its figure and no interval."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from scipy import stats

from app.researcher.ai_seeds import FILE, seed_estimates
from app.researcher.human_vs_ai import human_vs_ai_png, human_vs_ai_tables
from app.storage.models import Stimulus
from app.study import artifacts
from app.study.artifacts import reroll_episode
from tests.app.research_env import roomy
from tests.app.study_env import Env
from tests.app.test_human_vs_ai import ALGORITHM, play_two, true_set  # noqa: F401 (the fixture)
from training.adversary.networks import BUNDLED_ADVERSARY, load_adversary
from training.checkpoint import load_checkpoint


@pytest.fixture
def ai_env(tmp_path: Path, sqlite_url: str, true_set: Path) -> Iterator[Env]:  # noqa: F811
    with roomy(tmp_path, sqlite_url, true_set, conditions=f'["{ALGORITHM}"]') as built:
        yield built


def synthetic_observer(path: Path) -> Path:
    """A second Scalable-LSTM: the bundled one with its weights disturbed (as another training seed
    gives another model of the same architecture), saved as a checkpoint the loader reads."""
    payload = load_checkpoint(BUNDLED_ADVERSARY, "adversary")
    generator = torch.Generator().manual_seed(7)
    payload["state_dict"] = {k: v + 0.6 * v.std().nan_to_num(0.1) * torch.randn(v.shape, generator=generator)
                             if v.is_floating_point() and v.numel() > 1 else v
                             for k, v in payload["state_dict"].items()}
    torch.save(payload, path)
    return path


def expected_accuracy(rows: list[dict], model, labels: dict[int, list[int]], measure: str) -> float:  # noqa: ANN001
    """The model's accuracy on the scored answers, computed here from the re-rolled episodes."""
    right = []
    for row in rows:
        episode = reroll_episode(ALGORITHM, 6, row["stimulus_seed"])
        with torch.no_grad():
            probs = model.predict_proba(torch.from_numpy(episode.positions)[None])[0]
        frame = 50 if measure == "full" else row["ai_frames_at_stop"] - 1
        right.append(labels[row["stimulus_seed"]][int(probs[frame].argmax())] == row["true_leader"])
    return sum(right) / len(right)


def test_two_seeds_give_each_seed_the_mean_and_the_t_interval(ai_env: Env, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    play_two(ai_env)
    other = synthetic_observer(tmp_path / "scalable_lstm.seed1.pt")
    monkeypatch.setattr(artifacts, "observer_seeds", lambda: {0: BUNDLED_ADVERSARY, 1: other})
    with ai_env.db.read() as session:
        answers, seeds = human_vs_ai_tables(session, ai_env.study, "k")
        labels = {st.seed: st.labels for st in session.query(Stimulus)}
    assert seeds.name == FILE
    scored = [r for r in answers.dicts() if r["phase"] == "scored"]
    assert len(scored) == 4  # two people, two scored trials each (a demo each left out)
    rows = {r["measure"]: r for r in seeds.dicts()}
    assert set(rows) == {"full", "at_stop"}
    models = {0: load_adversary("scalable_lstm"), 1: load_adversary(other)}
    differed = False
    for measure, row in rows.items():
        figures = [expected_accuracy(scored, models[s], labels, measure) for s in (0, 1)]
        differed |= figures[0] != figures[1]
        # The bundled seed's figure is the per-answer columns' (those stay seed 0's).
        column = "ai_correct_full" if measure == "full" else "ai_correct_at_stop"
        assert figures[0] == sum(bool(r[column]) for r in scored) / 4
        mean = sum(figures) / 2
        sd = abs(figures[0] - figures[1]) / math.sqrt(2)
        half = stats.t.ppf(0.975, 1) * sd / math.sqrt(2)
        assert row["condition"] == ALGORITHM and row["answers"] == 4 and row["stimuli"] == 2
        assert row["seeds"] == "0 1" and row["n_seeds"] == 2 and row["interval"] == "95% t over 2 seeds"
        assert row["ai_accuracy_by_seed"] == f"seed 0: {figures[0]:.4f}; seed 1: {figures[1]:.4f}"
        assert row["ai_accuracy_mean"] == pytest.approx(mean)
        assert row["ai_accuracy_sd"] == pytest.approx(sd)
        assert row["ai_accuracy_ci_low"] == pytest.approx(mean - half)
        assert row["ai_accuracy_ci_high"] == pytest.approx(mean + half)
        human = sum(bool(r["human_correct"]) for r in scored) / 4
        assert row["human_accuracy"] == human and row["human_minus_ai"] == pytest.approx(human - mean)
    assert differed, "the synthetic observer should disagree with the bundled one somewhere"
    # The figure gets the seed means as error bars (two more series of bars).
    bars = seed_estimates(seeds, [ALGORITHM], "full")
    assert bars is not None and bars[0].value == pytest.approx(rows["full"]["ai_accuracy_mean"])
    assert human_vs_ai_png(answers, [ALGORITHM], seeds)[:8] == b"\x89PNG\r\n\x1a\n"


def test_one_seed_is_its_figure_without_an_interval(ai_env: Env, monkeypatch: pytest.MonkeyPatch) -> None:
    play_two(ai_env)
    monkeypatch.setattr(artifacts, "observer_seeds", lambda: {0: BUNDLED_ADVERSARY})
    with ai_env.db.read() as session:
        answers, seeds = human_vs_ai_tables(session, ai_env.study, "k")
    scored = [r for r in answers.dicts() if r["phase"] == "scored"]
    for row in seeds.dicts():
        column = "ai_correct_full" if row["measure"] == "full" else "ai_correct_at_stop"
        figure = sum(bool(r[column]) for r in scored) / len(scored)
        assert row["n_seeds"] == 1 and row["seeds"] == "0" and row["interval"] == "1 seed"
        assert row["ai_accuracy_mean"] == figure and row["ai_accuracy_by_seed"] == f"seed 0: {figure:.4f}"
        assert row["ai_accuracy_sd"] is None and row["ai_accuracy_ci_low"] is None
        assert row["ai_accuracy_ci_high"] is None
    assert seed_estimates(seeds, [ALGORITHM], "full") is None


def test_the_committed_store_gives_the_bundled_observer() -> None:
    """Today's store: the bundled seed's observer is the bundled checkpoint itself (not a copy)."""
    seeds = artifacts.observer_seeds()
    assert seeds[0] == BUNDLED_ADVERSARY
    assert all(p.is_file() for p in seeds.values())


def test_the_monitor_serves_the_seeds_file(ai_env: Env, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The researcher page's download is the same table (built in the monitor's worker)."""
    import csv
    import io

    from app.researcher.snapshot import human_vs_ai_bytes
    from app.researcher.study_pages import FILES

    play_two(ai_env)
    assert FILE in FILES
    other = synthetic_observer(tmp_path / "scalable_lstm.seed1.pt")
    monkeypatch.setattr(artifacts, "observer_seeds", lambda: {0: BUNDLED_ADVERSARY, 1: other})
    body, media_type = human_vs_ai_bytes(ai_env.db.url, "k", ai_env.study.slug, FILE)
    assert media_type.startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(body.decode())))
    assert [r["measure"] for r in rows] == ["full", "at_stop"] and {r["seeds"] for r in rows} == {"0 1"}
    with ai_env.db.read() as session:
        expected = human_vs_ai_tables(session, ai_env.study, "k")[1].dicts()
    assert [float(r["ai_accuracy_mean"]) for r in rows] == pytest.approx([r["ai_accuracy_mean"] for r in expected])
    png, kind = human_vs_ai_bytes(ai_env.db.url, "k", ai_env.study.slug, "human-vs-ai.png")
    assert kind == "image/png" and png[:4] == b"\x89PNG"


def test_a_condition_without_scored_answers_gets_an_empty_row() -> None:
    from app.researcher.ai_seeds import seed_accuracy_table
    from app.researcher.human_vs_ai import COLUMNS
    from app.researcher.tables import Table

    table = seed_accuracy_table(Table("human-vs-ai.csv", list(COLUMNS)), ["naive"], {0: {}, 1: {}})
    rows = table.dicts()
    assert [r["condition"] for r in rows] == ["naive", "naive"]
    assert all(r["answers"] == 0 and r["ai_accuracy_mean"] is None and r["ai_accuracy_by_seed"] == ""
               for r in rows)
