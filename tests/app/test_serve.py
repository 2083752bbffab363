"""``leaderid serve``: migrate, build a missing stimulus set, sync the studies, print the links."""

from __future__ import annotations

import re
import sys
import types
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from app.server import links, prepare
from app.storage.models import Condition, Stimulus, Study
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.live_server import ServeProcess, serve_environ
from tests.app.study_env import make_settings, write_study_file


def test_prepare_builds_missing_set_from_bundled_controllers(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    calls = []

    def build_stimulus_set(out_dir, algorithms, **kw):  # noqa: ANN001, ANN202
        calls.append((Path(out_dir), list(algorithms), kw))
        return write_fake_stimulus_set(Path(out_dir), tuple(algorithms), demos=kw["demos"],
                                       trials=kw["trials"], seconds=kw["seconds"],
                                       formats=kw["formats"])

    monkeypatch.setitem(sys.modules, "training.render.stimuli",
                        types.SimpleNamespace(build_stimulus_set=build_stimulus_set))
    import training.controllers

    monkeypatch.setattr(training.controllers, "available_controllers",
                        lambda: ["random", "scripted_pd", "ours", "cotrained"])
    study_file = write_study_file(tmp_path / "s.toml", tmp_path, conditions='"auto"')
    text = study_file.read_text().replace(f'stimuli = "{tmp_path}"\n', "")
    study_file.write_text(text + '\n[video]\nseconds = 2.0\nfps = 10\nsize = 64\n')
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    settings = make_settings(tmp_path, url, study_file)
    db, definitions = prepare(settings, progress=False)
    assert len(calls) == 1
    out_dir, algorithms, kw = calls[0]
    assert out_dir == settings.stimuli_dir() / "test-study"
    assert algorithms == ["scripted_pd", "ours"]  # the authors' algorithms that are there
    assert (kw["demos"], kw["trials"], kw["n_agents"], kw["seconds"], kw["fps"], kw["size"]) == (
        1, 2, 6, 2.0, 10, 64)
    assert kw["formats"] == ("mp4",)  # WebM only when a study asks for it
    with db.read() as s:
        study = s.scalars(select(Study)).one()
        assert [c.algorithm for c in s.scalars(select(Condition).order_by(Condition.position))] == [
            "scripted_pd", "ours"]
        assert len(s.scalars(select(Stimulus)).all()) == 6
        assert study.definition["resolved"]["seconds"] == 2.0
    # A second start finds the set and the study, and changes nothing.
    db.dispose()
    db, _ = prepare(settings, progress=False)
    assert len(calls) == 1
    db.dispose()
    found = links("http://localhost:8000", definitions[0])
    assert found["participant"] == "http://localhost:8000/study/test-study"
    assert all(k in found["mturk"] for k in ("assignmentId=", "hitId=", "workerId=", "turkSubmitTo="))
    assert found["prolific_study_url"] == (
        "http://localhost:8000/study/test-study?PROLIFIC_PID={{%PROLIFIC_PID%}}"
        "&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}")


def test_changed_design_after_participants_is_refused(tmp_path: Path, fake_set: Path) -> None:
    from app.participant.journey import start_direct
    from app.storage.db import Database
    from app.storage.migrate import upgrade
    from app.storage.models import utcnow
    from app.study.definition import load_study_definition
    from app.study.stimulus_set import load_stimulus_set
    from app.study.store import StudyContext, sync_study

    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    upgrade(url)
    db = Database(url)
    definition = load_study_definition(write_study_file(tmp_path / "a.toml", fake_set))
    with db.write() as s:
        study = StudyContext.from_row(sync_study(s, definition, load_stimulus_set(fake_set)))
        start_direct(s, study, utcnow())
    changed = load_study_definition(write_study_file(tmp_path / "b.toml", fake_set,
                                                     conditions='["naive"]'))
    with db.write() as s, pytest.raises(ValueError, match="already has 1 participants"):
        sync_study(s, changed, load_stimulus_set(fake_set))
    db.dispose()


@pytest.mark.slow
def test_leaderid_serve_command(tmp_path: Path, fake_set: Path) -> None:
    study_file = write_study_file(tmp_path / "s.toml", fake_set)
    served = ServeProcess(tmp_path, ["--study", str(study_file)], serve_environ(
        tmp_path / "data", LEADERID_ENV="development"))
    try:
        served.start(timeout_s=60)
        output, port = served.output(), served.port
        assert f"participant link : http://127.0.0.1:{port}/study/test-study" in output, output
        assert f"Researcher page  : http://127.0.0.1:{port}/researcher" in output
        token = (tmp_path / "data" / "researcher_token").read_text().strip()
        assert f"sign in with the development token {token}" in output
        # The URL to give Prolific has its placeholders; the test link is labelled as one.
        assert (f"give Prolific this one; it fills in each {{{{%…%}}}}):\n                     "
                f"http://127.0.0.1:{port}/study/test-study?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}"
                f"&STUDY_ID={{{{%STUDY_ID%}}}}&SESSION_ID={{{{%SESSION_ID%}}}}\n") in output
        assert "(a test link with made-up ids: open it yourself; never give it to Prolific)" in output
        mturk = re.search(r"MTurk test link  : (\S+)", output).group(1)
        response = httpx.get(mturk, follow_redirects=True, timeout=5)
        assert response.status_code == 200 and "Consent to take part" in response.text
        assert (tmp_path / "data" / "leaderid.sqlite3").is_file()
    finally:
        served.stop(timeout_s=10)


def test_formats_follow_the_study(tmp_path: Path, monkeypatch) -> None:  # noqa: ANN001
    """The default study builds MP4 only (the first start renders half the files); a study that
    asks for WebM gets both, and participants are sent what was built."""
    from app.paths import DEFAULT_STUDY_FILE
    from app.study.definition import load_study_definition

    assert load_study_definition(DEFAULT_STUDY_FILE).video.formats == ("mp4",)
    built = []

    def build_stimulus_set(out_dir, algorithms, **kw):  # noqa: ANN001, ANN202
        built.append(kw["formats"])
        return write_fake_stimulus_set(Path(out_dir), tuple(algorithms), demos=kw["demos"],
                                       trials=kw["trials"], seconds=kw["seconds"],
                                       formats=kw["formats"])

    monkeypatch.setitem(sys.modules, "training.render.stimuli",
                        types.SimpleNamespace(build_stimulus_set=build_stimulus_set))
    study_file = write_study_file(tmp_path / "s.toml", tmp_path, conditions='["scripted_pd"]')
    text = study_file.read_text().replace(f'stimuli = "{tmp_path}"\n', "")
    study_file.write_text(text + '\n[video]\nseconds = 2.0\nformats = ["webm", "mp4"]\n')
    settings = make_settings(tmp_path, f"sqlite:///{tmp_path / 'db.sqlite3'}", study_file)
    db, _ = prepare(settings, progress=False)
    with db.read() as s:
        assert {tuple(st.formats) for st in s.scalars(select(Stimulus))} == {("webm", "mp4")}
    db.dispose()
    assert built == [("webm", "mp4")]
