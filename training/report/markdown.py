"""``leaderid report RUN_DIR [RUN_DIR ...]``: the paper's comparison as markdown with PNG figures.

Each RUN_DIR is one ``leaderid train all`` folder (one training seed). Every table shows both goal
sets (the paper's region and the goal at the top) and the oracle as the physical reference row;
with several folders, cells are the mean ± a 95 % t-interval across seeds with each seed's figure beside it
(``training.report.seed_tables``, ``training.report.tables``;
the frontier section: ``training.report.frontier``).

Normalisation (the paper plots both rewards "normalized between 0 and 1" without saying how):
task reward → the share of its start distance to the goal each agent covered, averaged over
agents and episodes (1 = every agent on the goal); identity-hiding reward → the share of steps at
which the frozen adversary did *not* name the true leader (1 = never caught).

The README tables are rendered from the same tables (``training.report.readme_blocks``), from the committed
``training/bundled/metrics.json``, so that no number in prose is typed by hand.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from training.figures import pyplot, save_figure
from training.report import seed_tables
from training.report.frontier import frontier_section
from training.report.seeds import seed_entry
from training.report.tables import (
    GOAL_SETS,
    NAMES,
    ci95,
    findings,
    methods_in,
    rules_table,
    segments_table,
    selection_table,
    table_one,
    table_one_findings,
    timings,
    values_at,
)

__all__ = ["write_report", "load_run"]


def _stage_seconds(info: dict[str, Any]) -> float:
    """A stage's seconds: its marker's (the wall clock of the process that finished it), or for a
    stage trained in segments (``training.pipeline.segments``) the segments' sum where that is more
    (a stage resumed after some segments finished is timed by its marker from the resumption only)."""
    segments = info.get("result", {}).get("metrics", {}).get("segments") or []
    return max(info["seconds"], round(sum(s["seconds"] for s in segments), 1))


def load_run(run: Path) -> dict[str, Any]:
    """A finished pipeline folder as one dict: budget, seed, evaluation, Table I rows, stage seconds."""
    marker = run / "evaluation" / "stage.json"
    if not marker.is_file():
        raise ValueError(f"{run} has no finished evaluation stage; run `leaderid train all --out {run}` to finish it")
    pipeline = json.loads((run / "pipeline.json").read_text())
    from training.pipeline.train_all import STAGES

    stages, infos = {}, {}
    for name in STAGES:
        if (run / name / "stage.json").is_file():
            infos[name] = json.loads((run / name / "stage.json").read_text())
            stages[name] = {"seconds": _stage_seconds(infos[name]), "provenance": infos[name].get("provenance")}
            stage_metrics = infos[name].get("result", {}).get("metrics", {})
            segments = stage_metrics.get("segments")
            if segments:  # a stage trained in segments: each one's learning rate, λ_μ, validation, stage test and time
                stages[name]["segments"] = [{k: seg.get(k) for k in ("segment", "lr", "start", "seconds", "frames",
                                                                     "eval", "hiding", "validation", "choice")}
                                            for seg in segments]
                if "kept_segment" in stage_metrics:  # chains from before it kept their last (segments_table)
                    stages[name]["kept_segment"] = stage_metrics["kept_segment"]
    table = run / "table" / "summary.json"
    # Wall clock of the last `train all` start (each start writes pipeline.json) to the end of the
    # evaluation, and how many processes shared the stages; runs made before the times were written
    # into the files have only the files' modification times (which a copy without -a resets).
    started = pipeline.get("started_at", (run / "pipeline.json").stat().st_mtime)
    processes = {info.get("process") for info in infos.values() if info.get("finished_at", started) >= started}
    wall = infos["evaluation"].get("finished_at", marker.stat().st_mtime) - started
    # Checkpoint selection of each PPO stage (``training.team.ppo``): runs trained before it have none.
    selection = {name: infos[name]["result"]["metrics"]["selection"] for name in ("naive", "ours", "cotrained", "robust")
                 if "selection" in infos.get(name, {}).get("result", {}).get("metrics", {})}
    return {"budget_name": pipeline["budget_name"], "budget": pipeline["budget"], "seed": pipeline["seed"],
            "evaluation": infos["evaluation"]["result"], "stages": stages, "selection": selection,
            "wall": {"seconds": round(max(wall, 0.0), 1), "processes": len(processes - {None})},
            "table": json.loads(table.read_text())["rows"] if table.is_file() else []}


def success_by_goal_height(run: Path, methods: list[str], episodes: int, seed: int) -> list[str]:
    """Success in the paper's region by goal height: where the learned teams fail."""
    from sim.rollout import rollout
    from training.goals import eval_scenario
    from training.pipeline.evaluation import method_controller

    bins = ((0.0, 0.3), (0.3, 0.6), (0.6, 0.9))
    lines = ["| method | " + " | ".join(f"goal y in [{lo}, {hi})" for lo, hi in bins) + " |", "|---" * 4 + "|"]
    for m in methods:
        ep = rollout(method_controller(run, m), eval_scenario(6, "region"), episodes, seed + 7000)
        ok, y = ep.success(), ep.goal[:, 1]
        lines.append(f"| {NAMES[m]} | " + " | ".join(f"{ok[(y >= lo) & (y < hi)].mean():.3f} ({((y >= lo) & (y < hi)).sum()})"
                                                      for lo, hi in bins) + " |")
    return lines


def _bar_figure(evals: list[dict], gs: str, path: Path) -> None:
    """Both normalised rewards of every method but the oracle (mean ± 95 % t-interval over seeds)."""
    plt = pyplot()
    methods = [m for m in methods_in(evals) if m != "oracle"]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    width, x = 0.38, np.arange(len(methods))
    for k, (key, label) in enumerate((("task_reward_normalized", "task reward"),
                                       ("identity_hiding_normalized", "identity-hiding reward"))):
        stats = [ci95(values_at(evals, m, gs, key)) for m in methods]
        ax.bar(x + (k - 0.5) * width, [s[0] for s in stats], width, yerr=[s[1] for s in stats], capsize=3, label=label)
    ax.set_xticks(x, [NAMES[m] for m in methods])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("normalised (0–1)")
    ax.legend(loc="lower right")
    ax.set_title(f"Task and identity-hiding reward ({GOAL_SETS[gs]}), {len(evals)} seed(s)")
    save_figure(fig, path, 120)


def _snapshots(run: Path, out: Path, seed: int) -> list[str]:
    """Zheng et al., Ours and Robust for the same goal; Ours and Robust for three goals (goal at top)."""
    from training.adversary.data import rollout_episodes
    from training.pipeline.evaluation import method_controller
    from training.render.figures import snapshot_strip

    written = []
    for method in ("zheng", "ours", "robust"):
        try:
            ctrl = method_controller(run, method)
        except (ValueError, FileNotFoundError):
            continue
        ep = rollout_episodes(ctrl, 3, goal_at_top=True, seed=seed + 4242)
        for i in ((0,) if method == "zheng" else (0, 1, 2)):  # the same goals for Ours and Robust
            name = f"snapshots_{method}_goal{i}.png"
            snapshot_strip(ep, i, out / name)
            written.append(name)
    return written


def _comparison(runs: list[dict[str, Any]], paths: list[Path]) -> list[str]:
    """The comparison over the runs' seeds (mean ± 95 % t-interval, each seed's figure beside it), the
    fresh observers at the final step and at step 20, and the targets judged per seed and on the means."""
    entries = [seed_entry({**r, "run": str(p)}) for r, p in zip(runs, paths, strict=True)]
    caption = seed_tables.seeds_caption(entries)
    return [caption, "", *seed_tables.seeds_list(entries), "", *seed_tables.comparison_table(entries), "",
            "### Fresh observers at the final step and at step 20", "", *seed_tables.observers_table(entries), "",
            "### The targets of the fair comparison", "", "Judged on the means over the seeds and on every seed.", "",
            *seed_tables.targets_table(entries), ""]


def write_report(run_dirs: list[str | Path], out: str | Path | None = None, sweep: str | Path | None = None) -> Path:
    """``report.md`` and its figures for these runs into ``out`` (default: the first run's ``report/``)."""
    paths = [Path(r) for r in run_dirs]
    runs = [load_run(p) for p in paths]
    evals = [r["evaluation"] for r in runs]
    out_dir = Path(out) if out is not None else paths[0] / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = [r["seed"] for r in runs]
    budget = runs[0]["budget"]
    lines = ["# leaderid report", "",
             f"Written by `leaderid report {' '.join(str(p) for p in paths)}`; budget `{runs[0]['budget_name']}`, "
             f"seeds {seeds}; {budget['eval_episodes']} test episodes per goal set and method (the same seeds for every "
             f"method), n = 6 unless stated. Every learned or tuned method trained on one goal distribution "
             f"(`training/goals.py`).", "",
             "Success: at the last step the team's centroid is within 0.15 of the goal and every agent within "
             "0.25·√(n/6). Strict success: every agent within 0.12 (the reference's bonus radius). Frozen adversary: "
             "the stage-2 Scalable-LSTM trained on Naive MARL; fresh Scalable-LSTM / SetObserver: the fresh-observer "
             f"test (`leaderid observe`), each observer trained from scratch on {budget.get('observe_train', '?')} of the "
             f"method's own episodes and tested on {budget.get('observe_test', '?')} fresh ones, accuracy at the last "
             "step; white-box: the observer that knows the learned team's follower head and tests each slot as the "
             "leader (`training/adversary/whitebox.py`, greedy execution; the bound on any adapting observer); "
             "best hand-made rule: the most accurate of the rules in `training/adversary/rules.py`. Chance is "
             "1/6 ≈ 0.167.", "",
             "## Comparison", "", *_comparison(runs, paths), "### What the numbers say", "", *findings(evals), ""]
    for gs in GOAL_SETS:
        _bar_figure(evals, gs, out_dir / f"rewards_{gs}.png")
        lines += [f"![rewards, {GOAL_SETS[gs]}](rewards_{gs}.png)", ""]

    if sweep is not None:
        lines += frontier_section(Path(sweep), runs, out_dir)
    lines += ["### Success in the paper's region by goal height", "",
              "The same test episodes as the table above; in brackets the number of episodes in each band.", "",
              *success_by_goal_height(paths[0], methods_in(evals), budget["eval_episodes"], seeds[0]), ""]
    lines += ["## Table I: leader identification (stage 2), Naive MARL", ""]
    if len(runs) > 1:
        entries = [seed_entry(r) for r in runs]
        lines += [seed_tables.seeds_caption(entries), "", *seed_tables.table_one_over_seeds(entries), "",
                  f"Seed {runs[0]['seed']} in full:", ""]
    lines += [*table_one(runs[0]["table"]), "", *table_one_findings(runs[0]["table"]), ""]
    table_dir = paths[0] / "table"
    if (table_dir / "table.md").is_file():
        lines += ["Every team and the zero-shot team sizes: `table.md` beside this report.", ""]
        shutil.copy(table_dir / "table.md", out_dir / "table.md")
        curves = out_dir / "table_curves"
        curves.mkdir(exist_ok=True)
        for curve in sorted(table_dir.glob("runs/*/learning_curve.png")):
            shutil.copy(curve, curves / f"{curve.parent.name}.png")
        for name in ("team_size.png", "temporal.png", "example_episode.png", "table.csv", "team_size.csv", "temporal.csv"):
            if (table_dir / name).is_file():
                shutil.copy(table_dir / name, out_dir / name)
                if name.endswith(".png"):
                    lines += [f"![{name}]({name})", ""]

    lines += ["## Trajectory snapshots (goal at top)", ""]
    for name in _snapshots(paths[0], out_dir, seeds[0]):
        lines += [f"![{name}]({name})", ""]
    lines += ["## Hand-made rules", "", *rules_table(evals), ""]
    if any(r["selection"] for r in runs):
        lines += ["## Checkpoint selection", "", "Each PPO stage (of a stage trained in segments, the segment it kept) "
                  "kept the weights of the validation with the best mean greedy success (n = 6, both goal sets, "
                  "validation seeds of their own) over the last part of training; the last validation is the weights "
                  "training ended with.", "", *selection_table(runs), ""]
    for r in runs:
        table = segments_table(r["stages"])
        if table:
            lines += [f"## Segments (seed {r['seed']})", "", f"Each segment's own stage test ({r['budget']['eval_episodes']} "
                      "episodes per goal set and team size) at the weights it kept; the next segment starts from them. "
                      "Validation: the best of the segment's checkpoint selection. Choice: its kept weights measured "
                      "once more on segment-choice episodes of their own (greedy, n = 6, 1000 per goal set); the stage "
                      "keeps the segment (**bold**) whose worse goal set succeeds best there, then the better mean "
                      "(neither uses the test's episodes; a chain from before the choice kept the best validation).",
                      "", *table, ""]
    lines += ["## Time per stage", "", *timings(runs), ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
