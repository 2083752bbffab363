"""Ours with an adapting hiding weight, from a followers-only imitation, over seeds (the experiment of #14).

    python benchmarks/adaptive_hiding.py [--seeds 0,1,2] [--method ours|naive] [--segments 5] [--frames 2000000] [--target 0.2]
                                         [--rate 0.1] [--lambda-start 10] [--adversary scalable_lstm]
                                         [--out runs/adaptive] [--threads 1] [--plot FILE.png] [--json]
                                         [--observe] [--write DIR]

For each seed: ``leaderid train imitate --clone followers`` (the leader's head left blank), then
``--segments`` runs of ``leaderid train ours --hiding-target ACC``, each from the previous one's
checkpoint and its last λ_μ (``hiding.json``), so that λ_μ starts high (the leader learns to hide
before it learns to lead) and then follows the adversary's accuracy on the training rollouts.
``--method naive`` trains Naive MARL the same way (the same imitation, segments and frames, no
hiding reward): the fair reference at Ours' budget. The table lists every chain it finds.

Resumable: a step whose folder holds its ``checkpoint.pt`` is skipped, an unfinished one is started
again, so running the same command after an interruption goes on where it stopped, and running it
once more when every seed is done only prints the table. Run one process per seed to use several
cores (``--seeds 0`` / ``--seeds 1`` ...), then once with every seed for the table.

The table, per seed and segment: the stage test's success (1000 episodes per goal set, n = 6 and
zero-shot n = 12; the paper's region / the goal at the top), the frozen adversary's accuracy
(``leaderid adversary evaluate``, 1000 episodes per goal set, cached in ``adversary_eval.json``) and
λ_μ at the segment's end; and the same adversary on the bundled Naive MARL, the target's reference.
``--observe`` adds, for each chain's last segment, observers trained afresh on its own episodes
(``leaderid observe --observer all``, 1000 training and 1000 test episodes, 30 epochs at most).
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

GOAL_SETS = ("region", "top")
FOLDER = {"ours": "segment", "naive": "naive"}
"""Each method's segment folders, SEED/FOLDER1 .. SEED/FOLDERk."""


def run(cmd: list[str], log: Path) -> None:
    print("$ " + shlex.join(cmd), flush=True)
    with log.open("w") as fh:
        done = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=False)
    if done.returncode:
        sys.exit(f"failed (rc {done.returncode}); its log: {log}. Run the same command again to resume.")


def finished(folder: Path) -> bool:
    return (folder / "checkpoint.pt").is_file() and (folder / "metrics.json").is_file()


def restart(folder: Path) -> None:
    """An unfinished step's folder is cleared so that the step starts again from its beginning."""
    if folder.exists():
        shutil.rmtree(folder)


def train_seed(args: argparse.Namespace, seed: int) -> None:
    root = args.out / f"seed{seed}"
    root.mkdir(parents=True, exist_ok=True)
    threads = ["--threads", str(args.threads)]
    imit = root / "imitate"
    if not finished(imit):
        restart(imit)
        run(["leaderid", "train", "imitate", "--clone", "followers", "--seed", str(seed), "--out", str(imit), *threads],
            root / "imitate.log")
    init, lam = imit / "checkpoint.pt", args.lambda_start
    for k in range(1, args.segments + 1):
        seg = root / f"{FOLDER[args.method]}{k}"
        if not finished(seg):
            restart(seg)
            hiding = ["--adversary", adversary(args, seed), "--lambda-mu", f"{lam:.6g}", "--hiding-target", f"{args.target:g}",
                      "--lambda-rate", f"{args.rate:g}"] if args.method == "ours" else []
            run(["leaderid", "train", args.method, "--init", str(init), *hiding, "--frames", str(args.frames),
                 "--value-warmup", "10", "--seed", str(seed), "--out", str(seg), *threads], root / f"{seg.name}.log")
        init = seg / "checkpoint.pt"
        if args.method == "ours":
            lam = json.loads((seg / "hiding.json").read_text())["lambda_final"]


def adversary(args: argparse.Namespace, seed: int) -> str:
    """The frozen adversary of a seed's chain: ``--adversary`` with ``{seed}`` filled in."""
    return args.adversary.replace("{seed}", str(seed))


def cache_name(args: argparse.Namespace, stem: str, seed: int) -> str:
    """A cache file per adversary: ``STEM.json`` for the default one, ``STEM_<its path as a name>.json`` otherwise."""
    if args.adversary == "scalable_lstm":
        return f"{stem}.json"
    return f"{stem}_{re.sub(r'[^A-Za-z0-9]+', '_', adversary(args, seed)).strip('_')}.json"


def adversary_accuracy(args: argparse.Namespace, controller: str, cache: Path, seed: int) -> dict[str, float]:
    if cache.is_file():
        return json.loads(cache.read_text())
    acc = {}
    for gs in GOAL_SETS:
        cmd = ["leaderid", "adversary", "evaluate", "--model", adversary(args, seed), "--controller", controller,
               "--episodes", "1000", "--threads", str(args.threads), "--json", *(["--goal-at-top"] if gs == "top" else [])]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        acc[gs] = json.loads(out)["accuracy"]
    cache.write_text(json.dumps(acc, indent=2))
    return acc


def fresh_observers(args: argparse.Namespace, controller: str, folder: Path) -> dict[str, float]:
    """``leaderid observe --observer all`` (a Scalable-LSTM and a SetObserver trained afresh on the team's own
    episodes, the evaluation's settings) on both goal sets, cached in ``observe_region.json`` / ``observe_top.json``."""
    acc = {}
    for gs in GOAL_SETS:
        cache = folder / f"observe_{gs}.json"
        if not cache.is_file():
            cmd = ["leaderid", "observe", "--controller", controller, "--observer", "all", "--train-episodes", "1000",
                   "--test-episodes", "1000", "--max-epochs", "30", "--threads", str(args.threads), "--json",
                   *(["--goal-at-top"] if gs == "top" else [])]
            print("$ " + shlex.join(cmd), flush=True)
            cache.write_text(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
        for name, o in json.loads(cache.read_text())["observers"].items():
            acc[f"fresh_{name}_{gs}"] = o["accuracy"]
    return acc


def table(args: argparse.Namespace, seeds: list[int]) -> dict[str, dict]:
    rows: dict[str, dict] = {}
    for method, seed in ((m, s) for m in FOLDER for s in seeds):
        for k in range(1, args.segments + 1):
            seg = args.out / f"seed{seed}" / f"{FOLDER[method]}{k}"
            if not finished(seg):
                continue
            ev = json.loads((seg / "metrics.json").read_text())["eval"]
            hiding = seg / "hiding.json"
            row = rows[f"{method} seed {seed}, {k * args.frames / 1e6:g}M"] = {
                "method": method, "seed": seed, "frames": k * args.frames,
                **{f"success_n{n}_{gs}": ev[f"n{n}_{gs}"]["success_rate"] for n in (6, 12) for gs in GOAL_SETS},
                **{f"adversary_{gs}": a for gs, a in adversary_accuracy(args, str(seg / "checkpoint.pt"),
                                                                        seg / cache_name(args, "adversary_eval", seed),
                                                                        seed).items()},
                "lambda_final": json.loads(hiding.read_text())["lambda_final"] if hiding.is_file() else None}
            if args.observe and k == args.segments:
                row.update(fresh_observers(args, str(seg / "checkpoint.pt"), seg))
    per_seed = "{seed}" in args.adversary
    for seed in seeds if per_seed else seeds[:1]:
        name = "bundled Naive MARL" + (f" (seed {seed}'s adversary)" if per_seed else "")
        naive = adversary_accuracy(args, "naive", args.out / cache_name(args, "naive_adversary_eval", seed), seed)
        rows[name] = {f"adversary_{gs}": a for gs, a in naive.items()}
    return rows


def plot(rows: dict[str, dict], path: Path) -> Path:
    from training.figures import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=True)
    runs = sorted({(r["method"], r["seed"]) for r in rows.values() if "seed" in r})
    for i, (method, seed) in enumerate(runs):
        mine = [r for r in rows.values() if (r.get("method"), r.get("seed")) == (method, seed)]
        x = [r["frames"] / 1e6 for r in mine]
        for ax, key in zip(axes, ("success_n6", "success_n12", "adversary"), strict=True):
            for gs, ls in (("region", "-"), ("top", "--")):
                ax.plot(x, [r[f"{key}_{gs}"] for r in mine], ls, marker="o" if method == "ours" else "x", ms=3,
                        color=f"C{i}", label=f"{method} seed {seed}, {gs}")
    for ax, title, line in zip(axes, ("success, n = 6", "success, n = 12 (zero-shot)", "frozen adversary's accuracy"),
                               (0.95, 0.8, 0.35), strict=True):
        ax.axhline(line, color="0.6", lw=0.8)
        ax.set_title(title)
        ax.set_xlabel("frames (millions)")
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=7)
    return save_figure(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--method", choices=tuple(FOLDER), default="ours",
                   help="the chain to train: Ours with the adapting λ_μ, or Naive MARL from the same start, same frames")
    p.add_argument("--segments", type=int, default=5)
    p.add_argument("--frames", type=int, default=2_000_000, help="frames per segment")
    p.add_argument("--target", type=float, default=0.2, help="the adversary accuracy λ_μ steers to (--hiding-target)")
    p.add_argument("--rate", type=float, default=0.1, help="--lambda-rate")
    p.add_argument("--lambda-start", type=float, default=10.0)
    p.add_argument("--adversary", default="scalable_lstm",
                   help="the frozen adversary: a name or checkpoint, {seed} replaced by each chain's seed (default: the bundled one)")
    p.add_argument("--out", type=Path, default=Path("runs/adaptive"))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--plot", type=Path, default=None)
    p.add_argument("--json", action="store_true")
    p.add_argument("--observe", action="store_true",
                   help="also train fresh observers (leaderid observe --observer all) on each chain's last segment")
    p.add_argument("--write", type=Path, default=None, metavar="DIR",
                   help="also write the table (table.json with the command, commit and package versions; table.md) "
                        "and the plot (adaptive_hiding.png) into DIR")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    for seed in seeds:
        train_seed(args, seed)
    rows = table(args, seeds)
    text = markdown(rows)
    print(json.dumps(rows, indent=2) if args.json else text.rstrip("\n"))
    if args.plot is not None:
        print(f"wrote {plot(rows, args.plot)}")
    if args.write is not None:
        from training.provenance import provenance

        args.write.mkdir(parents=True, exist_ok=True)
        (args.write / "table.json").write_text(json.dumps({"provenance": provenance(), "rows": rows}, indent=2) + "\n")
        (args.write / "table.md").write_text(text)
        print(f"wrote {args.write / 'table.json'}, {args.write / 'table.md'} and {plot(rows, args.write / 'adaptive_hiding.png')}")
    return 0


def markdown(rows: dict[str, dict]) -> str:
    def pair(r: dict, key: str) -> str:
        return f"{r[key + '_region']:.3f} / {r[key + '_top']:.3f}" if key + "_region" in r else ""

    lines = ["| run | n = 6 region / top | n = 12 region / top | frozen adversary region / top | λ_μ at the end "
             "| fresh Scalable-LSTM | fresh SetObserver |", "|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        lam = "" if r.get("lambda_final") is None else format(r["lambda_final"], ".2f")
        lines.append(f"| {name} | {pair(r, 'success_n6')} | {pair(r, 'success_n12')} | {pair(r, 'adversary')} | {lam} "
                     f"| {pair(r, 'fresh_scalable_lstm')} | {pair(r, 'fresh_set_observer')} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
