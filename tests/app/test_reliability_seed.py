"""The stimulus seed is secret: the default study names none, the site draws one once and keeps it
in the data folder (so rebuilding is reproducible for the researcher), and episode seeds beyond
32-bit signed integers are stored on PostgreSQL too."""

from __future__ import annotations

import json
import stat
import sys
import types
from pathlib import Path

import pytest
from sqlalchemy import select

from app.paths import DEFAULT_STUDY_FILE
from app.server import ensure_stimuli
from app.storage.db import Database
from app.storage.models import Stimulus
from app.study.definition import load_study_definition
from app.study.seeds import SECRETS_FILE, study_seed
from app.study.stimulus_set import load_stimulus_set
from app.study.store import sync_study
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.study_env import make_settings, write_study_file


def test_default_study_names_no_seed() -> None:
    assert load_study_definition(DEFAULT_STUDY_FILE).seed is None
    assert "\nseed =" not in DEFAULT_STUDY_FILE.read_text()


def test_seed_is_drawn_once_kept_private_and_reused(tmp_path: Path) -> None:
    first = study_seed(tmp_path, "who-leads")
    assert study_seed(tmp_path, "who-leads") == first
    other = study_seed(tmp_path, "another-study")
    assert other != first and 0 <= first < 2**63
    path = tmp_path / SECRETS_FILE
    assert json.loads(path.read_text()) == {"stimulus_seeds": {"who-leads": first,
                                                               "another-study": other}}
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert study_seed(tmp_path / "elsewhere", "who-leads") != first  # a new site, a new secret
    path.write_text("{broken")
    with pytest.raises(ValueError, match="not valid JSON"):
        study_seed(tmp_path, "who-leads")


def test_building_without_a_seed_uses_the_secret_one(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    calls: list[int] = []

    def build_stimulus_set(out_dir, algorithms, **kw):  # noqa: ANN001, ANN202
        calls.append(kw["seed"])
        return write_fake_stimulus_set(Path(out_dir), tuple(algorithms), demos=kw["demos"],
                                       trials=kw["trials"], seconds=kw["seconds"])

    monkeypatch.setitem(sys.modules, "training.render.stimuli",
                        types.SimpleNamespace(build_stimulus_set=build_stimulus_set))
    study_file = write_study_file(tmp_path / "s.toml", tmp_path)
    study_file.write_text(study_file.read_text().replace(f'stimuli = "{tmp_path}"\n', ""))
    settings = make_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite3'}", study_file)
    definition = load_study_definition(study_file)
    assert definition.seed is None
    ensure_stimuli(definition, settings, progress=False)
    assert calls == [study_seed(settings.data_dir, definition.name)]
    assert calls[0] != 0
    # With a seed in the study file the builder gets it (and serve warns that it is public).
    pinned = definition.model_copy(update={"seed": 5, "name": "pinned"})
    ensure_stimuli(pinned, settings, progress=False)
    assert calls[-1] == 5


def test_large_episode_seeds_are_stored(tmp_path: Path, db_url: str) -> None:
    root = tmp_path / "set"
    write_fake_stimulus_set(root, ("scripted_pd", "naive"), demos=1, trials=2, seed=4_000_000)
    definition = load_study_definition(write_study_file(tmp_path / "s.toml", root))
    db = Database(db_url)
    with db.write() as session:
        sync_study(session, definition, load_stimulus_set(root))
    with db.read() as session:
        seeds = session.scalars(select(Stimulus.seed)).all()
    db.dispose()
    assert min(seeds) > 2**31  # beyond PostgreSQL's INTEGER: the column is BIGINT
