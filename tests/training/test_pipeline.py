"""The smoke pipeline runs end to end, resumes, and the report names every method."""

import json

import pytest
import torch

from training.pipeline.train_all import METHODS, run_pipeline
from training.report.markdown import write_report
from training.report.tables import NAMES


def _zheng_available() -> bool:
    try:
        import training.zheng.stage  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


@pytest.mark.slow
def test_smoke_pipeline_and_report(tmp_path):
    from sim.rollout import episode_metrics, rollout
    from training.checkpoint import load_checkpoint
    from training.controllers import load_controller
    from training.goals import EVAL_GOAL_SETS, TRAIN_TOP_GOAL_SHARE, eval_scenario
    from training.pipeline.evaluation import REFERENCE
    from training.pipeline.train_all import BUDGETS

    skip_zheng = not _zheng_available()
    run = run_pipeline(tmp_path / "run", "smoke", seed=0, threads=1, skip_zheng=skip_zheng)
    for stage in ("naive", "adversary", "table", "ours", "cotrained", "robust", "evaluation"):
        marker = json.loads((run / stage / "stage.json").read_text())
        assert marker["provenance"]["command"] and marker["provenance"]["commit"], stage
        # The CPU a stage ran on: fp32 results agree bit for bit only on CPUs with the same kernels.
        assert marker["provenance"]["cpu"]["torch_capability"] == torch.backends.cpu.get_cpu_capability(), stage
    evaluation = json.loads((run / "evaluation" / "stage.json").read_text())["result"]
    expected = [m for m in METHODS if not (skip_zheng and m == "zheng")]
    assert sorted(evaluation) == sorted([*expected, REFERENCE])
    budget = BUDGETS["smoke"]
    for method, by_goal_set in evaluation.items():
        assert set(by_goal_set) == set(EVAL_GOAL_SETS), method
        for row in by_goal_set.values():
            assert row["task"]["episodes"] == budget.eval_episodes
            assert set(row["observers"]) >= {"furthest_ahead", "moves_first"}
            assert row["zero_shot_n12"]["episodes"] == budget.eval_episodes
            # The fresh-observer test of every team: both observers, trained on its own episodes.
            assert set(row["observe"]) == {"scalable_lstm", "set_observer"}, method
            for o in row["observe"].values():
                lo, hi = o["ci95"]
                assert lo <= o["accuracy"] <= hi and o["epochs_run"] <= budget.observe_epochs
            # The white-box observer on the learned teams only, on the same test episodes.
            learned = method in ("naive", "ours", "cotrained", "robust")
            assert ("whitebox" in row) == learned, method
            if learned:
                assert row["whitebox"]["episodes"] == budget.eval_episodes and row["whitebox"]["action_recovery"] == 1.0
    # Every method is measured on the same test episodes: Scripted PD's row is what a plain rollout
    # of those seeds gives, on each goal set.
    for gs, top in EVAL_GOAL_SETS.items():
        ep = rollout(load_controller("scripted_pd"), eval_scenario(6, gs), budget.eval_episodes, 0 + 7000 + int(top))
        assert evaluation["scripted_pd"][gs]["task"] == episode_metrics(ep)
        # The physical reference reaches the goal; a broken success test or goal set would not.
        assert evaluation[REFERENCE][gs]["task"]["success_rate"] >= 0.9
    # One training distribution, written into every learned run's config.
    for stage in ("naive", "ours", "cotrained", "robust"):
        cfg = load_checkpoint(run / stage / "checkpoint.pt")["config"]["ppo"]
        assert cfg["top_goal_share"] == TRAIN_TOP_GOAL_SHARE and cfg["bf16"] is False, stage
        assert cfg["bonus_test"] == "team", stage
        # Checkpoint selection: validated from update 1 of 3 (the smoke budget), one of them kept.
        selection = load_checkpoint(run / stage / "checkpoint.pt")["metrics"]["selection"]
        assert [v["update"] for v in selection["validations"]] == [1, 2], stage
        assert selection["kept_update"] in (1, 2)
    # The robust stage saved its population (both architectures) and their on-line history.
    population = json.loads((run / "robust" / "observers" / "population.json").read_text())
    assert sorted(population["resets"]) == ["observer0_scalable_lstm", "observer1_set_observer"]
    assert sum(population["resets"].values()) >= 1  # the smoke budget re-initialises every update
    history = json.loads((run / "robust" / "observers" / "observer_history.json").read_text())
    assert len(history) == BUDGETS["smoke"].frames // (BUDGETS["smoke"].n_envs * 50)
    if not skip_zheng:
        genome = json.loads((run / "zheng" / "genome.json").read_text())
        assert genome["ga"]["top_goal_share"] == TRAIN_TOP_GOAL_SHARE
    from sim.episodes import load_episodes

    assert load_episodes(run / "adversary" / "data" / "train.npz").scenario().top_goal_share == TRAIN_TOP_GOAL_SHARE
    # Resuming a finished pipeline skips every stage and changes nothing.
    before = (run / "ours" / "checkpoint.pt").read_bytes()
    run_pipeline(run, "smoke", seed=0, threads=1, skip_zheng=skip_zheng)
    assert (run / "ours" / "checkpoint.pt").read_bytes() == before
    report = write_report([run]).read_text()
    for m in expected:
        assert NAMES[m] in report
    assert (run / "report" / "rewards_region.png").is_file() and (run / "report" / "rewards_top.png").is_file()
    assert "Table I" in report and (run / "report" / "team_size.png").is_file()
    assert report.count("| 0 | naive |") == 1 and "## Checkpoint selection" in report
    # The comparison shows the white-box observer's accuracy for each learned team, "—" for the others.
    head = next(line for line in report.splitlines() if line.startswith("| method | goal set | success |"))
    column = [c.strip() for c in head.split("|")].index("white-box (knows the follower head)")
    for m in expected:
        row = next(line for line in report.splitlines() if line.startswith(f"| {NAMES[m]} | goal at top |"))
        shown = [c.strip() for c in row.split("|")][column]
        wb = evaluation[m]["top"].get("whitebox")
        assert shown == (f"{wb['accuracy']:.3f}" if wb else "—"), m
    if skip_zheng:
        return
    # Bundling it where a frontier was bundled before keeps that frontier (its sweep folder is gone),
    # with this run's methods beside the sweep's points.
    from pathlib import Path

    from training.pipeline.bundle import bundle_run

    dest = tmp_path / "bundled"
    dest.mkdir()
    committed = json.loads((Path(__file__).resolve().parents[2] / "training" / "bundled" / "metrics.json").read_text())
    (dest / "metrics.json").write_text(json.dumps({"frontier": committed["frontier"]}))
    metrics = bundle_run(run, dest, readmes=())
    assert metrics["frontier"] == committed["frontier"]
    assert json.loads((dest / "metrics.json").read_text())["frontier"] == committed["frontier"]
    bundled_report = (dest / "figures" / "report" / "report.md").read_text()
    assert bundled_report.count("## Hiding–task frontier") == 1
    assert (dest / "figures" / "report" / "frontier.png").stat().st_size > 10_000


def test_stop_after_stops_and_resumes(tmp_path):
    run = run_pipeline(tmp_path / "run", "smoke", seed=0, threads=1, skip_zheng=True, stop_after="naive")
    assert (run / "naive" / "stage.json").is_file() and not (run / "adversary").exists()
    with pytest.raises(ValueError, match="unknown stage"):
        run_pipeline(tmp_path / "run", "smoke", seed=0, stop_after="nope")


@pytest.mark.slow
def test_skip_robust_leaves_the_stage_and_its_evaluation_out(tmp_path):
    """``--skip-robust``: the chain of the paper's four methods (issue 14's timed chain)."""
    with pytest.raises(ValueError, match="--skip-robust leaves out"):
        run_pipeline(tmp_path / "x", "smoke", seed=0, skip_robust=True, stop_after="robust")
    run = run_pipeline(tmp_path / "run", "smoke", seed=0, threads=1, skip_zheng=True, skip_robust=True)
    assert not (run / "robust").exists() and (run / "cotrained" / "stage.json").is_file()
    evaluation = json.loads((run / "evaluation" / "stage.json").read_text())["result"]
    assert sorted(evaluation) == sorted(["scripted_pd", "naive", "ours", "cotrained", "oracle"])
    # `leaderid bundle --timing RUN`: its stage times go beside the bundled run's, its teams nowhere.
    from training.pipeline.bundle import bundle_timing
    from training.report.readme_blocks import _timings_block

    dest = tmp_path / "bundled"
    dest.mkdir()
    # A chain of another budget than the bundled run's is timed beside it (each column names its budget);
    # one of the same budget and stages replaces it, one of another budget does not.
    other = {"budget_name": "default", "stages": {"naive": {"seconds": 1.0}, "ours": {"seconds": 1.0}}, "seed": 0}
    (dest / "metrics.json").write_text(json.dumps({"budget_name": "bundled", "seed": 0, "timing_runs": [other]}))
    bundle_timing(run, dest, readmes=())
    metrics = bundle_timing(run, dest, readmes=())  # the same chain timed again replaces the first
    assert [t["budget_name"] for t in metrics["timing_runs"]] == ["default", "smoke"]
    assert sorted(dest.iterdir()) == [dest / "metrics.json"]
    (dest / "metrics.json").write_text(json.dumps({"budget_name": "smoke", "seed": 0}))
    metrics = bundle_timing(run, dest, readmes=())
    assert len(metrics["timing_runs"]) == 1
    timed = metrics["timing_runs"][0]
    assert "robust" not in timed["stages"] and timed["wall"]["processes"] == 1
    assert timed["command"] is not None and timed["evaluation"]["naive"]["top"]["seconds"] > 0
    # The fresh SetObserver's training seconds travel too: the timings table prints their range.
    assert timed["evaluation"]["naive"]["top"]["observe"]["set_observer"]["train_seconds"] > 0
    assert "same_figures" not in timed  # nothing bundled to compare with
    # Compared with a bundled evaluation: equal figures (times aside) say so, one changed figure too.
    same = {m: {gs: {**row, "seconds": 0.0} for gs, row in by_gs.items()} for m, by_gs in evaluation.items()}
    (dest / "metrics.json").write_text(json.dumps({"budget_name": "smoke", "seed": 0, "evaluation": same}))
    assert bundle_timing(run, dest, readmes=())["timing_runs"][0]["same_figures"] is True
    same["naive"]["top"]["task"]["success_rate"] += 0.5
    (dest / "metrics.json").write_text(json.dumps({"budget_name": "smoke", "seed": 0, "evaluation": same}))
    metrics = bundle_timing(run, dest, readmes=())
    assert metrics["timing_runs"][0]["same_figures"] is False
    # A bundled run of another budget with an imitation stage: the timed chain's label names its budget
    # and only the --skip-* flags it ran with (there is no --skip-imitation).
    bundled = {"seed": 0, "budget_name": "bundled", "stages": {"imitation": {"seconds": 3.0}, **timed["stages"],
                                                                "robust": {"seconds": 7.0}},
               "evaluation": {}, "wall": {"seconds": 9.0, "processes": 1}}
    lines = _timings_block(metrics, bundled).splitlines()
    assert lines[0] == "| stage | bundled run (budget `bundled`, seed 0) | budget `smoke`, seed 0, `--skip-robust` |"
    assert "| imitation | 3 s | — |" in lines
    assert [r for r in lines if r.startswith("| robust |")] == ["| robust | 7 s | — |"]
    units = sum(row["seconds"] for by_gs in timed["evaluation"].values() for row in by_gs.values())
    cpu = (sum(v["seconds"] for k, v in timed["stages"].items() if k != "evaluation") + units) / 60
    assert f"| {cpu:.1f} min |" in [r for r in lines if r.startswith("| **CPU work**")][0]


def test_resume_refuses_another_budget(tmp_path):
    (tmp_path / "pipeline.json").write_text(json.dumps({"budget_name": "default", "seed": 0}))
    with pytest.raises(ValueError, match="budget 'default'"):
        run_pipeline(tmp_path, "smoke", seed=0)
    with pytest.raises(ValueError, match="unknown budget"):
        run_pipeline(tmp_path / "x", "huge")


@pytest.mark.slow
@pytest.mark.parametrize("skip_robust", [False, True], ids=["all", "skip-robust"])
def test_two_processes_share_one_pipeline_folder(tmp_path, skip_robust):
    """`leaderid train all --processes 2`: two processes on one folder split the stages (and the
    evaluation's methods) between them: every stage runs once, both processes work, and the result
    is a complete run folder. With `--skip-robust` (issue 14's timed chain) the second process has
    nothing to start but the evaluation, which must wait for the frozen adversary."""
    import re
    import subprocess
    import sys

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "app.cli", "train", "all", "--budget", "smoke", "--seed", "0", "--threads", "1",
           "--skip-zheng", "--out", str(run), "--processes", "2", *(["--skip-robust"] if skip_robust else [])]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = proc.communicate(timeout=900)[0]
    assert proc.returncode == 0, first
    worker = int(re.search(r"worker 2: pid (\d+)", first).group(1))
    outs = [first, (run / "worker-2.log").read_text()]
    assert "pipeline done" in outs[1], outs[1]
    stages = tuple(s for s in ("naive", "adversary", "ours", "cotrained", "robust", "table", "evaluation")
                   if not (skip_robust and s == "robust"))
    pids = {s: json.loads((run / s / "stage.json").read_text())["process"] for s in stages}
    assert set(pids.values()) == {proc.pid, worker}, pids
    from training.report.markdown import load_run

    wall = load_run(run)["wall"]  # the README's wall-clock row: both processes, a positive time
    assert wall["processes"] == 2 and wall["seconds"] > 0
    import shutil

    shutil.copytree(run, tmp_path / "copy", copy_function=shutil.copy)  # new file times, as `cp -r` gives
    assert load_run(tmp_path / "copy")["wall"] == wall
    # The evaluation's units are (method, goal set): each measured once, into its own file.
    units = sorted(p.name for p in (run / "evaluation" / "methods").glob("*.json"))
    methods = [m for m in ("naive", "ours", "cotrained", "robust", "scripted_pd", "oracle") if not (skip_robust and m == "robust")]
    assert units == sorted(f"{m}.{gs}.json" for m in methods for gs in ("region", "top")), units
    for s in stages:
        starts = sum(o.count(f"] {s} ...") for o in outs)
        assert starts == 1 or (s == "evaluation" and starts == 2), (s, outs)  # the evaluation is shared
        assert not (run / s / ".claim").exists()
    evaluation = json.loads((run / "evaluation" / "stage.json").read_text())["result"]
    assert sorted(evaluation) == sorted([m for m in METHODS if m != "zheng" and not (skip_robust and m == "robust")]
                                        + ["oracle"])
    assert ("Robust" in write_report([run]).read_text()) is not skip_robust
