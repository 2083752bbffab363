"""The report's markdown tables and findings from evaluation dicts (cells: mean ± 95 % t-interval)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from training.intervals import mean_t_interval

__all__ = ["NAMES", "GOAL_SETS", "ci95", "cell", "methods_in", "values_at", "best_rule", "selection_table",
           "table_one", "table_one_findings", "findings", "timings", "rules_table", "segments_table"]

NAMES = {"oracle": "Oracle (all agents told the goal)", "scripted_pd": "Scripted PD", "zheng": "Zheng et al.",
         "naive": "Naive MARL", "ours": "Ours", "cotrained": "Co-trained", "robust": "Robust"}
GOAL_SETS = {"region": "paper's region", "top": "goal at top"}


def ci95(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of a 95 % t-interval (0 for one value)."""
    if len(values) < 2:
        return float(np.mean(values)), 0.0
    with warnings.catch_warnings():  # seeds often agree exactly: scipy's precision-loss note is noise here
        warnings.filterwarnings("ignore", "Precision loss occurred", RuntimeWarning)
        mean, _, half = mean_t_interval(values)
    return mean, half


def cell(values: list[float | None], digits: int = 3) -> str:
    """A table cell over seeds: the mean of the values given (None left out), ± the half-width of its
    95 % t-interval for several, and then each seed's own figure in brackets (None as "—"); one value
    alone as it is."""
    have = [v for v in values if v is not None]
    if not have:
        return "—"
    mean, half = ci95(have)
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    text = f"{mean:.{digits}f}" + (f" ± {half:.{digits}f}" if len(have) > 1 else "")
    return text + " (" + " / ".join("—" if v is None else f"{v:.{digits}f}" for v in values) + ")"


def methods_in(evals: list[dict]) -> list[str]:
    """The methods any of the evaluations holds, in the report's order."""
    return [m for m in NAMES if any(m in e for e in evals)]


def values_at(evals: list[dict], method: str, gs: str, *path: str) -> list[float]:
    """``evaluation[method][gs][path...]`` of every evaluation that has it."""
    out = []
    for e in evals:
        node: Any = e.get(method, {}).get(gs)
        for key in path:
            node = None if node is None else node.get(key)
        if node is not None:
            out.append(node)
    return out


def best_rule(row: dict[str, Any]) -> tuple[str, float]:
    """The hand-made observer that finds this team's leader most often (name, accuracy)."""
    name = max(row["observers"], key=row["observers"].get)
    return name, row["observers"][name]


def table_one(rows: list[dict[str, Any]], controller_prefix: str | None = None) -> list[str]:
    """Table I for the first team in the rows (Naive MARL): each architecture in each setting."""
    if not rows:
        return ["(no Table I in this run)"]
    first = rows[0]["controller"] if controller_prefix is None else controller_prefix
    own = [r for r in rows if r["controller"] == first]
    lines = ["| architecture | setting | accuracy (region) | accuracy (goal at top) | train accuracy | epochs (best) "
             "| params | paper accuracy | within 0.05 of the paper |", "|---|---|---|---|---|---|---|---|---|"]
    for r in own:
        train = "—" if r["train_accuracy"] is None else f"{r['train_accuracy']:.3f}"
        epochs = "—" if not r["epochs_run"] else f"{r['epochs_run']} ({r['best_epoch']})"
        close = "yes" if abs(r["accuracy"] - r["paper_accuracy"]) <= 0.05 else "no"
        lines.append(f"| {r['architecture']} | {r['setting']} | {r['accuracy']:.3f} | {r['accuracy_goal_at_top']:.3f} | "
                     f"{train} | {epochs} | {r['params']:,} | {r['paper_accuracy']:.2f} | {close} |")
    return lines


def table_one_findings(rows: list[dict[str, Any]]) -> list[str]:
    """For each architecture in the paper's setting: how far from the paper, and what the capacity
    check (accuracy on its own training split) says about why."""
    if not rows:
        return []
    first = rows[0]["controller"]
    out = []
    for r in (r for r in rows if r["controller"] == first and r["setting"] == "paper"):
        gap = r["accuracy"] - r["paper_accuracy"]
        if abs(gap) <= 0.05:
            out.append(f"- {r['architecture']}, paper's setting: {r['accuracy']:.3f}, within 0.05 of the paper's "
                       f"{r['paper_accuracy']:.2f}.")
            continue
        improved = [x for x in rows if x["controller"] == first and x["model"] == r["model"] and x["setting"] == "improved"]
        underfits = r["train_accuracy"] is not None and r["train_accuracy"] < r["paper_accuracy"] - 0.05
        why = (f"it does not fit its own training split either ({r['train_accuracy']:.3f}): it underfits in this "
               "setting rather than overfits" if underfits
               else f"it fits its training split ({r['train_accuracy']:.3f}) better than the test set: it overfits")
        more = (f"; in the improved setting (4× the episodes, mirroring, slot shuffling for fixed-slot models) "
                f"{improved[0]['accuracy']:.3f}" if improved else "")
        out.append(f"- {r['architecture']}, paper's setting: {r['accuracy']:.3f} against the paper's "
                   f"{r['paper_accuracy']:.2f} ({gap:+.3f}); {why}{more}. Learning curves: "
                   f"`table_curves/*__paper__{r['model']}.png` beside the report.")
    return out


def selection_table(runs: list[dict]) -> list[str]:
    """Per run and PPO stage: the kept update and its validation success against the last validation's."""
    lines = ["| seed | stage | kept update | validation success kept (region / top) | last validation (update, region / top) |",
             "|---|---|---|---|---|"]
    for r in runs:
        for stage, sel in r.get("selection", {}).items():
            rows = sel["validations"]
            kept = next(v for v in rows if v["update"] == sel["kept_update"])
            last = rows[-1]
            lines.append(f"| {r['seed']} | {stage} | {sel['kept_update']} | {kept['region']:.3f} / {kept['top']:.3f} | "
                         f"{last['update']}: {last['region']:.3f} / {last['top']:.3f} |")
    return lines


def segments_table(stages: dict[str, Any]) -> list[str]:
    """Each segment of the stages trained in segments (``training.pipeline.segments``): its learning
    rate, the frames in all at its end, λ_μ where it adapted, its validation (the checkpoint selection's
    best mean success), its success on the segment-choice episodes (region / top; the segment the stage
    kept, the best on its worse goal set there, in bold) and its stage test (n = 6 and zero-shot n = 12,
    success on the paper's region / with the goal at the top). Empty when no stage has segments."""
    lines = ["| stage | segment | lr | frames in all | λ_μ (start → end) | validation | choice (region / top) | "
             "n = 6 success (region / top) | n = 12 zero-shot (region / top) | seconds |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for stage, info in stages.items():
        frames = 0
        segments = info.get("segments") or []
        kept = info.get("kept_segment", len(segments))
        for seg in segments:
            frames += seg["frames"]
            ev, hiding = seg.get("eval") or {}, seg.get("hiding") or {}
            lam = f"{hiding['lambda_start']:.2f} → {hiding['lambda_final']:.2f}" if hiding else "—"
            pair = [" / ".join(f"{ev[f'n{n}_{gs}']['success_rate']:.3f}" if f"n{n}_{gs}" in ev else "—"
                               for gs in ("region", "top")) for n in (6, 12)]
            number = f"**{seg['segment']}**" if seg["segment"] == kept else str(seg["segment"])
            validation = "—" if seg.get("validation") is None else f"{seg['validation']:.3f}"
            choice = seg.get("choice")
            choice = "—" if not choice else f"{choice['region']:.3f} / {choice['top']:.3f}"
            lines.append(f"| {NAMES.get(stage, stage)} | {number} | {seg['lr']:g} | {frames / 1e6:g}M | {lam} | "
                         f"{validation} | {choice} | {pair[0]} | {pair[1]} | {seg['seconds']:,.0f} |")
    return lines if len(lines) > 2 else []


def _unit_seconds(run: dict) -> list[float]:
    """CPU seconds of each evaluation unit (one method on one goal set) of a run that recorded them."""
    return [row["seconds"] for by_gs in run.get("evaluation", {}).values() for row in by_gs.values() if "seconds" in row]


def _cpu_seconds(run: dict) -> float:
    """The run's CPU work: its training stages' seconds and its evaluation units' (which several
    processes share, so that the evaluation stage's own seconds are one process's wall clock)."""
    units = _unit_seconds(run)
    return sum(v["seconds"] for k, v in run["stages"].items() if k != "evaluation" or not units) + sum(units)


def timings(runs: list[dict]) -> list[str]:
    """Seconds per stage, one column per run; the evaluation's units summed beside it; each run's CPU
    work in minutes, its wall clock, and the CPU work divided by its processes: the least wall clock
    any schedule of that work could take."""
    stages = list(dict.fromkeys(s for r in runs for s in r["stages"]))
    lines = ["| stage | " + " | ".join(r.get("label", f"seed {r['seed']}") for r in runs) + " |", "|---" * (1 + len(runs)) + "|"]

    def seconds(r: dict, s: str) -> str:
        if s not in r["stages"]:
            return "—"
        text = f"{r['stages'][s]['seconds']:,.0f} s"
        units = _unit_seconds(r) if s == "evaluation" else []
        return text + (f" ({len(units)} units, {sum(units):,.0f} CPU-s)" if units else "")

    def unit_range(r: dict) -> str:
        units = _unit_seconds(r)
        fits = [row["observe"]["set_observer"]["train_seconds"] for by_gs in r.get("evaluation", {}).values()
                for row in by_gs.values() if "train_seconds" in row.get("observe", {}).get("set_observer", {})]
        if not units:
            return "—"
        return f"{min(units):,.0f}–{max(units):,.0f} s" + (f" (SetObserver {min(fits):,.0f}–{max(fits):,.0f} s)" if fits else "")

    for s in stages:
        lines.append(f"| {s} | " + " | ".join(seconds(r, s) for r in runs) + " |")
        if s == "evaluation" and any(_unit_seconds(r) for r in runs):
            lines.append("| an evaluation unit (shortest–longest; of it, training the fresh SetObserver) | "
                         + " | ".join(unit_range(r) for r in runs) + " |")
    lines.append("| **CPU work** (the stages, the evaluation's units summed) | "
                 + " | ".join(f"{_cpu_seconds(r) / 60:.1f} min" for r in runs) + " |")
    # Runs bundled before the wall clock was recorded have none; a start that finished no stage has no processes.
    if all(r.get("wall", {}).get("processes") for r in runs):
        lines.append("| **wall clock** (last start → evaluation done) | " + " | ".join(
            f"{r['wall']['seconds'] / 60:.1f} min, {r['wall']['processes']} process(es); CPU work / processes "
            f"{_cpu_seconds(r) / r['wall']['processes'] / 60:.1f} min" for r in runs) + " |")
    return lines


def findings(evals: list[dict]) -> list[str]:
    """Plain statements computed from the numbers, favourable or not."""
    methods = methods_in(evals)
    out = []

    def mean(m: str, gs: str, *path: str) -> float:
        return float(np.mean(values_at(evals, m, gs, *path)))

    for gs, gs_name in GOAL_SETS.items():
        if "ours" in methods and "naive" in methods:
            out.append(f"- {gs_name}: the frozen adversary finds the leader of Naive MARL "
                       f"{mean('naive', gs, 'frozen_adversary_accuracy'):.3f} of the time and of Ours "
                       f"{mean('ours', gs, 'frozen_adversary_accuracy'):.3f}.")
        fresh = [m for m in methods if values_at(evals, m, gs, "observe", "set_observer", "accuracy")]
        if fresh:
            out.append(f"- {gs_name}: observers trained afresh on each team's own episodes (Scalable-LSTM / "
                       f"SetObserver) find the leader of " + "; ".join(
                           f"{NAMES[m]} {mean(m, gs, 'observe', 'scalable_lstm', 'accuracy'):.3f} / "
                           f"{mean(m, gs, 'observe', 'set_observer', 'accuracy'):.3f}" for m in fresh)
                       + f" (chance {1 / 6:.3f}).")
        if "oracle" in methods:
            learned = [m for m in ("naive", "ours", "cotrained") if m in methods]
            gaps = ", ".join(f"{NAMES[m]} {mean(m, gs, 'task', 'success_rate'):.3f}" for m in learned)
            out.append(f"- {gs_name}: success of the oracle {mean('oracle', gs, 'task', 'success_rate'):.3f}; {gaps}.")
    return out


def rules_table(evals: list[dict]) -> list[str]:
    """Every hand-made rule's accuracy on every method and goal set."""
    rules = sorted({o for e in evals for m in e for gs in e[m] for o in e[m][gs]["observers"]})
    lines = ["| method | goal set | " + " | ".join(rules) + " |", "|---" * (2 + len(rules)) + "|"]
    for m in methods_in(evals):
        for gs, gs_name in GOAL_SETS.items():
            lines.append(f"| {NAMES[m]} | {gs_name} | " + " | ".join(
                cell(values_at(evals, m, gs, "observers", o)) for o in rules) + " |")
    return lines
