"""``leaderid bundle RUN_DIR``: a finished ``leaderid train all`` folder becomes ``training/bundled/``.

Copies every controller, the stage-2 Scalable-LSTM and the Zheng genome, writes the report and Table I
beside them, writes ``metrics.json`` (the evaluation, Table I rows, stage times and each stage's
provenance, plus the provenance of this command) and renders the generated blocks of README.md,
``training/bundled/README.md`` and the results pages ``docs/results/*.md`` from that file. Nothing here is edited by hand; run the chain again to
change it.

A generated block in a README or a results page looks like::

    <!-- generated: comparison (leaderid bundle; do not edit) -->
    ...
    <!-- end generated: comparison -->
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path
from typing import Any

__all__ = ["bundle_run", "bundle_seed", "bundle_frontier", "bundle_timing", "render_readme", "bundled_metrics", "sha256", "README_FILES",
           "BLOCK", "ARTIFACTS", "DOCS_RESULTS", "DOCS_FIGURES", "ROOT", "copy_docs_figures",
           "rerender_readmes"]

ROOT = Path(__file__).resolve().parents[2]
BUNDLED = Path(__file__).resolve().parents[1] / "bundled"
DOCS_RESULTS = ROOT / "docs" / "results"
# Every file with generated blocks: the two READMEs and the documentation site's results pages.
README_FILES = (ROOT / "README.md", BUNDLED / "README.md", *sorted(DOCS_RESULTS.glob("*.md")))
# Figures the results pages show: the site serves only docs/, so the renderer copies them there.
DOCS_FIGURES = {"frontier.png": BUNDLED / "figures" / "report" / "frontier.png"}
BLOCK = re.compile(r"(<!-- generated: (?P<name>[a-z0-9_]+) \(leaderid bundle; do not edit\) -->\n)(?P<body>.*?)"
                   r"(\n<!-- end generated: (?P=name) -->)", re.S)
ARTIFACTS = {"naive.pt": "naive/checkpoint.pt", "ours.pt": "ours/checkpoint.pt", "cotrained.pt": "cotrained/checkpoint.pt",
             "robust.pt": "robust/checkpoint.pt", "scalable_lstm.pt": "adversary/checkpoint.pt", "zheng.json": "zheng/genome.json"}


def bundle_run(run: str | Path, dest: str | Path = BUNDLED, readmes: tuple[Path, ...] = README_FILES,
               sweep: str | Path | None = None) -> dict[str, Any]:
    from training.provenance import provenance
    from training.report.markdown import load_run, write_report

    made_by = provenance()  # before anything here is written, so that the commit is the one that ran
    run = Path(run)
    dest = Path(dest)
    info = load_run(run)
    # Without a sweep folder, the frontier bundled before is kept: its points with this run's methods.
    before = bundled_metrics(dest) if (dest / "metrics.json").is_file() else {}
    kept = before.get("frontier") if sweep is None else None
    missing = [src for src in ARTIFACTS.values() if not (run / src).is_file()]
    if missing:
        raise ValueError(f"{run} is not a finished `leaderid train all` folder: missing {', '.join(missing)}")
    dest.mkdir(parents=True, exist_ok=True)
    for name, src in ARTIFACTS.items():
        shutil.copy(run / src, dest / name)
    figures = dest / "figures"
    if figures.is_dir():
        shutil.rmtree(figures)
    report_dir = figures / "report"
    report = write_report([run], report_dir, sweep=sweep)
    if kept:
        from training.report.frontier import stored_frontier_section

        section = "\n".join(stored_frontier_section(kept, [info], report_dir))
        report.write_text(splice_section(report.read_text(), section))
    for stage in ("naive", "ours", "cotrained", "robust"):
        curve = run / stage / "learning_curve.png"
        if curve.is_file():
            shutil.copy(curve, figures / f"{stage}_learning_curve.png")
    if (run / "zheng" / "fitness.png").is_file():
        shutil.copy(run / "zheng" / "fitness.png", figures / "zheng_fitness.png")
    metrics = {"made_by": made_by, "run": str(run), **info,
               "artifacts": {name: sha256(dest / name) for name in ARTIFACTS}}
    if sweep is not None:
        from training.pipeline.sweep import load_sweep, sweep_results

        spec = load_sweep(Path(sweep) / "sweep.toml")
        metrics["frontier"] = {"sweep": str(sweep), "sweep_file": spec.source, "results": sweep_results(sweep)}
    elif kept:
        metrics["frontier"] = kept
    if "timing_runs" in before:  # other chains timed (bundle --timing), compared with this run's figures
        metrics["timing_runs"] = [_compare(t, metrics["evaluation"], before.get("evaluation"))
                                  for t in before["timing_runs"]]
    from training.report.seeds import load_seeds, save_seeds

    # The bundled run is one seed of the chain (_render_all writes its entry into the seed store); a
    # run of another budget is a new recipe, whose other seeds are still to be trained.
    store = load_seeds(dest / "seeds.json")
    if store.get("budget") not in (None, metrics["budget"]):
        save_seeds({**store, "seeds": {}, "budget": None, "budget_name": None}, dest / "seeds.json")
    _save(metrics, dest, readmes)
    return metrics


def bundle_seed(run: str | Path, dest: str | Path = BUNDLED, readmes: tuple[Path, ...] = README_FILES) -> dict[str, Any]:
    """``leaderid bundle RUN_DIR --seed-only``: add (or replace) another seed's entry in the seed store
    ``seeds.json`` from a finished `train all` folder of the same chain, and render the tables over
    seeds again; the seed's stage-2 Scalable-LSTM is kept beside the store (``_keep_observer``) for the
    human-vs-AI export. The bundled controllers, ``metrics.json`` and the report stay the bundled seed's."""
    from training.provenance import provenance
    from training.report.markdown import load_run
    from training.report.seeds import add_seed, load_seeds, save_seeds, seed_entry

    made_by = provenance()
    run, dest = Path(run), Path(dest)
    info = load_run(run)
    metrics = bundled_metrics(dest)
    if info["seed"] == metrics["seed"]:
        raise ValueError(f"{run} is seed {info['seed']}, the bundled seed: its entry comes from the bundled run "
                         f"(`leaderid bundle {run}` bundles it); --seed-only is for the other seeds")
    if info["budget"] != metrics["budget"]:
        differ = sorted(k for k in set(info["budget"]) | set(metrics["budget"])
                        if info["budget"].get(k) != metrics["budget"].get(k))
        raise ValueError(f"{run} was trained with budget {info['budget_name']!r}, not the bundled chain's "
                         f"{metrics['budget_name']!r} (differs in {', '.join(differ)}); train the seed with "
                         f"`leaderid train all --budget {metrics['budget_name']} --seed {info['seed']}`")
    entry = {**seed_entry({**info, "run": str(run)}, made_by), "observer": _keep_observer(run, dest, info)}
    store = add_seed(load_seeds(dest / "seeds.json"), entry, metrics["budget_name"], metrics["budget"])
    save_seeds(store, dest / "seeds.json")
    _render_all(metrics, dest, readmes)  # which also writes the bundled seed's entry where it is missing
    return load_seeds(dest / "seeds.json")


def _keep_observer(run: Path, dest: Path, info: dict[str, Any]) -> dict[str, Any]:
    """Copy the seed's stage-2 Scalable-LSTM beside the seed store (``training.report.seeds.observer_name``);
    its record names the file, its hash, and the command and commit of the stage that trained it."""
    from training.checkpoint import load_checkpoint
    from training.report.seeds import observer_name

    source = run / ARTIFACTS["scalable_lstm.pt"]
    if not source.is_file():
        raise ValueError(f"{run} has no stage-2 adversary ({source}); a finished `leaderid train all` folder has one")
    model = (load_checkpoint(source, "adversary").get("config") or {}).get("model")
    if model != "scalable_lstm":
        raise ValueError(f"{source} is a {model!r} adversary, not the chain's Scalable-LSTM")
    name = observer_name(info["seed"])
    (dest / name).parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(source, dest / name)
    made = (info.get("stages", {}).get("adversary") or {}).get("provenance") or {}
    return {"file": name, "sha256": sha256(dest / name), "source": str(source),
            "command": made.get("command"), "commit": made.get("commit")}


FRONTIER_HEADING = "## Hiding–task frontier"
NEXT_HEADING = "### Success in the paper's region by goal height"


def bundle_frontier(sweep: str | Path, dest: str | Path = BUNDLED, readmes: tuple[Path, ...] = README_FILES) -> dict[str, Any]:
    """Add a sweep's frontier to the bundled set without its `train all` folder: the fixed points (and
    the learned methods the sweep did not train at the same settings and seed) come from the bundled
    ``metrics.json``. Writes ``figures/report/frontier.png``, puts the frontier section into
    ``figures/report/report.md`` (in place of an earlier one), records the sweep and this command's
    provenance in ``metrics.json`` and renders the READMEs' blocks again."""
    from training.pipeline.sweep import load_sweep, sweep_results
    from training.provenance import provenance
    from training.report.frontier import frontier_section

    made_by = provenance()
    sweep, dest = Path(sweep), Path(dest)
    if not (sweep / "sweep.toml").is_file():
        raise ValueError(f"{sweep} is not a `leaderid sweep` folder (no sweep.toml)")
    metrics = bundled_metrics(dest)
    results = sweep_results(sweep)
    if not results:
        raise ValueError(f"{sweep} has no finished point yet; run `leaderid sweep {sweep / 'sweep.toml'}` first")
    run = {"evaluation": metrics["evaluation"], "budget": metrics["budget"], "seed": metrics["seed"]}
    report_dir = dest / "figures" / "report"
    report_dir.mkdir(parents=True, exist_ok=True)
    section = "\n".join(frontier_section(sweep, [run], report_dir))
    report = report_dir / "report.md"
    if report.is_file():
        report.write_text(splice_section(report.read_text(), section))
    spec = load_sweep(sweep / "sweep.toml")
    metrics["frontier"] = {"sweep": str(sweep), "sweep_file": spec.source, "results": results, "made_by": made_by}
    _save(metrics, dest, readmes)
    return metrics


def bundle_timing(run: str | Path, dest: str | Path = BUNDLED, readmes: tuple[Path, ...] = README_FILES) -> dict[str, Any]:
    """Record the stage times of another finished `train all` folder (a chain with other stages, e.g.
    ``--skip-robust``) in the bundled ``metrics.json`` beside the bundled run's, and render the READMEs'
    timings table with a column for it. Only times are kept: its teams are not bundled. A timed run
    with the same budget and stages as one recorded before replaces it."""
    from training.provenance import provenance
    from training.report.markdown import load_run

    run, dest = Path(run), Path(dest)
    info = load_run(run)
    metrics = bundled_metrics(dest)  # a chain of any budget: the timings table labels each column by its budget
    # The command typed: with --processes P its second process runs a command of its own (without
    # --processes), so take the stage provenance that names --processes where there is one.
    made = [v.get("provenance") or {} for v in info["stages"].values()]
    made = next((m for m in made if "--processes" in (m.get("command") or "")), made[-1])
    entry = {"run": str(run), "budget_name": info["budget_name"], "seed": info["seed"], "wall": info["wall"],
             "stages": {k: {"seconds": v["seconds"]} for k, v in info["stages"].items()},
             "evaluation": {m: {gs: _unit_times(row) for gs, row in by_gs.items() if "seconds" in row}
                            for m, by_gs in info["evaluation"].items()},
             "command": made.get("command"), "commit": made.get("commit"), "cpu": made.get("cpu"),
             "figures": {m: {gs: _digest(row) for gs, row in by_gs.items()} for m, by_gs in info["evaluation"].items()},
             "made_by": provenance()}
    entry = _compare(entry, metrics.get("evaluation"))
    kept = [t for t in metrics.get("timing_runs", [])
            if (t.get("budget_name"), sorted(t["stages"])) != (entry["budget_name"], sorted(entry["stages"]))]
    metrics["timing_runs"] = kept + [entry]
    _save(metrics, dest, readmes)
    return metrics


def _unit_times(row: dict) -> dict:
    """An evaluation unit's seconds, and its fresh observers' training seconds (the timings table's ranges)."""
    observe = {o: {"train_seconds": v["train_seconds"]} for o, v in row.get("observe", {}).items() if "train_seconds" in v}
    return {"seconds": row["seconds"], **({"observe": observe} if observe else {})}


def _digest(row: dict) -> str:
    """A digest of an evaluation row's figures (times and paths left out)."""
    return hashlib.sha256(json.dumps(_figures(row), sort_keys=True).encode()).hexdigest()


def _compare(entry: dict, evaluation: dict | None, before: dict | None = None) -> dict:
    """A timed chain's entry with ``same_figures``: whether every figure of its evaluation equals the
    bundled ``evaluation``'s where both measured a method on a goal set. An entry recorded without its
    digests keeps its verdict only while the bundled figures are those it was compared with (``before``)."""
    verdict = entry.get("same_figures")
    entry = {k: v for k, v in entry.items() if k != "same_figures"}
    if evaluation is None:
        return entry
    if "figures" in entry:
        shared = [(m, gs) for m in entry["figures"] for gs in entry["figures"][m] if gs in evaluation.get(m, {})]
        return {**entry, "same_figures": bool(shared) and all(
            entry["figures"][m][gs] == _digest(evaluation[m][gs]) for m, gs in shared)}
    if verdict is not None and before is not None and _figures(before) == _figures(evaluation):
        return {**entry, "same_figures": verdict}
    return entry  # not compared with these figures


def _figures(row: Any) -> Any:
    """An evaluation row without what differs between two runs of the same teams (times, paths)."""
    if isinstance(row, dict):
        return {k: _figures(v) for k, v in row.items() if k not in ("seconds", "train_seconds", "controller")}
    return row


def splice_section(text: str, section: str) -> str:
    """``text`` (a report) with its frontier section replaced by ``section``, or ``section`` put before
    the goal-height section (at the end when there is none)."""
    start = text.find(FRONTIER_HEADING)
    if start >= 0:
        ends = [i for i in (text.find("\n## ", start + 1) + 1, text.find(NEXT_HEADING, start)) if i > 0]
        cut = min(ends) if ends else len(text)
        return text[:start] + section.rstrip("\n") + "\n\n" + text[cut:]
    at = text.find(NEXT_HEADING)
    if at < 0:
        return text.rstrip("\n") + "\n\n" + section
    return text[:at] + section.rstrip("\n") + "\n\n" + text[at:]


def render_readme(text: str, metrics: dict[str, Any], store: dict[str, Any] | None = None) -> str:
    """``text`` with every generated block replaced by the one rendered from ``metrics`` and the seed
    store (default: the committed ``training/bundled/seeds.json``)."""
    from training.report.readme_blocks import readme_blocks

    blocks = readme_blocks(metrics, store)

    def sub(match: re.Match) -> str:
        name = match.group("name")
        if name not in blocks:
            raise ValueError(f"README block {name!r} is not one leaderid renders ({', '.join(blocks)})")
        return match.group(1) + blocks[name] + match.group(4)

    return BLOCK.sub(sub, text)


def _save(metrics: dict[str, Any], dest: Path, readmes: tuple[Path, ...]) -> None:
    """Write ``metrics.json`` and render the READMEs' generated blocks from it."""
    (dest / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    _render_all(metrics, dest, readmes)


def _render_all(metrics: dict[str, Any], dest: Path, readmes: tuple[Path, ...]) -> list[Path]:
    """Render every generated block of ``readmes`` from ``metrics`` and ``dest``'s seed store."""
    from training.report.seeds import add_seed, load_seeds, save_seeds, seed_entry

    # The bundled seed's entry is always the one metrics.json gives (written by the same `leaderid bundle`).
    store = load_seeds(dest / "seeds.json")
    if "evaluation" in metrics:  # a bundled set without its run's figures (only timings) has no seed to record
        synced = add_seed(store, seed_entry(metrics, metrics.get("made_by")), metrics.get("budget_name"),
                          metrics.get("budget"))
        if synced != store or not (dest / "seeds.json").is_file():
            save_seeds(synced, dest / "seeds.json")
        store = synced
    done = []
    for readme in readmes:
        if readme.is_file():
            readme.write_text(render_readme(readme.read_text(), metrics, store))
            done.append(readme)
    if readmes == README_FILES:
        done += copy_docs_figures()
    return done


def rerender_readmes(dest: Path = BUNDLED, readmes: tuple[Path, ...] = README_FILES) -> list[Path]:
    """Render the READMEs' generated blocks again from the committed ``metrics.json`` (after a change
    to how a block is written); no artifact changes."""
    return _render_all(bundled_metrics(dest), dest, readmes)


def copy_docs_figures(figures: Path = DOCS_RESULTS / "figures") -> list[Path]:
    """Copy the bundled figures the results pages show into ``docs/results/figures/`` (when the
    docs are there: an installed package has none)."""
    if not DOCS_RESULTS.is_dir():
        return []
    figures.mkdir(exist_ok=True)
    done = []
    for name, source in DOCS_FIGURES.items():
        if source.is_file():
            shutil.copy(source, figures / name)
            done.append(figures / name)
    return done


def sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def bundled_metrics(dest: Path = BUNDLED) -> dict[str, Any]:
    path = dest / "metrics.json"
    if not path.is_file():
        raise ValueError(f"{path} is missing; make it with `leaderid bundle RUN_DIR`")
    return json.loads(path.read_text())
