"""The study bundle: one archive that lets a reader check what each participant saw and the analysis used.

``leaderid export --bundle ARCHIVE`` writes it as a .zip, .tar.gz or .tgz.

Members, under one folder ``<study>-bundle/``:

- the export's CSV files (``trials.csv``, ``participants.csv``, ``summary.csv``,
  ``condition-tests.csv``, ``human-vs-ai.csv`` when computed), its figures unless ``--no-plots``;
- ``stimulus-files.csv``: every video and poster file of the study's stimuli (question and review
  videos in every served format, the poster), each with its size and SHA-256 and how many
  participants were issued the stimulus; ``trials.csv``'s ``stimulus_id`` joins to it;
- ``data-dictionary.csv``: every column of every CSV above, ``stimulus-files.csv`` included;
- ``stimulus-manifest.json``: the stimulus set's own manifest (episode seeds, leaders, goals);
- ``study-definition.json``: the definition the site stored for the study (what it ran), and
  ``study-file/<name>``: the study file among the settings' study files that defines it, if any;
- ``version.json``: the git commit of the code (and whether the tree had uncommitted changes), the
  package's version, Python's and the main libraries';
- ``metrics.json``: the bundled training artifacts' metrics (``training/bundled/metrics.json``);
- ``probe/<participant_id>-<trial_index>.npz``: a probe study's records (``app.probe.storage``),
  one per answered probe trial, named as ``trials.csv`` names the trial;
- ``bundle.json``: every other member's size and SHA-256; ``README.txt``: how to check.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
import shutil
import subprocess
import tarfile
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.paths import PROJECT_DIR
from app.researcher.results import StudyExport
from app.researcher.tables import Column, Table, data_dictionary, table_csv
from app.storage.models import Condition, Stimulus, Trial
from app.study.definition import load_study_definition
from app.study.store import StudyContext

__all__ = ["ARCHIVE_SUFFIXES", "BUNDLE_INDEX", "Bundle", "StimulusFile", "archive_kind",
           "code_version", "file_sha256", "probe_record_files", "read_stimulus_files",
           "stimulus_files_table", "write_bundle"]

ARCHIVE_SUFFIXES = {".zip": "zip", ".tar.gz": "tar.gz", ".tgz": "tar.gz"}
BUNDLE_INDEX = "bundle.json"
LIBRARIES = ("numpy", "scipy", "statsmodels", "torch", "sqlalchemy", "fastapi", "imageio")

STIMULUS_FILE_COLUMNS = [
    Column("condition", "string", "", "The algorithm whose video it is."),
    Column("stimulus_id", "string", "", "Id of the stimulus in the stimulus set's manifest "
           "(trials.csv's stimulus_id)."),
    Column("role", "string", "", "'demo' (practice) or 'trial' (scored)."),
    Column("index", "integer", "", "Number of the stimulus within its condition and role (0-based, "
           "the manifest's index)."),
    Column("stimulus_seed", "integer", "", "Seed of the stimulus's episode (trials.csv's stimulus_seed)."),
    Column("kind", "string", "", "question (the video participants answered, one colour, numbered), "
           "review (shown after the answer: the leader coloured, the goal) or poster (the still shown "
           "before the question video plays)."),
    Column("format", "string", "", "mp4, webm or png."),
    Column("file", "string", "", "The file's name in the stimulus set's media folder (participants' "
           "browsers saw it under an alias of their own; the bytes are the same)."),
    Column("bytes", "integer", "bytes", "Size of the file."),
    Column("sha256", "string", "", "SHA-256 of the file's bytes (hex): compare with "
           "`sha256sum FILE` of a copy of the video."),
    Column("participants_issued", "integer", "participants", "Participants the stimulus was issued to "
           "(their trial was shown; withdrawn participants' trials are deleted)."),
]


@dataclass(frozen=True)
class StimulusFile:
    condition: str
    stimulus_id: str
    role: str
    index: int
    seed: int | None
    kind: str
    format: str
    path: Path
    participants_issued: int


@dataclass(frozen=True)
class Bundle:
    path: Path
    members: list[str]   # archive names, in order


def archive_kind(path: str | Path) -> str:
    """``zip`` or ``tar.gz`` from the archive's name; a ValueError that says what is accepted."""
    name = Path(path).name.lower()
    for suffix, kind in ARCHIVE_SUFFIXES.items():
        if name.endswith(suffix) and len(name) > len(suffix):
            return kind
    raise ValueError(f"--bundle {str(path)!r}: the archive's name must end in .zip, .tar.gz or .tgz "
                     f"(e.g. --bundle {Path(str(path)).stem or 'study'}-bundle.zip)")


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_stimulus_files(session: Session, study: StudyContext) -> list[StimulusFile]:
    """Every file of the study's stimuli, in condition, role and index order."""
    issued = dict(session.execute(
        select(Trial.stimulus_id, func.count(func.distinct(Trial.participant_id)))
        .where(Trial.issued_at.is_not(None)).group_by(Trial.stimulus_id)).all())
    rows = session.execute(
        select(Stimulus, Condition.algorithm).join(Condition, Stimulus.condition_id == Condition.id)
        .where(Stimulus.study_id == study.id)
        .order_by(Condition.position, Stimulus.role, Stimulus.index)).all()
    found = []
    for stimulus, algorithm in rows:
        parts = [("question", stimulus.question_token, fmt) for fmt in stimulus.formats]
        parts += [("review", stimulus.review_token, fmt) for fmt in stimulus.formats]
        parts.append(("poster", stimulus.poster_token, "png"))
        for kind, token, fmt in parts:
            found.append(StimulusFile(
                condition=algorithm, stimulus_id=stimulus.stimulus_key, role=stimulus.role,
                index=stimulus.index, seed=stimulus.seed, kind=kind, format=fmt,
                path=study.media_dir / f"{token}.{fmt}",
                participants_issued=int(issued.get(stimulus.id, 0))))
    return found


def probe_record_files(session: Session, study: StudyContext, secret: str) -> dict[str, Path]:
    """``{"<participant_id>-<trial_index>.npz": record}`` of every answered probe trial whose
    record is on disk (the participant by the exports' pseudonym)."""
    from app.probe.storage import study_record
    from app.researcher.records import answer_rows
    from app.security import pseudonym

    if study.probe_dir is None:
        return {}
    found = {}
    for a in answer_rows(session, study):
        spec = study.spec_named(a.algorithm)
        path = study_record(study.probe_dir, a.trial_token)
        if spec is not None and spec.mode == "probe" and path.is_file():
            found[f"{pseudonym(secret, a.public_id)}-{a.trial_position + 1}.npz"] = path
    return found


def stimulus_files_table(files: Sequence[StimulusFile]) -> Table:
    """``stimulus-files.csv``, hashing every file; a missing one is a ValueError naming it."""
    missing = [f for f in files if not f.path.is_file()]
    if missing:
        shown = ", ".join(str(f.path) for f in missing[:3])
        raise ValueError(f"{len(missing)} stimulus file(s) the participants were served are missing "
                         f"(e.g. {shown}); the bundle must hash every one. Restore the stimulus "
                         f"set (`leaderid serve` rebuilds it from the study's seed in the same "
                         f"data folder) and run the command again")
    table = Table("stimulus-files.csv", list(STIMULUS_FILE_COLUMNS))
    for f in files:
        table.rows.append([f.condition, f.stimulus_id, f.role, f.index, f.seed, f.kind, f.format,
                           f.path.name, f.path.stat().st_size, file_sha256(f.path),
                           f.participants_issued])
    return table


def _git(*args: str) -> str | None:
    if not (PROJECT_DIR / ".git").exists():
        return None
    try:
        done = subprocess.run(["git", "-C", str(PROJECT_DIR), *args], capture_output=True,
                              text=True, timeout=20, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _version_of(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def code_version() -> dict[str, Any]:
    """The code that made the bundle: git commit (None outside a git checkout), package versions."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {
        "package": "leaderid", "version": _version_of("leaderid"),
        "git_commit": commit,
        "git_uncommitted_changes": None if status is None else bool(status),
        "git_note": ("" if commit else "not a git checkout (an installed package): the version "
                     "above names the code"),
        "python": platform.python_version(),
        "libraries": {name: _version_of(name) for name in LIBRARIES},
    }


def _study_file(study: StudyContext, candidates: Sequence[Path]) -> tuple[Path | None, str]:
    """The study file among ``candidates`` that defines ``study`` (and whether it still matches)."""
    stored = study.definition.model_dump(mode="json")
    for path in candidates:
        try:
            definition = load_study_definition(path)
        except (ValueError, FileNotFoundError):
            continue
        if definition.name == study.slug:
            same = definition.model_dump(mode="json") == stored
            return path, ("the file defines the study as the database stored it" if same else
                          "the file has changed since the site stored the study: "
                          "study-definition.json is what participants were run with")
    return None, ("no study file of the settings (LEADERID_STUDY_FILES) defines this study; "
                  "study-definition.json is the definition the site stored")


def _bundled_metrics() -> Path:
    from app.study.artifacts import bundled_metrics_file

    path = bundled_metrics_file()
    if not path.is_file():
        raise ValueError(f"the bundled artifacts' metrics file {path} is missing; reinstall "
                         f"leaderid (it ships with the package) or run `leaderid bundle RUN_DIR`")
    return path


README = """\
Study bundle of {slug!r}, made {created} by `leaderid export --bundle` (leaderid {version}, git
commit {commit}).

What each participant saw: trials.csv has one row per answer with the participant's pseudonym,
the stimulus_id and its seed; stimulus-files.csv lists, for every stimulus, the files served
(question and review videos, poster) with their SHA-256. To check a copy of a video:
`sha256sum FILE` and compare with the row of its file name. stimulus-manifest.json is the
stimulus set's manifest (leaders, goals, episode seeds): `leaderid episodes --controller
CONDITION --episodes 1 --goal-at-top --seed SEED` rolls an episode out again.
study-definition.json is the design the site ran; version.json the code; metrics.json the
bundled training artifacts' evaluation. data-dictionary.csv explains every column.
bundle.json lists every member's SHA-256. A probe trial's record (every step's robots and
probe, the probe's targets, the team's actions) is probe/<participant_id>-<trial_index>.npz.

This bundle holds the true leaders and the stimulus seeds: share it only once the study is closed.
"""


def write_bundle(archive: str | Path, export: StudyExport, files: Sequence[StimulusFile], *,
                 manifest_path: Path, study_files: Sequence[Path] = (),
                 extra: Sequence[Table] = (), figures: dict[str, bytes] | None = None,
                 records: dict[str, Path] | None = None) -> Bundle:
    """Write the bundle of ``export`` to ``archive`` (replaced atomically if it exists);
    ``records``: the probe trials' records by member name (``probe_record_files``)."""
    archive = Path(archive)
    kind = archive_kind(archive)
    if archive.is_dir():
        raise ValueError(f"--bundle {str(archive)!r} is a folder; give the archive's file name, "
                         f"e.g. {archive / (export.study.slug + '-bundle.zip')}")
    if not manifest_path.is_file():
        raise ValueError(f"the stimulus manifest {manifest_path} the study was built from is "
                         f"missing; restore the stimulus set and run the command again")
    stimuli = stimulus_files_table(files)
    tables = [*export.tables(), *extra, stimuli]
    version = code_version()
    study = export.study
    study_file, study_file_note = _study_file(study, study_files)
    metrics = _bundled_metrics()
    # The CSV files go through a scratch folder one at a time and are copied into the archive
    # from there, so the bundle of a large study never holds every file in memory at once.
    archive.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=".bundle-files-", dir=archive.parent))
    try:
        members: dict[str, bytes | Path] = {}
        for table in [*tables, data_dictionary(tables)]:
            path = scratch / table.name
            path.write_text(table_csv(table), encoding="utf-8")
            members[table.name] = path
        for name, data in (figures or {}).items():
            members[name] = data
        for name, path in sorted((records or {}).items()):
            members[f"probe/{name}"] = path
        members["stimulus-manifest.json"] = manifest_path
        members["study-definition.json"] = _study_snapshot(export, study_file, study_file_note)
        if study_file is not None:
            members[f"study-file/{study_file.name}"] = study_file
        members["version.json"] = _json(version)
        members["metrics.json"] = metrics
        members["README.txt"] = README.format(
            slug=study.slug, created=export.created_at.isoformat(timespec="seconds"),
            version=version["version"], commit=version["git_commit"] or "unknown").encode()
        index = {
            "format": "leaderid-study-bundle", "schema_version": 1, "study": study.slug,
            "created_at": export.created_at.isoformat(), "participants": len(export.participants.rows),
            "answers": len(export.trials.rows), "stimulus_files": len(stimuli.rows),
            "code": version, "study_file": study_file.name if study_file else None,
            "members": {name: _size_and_hash(data) for name, data in members.items()},
        }
        members[BUNDLE_INDEX] = _json(index)
        root = f"{study.slug}-bundle"
        fd, tmp = tempfile.mkstemp(prefix=".bundle-", dir=archive.parent)
        os.close(fd)
        try:
            _write_archive(Path(tmp), kind, root, members, export.created_at)
            os.replace(tmp, archive)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return Bundle(path=archive, members=[f"{root}/{name}" for name in members])
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _size_and_hash(data: bytes | Path) -> dict[str, Any]:
    if isinstance(data, Path):
        return {"bytes": data.stat().st_size, "sha256": file_sha256(data)}
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _json(data: Any) -> bytes:
    return (json.dumps(data, indent=1, sort_keys=False, default=str) + "\n").encode("utf-8")


def _study_snapshot(export: StudyExport, study_file: Path | None, note: str) -> bytes:
    study = export.study
    return _json({
        "study": study.slug, "title": study.title,
        "conditions": [name for _, name in study.conditions],
        # What each condition shows: algorithm, n_agents, clutter, seconds.
        "condition_specs": [spec.as_dict() for spec in study.specs],
        "definition": study.definition.model_dump(mode="json"),
        "seconds": study.seconds, "formats": list(study.formats),
        "study_file": study_file.name if study_file else None, "study_file_note": note})


def _write_archive(path: Path, kind: str, root: str, members: dict[str, bytes | Path],
                   when: datetime) -> None:
    """Each member is bytes or a file, copied in blocks."""
    if kind == "zip":
        stamp = when.timetuple()[:6]
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as out:
            for name, data in members.items():
                info = zipfile.ZipInfo(f"{root}/{name}", date_time=max(stamp, (1980, 1, 1, 0, 0, 0)))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                if isinstance(data, Path):
                    with data.open("rb") as src, out.open(info, "w") as dst:
                        shutil.copyfileobj(src, dst, 1 << 20)
                else:
                    out.writestr(info, data)
        return
    with tarfile.open(path, "w:gz") as out:
        for name, data in members.items():
            info = tarfile.TarInfo(f"{root}/{name}")
            info.size = data.stat().st_size if isinstance(data, Path) else len(data)
            info.mtime = int(when.timestamp())
            info.mode = 0o644
            if isinstance(data, Path):
                with data.open("rb") as src:
                    out.addfile(info, src)
            else:
                out.addfile(info, io.BytesIO(data))
