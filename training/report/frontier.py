"""The report's hiding–task frontier: a sweep's points and the `train all` runs as a table and a figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from training.figures import pyplot, save_figure
from training.report.tables import GOAL_SETS, NAMES, cell, ci95, methods_in, values_at

__all__ = ["SWEPT", "COLORS", "pipeline_points", "merge_points", "frontier_groups", "frontier_table",
           "frontier_figure", "frontier_findings", "frontier_section"]

COLORS = {"naive": "tab:blue", "ours": "tab:orange", "cotrained": "tab:green", "robust": "tab:red",
          "scripted_pd": "tab:gray", "zheng": "tab:purple", "oracle": "black"}

SWEPT = ("naive", "ours", "cotrained", "robust")
"""Methods a sweep trains: their `train all` runs join the sweep's points of the same settings."""


def _best_observer(observe: dict[str, Any]) -> float:
    """The fresh-observer figure of one team: the more accurate of its observers (final step)."""
    return max(v["accuracy"] for v in observe.values())


def pipeline_points(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The learned methods of `train all` runs as frontier points (settings as the sweep names them)."""
    out = []
    for r in runs:
        for m in SWEPT:
            by_gs = r["evaluation"].get(m)
            if not by_gs:
                continue
            # The budget's λ_μ of Ours and Co-trained (runs from before the budget held it: 1).
            settings = ({} if m == "naive"
                        else {"hiding_weight": float(r["budget"].get(f"{m}_hiding_weight", 1.0))}
                        if m in ("ours", "cotrained") else dict(r["budget"].get("robust") or {}))
            budget = r["budget"]
            if m in ("naive", "ours", "cotrained") and (budget.get("imitation") or budget.get("lrs")):
                # A chain from an imitation in segments is not the sweep's from-scratch point of that λ.
                settings["chain"] = r.get("budget_name", "?")
                if m == "ours" and budget.get("ours_hiding_target") is not None:
                    settings["hiding_target"] = budget["ours_hiding_target"]
            goal_sets = {gs: {"task": row["task"], "observe": {"observers": row["observe"]},
                              "zero_shot_n12": row.get("zero_shot_n12")}
                         for gs, row in by_gs.items() if "observe" in row}
            if goal_sets:
                out.append({"method": m, "settings": settings, "seed": r["seed"], "source": "train all",
                            "label": f"train all: {m}, seed {r['seed']}", "goal_sets": goal_sets})
    return out


def _settings_key(settings: dict[str, Any]) -> str:
    return ", ".join(f"{k}={float(v) if k == 'hiding_weight' else v}" for k, v in sorted(settings.items())) or "—"


_SHORT = {"hiding_weight=": "λ=", "observer_steps=": "steps=", "reset_every=": "reset=", "warmup_steps=": "warmup=",
          "blind_followers=True": "blind followers", "reward=": "", "chain=": "", "hiding_target=": "target "}


def _short(settings: str) -> str:
    """A point's settings as the figure annotates them (``hiding_weight=10.0, observer_steps=16`` → ``λ=10.0, steps=16``)."""
    for long, short in _SHORT.items():
        settings = settings.replace(long, short)
    return settings


def merge_points(swept: list[dict[str, Any]], runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A sweep's points and the `train all` runs' learned methods; where both hold the same method,
    settings and seed, the sweep's point (measured by the sweep's own observe settings) is kept for
    the goal sets it measured and the run's for the others."""
    have = {(r["method"], _settings_key(r["settings"]), r["seed"]): set(r["goal_sets"]) for r in swept}
    out = list(swept)
    for p in pipeline_points(runs):
        taken = have.get((p["method"], _settings_key(p["settings"]), p["seed"]), set())
        rest = {gs: v for gs, v in p["goal_sets"].items() if gs not in taken}
        if rest:
            out.append({**p, "goal_sets": rest})
    return out


def frontier_groups(results: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Sweep points grouped by method and settings (one entry per seed)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["method"], _settings_key(r["settings"])), []).append(r)
    return dict(sorted(groups.items(), key=lambda kv: (list(COLORS).index(kv[0][0]), kv[0][1])))


def zero_shot_n12(point: dict[str, Any], gs: str) -> float | None:
    """Success at n = 12 of a team trained at n = 6, on goal set ``gs``: a `train all` run's evaluation
    (``zero_shot_n12``), a sweep point's training stage's own test (``stage_eval``; points measured
    before results kept it have none)."""
    row = point["goal_sets"].get(gs, {}).get("zero_shot_n12") or (point.get("stage_eval") or {}).get(f"n12_{gs}")
    return None if row is None else row.get("success_rate")


def _partial_cell(values: list[float | None]) -> str:
    """``cell``, saying over how many of the seeds when some have no value (points kept from before)."""
    have = sum(v is not None for v in values)
    return cell(values) + (f" ({have} of {len(values)} seeds)" if 0 < have < len(values) else "")


def _observer_cells(obs: list[dict[str, Any]]) -> list[str]:
    """Fresh Scalable-LSTM, fresh SetObserver, the better of them, SetObserver at step 20."""
    return [cell([o.get("scalable_lstm", {}).get("accuracy") for o in obs]),
            cell([o.get("set_observer", {}).get("accuracy") for o in obs]),
            cell([_best_observer(o) for o in obs]),
            cell([o.get("set_observer", {}).get("accuracy_step20") for o in obs])]


def frontier_table(results: list[dict[str, Any]], evals: list[dict]) -> list[str]:
    """Success against fresh-observer accuracy: every group of points (a sweep's and the `train all`
    runs' learned methods; mean ± 95 % t-interval over seeds) and the runs' other methods (Scripted PD,
    Zheng et al., the oracle), per goal set."""
    lines = ["| method | settings | goal set | seeds | success | zero-shot n = 12 | fresh Scalable-LSTM | fresh SetObserver | best observer "
             "| SetObserver at step 20 | its own SetObserver at the end of training |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    goal_sets = [gs for gs in GOAL_SETS if any(gs in r["goal_sets"] for r in results)]
    for (method, settings), rows in frontier_groups(results).items():
        for gs in goal_sets:
            here = [r for r in rows if gs in r["goal_sets"]]
            got = [r["goal_sets"][gs] for r in here]
            if not got:
                continue
            lines.append("| " + " | ".join([
                NAMES[method], settings, GOAL_SETS[gs], ", ".join(str(r["seed"]) for r in here),
                cell([g["task"]["success_rate"] for g in got]), _partial_cell([zero_shot_n12(r, gs) for r in here]),
                *_observer_cells([g["observe"]["observers"] for g in got]),
                cell([(r.get("training_observers") or {}).get("set_observer") for r in here])]) + " |")
    for m in (m for m in methods_in(evals) if m not in SWEPT):
        for gs in goal_sets:
            obs = values_at(evals, m, gs, "observe")
            if not obs:
                continue
            lines.append("| " + " | ".join([
                NAMES[m], "`train all` run", GOAL_SETS[gs], ", ".join(str(i) for i in range(len(obs))),
                cell(values_at(evals, m, gs, "task", "success_rate")),
                cell(values_at(evals, m, gs, "zero_shot_n12", "success_rate")), *_observer_cells(obs), "—"]) + " |")
    return lines


OBSERVER_TARGET, SUCCESS_TARGET = 0.5, 0.9
"""Issue 15's target: both fresh observers at most 0.5 at the final step, success at least 0.9."""
TASK_TARGET, N12_TARGET = 0.95, 0.8
"""Issue 14's task targets for Naive MARL, Ours and Co-trained: success on each goal set, zero-shot n = 12."""


def _mean(values: list[float | None]) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _pair(values: dict[str, float | None]) -> str:
    return " / ".join("—" if values[gs] is None else f"{values[gs]:.3f}" for gs in GOAL_SETS)


def _seeds(points: list[dict[str, Any]]) -> str:
    if not points:
        return ""
    return f" (seed{'s' if len(points) > 1 else ''} {', '.join(str(p['seed']) for p in points)})"


def _overlap(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two settings' seed intervals (95 % t) of the better fresh observer's accuracy overlap
    on every goal set; a setting with one seed has no interval and is never called close."""
    if len(a["points"]) < 2 or len(b["points"]) < 2:
        return False
    for gs in GOAL_SETS:
        (ma, ha), (mb, hb) = (ci95([_best_observer(p["goal_sets"][gs]["observe"]["observers"]) for p in x["points"]])
                              for x in (a, b))
        if abs(ma - mb) > ha + hb:
            return False
    return True


def frontier_findings(results: list[dict[str, Any]]) -> list[str]:
    """What the frontier's learned settings say about the targets, computed from their points (means
    over seeds; goal sets in the order paper's region / goal at top): which settings meet issue 15's
    target, the one that hides best among those that keep the task, how the observers a team trained
    against ended training against fresh ones, and per seed, issue 14's task targets."""
    rows = []
    for (method, settings), points in frontier_groups(results).items():
        if not all(gs in p["goal_sets"] for p in points for gs in GOAL_SETS):
            continue  # a setting is judged on both goal sets
        label = NAMES[method] + ("" if settings == "—" else f" ({settings})")
        success = {gs: _mean([p["goal_sets"][gs]["task"]["success_rate"] for p in points]) for gs in GOAL_SETS}
        best = {gs: _mean([_best_observer(p["goal_sets"][gs]["observe"]["observers"]) for p in points]) for gs in GOAL_SETS}
        fresh_set = {gs: _mean([p["goal_sets"][gs]["observe"]["observers"].get("set_observer", {}).get("accuracy")
                                for p in points]) for gs in GOAL_SETS}
        own = _mean([(p.get("training_observers") or {}).get("set_observer") for p in points])
        rows.append({"method": method, "label": label, "points": points, "success": success, "best": best,
                     "fresh_set": fresh_set, "own": own})
    if not rows:
        return []
    met = [r["label"] for r in rows
           if all(r["best"][gs] <= OBSERVER_TARGET and r["success"][gs] >= SUCCESS_TARGET for gs in GOAL_SETS)]
    lines = [f"- Issue 15's target (both fresh observers at most {OBSERVER_TARGET} at the final step, success at least "
             f"{SUCCESS_TARGET}, on each goal set, means over seeds): met by {', '.join(met) if met else 'no setting'}."]
    keep = [r for r in rows if all(r["success"][gs] >= SUCCESS_TARGET for gs in GOAL_SETS)]
    if keep:  # ranked among the settings with the most seeds: a setting still missing seeds is named apart
        most = max(len(r["points"]) for r in keep)
        partial = [o for o in keep if len(o["points"]) < most]
        keep = [o for o in keep if len(o["points"]) == most]
        r = min(keep, key=lambda r: max(r["best"].values()))
        n = len(r["points"])
        lines.append(f"- Of the settings with success at least {SUCCESS_TARGET} on each goal set, the one whose leader the "
                     f"better fresh observer finds least often: {r['label']}, {_pair(r['best'])} (success "
                     f"{_pair(r['success'])}; {n} seed{'s' if n > 1 else ''}).")
        close = [o["label"] for o in keep if o is not r and _overlap(o, r)]
        if close:
            lines.append(f"  Its seeds' 95 % interval of that figure overlaps, on each goal set, that of: "
                         f"{', '.join(close)}.")
        if partial:
            lines.append(f"  Not ranked until they have {most} seeds: " + "; ".join(
                f"{o['label']} {_pair(o['best'])} ({len(o['points'])} seed{'s' if len(o['points']) > 1 else ''})"
                for o in partial) + ".")
    for r in rows:
        if r["own"] is not None:
            lines.append(f"- {r['label']}: the SetObserver it trained against found its leader {r['own']:.3f} of the time at "
                         f"the end of training; one trained afresh on its episodes finds it {_pair(r['fresh_set'])}.")
    seeds = []
    for r in rows:
        if r["method"] not in ("naive", "ours", "cotrained"):
            continue
        label, points = r["label"], r["points"]
        task = [p for p in points if all(p["goal_sets"][gs]["task"]["success_rate"] >= TASK_TARGET for gs in GOAL_SETS)]
        n12 = [p for p in task if all((zero_shot_n12(p, gs) or 0.0) >= N12_TARGET for gs in GOAL_SETS)]
        seeds.append(f"{label} {len(task)} of {len(points)}{_seeds(task)}, {len(n12)} with n = 12 as well{_seeds(n12)}")
    if seeds:
        lines.append(f"- Issue 14's task targets per seed (success at least {TASK_TARGET} on each goal set; zero-shot n = 12 at "
                     f"least {N12_TARGET} on each): " + "; ".join(seeds) + ".")
    return lines


def frontier_figure(results: list[dict[str, Any]], evals: list[dict], path: Path, n_agents: int = 6) -> None:
    """Success (new test) against the best fresh observer's accuracy: one panel per goal set (the
    whole range, chance as a line) and below it the same points over the range they occupy, with
    each point's settings written beside it."""
    plt = pyplot()
    goal_sets = [gs for gs in GOAL_SETS if any(gs in r["goal_sets"] for r in results) or
                 any(values_at(evals, m, gs, "observe") for m in methods_in(evals))]
    fig, axes = plt.subplots(2, len(goal_sets), figsize=(6.5 * len(goal_sets), 9.5), squeeze=False)
    for col, gs in enumerate(goal_sets):
        by_method: dict[str, list[tuple[float, float, float, float, str]]] = {}
        for (method, settings), rows in frontier_groups(results).items():
            got = [r["goal_sets"][gs] for r in rows if gs in r["goal_sets"]]
            if not got:
                continue
            x = ci95([_best_observer(g["observe"]["observers"]) for g in got])
            y = ci95([g["task"]["success_rate"] for g in got])
            by_method.setdefault(method, []).append((x[0], y[0], x[1], y[1], settings))
        fixed = []
        for m in (m for m in methods_in(evals) if m not in SWEPT):
            obs = values_at(evals, m, gs, "observe")
            if obs:
                fixed.append((m, float(np.mean([_best_observer(o) for o in obs])),
                              float(np.mean(values_at(evals, m, gs, "task", "success_rate")))))
        learned = [p for pts in by_method.values() for p in pts]
        for row, ax in enumerate((axes[0][col], axes[1][col])):
            for method, pts in by_method.items():
                pts.sort()
                ax.errorbar([p[0] for p in pts], [p[1] for p in pts], xerr=[p[2] for p in pts],
                            yerr=[p[3] for p in pts], marker="o", capsize=3, color=COLORS[method], label=NAMES[method],
                            ls="none" if row else "-")
                if row:  # a method's settings beside its points (a method swept at its only setting needs none)
                    for k, p in enumerate(pts):
                        if p[4] != "—":
                            ax.annotate(_short(p[4]), (p[0], p[1]), fontsize=7, xytext=(4, 4 - 9 * (k % 2)),
                                        textcoords="offset points")
            for m, x, y in fixed:
                ax.scatter([x], [y], marker="s", s=50, color=COLORS.get(m, "k"), edgecolor="k", zorder=5,
                           label=NAMES[m].split(" (")[0])
            ax.axvline(1 / n_agents, color="k", ls=":", lw=1, label=f"chance (1/{n_agents})")
            ax.set_xlabel("fresh-observer accuracy (the better observer, last step)")
            ax.set_ylabel("success rate")
            ax.grid(alpha=0.3)
        axes[0][col].set_xlim(0, 1.02)
        axes[0][col].set_ylim(0, 1.02)
        axes[0][col].set_title(f"Hiding–task frontier ({GOAL_SETS[gs]})")
        if learned:  # the lower panel: the range of the learned methods' means (the fixed points inside
            # it show; an interval wider than the panel runs off its edge rather than squeezing the rest)
            xs, ys = [p[0] for p in learned], [p[1] for p in learned]
            pad_x, pad_y = max(0.01, 0.25 * (max(xs) - min(xs))), max(0.01, 0.25 * (max(ys) - min(ys)))
            axes[1][col].set_xlim(max(0.0, min(xs) - pad_x), min(1.02, max(xs) + pad_x))
            axes[1][col].set_ylim(max(0.0, min(ys) - pad_y), min(1.02, max(ys) + pad_y))
        axes[1][col].set_title(f"the learned methods close up ({GOAL_SETS[gs]})")
    uniq: dict[str, Any] = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            uniq.setdefault(label, handle)
    fig.legend(uniq.values(), uniq.keys(), loc="lower center", ncol=min(5, len(uniq)), fontsize=8)
    save_figure(fig, path, 120, rect=(0, 0.07, 1, 1))


def frontier_section(sweep: Path, runs: list[dict[str, Any]], out_dir: Path) -> list[str]:
    """The report's frontier section (and ``frontier.png`` in ``out_dir``) from a sweep folder."""
    from training.pipeline.sweep import load_sweep, sweep_results

    swept = sweep_results(sweep)
    if not swept:
        return ["## Hiding–task frontier", "", f"(no finished points in {sweep} yet)", ""]
    return _section(sweep, load_sweep(sweep / "sweep.toml"), swept, runs, out_dir)


def stored_frontier_section(frontier: dict[str, Any], runs: list[dict[str, Any]], out_dir: Path) -> list[str]:
    """The same section from a frontier a bundled ``metrics.json`` keeps (its sweep file's text and
    its points' results), for runs bundled after the sweep's folder is gone."""
    from training.pipeline.sweep import parse_sweep

    sweep = Path(frontier["sweep"])
    spec = parse_sweep(frontier["sweep_file"], sweep / "sweep.toml")
    return _section(sweep, spec, frontier["results"], runs, out_dir)


def _section(sweep: Path, spec, swept: list[dict[str, Any]], runs: list[dict[str, Any]], out_dir: Path) -> list[str]:
    seconds = sum(r["train_seconds"] + r.get("measure_seconds", 0) for r in swept)
    results = merge_points(swept, runs)
    evals = [r["evaluation"] for r in runs]
    frontier_figure(results, evals, out_dir / "frontier.png")
    obs = spec.observe
    return ["## Hiding–task frontier", "",
            f"Sweep `{spec.name}` (`leaderid sweep {sweep / 'sweep.toml'}`): budget `{spec.budget}`, seeds "
            f"{list(spec.seeds)}, {len(swept)} finished points of {len(spec.points)}, {seconds / 3600:.2f} "
            f"CPU-hours of training and measuring; the learned methods of the `train all` run(s) join the points "
            f"of the same settings. Fresh observers trained on {obs.get('train_episodes', 1000)} of each team's "
            f"episodes and tested on {obs.get('test_episodes', 500)}; success on {obs.get('episodes', 1000)} test "
            "episodes (the evaluation's seeds); zero-shot n = 12: success of the n = 6 team with twelve agents, on "
            "the training stage's own 1000 test episodes for a sweep point (— for points stored before their results "
            "kept it) and on the evaluation's for a `train all` run.", "",
            "![frontier](frontier.png)", "", *frontier_table(results, evals), "", *frontier_findings(results), ""]
