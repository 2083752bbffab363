"""A sweep file (``leaderid sweep SWEEP.toml``): its points, their settings and the fresh-observer test,
read and checked; the layout and the running are in ``training.pipeline.sweep``."""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["SWEEP_METHODS", "NEEDS", "OBSERVE_KEYS", "Point", "SweepSpec", "load_sweep", "parse_sweep"]

SWEEP_METHODS = ("naive", "ours", "cotrained", "robust")
NEEDS = {"naive": ("naive",), "ours": ("naive", "adversary"), "cotrained": ("naive", "adversary"), "robust": ()}
"""Shared stages a point of each method reads from its seed's folder (robust trains from scratch
unless its ``init`` is ``naive``)."""
OBSERVE_KEYS = {"train_episodes", "test_episodes", "goal_sets", "observers", "max_epochs", "episodes"}


@dataclass(frozen=True)
class Point:
    method: str
    settings: dict[str, Any]
    seed: int

    @property
    def label(self) -> str:
        parts = [self.method] + [f"{k}={_fmt(v)}" for k, v in sorted(self.settings.items())]
        return "__".join(["_".join(parts), f"seed{self.seed}"]).replace("/", "-")


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class SweepSpec:
    name: str
    budget: str
    seeds: tuple[int, ...]
    points: tuple[Point, ...]
    observe: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def needs(self, point: Point) -> tuple[str, ...]:
        if point.method == "robust" and point.settings.get("init") == "naive":
            return ("naive",)
        return NEEDS[point.method]


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file; every error names the key and what it should be."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no sweep file at {path}")
    return parse_sweep(path.read_text(), path)


def parse_sweep(text: str, path: Path) -> SweepSpec:
    """A sweep file's text (``path`` names it in messages), read and checked as ``load_sweep`` does."""
    from training.pipeline.train_all import BUDGETS

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path} is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"name", "budget", "seeds", "points", "observe"})
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(unknown)}; a sweep has name, budget, seeds, points, observe")
    name = str(data.get("name") or path.stem)
    budget = data.get("budget", "default")
    if budget not in BUDGETS:
        raise ValueError(f"{path}: budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    if BUDGETS[budget].imitation is not None or BUDGETS[budget].lrs:
        scratch = ", ".join(k for k, v in BUDGETS.items() if v.imitation is None and not v.lrs)
        raise ValueError(f"{path}: budget {budget!r} starts from an imitation stage in segments, which a sweep point "
                         f"does not run; a sweep trains from scratch: use one of {scratch}")
    seeds = data.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise ValueError(f"{path}: seeds must be a non-empty list of non-negative integers, got {seeds!r}")
    raw = data.get("points")
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"{path}: give at least one [[points]] table with a method ({', '.join(SWEEP_METHODS)})")
    points: list[Point] = []
    for i, table in enumerate(raw, 1):
        table = dict(table)
        method = table.pop("method", None)
        point_seeds = table.pop("seeds", seeds)
        if not isinstance(point_seeds, list) or not point_seeds or not all(isinstance(x, int) and x >= 0 for x in point_seeds):
            raise ValueError(f"{path}: point {i}: seeds must be a non-empty list of non-negative integers, got {point_seeds!r}")
        if method not in SWEEP_METHODS:
            raise ValueError(f"{path}: point {i}: method must be one of {', '.join(SWEEP_METHODS)}, got {method!r}")
        keys = sorted(table)
        grids = [v if isinstance(v, list) and k != "observers" else [v] for k, v in ((k, table[k]) for k in keys)]
        for combo in itertools.product(*grids) if keys else [()]:
            settings = dict(zip(keys, combo, strict=True))
            _check_settings(path, i, method, settings)
            points += [Point(method, settings, s) for s in point_seeds]
    labels = [p.label for p in points]
    if len(set(labels)) != len(labels):
        raise ValueError(f"{path}: two points have the same method, settings and seed")
    observe = dict(data.get("observe", {}))
    bad = sorted(set(observe) - OBSERVE_KEYS)
    if bad:
        raise ValueError(f"{path}: unknown [observe] key(s) {', '.join(bad)}; known: {', '.join(sorted(OBSERVE_KEYS))}")
    return SweepSpec(name, budget, tuple(sorted({p.seed for p in points})), tuple(points), observe, text)


def _check_settings(path: Path, i: int, method: str, settings: dict[str, Any]) -> None:
    if method == "robust":
        from training.team.robust import RobustConfig

        try:
            RobustConfig.from_dict({k: v for k, v in settings.items()})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: point {i} (robust): {exc}") from None
        return
    allowed = {"naive": set(), "ours": {"hiding_weight"}, "cotrained": {"hiding_weight"}}[method]
    bad = sorted(set(settings) - allowed)
    if bad:
        raise ValueError(f"{path}: point {i} ({method}) takes {', '.join(sorted(allowed)) or 'no settings'}, "
                         f"got {', '.join(bad)}")
