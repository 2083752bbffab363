"""What the probe canvas draws with: the videos' own colours and sizes (``training.render.clip``).

The page draws the arena as the videos do (the floor, the wall ring, each robot a disc with a
darker edge and its number in white, all sizes from the same world-to-pixel scale), so a probe
trial looks like a watch trial's video. The leader's colours and the goal come only with the
review (``review_look``), after the answer.
"""

from __future__ import annotations

from typing import Any

from training.render.clip import (
    AGENT_COLOUR,
    AGENT_EDGE,
    BACKGROUND,
    GOAL_COLOUR,
    LEADER_COLOUR,
    LEADER_EDGE,
    OUTSIDE,
    TEXT_COLOUR,
    VIEW,
    WALL_COLOUR,
)

__all__ = ["PROBE_COLOUR", "PROBE_EDGE", "question_look", "review_look"]

PROBE_COLOUR = (255, 255, 255)
"""The probe: a white disc with a thick dark ring and a cross, unlike any robot."""
PROBE_EDGE = (40, 40, 40)
RADIUS = 0.05          # the physics' disc radius (robots and probe)
GOAL_ZONE = 0.12       # the review's goal zone: the success threshold, as the review videos draw it


def question_look(size: int) -> dict[str, Any]:
    scale = size / (2.0 * VIEW)
    radius = RADIUS * scale
    return {"size": size, "view": VIEW, "background": BACKGROUND, "outside": OUTSIDE,
            "wall": WALL_COLOUR, "wall_width": max(1.0, size / 320.0), "agent": AGENT_COLOUR,
            "agent_edge": AGENT_EDGE, "text": TEXT_COLOUR, "radius_px": radius,
            "edge_px": max(1.0, 0.12 * radius), "probe": PROBE_COLOUR, "probe_edge": PROBE_EDGE}


def review_look(size: int) -> dict[str, Any]:
    scale = size / (2.0 * VIEW)
    radius = RADIUS * scale
    return {"lead": LEADER_COLOUR, "lead_edge": LEADER_EDGE, "goal": GOAL_COLOUR,
            "goal_dot": (20, 95, 40), "goal_px": GOAL_ZONE * scale,
            "goal_dot_px": max(1.5, 0.4 * radius)}
