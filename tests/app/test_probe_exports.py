"""Probe trials in the exports: trials.csv's mode and probe columns from each trial's record, the
researcher-only .npz download, and a mixed design (mode as a factor) synced and named."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from app.researcher.bundle import probe_record_files, read_stimulus_files, write_bundle
from app.researcher.exports import collect
from app.researcher.records import manifest_path_of
from app.storage.models import utcnow
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from tests.app.probe_env import open_person, play_probe, probe_env, probe_set
from tests.app.researcher_client import signed_in
from tests.app.study_env import build_env


@pytest.fixture(scope="module")
def stimuli(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return probe_set(tmp_path_factory.mktemp("probe-exports") / "set")


def test_trials_csv_has_the_probe_columns_and_the_record_downloads(tmp_path: Path, sqlite_url: str,
                                                                  stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        with env.db.write() as s:  # as `leaderid serve` syncs: with the data folder
            study = StudyContext.from_row(sync_study(s, env.definition, load_stimulus_set(stimuli),
                                                     env.settings.data_dir))
        env.client.app.state.site.registry.forget()
        person = open_person(env)
        trial = person.trial().json()["trial"]
        _, _, last = play_probe(person, trial, [(0.0, -0.7)], stop_after=6)
        assert person.answer(trial["token"], trial["labels"][0]).status_code == 200
        with env.db.read() as s:
            rows = collect(s, study, env.settings.secret(), utcnow()).trials.dicts()
        (row,) = rows
        assert row["mode"] == "probe" and row["probe_steps"] == last["step"]
        assert row["probe_path_length"] > 0.05 and row["probe_pauses"] == 0
        assert row["probe_contacts"] is not None and row["probe_touched"] is not None
        url = row["probe_record"]
        assert person.client.get(url, follow_redirects=False).status_code in (303, 401, 403)
        researcher = signed_in(env.client.app)
        got = researcher.get(url)
        assert got.status_code == 200
        with np.load(io.BytesIO(got.content)) as data:
            assert data["positions"].shape == (last["step"] + 1, 6, 2)
            assert data["targets"].shape == (last["step"], 2)
            assert int(data["leader_label"]) == row["true_leader"]
        assert researcher.get(url.replace(".npz", "9.npz")).status_code == 404
        stats = researcher.get("/researcher/probe/stats").json()
        assert stats["ticks"] >= last["step"] and stats["frames"] >= 1
        assert person.client.get("/researcher/probe/stats", follow_redirects=False).status_code != 200
        # The study bundle carries the record, named as trials.csv names the trial.
        with env.db.read() as s:
            export = collect(s, study, env.settings.secret(), utcnow())
            made = write_bundle(tmp_path / "bundle.zip", export, read_stimulus_files(s, study),
                                manifest_path=manifest_path_of(s, study),
                                records=probe_record_files(s, study, env.settings.secret()))
        member = f"test-study-bundle/probe/{row['participant_id']}-{row['trial_index']}.npz"
        assert member in made.members
        with zipfile.ZipFile(made.path) as archive:
            carried = archive.read(member)
            index = json.loads(archive.read("test-study-bundle/bundle.json"))
        assert carried == got.content
        assert index["members"][member.split("/", 1)[1]]["sha256"] == hashlib.sha256(carried).hexdigest()


def test_mode_as_a_factor_crosses_watch_and_probe(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    env = build_env(tmp_path, sqlite_url, stimuli, extra='\n[factors]\nmode = ["watch", "probe"]\n')
    try:
        names = [name for _, name in env.study.conditions]
        assert names == ["scripted_pd/watch", "scripted_pd/probe", "naive/watch", "naive/probe"]
        assert [s.mode for s in env.study.specs] == ["watch", "probe", "watch", "probe"]
        assert env.study.specs[1].video.name == "scripted_pd"
    finally:
        env.db.dispose()


def test_probe_studies_refuse_clutter_and_catch_trials(tmp_path: Path, stimuli: Path) -> None:
    from tests.app.study_env import write_study_file

    for extra, top, word in (('\n[video]\nclutter = "high"\n', {}, "clutter"),
                             ("", {"catch_trials": 1}, "catch_trials")):
        path = write_study_file(tmp_path / "s.toml", stimuli, extra=extra, mode='"probe"', **top)
        with pytest.raises(ValueError, match=word):
            load_study_definition(path)
