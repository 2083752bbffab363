"""Visual clutter (issue 18, item 2) in the study file: ``[video] clutter``, passed to the
stimulus build, checked against the set the study runs on, bad values refused with the key named."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from app.server import ensure_stimuli
from app.storage.db import Database
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import sync_study
from tests.app.study_env import definition_error, make_settings, write_study_file
from training.render.manifest import ManifestError


def clutter_file(path: Path, stimuli: Path, clutter: str, **overrides: object) -> Path:
    return write_study_file(path, stimuli, **overrides, extra=(
        f'\n[video]\nseconds = 1.0\nfps = 10\nsize = 64\nclutter = {clutter}\n'))


def _set_with(fake_set: Path, tmp_path: Path, clutter: str | None) -> Path:
    root = tmp_path / "set"
    shutil.copytree(fake_set, root)
    path = root / "manifest.json"
    data = json.loads(path.read_text())
    if clutter is None:
        data["video"].pop("clutter", None)
    else:
        data["video"]["clutter"] = clutter
    path.write_text(json.dumps(data))
    return root


def test_default_is_no_clutter(tmp_path: Path, fake_set: Path) -> None:
    definition = load_study_definition(write_study_file(tmp_path / "s.toml", fake_set))
    assert definition.video.clutter == "none"
    assert load_stimulus_set(fake_set).clutter == "none"  # a manifest without the key


@pytest.mark.parametrize("value", ['"lots"', '"None"', "2", "true"])
def test_bad_clutter_names_the_key(tmp_path: Path, fake_set: Path, value: str) -> None:
    path = clutter_file(tmp_path / "s.toml", fake_set, value)
    message = definition_error(path)
    assert "video.clutter" in message and "'none', 'medium' or 'high'" in message, message


def test_a_bad_clutter_in_a_manifest_is_refused(tmp_path: Path, fake_set: Path) -> None:
    with pytest.raises(ManifestError, match="video.clutter must be none, medium or high"):
        load_stimulus_set(_set_with(fake_set, tmp_path, "lots"))


def test_sync_refuses_a_set_rendered_with_other_clutter(tmp_path: Path, sqlite_url: str,
                                                        fake_set: Path) -> None:
    db = Database(sqlite_url)
    try:
        high = load_study_definition(clutter_file(tmp_path / "s.toml", fake_set, '"high"'))
        with db.write() as s, pytest.raises(ValueError) as caught:
            sync_study(s, high, load_stimulus_set(fake_set))
        assert "video.clutter = 'high'" in str(caught.value) and "clutter 'none'" in str(caught.value)
        root = _set_with(fake_set, tmp_path, "high")
        with db.write() as s:
            row = sync_study(s, high, load_stimulus_set(root))
            assert row.definition["definition"]["video"]["clutter"] == "high"
    finally:
        db.dispose()


def test_serve_builds_the_set_with_the_study_files_clutter(tmp_path: Path, sqlite_url: str) -> None:
    target = tmp_path / "built"
    path = clutter_file(tmp_path / "s.toml", target, '"medium"', demos="1", trials="1",
                        conditions='["scripted_pd", "random"]', seed="3")
    definition = load_study_definition(path)
    stimuli = ensure_stimuli(definition, make_settings(tmp_path, sqlite_url, path), progress=False)
    assert stimuli.clutter == "medium" and stimuli.manifest["video"]["size"] == 64
    assert len(stimuli.entries) == 4
