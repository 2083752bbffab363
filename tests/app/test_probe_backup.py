"""A probe study's records travel with its backup: restored into another data folder (the first one
gone), `leaderid export` finds every record there, in trials.csv and human-vs-ai.csv."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from app.backup.create import backup
from app.backup.restore import restore
from app.cli import main
from app.settings import Settings, get_settings
from app.storage.migrate import upgrade
from tests.app.probe_env import open_person, probe_env, probe_set
from tests.app.test_probe_human_vs_ai import chase, synced


def test_probe_records_restore_with_the_study(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    stimuli = probe_set(tmp_path / "set")
    site = tmp_path / "site"
    data = site / "data"  # build_env's data folder, with the site's SQLite in it
    url = f"sqlite:///{data / 'leaderid.sqlite3'}"
    data.mkdir(parents=True)
    upgrade(url)
    with probe_env(site, url, stimuli) as env:
        synced(env, stimuli)
        person = open_person(env)
        for _ in range(2):
            trial = person.trial().json()["trial"]
            last = chase(person, trial, 0, 12)
            assert person.answer(trial["token"], trial["labels"][0]).status_code == 200
        secret = env.settings.secret()
    (data / "secrets.json").write_text('{"stimulus_seeds": {"test-study": 7}}')
    archive = Path(backup(Settings(_env_file=None, data_dir=data, study_files=[]), tmp_path / "b.tar.gz",
                          progress=False)["path"])
    shutil.rmtree(data)  # the site's folder is gone; only the archive is left
    elsewhere = tmp_path / "elsewhere" / "data"
    restore(Settings(_env_file=None, data_dir=elsewhere, study_files=[]), archive, progress=False)
    assert len(list((elsewhere / "probe" / "test-study").glob("*.npz"))) == 2
    monkeypatch.setenv("LEADERID_DATA_DIR", str(elsewhere))
    monkeypatch.delenv("DATABASE_URL", raising=False)
    monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
    get_settings.cache_clear()
    try:
        assert get_settings().secret() == secret
        out = tmp_path / "out"
        assert main(["export", "--study", "test-study", "--out", str(out)]) == 0
        with (out / "trials.csv").open() as f:
            rows = list(csv.DictReader(f))
        assert [r["mode"] for r in rows] == ["probe", "probe"]
        assert all(int(r["probe_steps"]) >= 11 and float(r["probe_path_length"]) > 0 for r in rows)
        assert int(rows[-1]["probe_steps"]) == last["step"]
        with (out / "human-vs-ai.csv").open() as f:
            ai = list(csv.DictReader(f))
        assert [int(r["ai_frames_at_stop"]) for r in ai] == [int(r["probe_steps"]) + 1 for r in rows]
    finally:
        get_settings.cache_clear()
