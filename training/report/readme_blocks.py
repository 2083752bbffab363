"""The READMEs' generated blocks, rendered from the committed ``training/bundled/metrics.json``.

No number in the READMEs' prose is typed by hand: ``leaderid bundle`` (``training.pipeline.bundle``) puts
these blocks between their markers.
"""

from __future__ import annotations

from typing import Any

from training.report import seed_tables
from training.report.frontier import frontier_findings, frontier_table, merge_points
from training.report.seeds import load_seeds, seed_entry, store_entries
from training.report.tables import (
    findings,
    segments_table,
    table_one,
    table_one_findings,
    timings,
)

__all__ = ["readme_blocks"]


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
    points = merge_points(done, [{**run, "budget": metrics["budget"]}])
    table = frontier_table(points, [run["evaluation"]])
    return head + "\n\n" + "\n".join(table) + "\n\n" + "\n".join(frontier_findings(points))


def _timings_block(metrics: dict[str, Any], run: dict[str, Any]) -> str:
    """The bundled run's stage times, and beside them every other chain timed with ``bundle --timing``."""
    others = metrics.get("timing_runs", [])
    runs = [{**run, "label": f"bundled run (budget `{run.get('budget_name', '?')}`, seed {run['seed']})"}]
    notes = []
    for t in others:
        left_out = [s for s in ("zheng", "robust") if s in run["stages"] and s not in t["stages"]]  # the --skip-* flags
        label = f"budget `{t.get('budget_name', '?')}`, seed {t['seed']}" + "".join(f", `--skip-{s}`" for s in left_out)
        runs.append({**t, "label": label})
        cpu = t.get("cpu") or {}
        same = {True: "every figure of its evaluation equals the bundled run's", False: "its figures differ from the "
                "bundled run's"}.get(t.get("same_figures"), "its figures were not compared")
        notes.append(f"{label}: `{t.get('command')}` at commit `{(t.get('commit') or '?')[:12]}` on an "
                     f"{cpu.get('model', '?')} ({cpu.get('torch_capability', '?')}); its teams are not bundled; {same}.")
    return "\n".join(timings(runs) + ([""] + notes if notes else []))


def seed_entries(metrics: dict[str, Any], store: dict[str, Any]) -> list[dict[str, Any]]:
    """The seeds the comparison tables are over: the store's, with the bundled seed's entry as
    ``metrics.json`` has it (the store's copy of it, written by the same ``leaderid bundle``, is the same)."""
    bundled = seed_entry(metrics)
    others = [e for e in store_entries(store) if e["seed"] != bundled["seed"]]
    return sorted([bundled, *others], key=lambda e: e["seed"])


def _over_seeds(entries: list[dict[str, Any]], table: list[str]) -> str:
    return seed_tables.seeds_caption(entries) + "\n\n" + "\n".join(table)


def _table1_block(entries: list[dict[str, Any]], metrics: dict[str, Any]) -> str:
    rows = metrics["table"]
    return (_over_seeds(entries, seed_tables.table_one_over_seeds(entries)) + "\n\n"
            + f"The bundled seed's (seed {metrics['seed']}) runs in full, on its Naive MARL:\n\n"
            + "\n".join(table_one(rows) + [""] + table_one_findings(rows)))


def readme_blocks(metrics: dict[str, Any], store: dict[str, Any] | None = None) -> dict[str, str]:
    """Markdown blocks for the READMEs and the results pages from ``training/bundled/metrics.json`` and
    the seed store ``training/bundled/seeds.json`` (see ``training.pipeline.bundle``)."""
    entries = seed_entries(metrics, load_seeds() if store is None else store)
    run = {"evaluation": metrics["evaluation"], "table": metrics["table"], "stages": metrics["stages"],
           "seed": metrics["seed"], "budget_name": metrics.get("budget_name", "?"),
           **({"wall": metrics["wall"]} if "wall" in metrics else {})}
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
        "seeds": _over_seeds(entries, seed_tables.seeds_list(entries) + [""] * (len(entries) > 1)
                             + seed_tables.seed_position(entries, metrics["seed"])),
        "headline": _over_seeds(entries, seed_tables.headline_table(entries)),
        "comparison": _over_seeds(entries, seed_tables.comparison_table(entries)),
        "observers": _over_seeds(entries, seed_tables.observers_table(entries)),
        "targets": "\n".join(seed_tables.targets_table(entries)),
        "findings": "\n".join(findings([run["evaluation"]])),
        "table1": _table1_block(entries, metrics),
        "timings": _timings_block(metrics, run),
        "segments": "\n".join(segments_table(metrics["stages"])) or "(the bundled run trained no stage in segments)",
        "frontier": _frontier_block(metrics, run) if metrics.get("frontier") else "(no sweep bundled)",
    }
