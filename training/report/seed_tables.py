"""The comparison tables over seeds: each cell the mean with its 95 % t-interval and each seed's own figure.

Rendered from seed-store entries (``training.report.seeds``): the bundled store for the READMEs and the
results pages, the runs given to ``leaderid report`` for its report. With one seed a cell is that seed's
figure and the caption says "n = 1 seed": no interval is drawn from one value.
"""

from __future__ import annotations

from typing import Any

from training.report.tables import GOAL_SETS, NAMES, ci95
from training.report.tables import cell as seed_cell

__all__ = ["seed_cell", "seeds_caption", "seeds_list", "comparison_table", "observers_table", "headline_table", "seed_position",
           "table_one_over_seeds", "TARGETS", "target_rows", "targets_table"]

OBSERVERS = {"scalable_lstm": "fresh Scalable-LSTM", "set_observer": "fresh SetObserver"}


def seeds_caption(entries: list[dict[str, Any]]) -> str:
    seeds = [e["seed"] for e in entries]
    if len(seeds) == 1:
        return f"Seed {seeds[0]} only (n = 1 seed): each cell is that seed's figure; no interval."
    return (f"Seeds {', '.join(map(str, seeds))} (n = {len(seeds)} seeds): each cell is the mean over the seeds ± the "
            f"half-width of its 95 % t-interval (t at 0.975 with n − 1 degrees of freedom × sd / √n), then each "
            f"seed's own figure in brackets, in seed order ({' / '.join(map(str, seeds))}).")


def seeds_list(entries: list[dict[str, Any]]) -> list[str]:
    """Which seeds the tables are over, and the command and commit that made each."""
    lines = ["| seed | command | commit | CPU |", "|---|---|---|---|"]
    for e in entries:
        cpu = e.get("cpu") or {}
        lines.append(f"| {e['seed']} | `{e.get('command') or '?'}` | `{(e.get('commit') or '?')[:12]}` | "
                     f"{cpu.get('model', '?')} ({cpu.get('torch_capability', '?')}) |")
    return lines


def seed_position(entries: list[dict[str, Any]], seed: int) -> list[str]:
    """Where one seed (the bundled one) falls among the others on the headline table's figures of the
    trained methods: how often it is the highest or the lowest, and how far from the others' mean."""
    others = [e for e in entries if e["seed"] != seed]
    mine = next((e for e in entries if e["seed"] == seed), None)
    if mine is None or not others:
        return []
    measures = [("n6", "success"), ("n12", "success"), ("n6", "frozen_adversary"),
                *(("n6", "fresh_observers", o, "final") for o in OBSERVERS)]
    label = {("n6", "success"): "success n = 6", ("n12", "success"): "success n = 12",
             ("n6", "frozen_adversary"): "frozen adversary",
             **{("n6", "fresh_observers", o, "final"): name for o, name in OBSERVERS.items()}}
    rows = []
    for m in (m for m in ("zheng", "naive", "ours", "cotrained", "robust") if m in mine.get("results", {})):
        for gs in GOAL_SETS:
            for path in measures:
                v = _at(mine, m, gs, *path)
                rest = [x for x in (_at(e, m, gs, *path) for e in others) if x is not None]
                if v is not None and rest:
                    rows.append((f"{NAMES[m]} {label[path]} ({GOAL_SETS[gs]})", v, rest))
    if not rows:
        return []
    high = sum(v > max(rest) for _, v, rest in rows)
    low = sum(v < min(rest) for _, v, rest in rows)
    gaps = [(abs(v - sum(rest) / len(rest)), name, v, sum(rest) / len(rest)) for name, v, rest in rows]
    gap, name, v, mean = max(gaps)
    return [f"- Seed {seed} (the bundled teams) against seeds {', '.join(str(e['seed']) for e in others)}, on the "
            f"headline table's {len(rows)} figures of the trained methods: above all of them in {high}, below all of them "
            f"in {low}, among them in {len(rows) - high - low}; on average {sum(g[0] for g in gaps) / len(gaps):.3f} from "
            f"their mean, at most {gap:.3f} ({name}: {v:.3f} against {mean:.3f})."]


def _at(entry: dict[str, Any], method: str, gs: str, *path: str) -> Any:
    node: Any = entry.get("results", {}).get(method, {}).get(gs)
    for key in path:
        node = node.get(key) if isinstance(node, dict) else None
    return node


def _values(entries: list[dict[str, Any]], method: str, gs: str, *path: str) -> list[float | None]:
    return [_at(e, method, gs, *path) for e in entries]


def _methods(entries: list[dict[str, Any]]) -> list[str]:
    return [m for m in NAMES if any(m in e.get("results", {}) for e in entries)]


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in rows)]


def comparison_table(entries: list[dict[str, Any]]) -> list[str]:
    """Success and hiding, both goal sets, one row per method and the oracle (n = 6; success at n = 12
    zero-shot). The white-box column (the observer that knows a learned team's follower head) is there
    when a seed measured it."""
    methods = _methods(entries)
    whitebox = any(v is not None for m in methods for gs in GOAL_SETS
                   for v in _values(entries, m, gs, "n6", "whitebox", "final"))
    header = ["method", "goal set", "success", "strict success", "leader at goal", "task reward",
              "success n = 12 (zero-shot)", "frozen adversary", *OBSERVERS.values(),
              *(["white-box (knows the follower head)"] if whitebox else []), "best hand-made rule"]
    rows = []
    for m in methods:
        for gs, gs_name in GOAL_SETS.items():
            rules = [_at(e, m, gs, "n6", "best_rule") for e in entries]
            names = sorted({r["name"] for r in rules if r})
            cells = [NAMES[m], gs_name, *(seed_cell(_values(entries, m, gs, "n6", k)) for k in
                                          ("success", "strict_success", "leader_at_goal")),
                     seed_cell(_values(entries, m, gs, "n6", "task_reward"), 1),
                     seed_cell(_values(entries, m, gs, "n12", "success")),
                     seed_cell(_values(entries, m, gs, "n6", "frozen_adversary")),
                     *(seed_cell(_values(entries, m, gs, "n6", "fresh_observers", o, "final")) for o in OBSERVERS)]
            if whitebox:
                cells.append(seed_cell(_values(entries, m, gs, "n6", "whitebox", "final")))
            rule = seed_cell([r["accuracy"] if r else None for r in rules])
            cells.append(rule + (f" ({', '.join(names)})" if names else ""))
            rows.append(cells)
    return _table(header, rows)


def observers_table(entries: list[dict[str, Any]]) -> list[str]:
    """Each fresh observer's accuracy at the final step and at step 20 of 50 (n = 6)."""
    header = ["method", "goal set", *(f"{name} {when}" for name in OBSERVERS.values() for when in ("final step", "step 20"))]
    rows = [[NAMES[m], gs_name, *(seed_cell(_values(entries, m, gs, "n6", "fresh_observers", o, when))
                                  for o in OBSERVERS for when in ("final", "step20"))]
            for m in _methods(entries) for gs, gs_name in GOAL_SETS.items()]
    return _table(header, rows)


def headline_table(entries: list[dict[str, Any]]) -> list[str]:
    """The README's table: success at n = 6 and n = 12, and how often each observer finds the leader."""
    header = ["method", "goal set", "success n = 6", "success n = 12 (zero-shot)", "frozen adversary",
              *OBSERVERS.values()]
    rows = [[NAMES[m], gs_name, seed_cell(_values(entries, m, gs, "n6", "success")),
             seed_cell(_values(entries, m, gs, "n12", "success")),
             seed_cell(_values(entries, m, gs, "n6", "frozen_adversary")),
             *(seed_cell(_values(entries, m, gs, "n6", "fresh_observers", o, "final")) for o in OBSERVERS)]
            for m in _methods(entries) for gs, gs_name in GOAL_SETS.items()]
    return _table(header, rows)


def table_one_over_seeds(entries: list[dict[str, Any]]) -> list[str]:
    """Table I's accuracy per architecture and setting over the seeds, against the paper's figure."""
    keys = list(dict.fromkeys((r["model"], r["setting"]) for e in entries for r in e.get("table1", [])))
    rows = []
    for model, setting in keys:
        got = [next((r for r in e.get("table1", []) if (r["model"], r["setting"]) == (model, setting)), None)
               for e in entries]
        first = next(r for r in got if r)
        region = [r["accuracy"] if r else None for r in got]
        have = [v for v in region if v is not None]
        close = "yes" if abs(sum(have) / len(have) - first["paper_accuracy"]) <= 0.05 else "no"
        rows.append([first["architecture"], setting, seed_cell(region),
                     seed_cell([r["accuracy_goal_at_top"] if r else None for r in got]),
                     f"{first['paper_accuracy']:.2f}", close])
    return _table(["architecture", "setting", "accuracy (region)", "accuracy (goal at top)", "paper accuracy",
                   "mean within 0.05 of the paper"], rows)


TARGETS = [*((m, "success", "n6", ">=", 0.95) for m in ("naive", "ours", "cotrained")),
           *((m, "success", "n12", ">=", 0.8) for m in ("naive", "ours", "cotrained")),
           ("zheng", "success", "n6", ">=", 0.9), ("ours", "frozen_adversary", "n6", "<=", 0.35)]
"""Issue 41's targets of the fair comparison, each on both goal sets: (method, measure, team size, sense, bound)."""
_MEASURE = {("success", "n6"): "success n = 6", ("success", "n12"): "success n = 12 (zero-shot)",
            ("frozen_adversary", "n6"): "frozen adversary"}


def _meets(value: float | None, sense: str, bound: float) -> bool | None:
    return None if value is None else (value >= bound if sense == ">=" else value <= bound)


def target_rows(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every target on every goal set: its per-seed values, the mean and interval, and the verdicts."""
    out = []
    for method, measure, n, sense, bound in TARGETS:
        for gs in GOAL_SETS:
            values = _values(entries, method, gs, n, measure)
            have = [v for v in values if v is not None]
            mean, half = ci95(have) if have else (None, 0.0)
            lo, hi = (None, None) if mean is None or len(have) < 2 else (mean - half, mean + half)
            clears = None if lo is None else (lo >= bound if sense == ">=" else hi <= bound)
            out.append({"method": method, "measure": measure, "n": n, "goal_set": gs, "sense": sense, "bound": bound,
                        "values": values, "mean": mean, "on_mean": _meets(mean, sense, bound), "interval_clears": clears,
                        "per_seed": [_meets(v, sense, bound) for v in values]})
    return out


def _mark(ok: bool | None) -> str:
    return {True: "met", False: "**missed**", None: "—"}[ok]


def targets_table(entries: list[dict[str, Any]]) -> list[str]:
    """The targets judged on the seed means and on every seed, with which seeds meet them all."""
    seeds = [e["seed"] for e in entries]
    rows = target_rows(entries)
    header = ["target", "goal set", "mean over seeds", "on the mean", "the whole interval",
              *(f"seed {s}" for s in seeds)]
    body = []
    for r in rows:
        sign = "≥" if r["sense"] == ">=" else "≤"
        whole = {True: "clears it", False: "does not clear it", None: "—"}[r["interval_clears"]]
        body.append([f"{NAMES[r['method']]} {_MEASURE[(r['measure'], r['n'])]} {sign} {r['bound']:g}",
                     GOAL_SETS[r["goal_set"]], seed_cell(r["values"]), _mark(r["on_mean"]), whole,
                     *(("—" if v is None else f"{v:.3f} {_mark(ok)}") for v, ok in zip(r["values"], r["per_seed"], strict=True))])
    lines = _table(header, body)
    judged = [r for r in rows if r["on_mean"] is not None]
    missed = [r for r in judged if not r["on_mean"]]
    lines += ["", f"- On the means (n = {len(seeds)} seed{'s' if len(seeds) > 1 else ''}): {len(judged) - len(missed)} of {len(judged)} targets met"
              + ("." if not missed else "; missed: " + "; ".join(
                  f"{NAMES[r['method']]} {_MEASURE[(r['measure'], r['n'])]} ({GOAL_SETS[r['goal_set']]}) {r['mean']:.3f}"
                  for r in missed) + ".")]
    for i, s in enumerate(seeds):
        own = [r for r in rows if r["per_seed"][i] is not None]
        fails = [r for r in own if not r["per_seed"][i]]
        lines.append(f"- Seed {s}: {len(own) - len(fails)} of {len(own)} targets met" + (
            "." if not fails else "; missed: " + "; ".join(
                f"{NAMES[r['method']]} {_MEASURE[(r['measure'], r['n'])]} ({GOAL_SETS[r['goal_set']]}) "
                f"{r['values'][i]:.3f}" for r in fails) + "."))
    passing = [s for i, s in enumerate(seeds) if all(r["per_seed"][i] is not False for r in rows)]
    lines.append(f"- Seeds that meet every target: {', '.join(map(str, passing)) if passing else 'none'} "
                 f"(seeds judged: {', '.join(map(str, seeds))}).")
    return lines
