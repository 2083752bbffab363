"""Run folders and scalar logs shared by every training stage.

A run lives in ``runs/{task}__{algo}__{seed}__{time}/`` (or a folder the user names) and holds its
config, checkpoint, ``scalars.csv``, TensorBoard event files, a log and plots.
"""

from __future__ import annotations

import csv
import json
import logging
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

__all__ = ["make_run_dir", "write_config", "ScalarLogger", "run_logger"]


def make_run_dir(task: str, algo: str, seed: int, out: str | Path | None = None, root: str | Path = "runs") -> Path:
    path = Path(out) if out is not None else Path(root) / f"{task}__{algo}__{seed}__{time.strftime('%Y%m%d-%H%M%S')}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_config(run_dir: Path, config: Any, name: str = "config.json") -> Path:
    data = asdict(config) if is_dataclass(config) else dict(config)
    path = run_dir / name
    path.write_text(json.dumps(data, indent=2, sort_keys=True, default=str))
    return path


def run_logger(run_dir: Path, name: str = "leaderid") -> logging.Logger:
    """A logger that writes ``train.log`` in the run folder."""
    logger = logging.getLogger(f"{name}.{run_dir.resolve()}")
    if not logger.handlers:
        handler = logging.FileHandler(run_dir / "train.log")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)
        logger.propagate = False
    return logger


class ScalarLogger:
    """Scalars to ``scalars.csv`` (one row per step, a header of every key seen) and TensorBoard."""

    def __init__(self, run_dir: Path, tensorboard: bool = True) -> None:
        self.run_dir = run_dir
        self.rows: list[dict[str, float]] = []
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(run_dir / "tb"))

    def log(self, step: int, scalars: dict[str, float]) -> None:
        row = {"step": step, **{k: float(v) for k, v in scalars.items()}}
        self.rows.append(row)
        if self.writer is not None:
            for k, v in scalars.items():
                self.writer.add_scalar(k, float(v), step)
        self.flush_csv()

    def flush_csv(self) -> None:
        keys: list[str] = []
        for row in self.rows:
            keys.extend(k for k in row if k not in keys)
        with open(self.run_dir / "scalars.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(self.rows)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
