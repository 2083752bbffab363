"""The seed store, ``training/bundled/seeds.json``: what each seed of the bundled chain measured.

The bundled controllers are one seed's (the human study's stimuli do not change), but one seed's
figures move by several points; the store keeps, for every seed of the same chain (the same command,
budget and code but ``--seed``), what its evaluation measured, so that every comparison table can be
the mean over seeds with an interval and each seed's figure beside it (``training.report.seed_tables``).
Weights are not kept; the command and commit that made each seed are.

``leaderid bundle RUN_DIR`` records the bundled run's seed; ``leaderid bundle RUN_DIR --seed-only``
adds (or replaces) another seed's entry without touching the bundled controllers, and keeps that seed's
stage-2 Scalable-LSTM (8 KB) in ``seed_observers/`` beside the store: the human-vs-AI export runs every
seed's observer on the study's stimuli, so that a human-vs-AI difference can be told from seed noise
(``observer_files``). The bundled seed's observer is ``scalable_lstm.pt`` itself.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["SEEDS_FILE", "OBSERVERS_DIR", "seed_entry", "add_seed", "load_seeds", "save_seeds", "store_entries",
           "observer_files", "observer_name"]

SEEDS_FILE = Path(__file__).resolve().parents[1] / "bundled" / "seeds.json"
OBSERVERS_DIR = "seed_observers"  # beside seeds.json
ABOUT = ("What each seed of the bundled chain measured (`leaderid bundle RUN_DIR` for the bundled seed, "
         "`leaderid bundle RUN_DIR --seed-only` for another): per method, goal set and team size the success "
         "rate, the frozen adversary's accuracy and each fresh observer's accuracy at the final step and at step 20 "
         "(n = 6; n = 12 is zero-shot and has success and the frozen adversary only), and Table I's accuracy per "
         "architecture and setting. Written by code; never edited by hand.")


def _get(node: Any, *path: str) -> Any:
    for key in path:
        if not isinstance(node, dict):
            return None
        node = node.get(key)
    return node


def _n6(row: dict[str, Any]) -> dict[str, Any]:
    """The figures of one method on one goal set at n = 6 that the comparison tables show."""
    out = {"success": _get(row, "task", "success_rate"), "strict_success": _get(row, "task", "strict_success_rate"),
           "leader_at_goal": _get(row, "task", "leader_at_goal_rate"), "task_reward": _get(row, "task", "task_reward"),
           "frozen_adversary": row.get("frozen_adversary_accuracy"),
           "fresh_observers": {name: {"final": o.get("accuracy"), "step20": o.get("accuracy_step20")}
                               for name, o in (row.get("observe") or {}).items()}}
    if row.get("whitebox"):
        out["whitebox"] = {"final": row["whitebox"].get("accuracy"), "step20": row["whitebox"].get("accuracy_step20")}
    if row.get("observers"):
        name = max(row["observers"], key=row["observers"].get)
        out["best_rule"] = {"name": name, "accuracy": row["observers"][name]}
    return out


def seed_entry(info: dict[str, Any], made_by: dict[str, Any] | None = None) -> dict[str, Any]:
    """A store entry from a finished run (``training.report.markdown.load_run``) or from the bundled
    ``metrics.json`` (which holds the same keys): its evaluation's figures, Table I, and the command,
    commit and CPU its evaluation stage recorded."""
    made = (info.get("stages", {}).get("evaluation") or {}).get("provenance") or {}
    results = {}
    for method, by_gs in info["evaluation"].items():
        results[method] = {}
        for gs, row in by_gs.items():
            n12 = row.get("zero_shot_n12") or {}
            results[method][gs] = {"n6": _n6(row), "n12": {"success": n12.get("success_rate"),
                                                            "frozen_adversary": n12.get("frozen_adversary_accuracy")}}
    table1 = [{k: r.get(k) for k in ("architecture", "setting", "model", "accuracy", "accuracy_goal_at_top",
                                     "paper_accuracy")} for r in info.get("table", [])]
    entry = {"seed": int(info["seed"]), "budget_name": info.get("budget_name"), "run": info.get("run"),
             "command": made.get("command"), "commit": made.get("commit"), "cpu": made.get("cpu"),
             "results": results, "table1": table1}
    if made_by:
        entry["added_by"] = {"command": made_by.get("command"), "commit": made_by.get("commit")}
    return entry


def load_seeds(path: Path = SEEDS_FILE) -> dict[str, Any]:
    """The store, or an empty one where there is none yet."""
    if not path.is_file():
        return {"about": ABOUT, "budget_name": None, "budget": None, "seeds": {}}
    return json.loads(path.read_text())


def save_seeds(store: dict[str, Any], path: Path = SEEDS_FILE) -> None:
    path.write_text(json.dumps(store, indent=2, default=float) + "\n")


def add_seed(store: dict[str, Any], entry: dict[str, Any], budget_name: str | None,
             budget: dict[str, Any] | None) -> dict[str, Any]:
    """``store`` with ``entry`` in place of any earlier entry of its seed. Every seed must come from the
    same budget (the same recipe), or the means would mix two chains."""
    if store.get("budget") is not None and budget is not None and store["budget"] != budget:
        differ = sorted(k for k in set(store["budget"]) | set(budget) if store["budget"].get(k) != budget.get(k))
        raise ValueError(f"seed {entry['seed']} was trained with another budget than the seeds in the store "
                         f"({store.get('budget_name')!r}; differs in {', '.join(differ)}): every seed must be the same "
                         f"chain. Train it with `leaderid train all --budget {store.get('budget_name')} --seed "
                         f"{entry['seed']}`, or start a new store")
    seeds = {**store.get("seeds", {}), str(entry["seed"]): entry}
    return {**store, "about": ABOUT, "budget_name": store.get("budget_name") or budget_name,
            "budget": store.get("budget") if store.get("budget") is not None else budget,
            "seeds": {k: seeds[k] for k in sorted(seeds, key=int)}}


def store_entries(store: dict[str, Any]) -> list[dict[str, Any]]:
    """The store's entries in seed order."""
    return [store["seeds"][k] for k in sorted(store.get("seeds", {}), key=int)]


def observer_name(seed: int) -> str:
    """Where a non-bundled seed's stage-2 Scalable-LSTM is kept, relative to the store's folder."""
    return f"{OBSERVERS_DIR}/scalable_lstm.seed{int(seed)}.pt"


def observer_files(path: Path = SEEDS_FILE) -> dict[int, Path]:
    """Every seed's stage-2 Scalable-LSTM, by seed: the bundled seed's ``scalable_lstm.pt`` and each
    stored seed's kept observer. A stored observer that is missing or not the file recorded is an
    error (the human-vs-AI export would otherwise quietly drop a seed or run another model)."""
    import hashlib

    folder = path.parent
    metrics = folder / "metrics.json"
    if not metrics.is_file():
        raise ValueError(f"{metrics} is missing; make it with `leaderid bundle RUN_DIR`")
    found = {int(json.loads(metrics.read_text())["seed"]): folder / "scalable_lstm.pt"}
    for entry in store_entries(load_seeds(path)):
        kept = entry.get("observer")
        if not kept or int(entry["seed"]) in found:
            continue
        file = folder / kept["file"]
        if not file.is_file() or hashlib.sha256(file.read_bytes()).hexdigest() != kept["sha256"]:
            raise ValueError(f"{path} names {file} as seed {entry['seed']}'s Scalable-LSTM, but it is "
                             f"{'missing' if not file.is_file() else 'another file (sha256 differs)'}; run "
                             f"`leaderid bundle {entry.get('run') or 'RUN_DIR'} --seed-only` again")
        found[int(entry["seed"])] = file
    return dict(sorted(found.items()))
