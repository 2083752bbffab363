"""Table I's two gaps, measured: why the LSTM and the CNN fall short of the paper in its own setting.

In the paper's setting (1000 training episodes of Naive MARL, 200 epochs, batch 20, Adam 5e-3 × 0.99
per epoch) the bundled chain's Table I gives the LSTM 0.812 against the paper's 0.95 and the CNN 0.912
against 0.97, while the Scalable-LSTM is within 0.01. This script changes one thing at a time from
that setting, for both models and several seeds, on the same Naive MARL and the same test episodes
(the table stage's: 500 per goal set, seed + 1,000,000), and prints the mean over seeds with a 95 %
t interval:

- ``table``: the setting as Table I runs it (weights of the lowest all-step validation loss);
- ``last`` / ``val_accuracy``: the weights of the last epoch, or of the best final-step validation
  accuracy (the paper does not say which epoch it reports);
- ``centred``: every frame's positions relative to the team's centroid (input normalisation);
- ``region_goals``: training goals from the paper's region only (Table I trains on the study's mix);
- ``data_4000``: four times the training episodes, nothing else changed;
- ``lr_1e-3``: a constant learning rate of 1e-3 instead of 5e-3 decaying;
- ``test_100``: the ``table`` models scored on five disjoint 100-episode test sets, the paper's test
  size (the spread of a 100-episode figure; no training of its own).

The sequence length needs no run: the paper's episodes have 51 position frames, and so do these.

    python benchmarks/table1_gaps.py --seeds 0 1 2 --threads 1 --out benchmarks/results/table1_gaps

Each (variant, model, seed) is written to ``OUT/runs/*.json`` as it finishes, so an interrupted run
resumes; ``OUT/table1_gaps.md`` and ``OUT/table1_gaps.json`` are rewritten at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.episodes import Episodes  # noqa: E402
from training.adversary.data import TEST_SEED_OFFSET, rollout_episodes  # noqa: E402
from training.adversary.table import PAPER_TABLE, TableConfig, setting_config  # noqa: E402
from training.adversary.train import evaluate_adversary, train_adversary  # noqa: E402
from training.goals import TRAIN_TOP_GOAL_SHARE  # noqa: E402
from training.intervals import mean_t_interval  # noqa: E402

VARIANTS = ("table", "last", "val_accuracy", "centred", "region_goals", "data_4000", "lr_1e-3")
MODELS = ("lstm", "cnn")


def centred(ep: Episodes) -> Episodes:
    """The same episodes with every frame's positions relative to the team's centroid."""
    pos = ep.positions - ep.positions.mean(axis=2, keepdims=True)
    return replace(ep, positions=pos.astype(np.float32))


def one_run(variant: str, model: str, seed: int, team: str, tests: dict[str, Episodes]) -> dict:
    tcfg, n_train, layout = setting_config("paper", model, TableConfig(seed=seed))
    share = TRAIN_TOP_GOAL_SHARE
    if variant in ("last", "val_accuracy"):
        tcfg = replace(tcfg, keep=variant)
    elif variant == "region_goals":
        share = 0.0
    elif variant == "data_4000":
        n_train *= 4
    elif variant == "lr_1e-3":
        tcfg = replace(tcfg, lr=1e-3, lr_decay=1.0)
    train = rollout_episodes(team, n_train, seed=seed, top_goal_share=share, layout=layout)
    if variant == "centred":
        train, tests = centred(train), {k: centred(v) for k, v in tests.items()}
    t0 = time.perf_counter()
    res = train_adversary(train, tcfg, progress=False)
    row = {"variant": variant, "model": model, "seed": seed, "train_seconds": round(time.perf_counter() - t0, 1),
           "kept_epoch": res.metrics["kept_epoch"], "best_val_loss_epoch": res.metrics["best_epoch"],
           "train_accuracy": round(res.metrics["train_accuracy"], 4)}
    for gs, ep in tests.items():
        row[f"accuracy_{gs}"] = round(evaluate_adversary(res.model, ep)["accuracy"], 4)
    if variant == "table":  # the paper's 100 test episodes: five disjoint subsets of the region set
        ep = tests["region"]
        row["accuracy_region_100"] = [
            round(evaluate_adversary(res.model, _subset(ep, slice(i * 100, (i + 1) * 100)))["accuracy"], 4)
            for i in range(len(ep.leader) // 100)]
    return row


def _subset(ep: Episodes, idx: slice) -> Episodes:
    return replace(ep, **{k: getattr(ep, k)[idx] for k in ("positions", "velocities", "actions", "goal", "leader", "labels")})


def _fmt(values: list[float]) -> str:
    if len(values) < 2:
        return f"{values[0]:.3f} (one seed)"
    mean, _, half = mean_t_interval(values)
    return f"{mean:.3f} ± {half:.3f}"


def summarise(rows: list[dict], seeds: list[int]) -> str:
    lines = [f"Seeds {', '.join(map(str, seeds))}; mean over seeds ± the 95 % t interval's half-width; test: 500 episodes per goal set.", "",
             "| model | variant | accuracy (region) | accuracy (goal at top) | train accuracy | kept epoch | paper |",
             "|---|---|---|---|---|---|---|"]
    for model in MODELS:
        for variant in VARIANTS:
            sel = [r for r in rows if r["model"] == model and r["variant"] == variant]
            if not sel:
                continue
            reg, top = [r["accuracy_region"] for r in sel], [r["accuracy_top"] for r in sel]
            tr, ke = [r["train_accuracy"] for r in sel], [r["kept_epoch"] for r in sel]
            lines.append(f"| {model} | {variant} | {_fmt(reg)} | {_fmt(top)} | {_fmt(tr)} | "
                         f"{', '.join(map(str, ke))} | {PAPER_TABLE[model][0]} |")
        table = [r for r in rows if r["model"] == model and r["variant"] == "table"]
        subsets = [a for r in table for a in r.get("accuracy_region_100", [])]
        if subsets:
            lines.append(f"| {model} | test_100 (the `table` models on 100-episode subsets) | "
                         f"{min(subsets):.3f}–{max(subsets):.3f} (sd {np.std(subsets, ddof=1):.3f}, "
                         f"{len(subsets)} subsets) | — | — | — | {PAPER_TABLE[model][0]} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--team", default="naive", help="the team whose episodes the adversaries learn (default: bundled naive)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "table1_gaps")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    runs = args.out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    jobs = [(v, m, s) for s in args.seeds for m in args.models for v in args.variants]
    tests_by_seed: dict[int, dict[str, Episodes]] = {}
    for v, m, s in tqdm(jobs, desc="table1 gaps", unit="run"):
        path = runs / f"{v}__{m}__{s}.json"
        if path.is_file():
            continue
        if s not in tests_by_seed:
            tests_by_seed[s] = {gs: rollout_episodes(args.team, 500, goal_at_top=top, seed=s + TEST_SEED_OFFSET + int(top))
                                for gs, top in (("region", False), ("top", True))}
        row = one_run(v, m, s, args.team, tests_by_seed[s])
        path.write_text(json.dumps(row, indent=2))
        tqdm.write(json.dumps(row))
    rows = [json.loads(f.read_text()) for f in sorted(runs.glob("*.json"))]
    from training.provenance import provenance

    command = "python benchmarks/table1_gaps.py " + " ".join(argv if argv is not None else sys.argv[1:])
    (args.out / "table1_gaps.json").write_text(json.dumps({"command": command, "rows": rows,
                                                            "provenance": provenance()}, indent=2, default=float))
    md = summarise(rows, sorted({r["seed"] for r in rows}))
    (args.out / "table1_gaps.md").write_text(f"`{command}`\n\n{md}")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
