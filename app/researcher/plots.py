"""PNG figures of the exports: the human-study figure and the human-vs-AI comparison.

The human-study figure shows score, accuracy and confidence per algorithm, as in the paper's
human-study figure.

Drawn with matplotlib's Agg canvas on a ``Figure`` of its own (no pyplot state), so the site can
render them from several threads.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import TYPE_CHECKING

from app.researcher.stats import Estimate

if TYPE_CHECKING:
    from app.researcher.results import StudyExport

__all__ = ["bar_panel_png", "human_study_png"]

COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c")


def _bars(ax, names: Sequence[str], estimates: Sequence[Estimate], scale: float, title: str,
          ylabel: str, ylim: float, colour_offset: int = 0, width: float = 0.7,
          offset: float = 0.0, label: str | None = None, annotate: bool = True) -> None:  # noqa: ANN001
    xs = [i + offset for i in range(len(names))]
    heights, lows, highs = [], [], []
    for e in estimates:
        v = (e.value or 0.0) * scale
        heights.append(v)
        lows.append(v - e.low * scale if e.low is not None else 0.0)
        highs.append(e.high * scale - v if e.high is not None else 0.0)
    colours = [COLOURS[(i + colour_offset) % len(COLOURS)] for i in range(len(names))]
    ax.bar(xs, heights, width=width, color=colours if label is None else COLOURS[colour_offset],
           yerr=[lows, highs], capsize=4, ecolor="#333", label=label)
    for x, e, h, up in zip(xs, estimates, heights, highs, strict=True):
        if not annotate:
            continue
        ax.text(x, min(h + up, ylim) + ylim * 0.02, "no data" if e.value is None else f"n={e.n} answers",
                ha="center", va="bottom", fontsize=8, color="#555")
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right")
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, ylim * 1.15)
    ax.grid(axis="y", alpha=0.3)


def _png(fig) -> bytes:  # noqa: ANN001
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    return buf.getvalue()


def _p(results: dict, measure: str) -> str:
    found = [r for r in results.get(measure, []) if r.test == "kruskal-wallis"]
    if not found or found[0].p_value is None:
        return ""
    return f"\nKruskal-Wallis p = {found[0].p_value:.3g}"


def human_study_png(export: StudyExport) -> bytes:
    """Humans' score, accuracy and confidence per condition (completed participants), 95 % CIs.

    A study with an exclusion rule (catch trials) gets two rows of panels: on top the figures with
    the rule's exclusions applied, below those of all participants (the test p-values in the
    titles are those of condition-tests.csv without exclusions, on the lower row only)."""
    from matplotlib.figure import Figure

    variants = [("completed participants", export.summary_for("completed"), export.test_results)]
    if export.has_exclusions:
        variants.insert(0, ("with exclusions (catch-trial rule)",
                            export.summary_for("completed", "catch"), {}))
    max_points = export.study.definition.score.max_points
    slider = export.study.definition.confidence
    fig = Figure(figsize=(12, 4.2 * len(variants)), layout="constrained")
    grid = fig.subplots(len(variants), 3, squeeze=False)
    counts = []
    for axes, (what, rows, results) in zip(grid, variants, strict=True):
        names = [r.condition for r in rows]
        tag = f" ({what})" if len(variants) > 1 else ""
        _bars(axes[0], names, [r.score for r in rows], 1.0,
              "Humans' score" + tag + _p(results, "mean_score"), "mean points per video", max_points)
        _bars(axes[1], names, [r.accuracy for r in rows], 100.0,
              "Humans' accuracy" + tag + _p(results, "accuracy"), "correct answers (%)", 100)
        _bars(axes[2], names, [r.confidence for r in rows], 1.0,
              "Humans' confidence" + tag + _p(results, "mean_confidence"),
              f"confidence ({slider.min}-{slider.max})", slider.max)
        # Within subjects every participant is in every condition's row.
        counts.append(max((r.participants for r in rows), default=0) if export.study.within
                      else sum(r.participants for r in rows))
    if len(variants) > 1:
        who = (f"{counts[1]} completed participants, {counts[1] - counts[0]} excluded by the "
               f"catch-trial rule")
    else:
        who = f"{counts[0]} completed participants"
    fig.suptitle(f"{export.study.title}: {who}, 95% intervals (lower is better for the team)",
                 fontsize=11)
    return _png(fig)


def bar_panel_png(title: str, names: Sequence[str], series: dict[str, Sequence[Estimate]],
                  ylabel: str, scale: float, ylim: float) -> bytes:
    """Grouped bars: one group per algorithm, one bar per series (e.g. humans vs the AI)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(max(6.0, 1.8 * len(names) + 3), 4.2), layout="constrained")
    ax = fig.subplots()
    k = max(len(series), 1)
    width = 0.8 / k
    for i, (label, estimates) in enumerate(series.items()):
        _bars(ax, names, estimates, scale, title, ylabel, ylim, colour_offset=i, width=width,
              offset=(i - (k - 1) / 2) * width, label=label, annotate=False)
    first = next(iter(series.values()), [])
    ax.set_xticks(range(len(names)), [f"{n}\n(n={e.n})" for n, e in zip(names, first, strict=True)])
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return _png(fig)
