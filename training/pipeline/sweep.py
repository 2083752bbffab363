"""``leaderid sweep SWEEP.toml``: training runs of a sweep through Ray, resumable, one run folder each.

A sweep file names a budget, seeds and points::

    name = "frontier"
    budget = "default"            # a `leaderid train all` budget
    seeds = [0, 1, 2]

    [[points]]
    method = "robust"             # naive, ours, cotrained or robust
    hiding_weight = [0.5, 1, 2]   # a list expands to one point per value (a grid over every list)
    reward = "prob"               # any other key is a setting of the method (robust: RobustConfig)
    # seeds = [0]                 # this table's own seeds instead of the sweep's

    [observe]                     # the fresh-observer test of every point (training.adversary.fresh)
    train_episodes = 1000
    test_episodes = 500
    goal_sets = ["top", "region"]
    observers = ["scalable_lstm", "set_observer"]

Layout (``--out``, default ``runs/sweeps/NAME``)::

    OUT/sweep.toml                the sweep file as run
    OUT/seed{S}/                  what the points of seed S share: naive/ and adversary/ stages
    OUT/points/{label}__seed{S}/  one ordinary run folder per point: its stage, point.json, result.json

Every stage is a `leaderid train all` stage, so a point folder is a run folder that ``leaderid report``
reads; a finished stage (``stage.json``) and a finished point (``result.json``) are never rerun, so
the same command resumes an interrupted sweep. A result counts as finished only if it was measured
with the sweep file's budget and ``[observe]`` table (both are written into it) and holds its stage's
own test at n = 6 and zero-shot n = 12: change the test and every point is measured again, from its
finished stage, without retraining (a stored result without n = 12, kept before results carried it,
has no stage to measure from and is trained again). Ray runs the points
(``--ray-address`` for a cluster, a local Ray by default) with one CPU and one torch thread each.

``--store DIR`` keeps the points beyond the run folders (a sweep that takes more than one session,
or more than one machine): every finished point's result is copied to ``DIR/points/{label}/result.json``
with the sweep file as ``DIR/sweep.toml``, and a point whose result is in the store (same budget and
``[observe]``) is not run again. ``DIR`` is laid out as a sweep folder, so ``leaderid report --sweep DIR``
and ``leaderid bundle --sweep DIR`` read it; the frontier's store is committed
(``training/sweeps/results/frontier``).

``--only PATTERN`` and ``--max-points K`` (``select_points``) run only some of the unfinished points,
in the sweep file's order; the rest stay unfinished for the next run.
"""

from __future__ import annotations

import fnmatch
import json
import os
import time
from pathlib import Path
from typing import Any

from training.pipeline.sweep_file import SWEEP_METHODS, Point, SweepSpec, load_sweep, parse_sweep

__all__ = ["SweepSpec", "Point", "load_sweep", "parse_sweep", "run_point", "run_sweep", "sweep_results", "finished_result",
           "next_task", "select_points", "SWEEP_METHODS"]

# ------------------------------------------------------------------------------------------ one point

def _ensure_shared(base: Path, stages: tuple[str, ...], budget_name: str, seed: int, threads: int) -> None:
    from training.pipeline import train_all as pipeline

    budget = pipeline.BUDGETS[budget_name]
    fns = {"naive": lambda: pipeline.stage_naive(base, budget, pipeline._ppo_config(budget, seed, threads)),
           "adversary": lambda: pipeline.stage_adversary(base, budget, seed)}
    for name in ("naive", "adversary"):
        wanted = name in stages or (name == "naive" and "adversary" in stages)
        if wanted and pipeline._done(base / name) is None:
            t0 = time.perf_counter()
            info = fns[name]()
            pipeline._finish(base / name, {"stage": name, "seconds": round(time.perf_counter() - t0, 1), "result": info})


def finished_result(path: Path, budget_name: str, observe: dict[str, Any]) -> dict[str, Any] | None:
    """The result.json at ``path`` if it was measured with this budget and ``[observe]`` table and holds
    its stage's own test (zero-shot n = 12), else None."""
    if not path.is_file():
        return None
    result = json.loads(path.read_text())
    if result.get("budget") != budget_name or result.get("observe") != observe or not result.get("stage_eval"):
        return None
    return result


def run_point(out: str | Path, point: Point, budget_name: str, observe: dict[str, Any], threads: int = 1,
              needs: tuple[str, ...] = ()) -> dict[str, Any]:
    """Train one point (its seed's shared stages first, if missing) and measure it; resumable."""
    import torch

    from training.pipeline import train_all as pipeline
    from training.provenance import provenance

    out = Path(out)
    folder = out / "points" / point.label
    done = folder / "result.json"
    finished = finished_result(done, budget_name, observe)
    if finished is not None:
        return finished
    if threads:
        torch.set_num_threads(threads)
    base = out / f"seed{point.seed}"
    _ensure_shared(base, needs, budget_name, point.seed, threads)
    folder.mkdir(parents=True, exist_ok=True)
    for name in needs:  # the shared stages appear inside the point's run folder
        link = folder / name
        if not link.exists():
            link.symlink_to(Path("..") / ".." / base.name / name, target_is_directory=True)
    (folder / "point.json").write_text(json.dumps({"method": point.method, "settings": point.settings,
                                                   "seed": point.seed, "budget": budget_name}, indent=2))
    budget = pipeline.BUDGETS[budget_name]
    stage_dir = folder / point.method
    if pipeline._done(stage_dir) is None:
        t0 = time.perf_counter()
        info = _train(folder, point, budget, threads)
        pipeline._finish(stage_dir, {"stage": point.method, "seconds": round(time.perf_counter() - t0, 1), "result": info})
    t0 = time.perf_counter()
    stage = json.loads((stage_dir / "stage.json").read_text())
    result = {"method": point.method, "settings": point.settings, "seed": point.seed, "label": point.label,
              "budget": budget_name, "observe": observe, "train_seconds": stage["seconds"],
              "goal_sets": measure_point(stage_dir / "checkpoint.pt", observe, point.seed),
              # Kept in the result, so that a stored point needs no run folder.
              "training_observers": training_observers(stage_dir),
              # Zero-shot n = 12 (and n = 6), from the training stage's own test episodes (its metrics).
              "stage_eval": stage.get("result", {}).get("metrics", {}).get("eval"),
              "trained_by": stage.get("provenance"), "measured_by": provenance()}
    result["measure_seconds"] = round(time.perf_counter() - t0, 1)
    done.write_text(json.dumps(result, indent=2))
    return result


def _train(folder: Path, point: Point, budget, threads: int) -> dict[str, Any]:
    from training.pipeline import train_all as pipeline

    s = point.settings
    cfg = pipeline._ppo_config(budget, point.seed, threads)
    if point.method == "naive":
        return pipeline.stage_naive(folder, budget, cfg)
    if point.method == "ours":
        return pipeline.stage_ours(folder, budget, cfg, lam=float(s.get("hiding_weight", budget.ours_hiding_weight)))
    if point.method == "cotrained":
        return pipeline.stage_cotrained(folder, budget, cfg,
                                        lam=float(s.get("hiding_weight", budget.cotrained_hiding_weight)))
    return pipeline.stage_robust(folder, budget, point.seed, threads, robust=s)


def measure_point(checkpoint: Path, observe: dict[str, Any], seed: int) -> dict[str, Any]:
    """Success (1000 test episodes, the evaluation's seeds) and the fresh-observer test per goal set."""
    from sim.rollout import episode_metrics
    from training.adversary.data import rollout_episodes
    from training.adversary.fresh import OBSERVERS, ObserveConfig
    from training.adversary.fresh import observe as fresh_observe
    from training.goals import EVAL_GOAL_SETS

    out: dict[str, Any] = {}
    episodes = int(observe.get("episodes", 1000))
    for gs in observe.get("goal_sets", ["top"]):
        top = EVAL_GOAL_SETS[gs]
        test = rollout_episodes(str(checkpoint), episodes, goal_at_top=top, seed=seed + 7000 + int(top))
        cfg = ObserveConfig(train_episodes=int(observe.get("train_episodes", 1000)),
                            test_episodes=int(observe.get("test_episodes", 500)), goal_at_top=top, seed=seed + 20_000,
                            max_epochs=int(observe.get("max_epochs", ObserveConfig.max_epochs)))
        obs = fresh_observe(str(checkpoint), cfg, tuple(observe.get("observers", OBSERVERS)), progress=False)
        out[gs] = {"task": episode_metrics(test), "observe": obs}
    return out


# ---------------------------------------------------------------------------------------- the sweep

def _write_result(folder: Path, result: dict[str, Any]) -> None:
    path = folder / "points" / result["label"] / "result.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2))


def select_points(points: list[Point], only: list[str] | None = None, max_points: int | None = None) -> list[Point]:
    """The unfinished points this run takes: those whose label matches one of ``only`` (shell patterns,
    e.g. ``robust_*__seed2``; None: all), at most ``max_points`` of them (None: all), in the sweep
    file's order. A pattern that matches no point of the sweep is an error (a typo would otherwise run nothing)."""
    if max_points is not None and max_points < 1:
        raise ValueError(f"--max-points must be at least 1, got {max_points}")
    if only:
        for pattern in only:
            if not any(fnmatch.fnmatchcase(p.label, pattern) for p in points):
                raise ValueError(f"--only {pattern!r} matches no point of the sweep; its labels are e.g. "
                                 f"{', '.join(p.label for p in points[:3])} (shell patterns: * and ?)")
        points = [p for p in points if any(fnmatch.fnmatchcase(p.label, pattern) for pattern in only)]
    return points if max_points is None else points[:max_points]


def run_sweep(path: str | Path, out: str | Path | None = None, ray_address: str | None = None,
              num_cpus: int | None = None, threads: int = 1, store: str | Path | None = None,
              only: list[str] | None = None, max_points: int | None = None) -> Path:
    """Run every unfinished point of a sweep file through Ray; returns the sweep folder.

    ``store``: a folder that keeps every finished point's result (see the module's docstring).
    ``only``, ``max_points``: run only the unfinished points that match, at most this many of them
    (``select_points``); the others stay unfinished for a later run (a session that cannot fit them all).
    """
    spec = load_sweep(path)
    select_points(spec.points, only, max_points)  # bad selection fails before anything is written
    out = Path(out) if out is not None else Path("runs") / "sweeps" / spec.name
    out.mkdir(parents=True, exist_ok=True)
    old = out / "sweep.toml"
    if old.is_file() and load_sweep(old).budget != spec.budget:
        raise ValueError(f"{out} holds a sweep with budget {load_sweep(old).budget!r}; give another --out")
    old.write_text(spec.source)
    done = {p.label: finished_result(out / "points" / p.label / "result.json", spec.budget, spec.observe) for p in spec.points}
    store = Path(store) if store is not None else None
    stored = 0
    if store is not None:
        store.mkdir(parents=True, exist_ok=True)
        (store / "sweep.toml").write_text(spec.source)
        for label, result in done.items():
            kept = finished_result(store / "points" / label / "result.json", spec.budget, spec.observe)
            if result is None and kept is not None:  # a point the store holds is finished here too
                _write_result(out, kept)
                done[label], stored = kept, stored + 1
            elif result is not None and kept is None:  # finished in the run folder but not yet kept
                _write_result(store, result)
    unfinished = [p for p in spec.points if done[p.label] is None]
    todo = select_points(unfinished, only, max_points) if unfinished else []
    print(f"sweep {spec.name}: {len(spec.points)} points, {len(spec.points) - len(unfinished)} already done"
          + (f" ({stored} from the store {store})" if stored else "")
          + (f"; this run takes {len(todo)} of the {len(unfinished)} unfinished: {', '.join(p.label for p in todo)}"
             if len(todo) < len(unfinished) else ""), flush=True)
    if not todo:
        return out
    try:
        import ray
    except ImportError:
        raise SystemExit("leaderid sweep runs its points through Ray: pip install -e \".[cluster]\"") from None
    from tqdm import tqdm

    if not ray.is_initialized():
        if ray_address:
            ray.init(address=ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False, log_to_driver=False)
    point_task = ray.remote(num_cpus=1)(run_point)
    shared_task = ray.remote(num_cpus=1)(_ensure_shared)
    # Ray does not start tasks in the order they were submitted once some wait on others (a task whose
    # arguments become ready later queues behind those that were ready at once), so the order is kept
    # here: at most as many tasks in flight as the cluster has CPUs, each next one the first point in
    # the sweep file's order that can start (`next_task`), or the shared stages it waits for.
    capacity = max(1, int(ray.cluster_resources().get("CPU", 1)))
    shared = {seed: "done" for seed in {p.seed for p in todo} if _shared_done(out / f"seed{seed}", todo, spec, seed)}
    queue, in_flight, failures = list(todo), {}, []
    with tqdm(total=len(todo), desc=f"sweep {spec.name}", unit="point") as bar:
        while queue or in_flight:
            while len(in_flight) < capacity and (task := next_task(queue, shared, spec.needs)) is not None:
                kind, item = task
                if kind == "shared":
                    ref = shared_task.remote(out.resolve() / f"seed{item}", _seed_needs(todo, spec, item), spec.budget,
                                             item, threads)
                    shared[item] = "running"
                else:
                    queue.remove(item)
                    ref = point_task.options(name=item.label).remote(out.resolve(), item, spec.budget, spec.observe,
                                                                     threads, spec.needs(item))
                in_flight[ref] = task
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            kind, item = in_flight.pop(ready[0])
            try:
                result = ray.get(ready[0])
            except Exception as exc:  # a failed point is reported; the others go on
                if kind == "shared":  # the points of that seed cannot run
                    lost = [q for q in queue if q.seed == item and spec.needs(q)]
                    queue = [q for q in queue if q not in lost]
                    failures.append(f"the shared stages of seed {item} ({', '.join(q.label for q in lost)}): {exc}")
                    bar.update(len(lost))
                else:
                    failures.append(f"{item.label}: {exc}")
                    bar.update(1)
                continue
            if kind == "shared":
                shared[item] = "done"
                continue
            if store is not None:  # written here, so that a cluster's points land in this checkout
                _write_result(store, result)
            bar.update(1)
    if failures:
        raise RuntimeError("some points failed (the rest are saved; run the command again to retry them):\n" + "\n".join(failures))
    if len(todo) < len(unfinished):
        print(f"sweep {spec.name}: {len(unfinished) - len(todo)} points left unfinished (--only / --max-points); "
              "the same command without them runs them", flush=True)
    return out


def next_task(queue: list[Point], shared: dict[int, str], needs) -> tuple[str, Any] | None:
    """What to start next: the first point of ``queue`` (the sweep file's order) whose seed's shared
    stages it can use (``shared[seed] == "done"``, or it needs none), as ``("point", p)``; where an
    earlier point waits for shared stages nobody runs yet, ``("shared", seed)`` first; None when
    every point left waits for shared stages in flight."""
    for p in queue:
        if not needs(p) or shared.get(p.seed) == "done":
            return ("point", p)
        if shared.get(p.seed) is None:
            return ("shared", p.seed)
    return None


def _seed_needs(todo: list[Point], spec: SweepSpec, seed: int) -> tuple[str, ...]:
    """The shared stages that the points of ``seed`` left to run need, together."""
    return tuple(sorted({s for q in todo if q.seed == seed for s in spec.needs(q)}))


def _shared_done(base: Path, todo: list[Point], spec: SweepSpec, seed: int) -> bool:
    """Every shared stage the points of ``seed`` need is finished in ``base`` (an earlier run)."""
    from training.pipeline import train_all as pipeline

    return all(pipeline._done(base / name) is not None for name in _seed_needs(todo, spec, seed))


def sweep_results(folder: str | Path) -> list[dict[str, Any]]:
    """Every finished point's result.json of a sweep folder, with ``training_observers``: what the
    observers the team trained against scored at the end of training (see `training_observers`)."""
    out = []
    for path in sorted(Path(folder).glob("points/*/result.json")):
        result = json.loads(path.read_text())
        stage = path.parent / result["method"]
        if stage.is_dir() or "training_observers" not in result:  # a stored point carries its own
            result["training_observers"] = training_observers(stage)
        out.append(result)
    return out


def training_observers(stage: Path, last: int = 10) -> dict[str, float] | None:
    """Mean final-step accuracy over the last ``last`` updates of each observer a robust team trained
    against (``scalars.csv``: measured on each new rollout before the observer trains on it), by
    architecture; None for a stage without such observers."""
    import csv

    path = stage / "scalars.csv"
    if not path.is_file():
        return None
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, list[float]] = {}
    for row in rows[-last:]:
        for key, value in row.items():
            if key and key.startswith("observer") and key.endswith("/final_accuracy") and value not in ("", None):
                arch = key.split("/")[0].split("_", 1)[1]
                out.setdefault(arch, []).append(float(value))
    return {arch: sum(v) / len(v) for arch, v in out.items()} or None
