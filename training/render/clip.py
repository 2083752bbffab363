"""What a clip is: its two versions, formats, colours, size and timing, and where the world falls in it.

Two versions of every clip:

- ``question``: every agent the same colour, the goal hidden, each agent's display number drawn on
  it. Agents are drawn in display-slot order, a random permutation that does not depend on who
  leads, so overlaps cannot give the leader away; the frames do not depend on ``leader`` or
  ``goal`` at all (the tests check exactly that).
- ``review``: the leader in another colour, the goal (its success zone) shown, short trails.

The 51 physics frames (10 Hz) are stretched over ``seconds`` × ``fps`` video frames by linear
interpolation, which is exact for this integrator: ``p[t+1] = p[t] + v[t+1]·dt``, so an agent moves
at constant velocity within a step. The first and last video frames are the first and last
physics frames.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only: the site reads this module's names without loading the simulator
    from sim.episodes import Episodes

__all__ = [
    "QUESTION", "REVIEW", "VERSIONS", "FORMATS", "RENDER_VERSION", "VIEW", "BACKGROUND", "OUTSIDE",
    "WALL_COLOUR", "AGENT_COLOUR", "AGENT_EDGE", "LEADER_COLOUR", "LEADER_EDGE", "TEXT_COLOUR", "GOAL_COLOUR",
    "TRAIL_SECONDS", "CLUTTER_LEVELS", "VideoSpec", "frame_positions", "world_to_pixel", "episode_config",
    "agent_radius_px", "check_index", "check_version",
]

QUESTION, REVIEW = "question", "review"
VERSIONS = (QUESTION, REVIEW)
FORMATS = ("webm", "mp4")
RENDER_VERSION = 1
"""Bumped whenever the look of the frames changes, so that stimulus sets re-render."""

VIEW = 1.08
"""Half-width of the square of the world that is shown (walls at ±1, agents may touch them)."""

BACKGROUND = (250, 250, 247)
OUTSIDE = (228, 228, 223)
WALL_COLOUR = (160, 160, 152)
AGENT_COLOUR = (62, 110, 180)
AGENT_EDGE = (30, 58, 102)
LEADER_COLOUR = (224, 100, 36)
LEADER_EDGE = (128, 52, 12)
TEXT_COLOUR = (255, 255, 255)
GOAL_COLOUR = (40, 150, 70)
TRAIL_SECONDS = 0.5
"""Trail length in seconds of video."""

CLUTTER_LEVELS = ("none", "medium", "high")


@dataclass(frozen=True)
class VideoSpec:
    """Size and timing of a clip: ``size`` × ``size`` pixels, ``seconds`` long at ``fps``; distractor
    shapes at ``clutter`` level laid out by ``clutter_seed``."""

    size: int = 480
    fps: int = 30
    seconds: float = 5.0
    clutter: str = "none"
    clutter_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.size, int) or self.size < 32 or self.size > 4096 or self.size % 2:
            raise ValueError(f"video size must be an even number of pixels in 32..4096 (yuv420p needs even sizes), got {self.size!r}")
        if not isinstance(self.fps, int) or not 1 <= self.fps <= 120:
            raise ValueError(f"fps must be an integer in 1..120, got {self.fps!r}")
        if not 0 < float(self.seconds) <= 120 or round(self.seconds * self.fps) < 2:
            raise ValueError(f"seconds must be in (0, 120] and give at least 2 frames at {self.fps} fps, got {self.seconds!r}")
        if self.clutter not in CLUTTER_LEVELS:
            raise ValueError(f"clutter must be one of {', '.join(CLUTTER_LEVELS)}, got {self.clutter!r}")
        if isinstance(self.clutter_seed, bool) or not isinstance(self.clutter_seed, int | np.integer) or self.clutter_seed < 0:
            raise ValueError(f"clutter_seed must be an integer >= 0, got {self.clutter_seed!r}")

    @property
    def n_frames(self) -> int:
        return int(round(self.seconds * self.fps))


# --------------------------------------------------------------------------------------- geometry

def frame_positions(positions: np.ndarray, n_frames: int) -> np.ndarray:
    """Physics frames ``(T+1, n, 2)`` → video frames ``(n_frames, n, 2)``, endpoints kept."""
    t_max = positions.shape[0] - 1
    s = np.linspace(0.0, t_max, n_frames)
    i0 = np.minimum(np.floor(s).astype(np.int64), max(t_max - 1, 0))
    w = (s - i0)[:, None, None]
    i1 = np.minimum(i0 + 1, t_max)
    return positions[i0] * (1.0 - w) + positions[i1] * w


def world_to_pixel(xy: np.ndarray, size: int) -> np.ndarray:
    """World ``(..., 2)`` → continuous pixel coordinates ``(..., 2)`` (x right, y down; pixel i spans [i, i+1))."""
    xy = np.asarray(xy, dtype=np.float64)
    scale = size / (2.0 * VIEW)
    return np.stack([(xy[..., 0] + VIEW) * scale, (VIEW - xy[..., 1]) * scale], axis=-1)


def episode_config(episodes: Episodes) -> dict:
    try:
        return json.loads(episodes.config_json or "{}")
    except json.JSONDecodeError:
        return {}


def agent_radius_px(episodes: Episodes, size: int) -> float:
    """The agents' physical radius (0.05 by default) in pixels at this video size."""
    radius = float(episode_config(episodes).get("physics", {}).get("radius", 0.05))
    return radius * size / (2.0 * VIEW)


def check_index(episodes: Episodes, index: int) -> int:
    if not isinstance(index, int | np.integer) or not 0 <= int(index) < episodes.n_episodes:
        raise ValueError(f"episode index must be in 0..{episodes.n_episodes - 1}, got {index!r}")
    return int(index)


def check_version(version: str) -> str:
    if version not in VERSIONS:
        raise ValueError(f"version must be one of {', '.join(VERSIONS)}, got {version!r}")
    return version
