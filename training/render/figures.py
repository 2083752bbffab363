"""Pictures of an episode with matplotlib: the agents' paths and a strip of snapshots over time."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim.episodes import Episodes
from training.render.clip import (
    AGENT_COLOUR,
    AGENT_EDGE,
    GOAL_COLOUR,
    LEADER_COLOUR,
    LEADER_EDGE,
    VIEW,
    WALL_COLOUR,
    check_index,
    episode_config,
    frame_positions,
)

__all__ = ["plot_paths", "snapshot_strip"]


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=120)
    FigureCanvasAgg(fig)
    return fig


def _arena(ax, episodes: Episodes, index: int) -> None:
    from matplotlib.patches import Circle, Rectangle

    ax.add_patch(Rectangle((-1, -1), 2, 2, fill=False, edgecolor=np.asarray(WALL_COLOUR) / 255, lw=1))
    gx, gy = episodes.goal[index]
    threshold = float(episode_config(episodes).get("success_threshold", 0.12))
    ax.add_patch(Circle((gx, gy), threshold, color=np.asarray(GOAL_COLOUR) / 255, alpha=0.2, lw=0))
    ax.plot([gx], [gy], marker="*", ms=12, color=np.asarray(GOAL_COLOUR) / 255, zorder=5)
    ax.set_xlim(-VIEW, VIEW)
    ax.set_ylim(-VIEW, VIEW)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _agents_at(ax, episodes: Episodes, index: int, xy: np.ndarray, *, numbers: bool = True) -> None:
    from matplotlib.patches import Circle

    radius = float(episode_config(episodes).get("physics", {}).get("radius", 0.05))
    leader = int(episodes.leader[index])
    for slot in range(episodes.n_agents):
        colour = LEADER_COLOUR if slot == leader else AGENT_COLOUR
        edge = LEADER_EDGE if slot == leader else AGENT_EDGE
        ax.add_patch(Circle(tuple(xy[slot]), radius, facecolor=np.asarray(colour) / 255,
                            edgecolor=np.asarray(edge) / 255, lw=0.8, zorder=10 + slot))
        if numbers:
            ax.text(*xy[slot], str(int(episodes.labels[index, slot])), ha="center", va="center",
                    fontsize=6, color="white", fontweight="bold", zorder=30)


def _title(episodes: Episodes, index: int) -> str:
    ok = "reached the goal" if bool(episodes.success()[index]) else "did not reach the goal"
    return (f"{episodes.controller}, episode {index}: leader is number {int(episodes.leader_label()[index])}, "
            f"team {ok}")


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def plot_paths(episodes: Episodes, index: int, path: str | Path) -> Path:
    """PNG of every agent's path over the episode; the leader's path in the leader colour, thicker."""
    index = check_index(episodes, index)
    fig = _figure(5.2, 5.6)
    ax = fig.add_subplot(1, 1, 1)
    _arena(ax, episodes, index)
    pos = episodes.positions[index]
    leader = int(episodes.leader[index])
    for slot in range(episodes.n_agents):
        is_leader = slot == leader
        colour = np.asarray(LEADER_COLOUR if is_leader else AGENT_COLOUR) / 255
        ax.plot(pos[:, slot, 0], pos[:, slot, 1], color=colour, lw=2.0 if is_leader else 1.0,
                alpha=0.95 if is_leader else 0.6, zorder=8 if is_leader else 6,
                label="leader" if is_leader else ("followers" if slot == (1 if leader == 0 else 0) else None))
        ax.plot([pos[0, slot, 0]], [pos[0, slot, 1]], marker="o", ms=3, mfc="none", color=colour, zorder=7)
    _agents_at(ax, episodes, index, pos[-1])
    ax.legend(loc="lower right", fontsize=7, frameon=False)
    ax.set_title(_title(episodes, index), fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def snapshot_strip(episodes: Episodes, index: int, path: str | Path,
                   times: Sequence[float] | None = None) -> Path:
    """PNG of the team at several times (seconds of the episode), with trails so far; leader marked."""
    index = check_index(episodes, index)
    dt = float(episode_config(episodes).get("physics", {}).get("dt", 0.1))
    end = episodes.steps * dt
    times = list(np.linspace(0.0, end, 5)) if times is None else [float(t) for t in times]
    if not times or any(not 0.0 <= t <= end + 1e-9 for t in times):
        raise ValueError(f"times must be a non-empty list of seconds in [0, {end:g}] (the episode's length), got {times}")
    pos = episodes.positions[index].astype(np.float64)
    fine = frame_positions(pos, episodes.steps * 10 + 1)  # 10 samples per step for smooth trails
    leader = int(episodes.leader[index])
    fig = _figure(2.3 * len(times), 2.8)
    for k, t in enumerate(times):
        ax = fig.add_subplot(1, len(times), k + 1)
        _arena(ax, episodes, index)
        upto = int(round(t / end * (fine.shape[0] - 1)))
        for slot in range(episodes.n_agents):
            colour = np.asarray(LEADER_COLOUR if slot == leader else AGENT_COLOUR) / 255
            ax.plot(fine[: upto + 1, slot, 0], fine[: upto + 1, slot, 1], color=colour, lw=0.8, alpha=0.6)
        _agents_at(ax, episodes, index, fine[upto])
        ax.set_title(f"t = {t:.1f} s", fontsize=8)
    fig.suptitle(_title(episodes, index), fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
