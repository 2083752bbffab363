"""Carry a resumable ``leaderid train all`` run folder across machines that keep only what is committed.

A chain of the bundled budget takes about 190 CPU-minutes on one core, longer than one working session
on a machine that keeps only committed files. ``save`` copies what a resume needs into a folder that
can be committed (every ``stage.json``, ``segment.json``, metrics, configs, logs and checkpoints), and
leaves out what a finished stage never reads again (the adversary's training episodes, TensorBoard
events, claims of live processes). ``restore`` puts it back as a run folder; the same ``leaderid train
all`` command then resumes at the stage, segment or evaluation unit it was in.

    python benchmarks/carry_run.py save runs/bundled-seed1 benchmarks/results/seed_runs/bundled-seed1
    python benchmarks/carry_run.py restore benchmarks/results/seed_runs/bundled-seed1 runs/bundled-seed1

Only finished units are carried: a stage or segment folder without its ``stage.json`` / ``segment.json``
is an interrupted one, which the chain clears and runs again anyway.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

LEFT_OUT_DIRS = {"data", "observers_data"}
"""Folders a finished stage does not read again (the adversary's and observers' training episodes)."""
LEFT_OUT_NAMES = (".claim", ".tmp")
EPISODE_FILES = ("train.npz", "test.npz")
"""Episode files of a finished stage's observer runs (the table's: up to 18 MB each, three copies of
the same episodes); nothing reads them once the stage is done."""
MAX_FILE_BYTES = 20_000_000


def _unfinished(rel: Path, run: Path) -> bool:
    """Whether ``rel`` lies in a stage or segment that had not finished (the chain runs it again)."""
    for depth in range(1, len(rel.parts)):
        folder = run.joinpath(*rel.parts[:depth])
        if folder.name.startswith("segment") and not (folder / "segment.json").is_file():
            return True
    stage = run / rel.parts[0]
    if len(rel.parts) == 1 or (stage / "stage.json").is_file():
        return False
    # A stage in progress: its finished segments and the evaluation's finished units are kept.
    return not (rel.parts[1].startswith("segment") or rel.parts[0] == "evaluation")


def carried(run: Path) -> list[Path]:
    """The files of ``run`` that ``save`` copies, relative to it."""
    out = []
    for path in sorted(run.rglob("*")):
        if not path.is_file():
            continue
        rel = path.relative_to(run)
        if any(part in LEFT_OUT_DIRS for part in rel.parts) or path.name.endswith(LEFT_OUT_NAMES):
            continue
        if path.name.startswith("events.out.tfevents") or path.stat().st_size > MAX_FILE_BYTES:
            continue
        if path.name in EPISODE_FILES and (run / rel.parts[0] / "stage.json").is_file():
            continue
        if rel.parts[0] == "pipeline.json" or not _unfinished(rel, run):
            out.append(rel)
    return out


def save(run: Path, dest: Path) -> int:
    if not (run / "pipeline.json").is_file():
        raise SystemExit(f"{run} is not a run folder of `leaderid train all` (no pipeline.json)")
    files = carried(run)
    if dest.exists():
        shutil.rmtree(dest)
    for rel in files:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(run / rel, target)
    size = sum((dest / rel).stat().st_size for rel in files)
    print(f"saved {len(files)} files ({size / 1e6:.1f} MB) of {run} into {dest}")
    return 0


def restore(src: Path, run: Path) -> int:
    if not (src / "pipeline.json").is_file():
        raise SystemExit(f"{src} holds no carried run (no pipeline.json)")
    if run.exists() and any(run.iterdir()):
        raise SystemExit(f"{run} is not empty; restore into a new folder (or remove it first)")
    shutil.copytree(src, run, dirs_exist_ok=True)
    print(f"restored {src} into {run}; resume with the same `leaderid train all` command")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("verb", choices=("save", "restore"),
                   help="save: a run folder's resumable part into a committable folder; restore: back as a run folder")
    p.add_argument("source", type=Path, help="save: the run folder; restore: the carried folder")
    p.add_argument("dest", type=Path, help="save: the carried folder; restore: the new run folder")
    args = p.parse_args(argv)
    return save(args.source, args.dest) if args.verb == "save" else restore(args.source, args.dest)

if __name__ == "__main__":
    sys.exit(main())
