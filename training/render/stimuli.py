"""Stimulus sets for a human study: roll out each algorithm on test goals, render, write the manifest.

``build_stimulus_set(out_dir, ["scripted_pd", "ours"], demos=3, trials=50)`` writes::

    out_dir/manifest.json      the study's source of truth (format "leaderid-stimuli", schema 1)
    out_dir/media/<token>.webm, <token>.mp4, <token>.png   (flat; names are opaque tokens alone)
    out_dir/build.log          what each build did, with times

Per algorithm, ``demos`` demo stimuli then ``trials`` trial stimuli; each is one episode of the
algorithm's controller with the goal at the top (``LeaderFollowerConfig(goal_at_top=True)``),
rendered as a question video, a review video (both in every format) and a poster.

Seeds, ids and secrecy. Everything random follows from ``seed`` through numpy SeedSequences
keyed by the stimulus's place (algorithm, role, index):

- episode seeds depend on (seed, role, index) only, so demo i / trial i of every algorithm start
  from the same positions and goal (a paired design); the manifest records each episode's seed,
  and ``leaderid episodes --controller A --episodes 1 --goal-at-top --seed S`` reproduces its
  motion exactly;
- the display numbers are drawn per (seed, algorithm, role, index): each stimulus numbers its
  agents with its own permutation of 1..n (the manifest's ``labels``, slot by slot), so the same
  trial of two conditions has unrelated leader numbers and its posters differ, and an answer list
  from one condition says nothing about another;
- stimulus ids depend on (seed, algorithm, role, index); file tokens on those plus the render
  settings and a digest of the episode, so changing the size, the length or a controller gives new
  files instead of reusing stale ones;
- the same seed gives the same manifest and byte-identical files.

Ids and tokens are drawn from a seeded generator: without the seed they cannot be guessed, and a
review file's name cannot be derived from the question file's. With the seed (and this code)
everything can be recomputed, the leaders included, so a deployed study must use a secret random
seed, e.g. ``python -c "import secrets; print(secrets.randbits(63))"``, and never serve the
manifest. The default seed 0 is for trying things out.

Builds are resumable: files already in ``media/`` are kept (every file is written under a
temporary name and renamed when complete), so an interrupted build picks up where it stopped and
a build with more trials or algorithms renders only what is new.

Catch trials. ``catch=K`` adds K attention-check stimuli (``role: "catch"``, ``algorithm:
"leader_only"``, the manifest's ``catch: K``; a manifest without it has none): episodes of
``training.catch.LeaderOnly``, in which only the leader moves toward the goal and the followers
stand still, rolled out on the same test goals and rendered exactly like the others (same size,
numbers, clutter, hidden goal in the question video, opaque file names). They belong to no
algorithm: a study mixes the same K into every condition's scored trials.

Clutter. ``clutter="medium"`` or ``"high"`` draws distractor shapes (``training.render.draw``) into both
videos of every stimulus, the same in each, laid out from (seed, role, index) -- never from the
leader -- so trial i of every algorithm has the same distractors, like its start. The manifest's
``video.clutter`` records the level (a manifest without it is ``"none"``), and the level is part of
every file token, so a set rebuilt with another level gets new files.

Conditions with more factors. ``conditions=[{"name", "algorithm", "n_agents", "clutter",
"seconds"}, ...]`` (a study's ``[factors]``, ``app.study.definition.ConditionSpec.as_dict``) renders
each condition's demos and trials with that condition's team size, clutter and length, and
(with ``catch=K``) K catch stimuli per condition with the same settings, so a catch video looks
like the scored videos of the block it is shown in. The manifest then lists the conditions
(``"conditions"``) and names each stimulus's (``"condition"``); ``n_agents``, ``video.seconds``
and ``video.clutter`` stay the set-wide defaults. Stimulus ids, display numbers and file tokens
are keyed by the condition's name instead of the algorithm's. Conditions that are the algorithms
themselves with the set-wide settings (no factor varied) give the manifest of a plain set, byte
for byte.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import re
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["MANIFEST_FORMAT", "SCHEMA_VERSION", "MANIFEST_NAME", "MEDIA_DIR", "ROLES", "ManifestError",
           "build_stimulus_set", "display_labels", "load_manifest", "media_dir"]

MANIFEST_FORMAT = "leaderid-stimuli"
SCHEMA_VERSION = 1
MANIFEST_NAME = "manifest.json"
MEDIA_DIR = "media"
ROLES = ("demo", "trial", "catch")
CATCH_CONTROLLER = "leader_only"
_VIDEO_FORMATS = ("webm", "mp4")

# Domain tags keep the different streams drawn from one seed apart.
_EPISODE, _ID, _QUESTION, _REVIEW, _POSTER, _LABELS, _CLUTTER, _CONDITION = 1, 2, 3, 4, 5, 6, 7, 8
CLUTTER_LEVELS = ("none", "medium", "high")
_HEX16 = re.compile(r"^[0-9a-f]{16}$")


class ManifestError(ValueError):
    """A stimulus manifest is missing, corrupt, of another format or inconsistent."""


def media_dir(manifest_path: str | Path) -> Path:
    """The folder holding a manifest's media files (``DIR/media`` for ``DIR`` or ``DIR/manifest.json``)."""
    path = Path(manifest_path)
    return (path if path.is_dir() else path.parent) / MEDIA_DIR


# ------------------------------------------------------------------------------------ randomness

def _key(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "big")


def _token(seed: int, *key: int) -> str:
    """16 hex digits from a generator seeded by ``seed`` and the place ``key``."""
    rng = np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=key))
    return rng.bytes(8).hex()


def _episode_seed(seed: int, role: str, index: int) -> int:
    ss = np.random.SeedSequence(entropy=seed, spawn_key=(_EPISODE, ROLES.index(role), index))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _clutter_seed(seed: int, role: str, index: int) -> int:
    ss = np.random.SeedSequence(entropy=seed, spawn_key=(_CLUTTER, ROLES.index(role), index))
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def display_labels(seed: int, algorithm: str, role: str, index: int, n_agents: int) -> np.ndarray:
    """The numbers drawn on the display slots of one stimulus: a permutation of 1..n of its own."""
    rng = np.random.default_rng(np.random.SeedSequence(
        entropy=seed, spawn_key=(_LABELS, _key(algorithm), ROLES.index(role), index)))
    return (rng.permutation(n_agents) + 1).astype(np.int64)


def _digest(ep) -> int:
    h = hashlib.sha256()
    for array in (ep.positions.astype(np.float32), ep.goal.astype(np.float32), ep.leader.astype(np.int64),
                  ep.labels.astype(np.int64)):
        h.update(np.ascontiguousarray(array).tobytes())
    return int.from_bytes(h.digest()[:16], "big")


# ----------------------------------------------------------------------------------------- tasks

@dataclass(frozen=True)
class _Task:
    algorithm: str
    role: str
    index: int
    seed: int
    episode_seed: int
    n_agents: int
    size: int
    fps: int
    seconds: float
    formats: tuple[str, ...]
    media: str
    clutter: str = "none"
    condition: str | None = None  # the condition's name in a set with factors; None: plain set

    @property
    def place_name(self) -> str:
        """What ids and display numbers are keyed by: the condition, else the algorithm."""
        return self.condition if self.condition is not None else self.algorithm


_CONTROLLERS: dict[str, Any] = {}


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)  # the pool already uses every core; ffmpeg has its own threads


def _run_task(task: _Task) -> dict[str, Any]:
    """Roll out one episode, render the files it lacks, return its manifest entry (less the id)."""
    from sim.rollout import rollout
    from sim.scenario import LeaderFollowerConfig
    from training.controllers import load_controller
    from training.render.draw import (
        QUESTION,
        RENDER_VERSION,
        REVIEW,
        VideoSpec,
        write_poster,
        write_video,
    )

    if task.algorithm not in _CONTROLLERS:
        _CONTROLLERS[task.algorithm] = load_controller(task.algorithm)
    cfg = LeaderFollowerConfig(n_agents=task.n_agents, goal_at_top=True)
    ep = rollout(_CONTROLLERS[task.algorithm], cfg, 1, task.episode_seed)
    ep.labels = display_labels(task.seed, task.place_name, task.role, task.index, task.n_agents)[None]
    spec = VideoSpec(task.size, task.fps, task.seconds, clutter=task.clutter,
                     clutter_seed=_clutter_seed(task.seed, task.role, task.index))
    place = (_key(task.algorithm), ROLES.index(task.role), task.index, task.size, task.fps,
             int(round(task.seconds * 1000)), RENDER_VERSION, task.n_agents, _digest(ep))
    if task.clutter != "none":  # sets without clutter keep the names they always had
        place += (_CLUTTER, CLUTTER_LEVELS.index(task.clutter))
    if task.condition is not None:  # two conditions never share a file
        place += (_CONDITION, _key(task.condition))
    media = Path(task.media)
    files: dict[str, Any] = {}
    written = kept = 0
    for version, tag in ((QUESTION, _QUESTION), (REVIEW, _REVIEW)):
        token = _token(task.seed, tag, *place)
        names = {fmt: f"{token}.{fmt}" for fmt in task.formats}
        missing = {fmt: media / name for fmt, name in names.items() if not (media / name).is_file()}
        if missing:
            write_video(ep, 0, version, missing, spec)
        written += len(missing)
        kept += len(names) - len(missing)
        files[version] = names
    poster = f"{_token(task.seed, _POSTER, *place)}.png"
    if (media / poster).is_file():
        kept += 1
    else:
        write_poster(ep, 0, media / poster, spec)
        written += 1
    files["poster"] = poster
    return {
        "leader_label": int(ep.leader_label()[0]),
        "labels": [int(v) for v in ep.labels[0]],
        "goal": [round(float(v), 6) for v in ep.goal[0]],
        "success": bool(ep.success()[0]),
        "files": files,
        "written": written,
        "kept": kept,
    }


# -------------------------------------------------------------------------------------- checking

def _check_algorithms(algorithms: str | Sequence[str]) -> list[str]:
    from training.controllers import available_controllers

    if isinstance(algorithms, str):
        algorithms = [a.strip() for a in algorithms.split(",") if a.strip()]
    algorithms = list(algorithms)
    if not algorithms or not all(isinstance(a, str) and a for a in algorithms):
        raise ValueError(f"give at least one algorithm (a controller name), e.g. scripted_pd; got {algorithms!r}")
    duplicates = sorted({a for a in algorithms if algorithms.count(a) > 1})
    if duplicates:
        raise ValueError(f"algorithms must be distinct; repeated: {', '.join(duplicates)}")
    available = available_controllers()
    missing = [a for a in algorithms if a not in available and not _is_checkpoint(a)]
    if missing:
        raise ValueError(
            f"controller{'s' if len(missing) > 1 else ''} not available: {', '.join(missing)}; "
            f"available now: {', '.join(available)} (or the path of a checkpoint file)")
    return algorithms


def _check_conditions(conditions: Sequence[dict[str, Any]] | None, algorithms: list[str], n_agents: int,
                      clutter: str, seconds: float) -> list[dict[str, Any]] | None:
    """The conditions of a set with factors, checked; None when they are the plain algorithms."""
    if conditions is None:
        return None
    specs = []
    for raw in conditions:
        spec = {"name": str(raw["name"]), "algorithm": str(raw["algorithm"]),
                "n_agents": _check_count("n_agents", raw["n_agents"], 2), "clutter": str(raw["clutter"]),
                "seconds": float(raw["seconds"])}
        if spec["clutter"] not in CLUTTER_LEVELS:
            raise ValueError(f"condition {spec['name']}: clutter must be one of {', '.join(CLUTTER_LEVELS)}")
        if spec["algorithm"] not in algorithms:
            raise ValueError(f"condition {spec['name']}: algorithm {spec['algorithm']!r} is not among {algorithms}")
        specs.append(spec)
    names = [c["name"] for c in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"two conditions share a name: {names}")
    settings = [(c["algorithm"], c["n_agents"], c["clutter"], c["seconds"]) for c in specs]
    if len(set(settings)) != len(settings):
        raise ValueError("two conditions have the same algorithm, n_agents, clutter and seconds")
    plain = [{"name": a, "algorithm": a, "n_agents": n_agents, "clutter": clutter, "seconds": float(seconds)}
             for a in algorithms]
    return None if specs == plain else specs


def _is_checkpoint(name: str) -> bool:
    path = Path(name)
    return path.suffix in (".pt", ".json") and path.is_file()


def _check_count(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _check_formats(formats: str | Sequence[str]) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = [f.strip() for f in formats.split(",") if f.strip()]
    formats = tuple(formats)
    bad = [f for f in formats if f not in _VIDEO_FORMATS]
    if not formats or bad or len(set(formats)) != len(formats):
        raise ValueError(f"formats must be distinct names among {', '.join(_VIDEO_FORMATS)}, got {list(formats)!r}")
    return formats


class _BuildLock:
    """``DIR/.build.lock`` with the builder's pid: two builds must not write one folder at once."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".build.lock"

    def __enter__(self) -> _BuildLock:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and _alive(pid):
                    raise ValueError(f"another build (pid {pid}) is writing to {self.path.parent}; wait for it "
                                     f"or remove {self.path} if that process is gone") from None
                self.path.unlink(missing_ok=True)  # left by a build that died
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            return self
        raise ValueError(f"could not take the build lock {self.path}")

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ---------------------------------------------------------------------------------------- build

def build_stimulus_set(out_dir: str | Path, algorithms: str | Sequence[str], demos: int = 3, trials: int = 50,
                       n_agents: int = 6, seed: int = 0, size: int = 480, seconds: float = 5.0, fps: int = 30,
                       formats: str | Sequence[str] = ("webm", "mp4"), workers: int = 2,
                       progress: bool = True, clutter: str = "none", catch: int = 0,
                       conditions: Sequence[dict[str, Any]] | None = None) -> Path:
    """Build (or complete) a stimulus set in ``out_dir`` and return the path of its manifest.json.

    ``conditions`` (optional): the conditions of a study with factors (module docstring); their
    algorithms must be among ``algorithms``.

    Raises ValueError for bad arguments, naming the available controllers when one is not there.
    """
    from training.controllers import load_controller
    from training.render.draw import VideoSpec

    algorithms = _check_algorithms(algorithms)
    demos, trials = _check_count("demos", demos, 0), _check_count("trials", trials, 0)
    if demos + trials < 1:
        raise ValueError("demos + trials must be at least 1")
    catch = _check_count("catch", catch, 0)
    n_agents = _check_count("n_agents", n_agents, 2)
    seed = _check_count("seed", seed, 0)
    workers = _check_count("workers", workers, 1)
    formats = _check_formats(formats)
    if clutter not in CLUTTER_LEVELS:
        raise ValueError(f"clutter must be one of {', '.join(CLUTTER_LEVELS)}, got {clutter!r}")
    VideoSpec(size, fps, seconds)  # checks size, fps and seconds
    specs = _check_conditions(conditions, algorithms, n_agents, clutter, seconds)
    for spec in specs or ():
        VideoSpec(size, fps, spec["seconds"])
    for name in algorithms:
        load_controller(name)  # fail before any work if an artifact is broken

    out = Path(out_dir)
    media = out / MEDIA_DIR
    media.mkdir(parents=True, exist_ok=True)
    if specs is None:
        tasks = [_Task(algorithm, role, i, seed, _episode_seed(seed, role, i), n_agents, size, fps, float(seconds),
                       formats, str(media), clutter)
                 for algorithm in algorithms for role, count in (("demo", demos), ("trial", trials))
                 for i in range(count)]
        tasks += [_Task(CATCH_CONTROLLER, "catch", i, seed, _episode_seed(seed, "catch", i), n_agents, size, fps,
                        float(seconds), formats, str(media), clutter) for i in range(catch)]
    else:
        tasks = [_Task(c["algorithm"], role, i, seed, _episode_seed(seed, role, i), c["n_agents"], size, fps,
                       c["seconds"], formats, str(media), c["clutter"], c["name"])
                 for c in specs for role, count in (("demo", demos), ("trial", trials)) for i in range(count)]
        tasks += [_Task(CATCH_CONTROLLER, "catch", i, seed, _episode_seed(seed, "catch", i), c["n_agents"], size,
                        fps, c["seconds"], formats, str(media), c["clutter"], c["name"])
                  for c in specs for i in range(catch)]
    with _BuildLock(out), open(out / "build.log", "a", encoding="utf-8") as log:
        for stale in media.glob(".*.part"):
            stale.unlink(missing_ok=True)  # half-written files of an interrupted build
        start = time.perf_counter()
        log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} build: algorithms={','.join(algorithms)} demos={demos} "
                  f"trials={trials} catch={catch} n_agents={n_agents} seed={seed} size={size} seconds={seconds} fps={fps} "
                  f"formats={','.join(formats)} clutter={clutter} workers={workers}\n")
        log.flush()
        results = _execute(tasks, workers, progress, log)
        stimuli = []
        for task, res in zip(tasks, results, strict=True):
            entry = {
                "id": _token(seed, _ID, _key(task.place_name), ROLES.index(task.role), task.index),
                "algorithm": task.algorithm, "role": task.role, "index": task.index,
                "leader_label": res["leader_label"], "labels": res["labels"], "n_agents": task.n_agents,
                "seed": task.episode_seed, "goal": res["goal"], "success": res["success"], "files": res["files"],
            }
            if task.condition is not None:
                entry["condition"] = task.condition
            stimuli.append(entry)
        manifest = {
            "format": MANIFEST_FORMAT, "schema_version": SCHEMA_VERSION, "created_by": _created_by(),
            "seed": seed, "n_agents": n_agents, "demos": demos, "trials": trials, "catch": catch,
            "algorithms": algorithms,
            "video": {"fps": fps, "seconds": float(seconds), "size": size, "formats": list(formats),
                      "clutter": clutter},
            "stimuli": stimuli,
        }
        if specs is not None:
            manifest["conditions"] = specs
        path = out / MANIFEST_NAME
        tmp = out / f".{MANIFEST_NAME}.part"
        tmp.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, path)
        written = sum(r["written"] for r in results)
        kept = sum(r["kept"] for r in results)
        log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} done: {len(stimuli)} stimuli, {written} files written, "
                  f"{kept} kept, {time.perf_counter() - start:.1f} s -> {path}\n")
    return path


def _execute(tasks: list[_Task], workers: int, progress: bool, log) -> list[dict[str, Any]]:
    from tqdm import tqdm

    results: list[dict[str, Any] | None] = [None] * len(tasks)
    bar = tqdm(total=len(tasks), desc="stimuli", unit="episode", disable=not progress, dynamic_ncols=True)

    def done(i: int, res: dict[str, Any]) -> None:
        results[i] = res
        t = tasks[i]
        log.write(f"  {t.algorithm} {t.role} {t.index}: {res['written']} written, {res['kept']} kept\n")
        bar.update()

    try:
        if workers == 1 or len(tasks) == 1:
            import torch

            threads = torch.get_num_threads()
            torch.set_num_threads(1)  # batch-1 rollouts: extra threads only add waiting (10x slower here)
            try:
                for i, task in enumerate(tasks):
                    done(i, _run_task(task))
            finally:
                torch.set_num_threads(threads)
        else:
            context = multiprocessing.get_context("spawn")  # torch and fork do not mix well
            with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=context, initializer=_init_worker) as pool:
                futures = {pool.submit(_run_task, task): i for i, task in enumerate(tasks)}
                try:
                    for future in as_completed(futures):
                        done(futures[future], future.result())
                except BaseException:
                    for future in futures:
                        future.cancel()
                    raise
    finally:
        bar.close()
        log.flush()
    return results  # type: ignore[return-value]


def _created_by() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"leaderid {version('leaderid')}"
    except PackageNotFoundError:
        return "leaderid"


# ------------------------------------------------------------------------------------------ load

def load_manifest(path: str | Path, *, check_files: bool = False) -> dict[str, Any]:
    """Read and validate a stimulus manifest (``DIR`` or ``DIR/manifest.json``).

    Raises ManifestError (a ValueError) saying what is wrong. With ``check_files`` every media file
    it names must exist in ``DIR/media``.
    """
    path = Path(path)
    if path.is_dir():
        path = path / MANIFEST_NAME
    if not path.is_file():
        raise ManifestError(f"{path}: no stimulus manifest there; build one with `leaderid stimuli build --out DIR`")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ManifestError(f"{path}: not a readable manifest (truncated or corrupt?): {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ManifestError(f"{path}: format {got!r}, expected {MANIFEST_FORMAT!r}")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise ManifestError(f"{path}: schema version {data.get('schema_version')!r}; this leaderid reads version {SCHEMA_VERSION}")
    try:
        _validate(data)
    except ManifestError as exc:
        raise ManifestError(f"{path}: {exc}") from None
    if check_files:
        media = path.parent / MEDIA_DIR
        names = [name for s in data["stimuli"] for name in _file_names(s)]
        missing = [name for name in names if not (media / name).is_file()]
        if missing:
            raise ManifestError(f"{path}: {len(missing)} of {len(names)} media files missing from {media} "
                                f"(e.g. {', '.join(missing[:3])}); rebuild with the same settings to restore them")
    return data


def _file_names(stimulus: dict[str, Any]) -> list[str]:
    files = stimulus["files"]
    return [*files["question"].values(), *files["review"].values(), files["poster"]]


def _need(cond: bool, message: str) -> None:
    if not cond:
        raise ManifestError(message)


def _is_int(value: Any, low: int = 0) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _validate_conditions(data: dict[str, Any], algorithms: list[str]) -> dict[str, dict[str, Any]] | None:
    """The manifest's conditions by name (a set with factors), or None (a plain set)."""
    if "conditions" not in data:
        return None
    raw = data["conditions"]
    _need(isinstance(raw, list) and raw, "'conditions' must be a non-empty list")
    found: dict[str, dict[str, Any]] = {}
    for c in raw:
        _need(isinstance(c, dict) and isinstance(c.get("name"), str) and c["name"], f"condition {c!r} needs a name")
        _need(c["name"] not in found, f"condition {c['name']!r} appears twice")
        _need(c.get("algorithm") in algorithms, f"condition {c['name']}: algorithm {c.get('algorithm')!r} is not among {algorithms}")
        _need(_is_int(c.get("n_agents"), 2), f"condition {c['name']}: n_agents must be an integer >= 2")
        _need(c.get("clutter") in CLUTTER_LEVELS, f"condition {c['name']}: clutter must be one of {list(CLUTTER_LEVELS)}")
        _need(isinstance(c.get("seconds"), int | float) and not isinstance(c.get("seconds"), bool) and c["seconds"] > 0,
              f"condition {c['name']}: seconds must be positive")
        found[c["name"]] = c
    return found


def _validate(data: dict[str, Any]) -> None:
    for key in ("seed", "demos", "trials"):
        _need(_is_int(data.get(key)), f"{key!r} must be an integer >= 0, got {data.get(key)!r}")
    _need(_is_int(data.get("catch", 0)), f"'catch' must be an integer >= 0, got {data.get('catch')!r}")
    _need(_is_int(data.get("n_agents"), 2), f"'n_agents' must be an integer >= 2, got {data.get('n_agents')!r}")
    algorithms = data.get("algorithms")
    _need(isinstance(algorithms, list) and algorithms and all(isinstance(a, str) and a for a in algorithms)
          and len(set(algorithms)) == len(algorithms), f"'algorithms' must be a list of distinct names, got {algorithms!r}")
    video = data.get("video")
    _need(isinstance(video, dict), "'video' must be an object with fps, seconds, size, formats")
    _need(_is_int(video.get("fps"), 1) and _is_int(video.get("size"), 1)
          and isinstance(video.get("seconds"), int | float) and video["seconds"] > 0,
          f"'video' needs integer fps and size and positive seconds, got {video!r}")
    formats = video.get("formats")
    _need(isinstance(formats, list) and formats and set(formats) <= set(_VIDEO_FORMATS) and len(set(formats)) == len(formats),
          f"'video.formats' must be distinct names among {list(_VIDEO_FORMATS)}, got {formats!r}")
    _need(video.get("clutter", "none") in CLUTTER_LEVELS,
          f"'video.clutter' must be one of {list(CLUTTER_LEVELS)}, got {video.get('clutter')!r}")
    stimuli = data.get("stimuli")
    _need(isinstance(stimuli, list), "'stimuli' must be a list")
    conditions = _validate_conditions(data, algorithms)
    seen_ids: set[str] = set()
    seen_files: set[str] = set()
    places: dict[tuple[str, str], list[int]] = {}
    for k, s in enumerate(stimuli):
        where = f"stimulus {k}"
        _need(isinstance(s, dict), f"{where} must be an object")
        _need(isinstance(s.get("id"), str) and bool(_HEX16.match(s["id"])), f"{where}: id must be 16 hex digits, got {s.get('id')!r}")
        _need(s["id"] not in seen_ids, f"{where}: id {s['id']} appears twice")
        seen_ids.add(s["id"])
        where = f"stimulus {s['id']}"
        _need(s.get("role") in ROLES, f"{where}: role must be one of {list(ROLES)}, got {s.get('role')!r}")
        if s["role"] == "catch":
            _need(s.get("algorithm") == CATCH_CONTROLLER,
                  f"{where}: a catch stimulus has algorithm {CATCH_CONTROLLER!r}, got {s.get('algorithm')!r}")
        else:
            _need(s.get("algorithm") in algorithms, f"{where}: algorithm {s.get('algorithm')!r} is not among {algorithms}")
        _need(_is_int(s.get("index")), f"{where}: index must be an integer >= 0")
        n_agents = data["n_agents"]
        if conditions is not None:
            condition = conditions.get(s.get("condition"))
            _need(condition is not None, f"{where}: condition {s.get('condition')!r} is not among {list(conditions)}")
            _need(s["role"] == "catch" or condition["algorithm"] == s["algorithm"],
                  f"{where}: algorithm {s['algorithm']!r} is not its condition's {condition['algorithm']!r}")
            n_agents = condition["n_agents"]
        else:
            _need("condition" not in s, f"{where}: names a condition, but the manifest lists none")
        _need(s.get("n_agents") == n_agents, f"{where}: n_agents {s.get('n_agents')!r} differs from the {n_agents} expected")
        labels = s.get("labels")
        _need(isinstance(labels, list) and len(labels) == n_agents and all(_is_int(v, 1) for v in labels)
              and len(set(labels)) == len(labels), f"{where}: labels must be {n_agents} distinct integers >= 1")
        _need(s.get("leader_label") in labels, f"{where}: leader_label {s.get('leader_label')!r} is not one of the labels")
        _need(_is_int(s.get("seed")), f"{where}: seed must be an integer >= 0")
        goal = s.get("goal")
        _need(isinstance(goal, list) and len(goal) == 2 and all(isinstance(v, int | float) and not isinstance(v, bool) for v in goal),
              f"{where}: goal must be [x, y]")
        _need(isinstance(s.get("success"), bool), f"{where}: success must be true or false")
        files = s.get("files")
        _need(isinstance(files, dict), f"{where}: files must be an object")
        for version in ("question", "review"):
            entry = files.get(version)
            _need(isinstance(entry, dict) and set(entry) == set(formats),
                  f"{where}: files.{version} must name one file for each of {formats}")
            for fmt, name in entry.items():
                _need(isinstance(name, str) and bool(re.fullmatch(r"[0-9a-f]{16}\." + fmt, name)),
                      f"{where}: files.{version}.{fmt} must be <16 hex>.{fmt}, got {name!r}")
        poster = files.get("poster")
        _need(isinstance(poster, str) and bool(re.fullmatch(r"[0-9a-f]{16}\.png", poster)),
              f"{where}: files.poster must be <16 hex>.png, got {poster!r}")
        for name in _file_names(s):
            _need(name not in seen_files, f"{where}: file {name} is named twice in the manifest")
            seen_files.add(name)
        places.setdefault((s.get("condition", s["algorithm"]), s["role"]), []).append(s["index"])
    if conditions is not None:
        for name in conditions:
            for role, count in (("demo", data["demos"]), ("trial", data["trials"]), ("catch", data.get("catch", 0))):
                got = sorted(places.get((name, role), []))
                _need(got == list(range(count)), f"{name} {role}s: indices {got} where 0..{count - 1} were expected")
        return
    for algorithm in algorithms:
        for role, count in (("demo", data["demos"]), ("trial", data["trials"])):
            got = sorted(places.get((algorithm, role), []))
            _need(got == list(range(count)), f"{algorithm} {role}s: indices {got} where 0..{count - 1} were expected")
    got = sorted(places.get((CATCH_CONTROLLER, "catch"), []))
    count = data.get("catch", 0)
    _need(got == list(range(count)), f"catch stimuli: indices {got} where 0..{count - 1} were expected")
