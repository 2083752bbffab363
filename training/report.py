"""``leaderid report RUN_DIR [RUN_DIR ...]``: the paper's comparison as markdown with PNG figures.

Each RUN_DIR is one ``leaderid train all`` folder (one training seed). Every table shows both goal
sets (the paper's region and the goal at the top) and the oracle as the physical reference row;
with several folders, cells are the mean ± a 95 % t-interval across seeds.

Normalisation (the paper plots both rewards "normalized between 0 and 1" without saying how):
task reward → the share of its start distance to the goal each agent covered, averaged over
agents and episodes (1 = every agent on the goal); identity-hiding reward → the share of steps at
which the frozen adversary did *not* name the true leader (1 = never caught).

The README tables are rendered here too (``readme_blocks``), from the committed
``training/bundled/metrics.json``, so that no number in prose is typed by hand.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["NAMES", "write_report", "load_run", "readme_blocks", "ci95"]

NAMES = {"oracle": "Oracle (all agents told the goal)", "scripted_pd": "Scripted PD", "zheng": "Zheng et al.",
         "naive": "Naive MARL", "ours": "Ours", "cotrained": "Co-trained", "robust": "Robust"}
GOAL_SETS = {"region": "paper's region", "top": "goal at top"}
ARCH_NAMES = {"random": "Random guess", "lstm": "LSTM", "cnn": "Zheng et al. (CNN)", "scalable_lstm": "Scalable-LSTM"}


def load_run(run: Path) -> dict[str, Any]:
    """A finished pipeline folder as one dict: budget, seed, evaluation, Table I rows, stage seconds."""
    marker = run / "evaluation" / "stage.json"
    if not marker.is_file():
        raise ValueError(f"{run} has no finished evaluation stage; run `leaderid train all --out {run}` to finish it")
    pipeline = json.loads((run / "pipeline.json").read_text())
    from training.pipeline import STAGES

    stages = {}
    for name in STAGES:
        if (run / name / "stage.json").is_file():
            info = json.loads((run / name / "stage.json").read_text())
            stages[name] = {"seconds": info["seconds"], "provenance": info.get("provenance")}
    table = run / "table" / "summary.json"
    return {"budget_name": pipeline["budget_name"], "budget": pipeline["budget"], "seed": pipeline["seed"],
            "evaluation": json.loads(marker.read_text())["result"], "stages": stages,
            "table": json.loads(table.read_text())["rows"] if table.is_file() else []}


def ci95(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of a 95 % t-interval (0 for one value)."""
    arr = np.asarray(values, dtype=float)
    if len(arr) < 2:
        return float(arr.mean()), 0.0
    from scipy.stats import t

    return float(arr.mean()), float(t.ppf(0.975, len(arr) - 1) * arr.std(ddof=1) / np.sqrt(len(arr)))


def _cell(values: list[float], digits: int = 3) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    mean, half = ci95(values)
    return f"{mean:.{digits}f}" + (f" ± {half:.{digits}f}" if len(values) > 1 else "")


def _methods(evals: list[dict]) -> list[str]:
    return [m for m in NAMES if any(m in e for e in evals)]


def _get(evals: list[dict], method: str, gs: str, *path: str) -> list[float]:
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


# ------------------------------------------------------------------------------------------ tables

def comparison_table(evals: list[dict]) -> list[str]:
    """The headline table: success and hiding, both goal sets, one row per method and the oracle."""
    lines = ["| method | goal set | success | strict success | leader at goal | task reward | success n = 12 (zero-shot) "
             "| frozen adversary | fresh Scalable-LSTM | fresh SetObserver | best hand-made rule |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in _methods(evals):
        for gs, gs_name in GOAL_SETS.items():
            rules = [best_rule(e[m][gs]) for e in evals if m in e]
            rule = _cell([acc for _, acc in rules]) + (f" ({rules[0][0]})" if rules else "")
            lines.append("| " + " | ".join([
                NAMES[m], gs_name, _cell(_get(evals, m, gs, "task", "success_rate")),
                _cell(_get(evals, m, gs, "task", "strict_success_rate")),
                _cell(_get(evals, m, gs, "task", "leader_at_goal_rate")),
                _cell(_get(evals, m, gs, "task", "task_reward"), 1),
                _cell(_get(evals, m, gs, "zero_shot_n12", "success_rate")),
                _cell(_get(evals, m, gs, "frozen_adversary_accuracy")),
                _cell(_get(evals, m, gs, "observe", "scalable_lstm", "accuracy")),
                _cell(_get(evals, m, gs, "observe", "set_observer", "accuracy")), rule]) + " |")
    return lines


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


def success_by_goal_height(run: Path, methods: list[str], episodes: int, seed: int) -> list[str]:
    """Success in the paper's region by goal height: where the learned teams fail."""
    from sim.rollout import rollout
    from training.goals import eval_scenario
    from training.pipeline import method_controller

    bins = ((0.0, 0.3), (0.3, 0.6), (0.6, 0.9))
    lines = ["| method | " + " | ".join(f"goal y in [{lo}, {hi})" for lo, hi in bins) + " |", "|---" * 4 + "|"]
    for m in methods:
        ep = rollout(method_controller(run, m), eval_scenario(6, "region"), episodes, seed + 7000)
        ok, y = ep.success(), ep.goal[:, 1]
        lines.append(f"| {NAMES[m]} | " + " | ".join(f"{ok[(y >= lo) & (y < hi)].mean():.3f} ({((y >= lo) & (y < hi)).sum()})"
                                                      for lo, hi in bins) + " |")
    return lines


def timings(runs: list[dict]) -> list[str]:
    stages = list(dict.fromkeys(s for r in runs for s in r["stages"]))
    lines = ["| stage | " + " | ".join(f"seed {r['seed']}" for r in runs) + " |", "|---" * (1 + len(runs)) + "|"]
    for s in stages:
        lines.append(f"| {s} | " + " | ".join(f"{r['stages'].get(s, {}).get('seconds', float('nan')):,.0f} s" for r in runs) + " |")
    lines.append("| **total** | " + " | ".join(f"{sum(v['seconds'] for v in r['stages'].values()) / 60:.1f} min"
                                             for r in runs) + " |")
    return lines


def findings(evals: list[dict]) -> list[str]:
    """Plain statements computed from the numbers, favourable or not."""
    methods = _methods(evals)
    out = []

    def mean(m: str, gs: str, *path: str) -> float:
        return float(np.mean(_get(evals, m, gs, *path)))

    for gs, gs_name in GOAL_SETS.items():
        if "ours" in methods and "naive" in methods:
            out.append(f"- {gs_name}: the frozen adversary finds the leader of Naive MARL "
                       f"{mean('naive', gs, 'frozen_adversary_accuracy'):.3f} of the time and of Ours "
                       f"{mean('ours', gs, 'frozen_adversary_accuracy'):.3f}.")
        fresh = [m for m in methods if _get(evals, m, gs, "observe", "set_observer", "accuracy")]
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


# ----------------------------------------------------------------------------------------- figures

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bar_figure(evals: list[dict], gs: str, path: Path) -> None:
    plt = _plt()
    methods = [m for m in _methods(evals) if m != "oracle"]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    width, x = 0.38, np.arange(len(methods))
    for k, (key, label) in enumerate((("task_reward_normalized", "task reward"),
                                       ("identity_hiding_normalized", "identity-hiding reward"))):
        stats = [ci95(_get(evals, m, gs, key)) for m in methods]
        ax.bar(x + (k - 0.5) * width, [s[0] for s in stats], width, yerr=[s[1] for s in stats], capsize=3, label=label)
    ax.set_xticks(x, [NAMES[m] for m in methods])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("normalised (0–1)")
    ax.legend(loc="lower right")
    ax.set_title(f"Task and identity-hiding reward ({GOAL_SETS[gs]}), {len(evals)} seed(s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _snapshots(run: Path, out: Path, seed: int) -> list[str]:
    """Zheng et al., Ours and Robust for the same goal; Ours and Robust for three goals (goal at top)."""
    from training.adversary_data import rollout_episodes
    from training.pipeline import method_controller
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


# --------------------------------------------------------------------------------------- frontier

OBSERVER_NAMES = {"scalable_lstm": "Scalable-LSTM", "set_observer": "SetObserver"}
COLORS = {"naive": "tab:blue", "ours": "tab:orange", "cotrained": "tab:green", "robust": "tab:red",
          "scripted_pd": "tab:gray", "zheng": "tab:purple", "oracle": "black"}


def _best_observer(observe: dict[str, Any]) -> float:
    """The fresh-observer figure of one team: the more accurate of its observers (final step)."""
    return max(v["accuracy"] for v in observe.values())


SWEPT = ("naive", "ours", "cotrained", "robust")
"""Methods a sweep trains: their `train all` runs join the sweep's points of the same settings."""


def pipeline_points(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The learned methods of `train all` runs as frontier points (settings as the sweep names them)."""
    out = []
    for r in runs:
        for m in SWEPT:
            by_gs = r["evaluation"].get(m)
            if not by_gs:
                continue
            settings = ({} if m == "naive" else {"hiding_weight": 1.0} if m in ("ours", "cotrained")
                        else dict(r["budget"].get("robust") or {}))
            goal_sets = {gs: {"task": row["task"], "observe": {"observers": row["observe"]}}
                         for gs, row in by_gs.items() if "observe" in row}
            if goal_sets:
                out.append({"method": m, "settings": settings, "seed": r["seed"], "source": "train all",
                            "label": f"train all: {m}, seed {r['seed']}", "goal_sets": goal_sets})
    return out


def _settings_key(settings: dict[str, Any]) -> str:
    return ", ".join(f"{k}={float(v) if k == 'hiding_weight' else v}" for k, v in sorted(settings.items())) or "—"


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


def frontier_table(results: list[dict[str, Any]], evals: list[dict]) -> list[str]:
    """Success against fresh-observer accuracy: every group of points (a sweep's and the `train all`
    runs' learned methods; mean ± 95 % t-interval over seeds) and the runs' other methods (Scripted PD,
    Zheng et al., the oracle), per goal set."""
    lines = ["| method | settings | goal set | seeds | success | fresh Scalable-LSTM | fresh SetObserver | best observer "
             "| SetObserver at step 20 | its own SetObserver at the end of training |", "|---|---|---|---|---|---|---|---|---|---|"]
    goal_sets = [gs for gs in GOAL_SETS if any(gs in r["goal_sets"] for r in results)]
    for (method, settings), rows in frontier_groups(results).items():
        for gs in goal_sets:
            here = [r for r in rows if gs in r["goal_sets"]]
            got = [r["goal_sets"][gs] for r in here]
            if not got:
                continue
            obs = [g["observe"]["observers"] for g in got]
            lines.append("| " + " | ".join([
                NAMES[method], settings, GOAL_SETS[gs], ", ".join(str(r["seed"]) for r in here),
                _cell([g["task"]["success_rate"] for g in got]),
                _cell([o.get("scalable_lstm", {}).get("accuracy") for o in obs]),
                _cell([o.get("set_observer", {}).get("accuracy") for o in obs]),
                _cell([_best_observer(o) for o in obs]),
                _cell([o.get("set_observer", {}).get("accuracy_step20") for o in obs]),
                _cell([(r.get("training_observers") or {}).get("set_observer") for r in here])]) + " |")
    for m in (m for m in _methods(evals) if m not in SWEPT):
        for gs in goal_sets:
            obs = _get(evals, m, gs, "observe")
            if not obs:
                continue
            lines.append("| " + " | ".join([
                NAMES[m], "`train all` run", GOAL_SETS[gs], ", ".join(str(i) for i in range(len(obs))),
                _cell(_get(evals, m, gs, "task", "success_rate")),
                _cell([o.get("scalable_lstm", {}).get("accuracy") for o in obs]),
                _cell([o.get("set_observer", {}).get("accuracy") for o in obs]),
                _cell([_best_observer(o) for o in obs]),
                _cell([o.get("set_observer", {}).get("accuracy_step20") for o in obs]), "—"]) + " |")
    return lines


def frontier_figure(results: list[dict[str, Any]], evals: list[dict], path: Path, n_agents: int = 6) -> None:
    """Success (new test) against the best fresh observer's accuracy: one panel per goal set (the
    whole range, chance as a line) and below it the same points over the range they occupy, with
    each point's settings written beside it."""
    plt = _plt()
    goal_sets = [gs for gs in GOAL_SETS if any(gs in r["goal_sets"] for r in results) or
                 any(_get(evals, m, gs, "observe") for m in _methods(evals))]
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
        for m in (m for m in _methods(evals) if m not in SWEPT):
            obs = _get(evals, m, gs, "observe")
            if obs:
                fixed.append((m, float(np.mean([_best_observer(o) for o in obs])),
                              float(np.mean(_get(evals, m, gs, "task", "success_rate")))))
        learned = [p for pts in by_method.values() for p in pts]
        for row, ax in enumerate((axes[0][col], axes[1][col])):
            for method, pts in by_method.items():
                pts.sort()
                ax.errorbar([p[0] for p in pts], [p[1] for p in pts], xerr=[p[2] for p in pts],
                            yerr=[p[3] for p in pts], marker="o", capsize=3, color=COLORS[method], label=NAMES[method],
                            ls="none" if row else "-")
                if row:
                    for k, p in enumerate(pts):
                        ax.annotate(p[4].replace("hiding_weight=", "λ=").replace("observer_steps=", "steps="),
                                    (p[0], p[1]), fontsize=7, xytext=(4, 4 - 9 * (k % 2)), textcoords="offset points")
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
        if learned:  # the lower panel: the learned methods' range (the fixed points inside it show)
            xs = [p[0] - p[2] for p in learned] + [p[0] + p[2] for p in learned]
            ys = [p[1] - p[3] for p in learned] + [p[1] + p[3] for p in learned]
            pad_x, pad_y = max(0.01, 0.1 * (max(xs) - min(xs))), max(0.01, 0.1 * (max(ys) - min(ys)))
            axes[1][col].set_xlim(max(0.0, min(xs) - pad_x), min(1.02, max(xs) + pad_x))
            axes[1][col].set_ylim(max(0.0, min(ys) - pad_y), min(1.02, max(ys) + pad_y))
        axes[1][col].set_title(f"the learned methods close up ({GOAL_SETS[gs]})")
    uniq: dict[str, Any] = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            uniq.setdefault(label, handle)
    fig.legend(uniq.values(), uniq.keys(), loc="lower center", ncol=min(5, len(uniq)), fontsize=8)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def frontier_section(sweep: Path, runs: list[dict[str, Any]], out_dir: Path) -> list[str]:
    from training.sweep import load_sweep, sweep_results

    swept = sweep_results(sweep)
    if not swept:
        return ["## Hiding–task frontier", "", f"(no finished points in {sweep} yet)", ""]
    spec = load_sweep(sweep / "sweep.toml")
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
            "episodes (the evaluation's seeds).", "",
            "![frontier](frontier.png)", "", *frontier_table(results, evals), ""]


# ------------------------------------------------------------------------------------------ report

def write_report(run_dirs: list[str | Path], out: str | Path | None = None, sweep: str | Path | None = None) -> Path:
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
             "step; best hand-made rule: the most accurate of the rules in `training/observers.py`. Chance is "
             "1/6 ≈ 0.167.", "",
             "## Comparison", "", *comparison_table(evals), "", "### What the numbers say", "", *findings(evals), ""]
    for gs in GOAL_SETS:
        _bar_figure(evals, gs, out_dir / f"rewards_{gs}.png")
        lines += [f"![rewards, {GOAL_SETS[gs]}](rewards_{gs}.png)", ""]

    if sweep is not None:
        lines += frontier_section(Path(sweep), runs, out_dir)
    lines += ["### Success in the paper's region by goal height", "",
              "The same test episodes as the table above; in brackets the number of episodes in each band.", "",
              *success_by_goal_height(paths[0], _methods(evals), budget["eval_episodes"], seeds[0]), ""]
    lines += ["## Table I: leader identification (stage 2), Naive MARL", "", *table_one(runs[0]["table"]), "",
              *table_one_findings(runs[0]["table"]), ""]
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
    lines += ["## Hand-made rules", "", "| method | goal set | " + " | ".join(_rule_names(evals)) + " |",
              "|---" * (2 + len(_rule_names(evals))) + "|"]
    for m in _methods(evals):
        for gs, gs_name in GOAL_SETS.items():
            lines.append(f"| {NAMES[m]} | {gs_name} | " + " | ".join(
                _cell(_get(evals, m, gs, "observers", o)) for o in _rule_names(evals)) + " |")
    lines += ["", "## Time per stage", "", *timings(runs), ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


def _rule_names(evals: list[dict]) -> list[str]:
    return sorted({o for e in evals for m in e for gs in e[m] for o in e[m][gs]["observers"]})


# ------------------------------------------------------------------------------------ README blocks

def _frontier_block(metrics: dict[str, Any], run: dict[str, Any]) -> str:
    import tomllib

    front = metrics["frontier"]
    spec = tomllib.loads(front["sweep_file"])
    done = front["results"]
    hours = sum(r["train_seconds"] + r.get("measure_seconds", 0) for r in done) / 3600
    head = (f"Sweep `{spec.get('name')}` (`training/sweeps/frontier.toml`, budget `{spec.get('budget')}`): "
            f"{len(done)} points finished, {hours:.2f} CPU-hours of training and measuring (one torch thread "
            f"per point); with them the bundled `train all` run's learned methods (seed {metrics['seed']}; where the "
            f"sweep has a point of the same settings and seed, the sweep's figures for the goal sets it measured) "
            f"and its other methods as fixed points.")
    made = front.get("made_by")
    if made:
        head += (f" Bundled by `{made.get('command', '?')}` at commit `{made.get('commit', '?')[:12]}`; figure: "
                 "`training/bundled/figures/report/frontier.png`.")
    table = frontier_table(merge_points(done, [{**run, "budget": metrics["budget"]}]), [run["evaluation"]])
    return head + "\n\n" + "\n".join(table)


def readme_blocks(metrics: dict[str, Any]) -> dict[str, str]:
    """Markdown blocks for the READMEs from ``training/bundled/metrics.json`` (see ``training.bundle``)."""
    run = {"evaluation": metrics["evaluation"], "table": metrics["table"], "stages": metrics["stages"],
           "seed": metrics["seed"]}
    stage_of = {"naive.pt": "naive", "ours.pt": "ours", "cotrained.pt": "cotrained", "robust.pt": "robust",
                "scalable_lstm.pt": "adversary",
                "zheng.json": "zheng"}
    artifacts = ["| file | stage | seconds | commit | sha256 |", "|---|---|---|---|---|"]
    for name, digest in metrics.get("artifacts", {}).items():
        stage = metrics["stages"].get(stage_of.get(name, ""), {})
        commit = (stage.get("provenance") or {}).get("commit", "unknown")
        artifacts.append(f"| `{name}` | {stage_of.get(name, '—')} | {stage.get('seconds', float('nan')):,.0f} | "
                         f"`{commit[:12]}{'+dirty' if commit.endswith('+dirty') else ''}` | `{digest[:12]}` |")
    made = metrics.get("made_by", {})
    return {
        "artifacts": "\n".join(artifacts) + f"\n\nBundled by `{made.get('command', '?')}` at commit "
                                           f"`{made.get('commit', '?')[:12]}` from `leaderid train all` in `{metrics.get('run', '?')}` "
                                           f"(budget `{metrics.get('budget_name', '?')}`, seed {metrics.get('seed', '?')}); "
                                           f"torch {made.get('packages', {}).get('torch', '?')}.",
        "comparison": "\n".join(comparison_table([run["evaluation"]])),
        "findings": "\n".join(findings([run["evaluation"]])),
        "table1": "\n".join(table_one(run["table"]) + [""] + table_one_findings(run["table"])),
        "timings": "\n".join(timings([run])),
        "frontier": _frontier_block(metrics, run) if metrics.get("frontier") else "(no sweep bundled)",
    }
