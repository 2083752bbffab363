"""``leaderid train all``: every stage of the paper into one run folder, resumable.

    RUN/imitation/    (budgets with ``imitation``) the followers fitted to a teacher: where Naive MARL,
                      Ours and Co-trained start (``training.pipeline.segments``)
    RUN/naive/        stage 1: PPO on the task reward (Naive MARL)
    RUN/adversary/    stage 2: Scalable-LSTM trained on Naive MARL episodes (frozen afterwards)
    RUN/ours/         stage 3: PPO on task reward + λ_μ·μ_t from the frozen adversary
    RUN/cotrained/    stage 4: the same while the adversary keeps learning (co-training)
    RUN/robust/       robust hiding: PPO against a population of observers that keep learning
                      (``training.team.robust``)
    RUN/zheng/        the Zheng et al. GA baseline, co-optimised against its CNN
    RUN/table/        Table I: every adversary on Naive MARL and Scripted PD, team-size and temporal figures
    RUN/evaluation/   task metrics and the adversaries' accuracy on every method and the oracle, on both
                      goal sets (the paper's region and the goal at the top; ``training.pipeline.evaluation``)

Every learned or tuned stage trains on the one goal distribution of ``training.goals``. A budget
with ``lrs`` trains Naive MARL, Ours and Co-trained in segments (``RUN/<stage>/segmentK/``), each
resumable on its own, and keeps the segment that validated best. A stage that
finished wrote ``RUN/<stage>/stage.json`` (with the command, commit and package versions that made
it); running the command again skips it, so an interrupted pipeline picks up at the stage it was in.
A stage being run holds ``RUN/<stage>/.claim`` (its process id): a second ``train all`` on the same
folder runs the stages nobody holds whose inputs are ready and shares the evaluation's methods, so
two processes (one torch thread each) use both cores of a small machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from training.pipeline.segments import stage_cotrained, stage_imitation, stage_naive, stage_ours
from training.processes import pid_alive

__all__ = ["Budget", "BUDGETS", "run_pipeline", "METHODS"]

METHODS = ("scripted_pd", "zheng", "naive", "ours", "cotrained", "robust")


@dataclass(frozen=True)
class Budget:
    frames: int
    """PPO environment frames for each of stages 1, 3 and 4."""
    n_envs: int
    """Parallel environments in PPO."""
    adversary_train: int
    """Episodes the stage-2 adversary is trained on."""
    adversary_test: int
    """Held-out episodes for every adversary accuracy."""
    adversary_epochs: int
    """At most this many epochs (early stopping on a validation split)."""
    adversary_batch: int
    """Episodes per adversary gradient step."""
    zheng_generations: int
    """GA generations of the Zheng baseline."""
    eval_episodes: int
    """Test episodes per goal set for the task metrics and the frozen adversary."""
    zheng_episodes: int = 128
    """Episodes per genome and generation in the GA."""
    table_epochs: int = 200
    """Table I: at most this many epochs per adversary (200 in the paper's setting)."""
    table_scale: float = 1.0
    """Table I: multiplies its training-set sizes (1000 in the paper's setting, 4000 in the improved one)."""
    adversary_mirror: bool = False
    """Augment the adversaries' training by mirroring x (the task is symmetric about x = 0)."""
    adversary_patience: int = 20
    """Early stopping: epochs without a lower validation loss."""
    robust: dict = field(default_factory=dict)
    """Settings of the robust stage (``training.team.robust.RobustConfig``) other than its defaults."""
    observe_train: int = 1000
    """The evaluation's fresh-observer test (``leaderid observe``, both observers): training episodes ..."""
    observe_test: int = 500
    """... and fresh test episodes."""
    observe_epochs: int = 200
    """... and at most this many epochs per observer (early stopping usually ends sooner)."""
    ours_hiding_weight: float = 1.0
    """λ_μ of Ours: the weight of the identity-hiding reward beside the task reward (the paper's 1)."""
    cotrained_hiding_weight: float = 1.0
    """λ_μ of Co-trained."""
    ours_hiding_target: float | None = None
    """With a value, Ours' λ_μ (starting at ``ours_hiding_weight``) adapts so that the frozen adversary names
    the leader at the last step of at most this share of the training episodes (``HidingTarget``)."""
    imitation: dict | None = None
    """Settings of an imitation stage (``ImitationConfig`` other than its defaults; ``clone`` is
    ``followers`` unless given) from which Naive MARL, Ours and Co-trained all start; None: fresh weights."""
    lrs: tuple[float, ...] = ()
    """One learning rate per PPO segment of ``frames`` frames (``training.pipeline.segments``), for Naive
    MARL, Ours and Co-trained alike; empty: one run at PPOConfig's learning rate."""
    naive_lrs: tuple[float, ...] = ()
    """Naive MARL's own segment learning rates, where they differ from ``lrs`` (empty: ``lrs``)."""


BUDGETS = {
    "smoke": Budget(frames=15_000, n_envs=100, adversary_train=80, adversary_test=30, adversary_epochs=3,
                    adversary_batch=20, zheng_generations=1, zheng_episodes=8, eval_episodes=50,
                    table_epochs=3, table_scale=0.08, adversary_patience=3,
                    observe_train=80, observe_test=30, observe_epochs=3, robust={"warmup_steps": 2, "reset_every": 1}),
    # Stage 2 as the bundled Scalable-LSTM always was (4000 mirrored episodes): trained on 1000 for 60
    # epochs it found Naive MARL's leader 0.87 of the time with the goal at the top, too weak a
    # frozen adversary for the hiding comparison.
    # Ours at λ_μ = 10: with the +50 on the success test a successful episode earns far more task
    # reward than before, and λ_μ = 1 no longer hid (frozen adversary 0.85 / 0.99). The frontier
    # sweep's Ours at λ_μ = 10 (seed 0): success 0.953 / 0.962, frozen adversary 0.022 / 0.059.
    "default": Budget(frames=2_000_000, n_envs=400, adversary_train=4000, adversary_test=500, adversary_epochs=200,
                      adversary_batch=50, zheng_generations=300, eval_episodes=1000, adversary_mirror=True,
                      observe_test=1000, observe_epochs=30, robust={"hiding_weight": 10.0}, ours_hiding_weight=10.0),
    # The bundled set (issue 14's fair chain): every learned method from the same followers-only imitation, in
    # 2M-frame segments whose learning rate drops to 3e-4 after the second (a restarted 1e-3 on a converged Naive
    # MARL collapsed it in an earlier chain), Ours with λ_μ adapting to a frozen-adversary accuracy of 0.2 (from
    # 10); each stage keeps the segment whose worse goal set does best on choice episodes of its own. Naive MARL
    # converges in its first segment and a second at 1e-3 lost it the task (seed 0, three 1e-3, 1e-3, 3e-4
    # segments: 0.976 / 0.937 at 2M, 0.883 / 0.910 at 6M; benchmarks/results/bundled_chain/), so its three later
    # segments are at 3e-4 (a 3e-4 segment after two took the other chains' Naive MARL over 0.95 at the top:
    # benchmarks/results/adaptive_hiding/naive_segment3_lr3e-4); Ours and Co-trained, whose hiding term costs the
    # task first, run 14M (the 5-segment chain was still climbing at 10M). Co-trained at λ_μ = 0.5: at the
    # paper's 1 the chain of 38a27a2 left it at 0.956 / 0.916 (no segment reached 0.95 at the top on the choice
    # episodes). Robust and the GA as in "default".
    "bundled": Budget(frames=2_000_000, n_envs=400, adversary_train=4000, adversary_test=500, adversary_epochs=200,
                      adversary_batch=50, zheng_generations=300, eval_episodes=1000, adversary_mirror=True,
                      observe_test=1000, observe_epochs=30, robust={"hiding_weight": 10.0}, ours_hiding_weight=10.0,
                      ours_hiding_target=0.2, imitation={"clone": "followers"},
                      lrs=(1e-3, 1e-3, 3e-4, 3e-4, 3e-4, 3e-4, 3e-4), naive_lrs=(1e-3, 3e-4, 3e-4, 3e-4),
                      cotrained_hiding_weight=0.5),
    "paper": Budget(frames=1_000_000, n_envs=400, adversary_train=1000, adversary_test=500, adversary_epochs=200,
                    adversary_batch=20, zheng_generations=300, eval_episodes=1000),
}


def _done(stage_dir: Path) -> dict[str, Any] | None:
    marker = stage_dir / "stage.json"
    return json.loads(marker.read_text()) if marker.is_file() else None


def _finish(stage_dir: Path, info: dict[str, Any]) -> dict[str, Any]:
    from training.provenance import provenance

    info = {**info, "process": os.getpid(), "finished_at": time.time(), "provenance": provenance()}
    stage_dir.mkdir(parents=True, exist_ok=True)
    (stage_dir / "stage.json").write_text(json.dumps(info, indent=2, default=float))
    return info


def _ppo_config(budget: Budget, seed: int, threads: int, blind_followers: bool = False):
    from training.team.ppo import PPOConfig

    # top_goal_share, fp32 and every other setting: PPOConfig's defaults, the same for every method.
    return PPOConfig(frames=budget.frames, n_envs=budget.n_envs, seed=seed, threads=threads,
                     followers_know_leader=not blind_followers)


def _adv_config(budget: Budget, seed: int):
    from training.adversary.train import TrainConfig

    return TrainConfig(model="scalable_lstm", epochs=budget.adversary_epochs, batch_size=budget.adversary_batch,
                       patience=budget.adversary_patience, mirror=budget.adversary_mirror, seed=seed)


def stage_adversary(run: Path, budget: Budget, seed: int) -> dict[str, Any]:
    from training.adversary.data import TEST_SEED_OFFSET, make_datasets, rollout_episodes
    from training.adversary.train import train_adversary
    from training.goals import TRAIN_TOP_GOAL_SHARE

    naive = str(run / "naive" / "checkpoint.pt")
    data = make_datasets(naive, train=budget.adversary_train, test=budget.adversary_test, seed=seed + 100,
                         top_goal_share=TRAIN_TOP_GOAL_SHARE, out_dir=run / "adversary" / "data")
    tests = {gs: rollout_episodes(naive, budget.adversary_test, seed=seed + 100 + TEST_SEED_OFFSET + 1, goal_at_top=top)
             for gs, top in (("region", False), ("top", True))}
    res = train_adversary(data.train, _adv_config(budget, seed), run_dir=run / "adversary", test=data.test,
                          extra_tests=tests)
    return {"checkpoint": "adversary/checkpoint.pt", "metrics": {k: v for k, v in res.metrics.items()
                                                                 if k != "test_accuracy_per_step"}}


def stage_table(run: Path, budget: Budget, seed: int) -> dict[str, Any]:
    """Table I (paper and improved settings) and the team-size / temporal figures, on this run's Naive
    MARL (the paper's Table I team; ``leaderid adversary table --controllers`` adds others)."""
    from training.adversary.table import TableConfig, write_table

    cfg = TableConfig(controllers=(str(run / "naive" / "checkpoint.pt"),), test_episodes=budget.adversary_test,
                      seed=seed, epochs=budget.table_epochs, scale=budget.table_scale)
    summary = write_table(run / "table", cfg)
    return {"table": "table/table.md", "rows": summary["rows"]}


def stage_robust(run: Path, budget: Budget, seed: int, threads: int, robust: dict[str, Any] | None = None) -> dict[str, Any]:
    from training.team.robust import ObserverPopulation, RobustConfig
    from training.team.stage import initial_policy, run_ppo_stage

    cfg = RobustConfig.from_dict({**budget.robust, **(robust or {}), "seed": seed})
    init = cfg.init
    if init == "naive":
        init = str(run / "naive" / "checkpoint.pt")
    population = ObserverPopulation(cfg)
    _, metrics = run_ppo_stage("robust", _ppo_config(budget, seed, threads, cfg.blind_followers), str(run / "robust"),
                               budget.eval_episodes,
                               extra_reward=population, on_update=population.on_update, policy=initial_policy(init))
    population.save(run / "robust" / "observers")
    return {"checkpoint": "robust/checkpoint.pt", "robust": asdict(cfg), "population": population.summary(),
            "metrics": metrics}


def stage_zheng(run: Path, budget: Budget, seed: int) -> dict[str, Any]:
    from training.zheng.stage import run_zheng_stage

    small = {"final_episodes": budget.eval_episodes, "eval_episodes": budget.eval_episodes}
    return run_zheng_stage(run / "zheng", generations=budget.zheng_generations, seed=seed,
                           episodes=budget.zheng_episodes, **small)


def stage_evaluation(run: Path, budget: Budget, seed: int, methods: tuple[str, ...]) -> dict[str, Any] | None:
    """Task metrics and leader-identification accuracy for every method and the oracle, on both goal
    sets (the same test episodes' seeds for every method), and zero-shot n = 12.

    Each method's row on each goal set goes to ``evaluation/methods/METHOD.GOALSET.json`` as soon as it
    is measured, under a claim of its own: several ``train all`` processes on one folder share these
    units between them, and an interrupted evaluation keeps the units it finished. Returns None while
    units that other processes hold are unfinished."""
    from training.goals import EVAL_GOAL_SETS
    from training.pipeline.evaluation import (
        REFERENCE,
        evaluate_goal_set,
        load_frozen_adversary,
        method_controller,
    )

    folder = run / "evaluation" / "methods"
    folder.mkdir(parents=True, exist_ok=True)
    frozen = load_frozen_adversary(run)
    everything = (*methods, REFERENCE)
    units = [(method, gs) for method in everything for gs in EVAL_GOAL_SETS]
    for method, gs in units:
        done = folder / f"{method}.{gs}.json"
        stage = {"scripted_pd": None, REFERENCE: None}.get(method, method)
        if done.is_file() or (stage is not None and _done(run / stage) is None):
            continue  # finished, or its training stage is not (the pipeline comes back for it)
        with _claim(folder / f"{method}.{gs}") as mine:
            if not mine or done.is_file():
                continue
            t0 = time.perf_counter()
            row = evaluate_goal_set(method_controller(run, method), frozen, budget, seed, EVAL_GOAL_SETS[gs])
            row["seconds"] = round(time.perf_counter() - t0, 1)
            tmp = done.with_suffix(".tmp")
            tmp.write_text(json.dumps(row, default=float))
            tmp.replace(done)
    if not all((folder / f"{m}.{gs}.json").is_file() for m, gs in units):
        return None
    return {m: {gs: json.loads((folder / f"{m}.{gs}.json").read_text()) for gs in EVAL_GOAL_SETS} for m in everything}


STAGES = ("imitation", "naive", "adversary", "ours", "cotrained", "robust", "zheng", "table", "evaluation")
POLL_S = 5.0
"""Seconds between looks at stages another process is running."""


def _needs(stage: str, budget: Budget) -> tuple[str, ...]:
    """Stages that must be finished before ``stage`` starts (the evaluation needs the frozen adversary
    for every unit and waits per method for the rest)."""
    needs = {"naive": ("imitation",), "adversary": ("naive",), "ours": ("adversary",), "cotrained": ("adversary",), "table": ("naive",),
             "evaluation": ("adversary",)}
    if budget.imitation is None:
        needs.pop("naive")
    if stage == "robust" and (budget.robust or {}).get("init") == "naive":
        return ("naive",)
    return needs.get(stage, ())


def _claimed_by_other(stage_dir: Path) -> bool:
    """Another live process on this machine is running this stage (its ``.claim`` names it)."""
    claim = stage_dir / ".claim"
    try:
        info = json.loads(claim.read_text())
    except (FileNotFoundError, ValueError):
        return False
    return info.get("host") == socket.gethostname() and info.get("pid") != os.getpid() and pid_alive(int(info["pid"]))


@contextlib.contextmanager
def _claim(stage_dir: Path, shared: bool = False):
    """Hold ``stage_dir/.claim`` while running the stage, so that a second ``train all`` on the same
    folder runs other stages meanwhile. Yields False if another live process holds it. A claim left
    by a process that died is taken over. ``shared`` stages (the evaluation) claim per method instead."""
    if shared:
        yield True
        return
    stage_dir.mkdir(parents=True, exist_ok=True)
    claim = stage_dir / ".claim"
    body = json.dumps({"pid": os.getpid(), "host": socket.gethostname()})
    for _ in range(2):
        try:
            fd = os.open(claim, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            if _claimed_by_other(stage_dir):
                yield False
                return
            claim.unlink(missing_ok=True)  # stale: its process is gone
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(body)
        break
    else:
        yield False
        return
    try:
        yield True
    finally:
        claim.unlink(missing_ok=True)


def run_pipeline(out: str | Path, budget_name: str = "default", seed: int = 0, threads: int = 0,
                 skip_zheng: bool = False, stop_after: str | None = None, skip_robust: bool = False) -> Path:
    if budget_name not in BUDGETS:
        raise ValueError(f"unknown budget {budget_name!r}; choose one of {', '.join(BUDGETS)}")
    if stop_after is not None and stop_after not in STAGES:
        raise ValueError(f"unknown stage {stop_after!r} for --stop-after; choose one of {', '.join(STAGES)}")
    skipped = {name for name, skip in (("zheng", skip_zheng), ("robust", skip_robust)) if skip}
    if BUDGETS.get(budget_name) is not None and BUDGETS[budget_name].imitation is None:
        skipped.add("imitation")
    if stop_after in skipped:
        raise ValueError(f"--stop-after {stop_after} names a stage that --skip-{stop_after} leaves out")
    budget = BUDGETS[budget_name]
    run = Path(out)
    run.mkdir(parents=True, exist_ok=True)
    from training.provenance import pin_commit

    pin_commit()  # every stage this process finishes records the commit it started from
    # started_at: the wall clock's start (the report's wall-clock row), written by every start, so
    # that copying the folder, which resets file times, keeps it.
    meta = {"budget_name": budget_name, "budget": asdict(budget), "seed": seed, "started_at": time.time()}
    old = run / "pipeline.json"
    if old.is_file():
        prev = json.loads(old.read_text())
        if prev.get("budget_name") != budget_name or prev.get("seed") != seed:
            raise ValueError(f"{run} holds a pipeline with budget {prev.get('budget_name')!r} and seed {prev.get('seed')}; "
                             f"resume it with those, or give another --out")
        if _done(run / "evaluation") is not None and "started_at" in prev:
            meta["started_at"] = prev["started_at"]  # a finished chain started again does nothing: its start stays
    old.write_text(json.dumps(meta, indent=2))
    if threads:
        torch.set_num_threads(threads)
    methods = tuple(m for m in METHODS if m not in skipped)
    ppo = _ppo_config(budget, seed, threads)
    stages = [
        ("imitation", lambda: stage_imitation(run, budget, seed, threads)),
        ("naive", lambda: stage_naive(run, budget, ppo)),
        ("adversary", lambda: stage_adversary(run, budget, seed)),
        ("ours", lambda: stage_ours(run, budget, ppo)),
        ("cotrained", lambda: stage_cotrained(run, budget, ppo)),
        ("robust", lambda: stage_robust(run, budget, seed, threads)),
        ("zheng", lambda: stage_zheng(run, budget, seed)),
        ("table", lambda: stage_table(run, budget, seed)),
        ("evaluation", lambda: stage_evaluation(run, budget, seed, methods)),
    ]
    stages = [(name, fn) for name, fn in stages if name not in skipped]
    names = [name for name, _ in stages]
    fns = dict(stages)
    total = len(stages)
    for i, name in enumerate(names, 1):
        if _done(run / name) is not None:
            print(f"[{i}/{total}] {name}: already done, skipped", flush=True)
    started: set[str] = set()
    waiting: set[str] = set()
    while True:
        pending = [n for n in names if _done(run / n) is None]
        if not pending or (stop_after is not None and _done(run / stop_after) is not None):
            break
        runnable = [n for n in pending if n == "evaluation" or not _claimed_by_other(run / n)]
        runnable = [n for n in runnable if all(_done(run / d) is not None for d in _needs(n, budget))]
        if not runnable:  # everything left waits on stages another process is running
            time.sleep(POLL_S)
            continue
        name = runnable[0]
        i = names.index(name) + 1
        t0 = time.perf_counter()
        with _claim(run / name, shared=name == "evaluation") as mine:
            if not mine:
                continue
            if name not in started:
                print(f"[{i}/{total}] {name} ...", flush=True)
                started.add(name)
            info = fns[name]()
            if info is None:  # evaluation: methods that other processes hold are not finished yet
                if name not in waiting:
                    print(f"[{i}/{total}] {name}: waiting for methods another process is measuring", flush=True)
                    waiting.add(name)
                time.sleep(POLL_S)
                continue
            if _done(run / name) is None:
                _finish(run / name, {"stage": name, "seconds": round(time.perf_counter() - t0, 1), "result": info})
        print(f"[{i}/{total}] {name}: done in {time.perf_counter() - t0:.0f} s", flush=True)
        if name == stop_after:
            print(f"stopped after {name} (--stop-after); run the command again without it to go on", flush=True)
            break
    return run
