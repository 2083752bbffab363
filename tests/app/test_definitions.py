"""Study definition files and the stimulus-set loader: good files load, bad ones say what is wrong."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from app.paths import DEFAULT_STUDY_FILE
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from tests.app.study_env import write_study_file
from training.render.manifest import ManifestError


def test_default_study_is_the_authors_protocol() -> None:
    study = load_study_definition(DEFAULT_STUDY_FILE)
    assert (study.demos, study.trials, study.n_agents, study.video.seconds) == (3, 50, 6, 5.0)
    assert study.conditions == "auto"
    assert (study.confidence.min, study.confidence.max, study.confidence.start) == (0, 100, 50)
    assert study.score.points(True, 5.0, 5.0) == 100
    assert any("differences did you observe" in q.question for q in study.questionnaire)


def test_relative_stimuli_path_is_relative_to_the_file(tmp_path: Path) -> None:
    path = write_study_file(tmp_path / "s.toml", Path("sets/mine"))
    assert load_study_definition(path).stimuli == tmp_path / "sets/mine"


@pytest.mark.parametrize(("override", "message"), [
    ({"name": '"Bad Name"'}, "name: String should match pattern"),
    ({"demos": "-1"}, "demos: Input should be greater than or equal to 0"),
    ({"conditions": "[]"}, "give at least one algorithm"),
    ({"conditions": '["a", "a"]'}, "listed twice"),
    ({"typo_key": "1"}, "typo_key: Extra inputs are not permitted"),
])
def test_bad_definitions_name_the_problem(tmp_path: Path, override: dict, message: str) -> None:
    path = write_study_file(tmp_path / "s.toml", tmp_path, **override)
    with pytest.raises(ValueError, match=message):
        load_study_definition(path)


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = ")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_study_definition(bad)
    with pytest.raises(FileNotFoundError):
        load_study_definition(tmp_path / "none.toml")


def _copy(fake_set: Path, tmp_path: Path) -> Path:
    target = tmp_path / "set"
    shutil.copytree(fake_set, target)
    return target


def _edit(root: Path, change) -> None:  # noqa: ANN001
    path = root / "manifest.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def test_stimulus_set_loads(fake_set: Path) -> None:
    stimuli = load_stimulus_set(fake_set)
    assert stimuli.algorithms == ("scripted_pd", "naive") and stimuli.seconds == 2.0
    assert [e.role for e in stimuli.of("naive", "demo")] == ["demo"]
    assert [e.index for e in stimuli.of("naive", "trial")] == [0, 1]


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: d.update(format="other"), "not a leaderid-stimuli manifest"),
    (lambda d: d.update(schema_version=7), "schema_version 7"),
    (lambda d: d["stimuli"][0].update(leader_label=99), "leader_label is not one of its labels"),
    (lambda d: d["stimuli"][0]["files"].update(question={"webm": "0123456789abcdef.webm",
                                                          "mp4": "0123456789abcdef.mp4"}),
     "2 of 30 media files missing"),
    (lambda d: d["stimuli"][0]["files"]["question"].update(webm="0123456789abcdef.webm"), "share one token"),
    (lambda d: d["stimuli"][0]["files"].update(poster="../x.png"), "is not <16 hex>"),
    (lambda d: d["stimuli"].pop(), "manifest says"),
])
def test_broken_stimulus_sets_are_refused(fake_set: Path, tmp_path: Path, change, message: str) -> None:  # noqa: ANN001
    root = _copy(fake_set, tmp_path)
    _edit(root, change)
    with pytest.raises(ManifestError, match=message):
        load_stimulus_set(root)


def test_a_manifest_from_before_catch_stimuli_still_loads(fake_set: Path, tmp_path: Path) -> None:
    root = _copy(fake_set, tmp_path)
    _edit(root, lambda d: d.pop("catch"))
    assert load_stimulus_set(root).catch == [] and len(load_stimulus_set(root).entries) == 6


def test_missing_manifest(tmp_path: Path) -> None:
    with pytest.raises(ManifestError, match="manifest.json: no stimulus manifest there"):
        load_stimulus_set(tmp_path)


def test_consent_text_reads_as_paragraphs_not_as_the_files_wrapping() -> None:
    """A blank line ends a paragraph; a single line break (the TOML's wrapping) is a space."""
    from app.study.definition import Consent

    consent = Consent(version="1", text="\nFirst line wrapped\n  here.\n\n \t\nSecond <b>one</b>.\n\n\n")
    assert consent.paragraphs == ["First line wrapped here.", "Second <b>one</b>."]
    default = load_study_definition(DEFAULT_STUDY_FILE).consent
    assert len(default.paragraphs) > 3 and not any("\n" in p for p in default.paragraphs)
    assert any("moving together and, for each one" in p for p in default.paragraphs)


def test_replace_excluded_needs_an_exclusion_rule(tmp_path: Path) -> None:
    path = write_study_file(tmp_path / "s.toml", tmp_path)
    text = path.read_text()
    assert "participants_per_condition = 3" in text and "catch_trials" not in text
    path.write_text(text.replace("participants_per_condition = 3",
                                 "participants_per_condition = 3\nreplace_excluded = true"))
    with pytest.raises(ValueError, match="replace_excluded = true needs an exclusion rule"):
        load_study_definition(path)
