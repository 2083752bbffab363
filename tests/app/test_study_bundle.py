"""``leaderid export --bundle``: one archive with the data, the design, the hash of every file the
participants were served, the code version and the bundled metrics; wrong arguments get a message."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shutil
import subprocess
import tarfile
import zipfile
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.cli import main
from app.paths import PROJECT_DIR
from app.researcher.exports import collect
from app.researcher.tables import table_csv
from app.settings import get_settings
from app.storage.models import Condition, Stimulus, Trial, utcnow
from app.study.stimulus_set import load_stimulus_set
from tests.app.flow import Person
from tests.app.research_env import roomy
from tests.app.study_env import Env

METRICS = PROJECT_DIR / "training" / "bundled" / "metrics.json"
CSVS = {"trials.csv", "participants.csv", "summary.csv", "condition-tests.csv",
        "stimulus-files.csv", "data-dictionary.csv"}
OTHERS = {"stimulus-manifest.json", "study-definition.json", "study-file/study.toml",
          "version.json", "metrics.json", "README.txt", "bundle.json"}


@pytest.fixture
def bundle_env(tmp_path: Path, sqlite_url: str, fake_set: Path,
               monkeypatch: pytest.MonkeyPatch) -> Iterator[Env]:
    """A small played study on its own copy of the stimulus set, and the command's settings."""
    stimuli = tmp_path / "stimuli"
    shutil.copytree(fake_set, stimuli)
    with roomy(tmp_path, sqlite_url, stimuli) as env:
        for _ in range(3):
            p = Person(env.client.app)
            p.begin()
            p.play_all()
            assert p.questionnaire().status_code == 303
        busy = Person(env.client.app)
        busy.begin()
        busy.trial()  # one video issued, not answered
        monkeypatch.setenv("LEADERID_DATA_DIR", str(env.settings.data_dir))
        monkeypatch.setenv("DATABASE_URL", env.db.url)
        monkeypatch.setenv("LEADERID_SECRET_KEY", "test-secret-key")
        monkeypatch.setenv("LEADERID_STUDY_FILES", json.dumps([str(tmp_path / "study.toml")]))
        get_settings.cache_clear()
        try:
            yield env
        finally:
            get_settings.cache_clear()


def members(path: Path) -> dict[str, bytes]:
    """Archive member name (without the top folder) -> bytes; checks the one top folder."""
    if path.suffix == ".zip":
        with zipfile.ZipFile(path) as archive:
            found = {name: archive.read(name) for name in archive.namelist()}
    else:
        with tarfile.open(path, "r:gz") as archive:
            found = {m.name: archive.extractfile(m).read() for m in archive.getmembers() if m.isfile()}
    assert {name.split("/", 1)[0] for name in found} == {"test-study-bundle"}
    return {name.split("/", 1)[1]: data for name, data in found.items()}


def rows(data: bytes) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(data.decode("utf-8"))))


def served_files(env: Env) -> dict[tuple[str, str], dict]:
    """(file name) -> what the stimulus set's manifest says of it, for the study's stimuli;
    with the participants each stimulus was issued to, from the database."""
    entries = {e.key: e for e in load_stimulus_set(env.tmp / "stimuli").entries}
    with env.db.read() as session:
        stimuli = session.execute(select(Stimulus.id, Stimulus.stimulus_key, Condition.algorithm)
                                  .join(Condition, Stimulus.condition_id == Condition.id)).all()
        issued = dict(session.execute(
            select(Trial.stimulus_id, func.count(func.distinct(Trial.participant_id)))
            .where(Trial.issued_at.is_not(None)).group_by(Trial.stimulus_id)).all())
    found = {}
    for sid, key, algorithm in stimuli:
        e = entries[key]
        names = [*((n, "question") for n in e.question.values()),
                 *((n, "review") for n in e.review.values()), (e.poster, "poster")]
        for name, kind in names:
            found[name] = {"stimulus_id": key, "condition": algorithm, "kind": kind,
                           "issued": issued.get(sid, 0)}
    return found


@pytest.mark.parametrize("name", ["study.zip", "study.tar.gz"])
def test_bundle_holds_everything_with_true_hashes(bundle_env: Env, tmp_path: Path, name: str,
                                                  capsys: pytest.CaptureFixture) -> None:
    archive = tmp_path / "out" / name
    plots = [] if name.endswith(".zip") else ["--no-plots"]
    assert main(["export", "--study", "test-study", "--bundle", str(archive), "--no-ai", *plots]) == 0
    assert f"wrote {archive}" in capsys.readouterr().out
    got = members(archive)
    figures = {"human-study.png"} if not plots else set()
    assert set(got) == CSVS | OTHERS | figures

    # bundle.json: every other member's size and SHA-256.
    index = json.loads(got["bundle.json"])
    assert index["study"] == "test-study" and index["format"] == "leaderid-study-bundle"
    assert set(index["members"]) == set(got) - {"bundle.json"}
    for member, facts in index["members"].items():
        assert facts == {"bytes": len(got[member]), "sha256": hashlib.sha256(got[member]).hexdigest()}

    # Every file of the study's stimuli, hashed from the media folder itself.
    media = bundle_env.tmp / "stimuli" / "media"
    listed = rows(got["stimulus-files.csv"])
    expected = served_files(bundle_env)
    assert {r["file"] for r in listed} == set(expected)
    assert len(listed) == len(expected) == 2 * 3 * 5  # conditions x stimuli x (2+2 videos, poster)
    for r in listed:
        path = media / r["file"]
        assert r["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert int(r["bytes"]) == path.stat().st_size
        facts = expected[r["file"]]
        assert (r["stimulus_id"], r["condition"], r["kind"]) == (
            facts["stimulus_id"], facts["condition"], facts["kind"])
        assert int(r["participants_issued"]) == facts["issued"]
    assert sum(int(r["participants_issued"]) for r in listed if r["kind"] == "poster") == 3 * 3 + 1

    # What each participant saw: every answer's stimulus is in the list.
    trials = rows(got["trials.csv"])
    assert len(trials) == 3 * 3 and {t["stimulus_id"] for t in trials} <= {r["stimulus_id"] for r in listed}
    with bundle_env.db.read() as session:
        export = collect(session, bundle_env.study, "test-secret-key", utcnow())
    assert got["trials.csv"].decode() == table_csv(export.trials)
    assert got["summary.csv"].decode() == table_csv(export.summary)

    # The data dictionary covers every column of every CSV, stimulus-files.csv included.
    covered = {(r["file"], r["column"]) for r in rows(got["data-dictionary.csv"])}
    for member in CSVS:
        header = next(csv.reader(io.StringIO(got[member].decode())))
        assert {(member, c) for c in header} <= covered, member

    # The design, the stimulus manifest, the code and the bundled metrics, byte for byte.
    assert got["stimulus-manifest.json"] == (bundle_env.tmp / "stimuli" / "manifest.json").read_bytes()
    assert got["study-file/study.toml"] == (bundle_env.tmp / "study.toml").read_bytes()
    design = json.loads(got["study-definition.json"])
    assert design["definition"] == bundle_env.definition.model_dump(mode="json")
    assert design["conditions"] == ["scripted_pd", "naive"]
    assert "as the database stored it" in design["study_file_note"]
    assert got["metrics.json"] == METRICS.read_bytes()
    version = json.loads(got["version.json"])
    assert version["version"] == metadata.version("leaderid")
    head = subprocess.run(["git", "-C", str(PROJECT_DIR), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    assert version["git_commit"] == head and isinstance(version["git_uncommitted_changes"], bool)
    assert head in got["README.txt"].decode()


def test_wrong_arguments_say_what_to_do(bundle_env: Env, tmp_path: Path,
                                        capsys: pytest.CaptureFixture) -> None:
    def refused(*args: str) -> str:
        assert main(["export", "--study", "test-study", "--no-ai", "--no-plots", *args]) == 2
        captured = capsys.readouterr()
        assert "Traceback" not in captured.err
        return captured.err

    assert "must end in .zip, .tar.gz or .tgz" in refused("--bundle", str(tmp_path / "study.rar"))
    assert "must end in .zip" in refused("--bundle", str(tmp_path / ".zip"))
    folder = tmp_path / "folder.zip"
    folder.mkdir()
    assert "is a folder" in refused("--bundle", str(folder))
    assert "--out DIR" in refused()
    assert "goes with --bundle" in refused("--out", str(tmp_path / "o"), "--study-file", "x.toml")
    other = tmp_path / "other.toml"
    other.write_text((tmp_path / "study.toml").read_text().replace('name = "test-study"',
                                                                    'name = "other-study"'))
    assert "defines the study 'other-study'" in refused("--bundle", str(tmp_path / "b.zip"),
                                                        "--study-file", str(other))
    assert "no study definition at" in refused("--bundle", str(tmp_path / "b.zip"),
                                               "--study-file", str(tmp_path / "none.toml"))
    assert main(["export", "--study", "missing", "--bundle", str(tmp_path / "b.zip")]) == 2
    assert "no study 'missing'" in capsys.readouterr().err
    # A served file gone from the media folder: no bundle (and nothing half-written) left behind.
    media = bundle_env.tmp / "stimuli" / "media"
    victim = sorted(media.glob("*.mp4"))[0]
    victim.rename(victim.with_suffix(".gone"))
    err = refused("--bundle", str(tmp_path / "b.zip"))
    assert "missing" in err and victim.name in err and "Restore the stimulus set" in err
    assert not (tmp_path / "b.zip").exists() and not list(tmp_path.glob(".bundle-*"))
    # --out and --bundle together write both.
    victim.with_suffix(".gone").rename(victim)
    assert main(["export", "--study", "test-study", "--no-ai", "--no-plots", "--out",
                 str(tmp_path / "files"), "--bundle", str(tmp_path / "b.tgz")]) == 0
    assert (tmp_path / "files" / "trials.csv").read_bytes() == \
        members(tmp_path / "b.tgz")["trials.csv"]
