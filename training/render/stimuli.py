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
``training.scripted.catch.LeaderOnly``, in which only the leader moves toward the goal and the followers
stand still, rolled out on the same test goals and rendered exactly like the others (same size,
numbers, clutter, hidden goal in the question video, opaque file names). They belong to no
algorithm: a study mixes the same K into every condition's scored trials.

Clutter. ``clutter="medium"`` or ``"high"`` draws distractor shapes (``training.render.clutter``) into both
videos of every stimulus, the same in each, laid out from (seed, role, index) -- never from the
leader -- so trial i of every algorithm has the same distractors, like its start. The manifest's
``video.clutter`` records the level (a manifest without it is ``"none"``), and the level is part of
every file token, so a set rebuilt with another level gets new files.

Conditions with more factors. ``conditions=[{"name", "algorithm", "n_agents", "clutter",
"seconds"}, ...]`` (a study's ``[factors]``, ``app.study.conditions.ConditionSpec.as_dict``) renders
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

import json
import multiprocessing
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from training.processes import pid_alive
from training.render.clip import CLUTTER_LEVELS, FORMATS, VideoSpec
from training.render.manifest import (
    CATCH_CONTROLLER,
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    MEDIA_DIR,
    ROLES,
    SCHEMA_VERSION,
)
from training.render.padding import pad_catch_videos
from training.render.stimulus_task import (
    ID_DOMAIN,
    StimulusTask,
    episode_seed_of,
    init_worker,
    name_key,
    run_task,
    seeded_token,
)

__all__ = ["build_stimulus_set"]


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
    bad = [f for f in formats if f not in FORMATS]
    if not formats or bad or len(set(formats)) != len(formats):
        raise ValueError(f"formats must be distinct names among {', '.join(FORMATS)}, got {list(formats)!r}")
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
                if pid and pid_alive(pid):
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
        tasks = [StimulusTask(algorithm, role, i, seed, episode_seed_of(seed, role, i), n_agents, size, fps, float(seconds),
                       formats, str(media), clutter)
                 for algorithm in algorithms for role, count in (("demo", demos), ("trial", trials))
                 for i in range(count)]
        tasks += [StimulusTask(CATCH_CONTROLLER, "catch", i, seed, episode_seed_of(seed, "catch", i), n_agents, size, fps,
                        float(seconds), formats, str(media), clutter) for i in range(catch)]
    else:
        tasks = [StimulusTask(c["algorithm"], role, i, seed, episode_seed_of(seed, role, i), c["n_agents"], size, fps,
                       c["seconds"], formats, str(media), c["clutter"], c["name"])
                 for c in specs for role, count in (("demo", demos), ("trial", trials)) for i in range(count)]
        tasks += [StimulusTask(CATCH_CONTROLLER, "catch", i, seed, episode_seed_of(seed, "catch", i), c["n_agents"], size,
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
                "id": seeded_token(seed, ID_DOMAIN, name_key(task.place_name), ROLES.index(task.role), task.index),
                "algorithm": task.algorithm, "role": task.role, "index": task.index,
                "leader_label": res["leader_label"], "labels": res["labels"], "n_agents": task.n_agents,
                "seed": task.episode_seed, "goal": res["goal"], "success": res["success"], "files": res["files"],
            }
            if task.condition is not None:
                entry["condition"] = task.condition
            stimuli.append(entry)
        if catch:
            # Catch videos are about half the size of scored ones; see training.render.padding.
            pad_catch_videos(media, seed, stimuli)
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


def _execute(tasks: list[StimulusTask], workers: int, progress: bool, log) -> list[dict[str, Any]]:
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
                    done(i, run_task(task))
            finally:
                torch.set_num_threads(threads)
        else:
            context = multiprocessing.get_context("spawn")  # torch and fork do not mix well
            with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=context, initializer=init_worker) as pool:
                futures = {pool.submit(run_task, task): i for i, task in enumerate(tasks)}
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
