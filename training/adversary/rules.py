"""Hand-made observers: simple rules a person might use to spot the leader, from positions alone.

Each maps display-order positions ``(E, T+1, n, 2)`` to a guessed slot ``(E,)`` at the last frame.
They need no training, so they test whether a team hides its leader from cues that a learned
adversary might never have been pushed towards.
"""

from __future__ import annotations

import numpy as np

__all__ = ["OBSERVERS", "furthest_ahead", "moves_first", "fastest", "closest_to_centroid_heading", "most_approached"]


def furthest_ahead(pos: np.ndarray) -> np.ndarray:
    """The agent furthest ahead along the team's heading (centroid displacement, start → now)."""
    centroid = pos.mean(axis=2)  # (E, T+1, 2)
    heading = centroid[:, -1] - centroid[:, 0]
    heading /= np.linalg.norm(heading, axis=-1, keepdims=True) + 1e-9
    ahead = ((pos[:, -1] - centroid[:, -1, None]) * heading[:, None]).sum(-1)  # (E, n)
    return ahead.argmax(axis=1)


def moves_first(pos: np.ndarray, frames: int = 3) -> np.ndarray:
    """The agent that has moved furthest after the first few frames."""
    k = min(frames, pos.shape[1] - 1)
    return np.linalg.norm(pos[:, k] - pos[:, 0], axis=-1).argmax(axis=1)


def fastest(pos: np.ndarray) -> np.ndarray:
    """The agent with the longest path over the whole episode."""
    return np.linalg.norm(np.diff(pos, axis=1), axis=-1).sum(axis=1).argmax(axis=1)


def closest_to_centroid_heading(pos: np.ndarray) -> np.ndarray:
    """The agent whose own start-to-now direction is closest to where the team ended up going first."""
    disp = pos[:, -1] - pos[:, 0]  # (E, n, 2)
    centroid_disp = disp.mean(axis=1, keepdims=True)
    cos = (disp * centroid_disp).sum(-1) / (np.linalg.norm(disp, axis=-1) * np.linalg.norm(centroid_disp, axis=-1) + 1e-9)
    early = np.linalg.norm(pos[:, min(10, pos.shape[1] - 1)] - pos[:, 0], axis=-1)
    return (cos + early / (early.max(axis=1, keepdims=True) + 1e-9)).argmax(axis=1)


def most_approached(pos: np.ndarray) -> np.ndarray:
    """The agent the others move towards the most: for each agent ``i``, the part of every other agent
    ``j``'s velocity that points at ``i`` (``v_j · (p_i − p_j) / |p_i − p_j|``), summed over the steps
    and the others. A team whose followers close on their leader gives it away to this rule even when
    the leader itself moves like a follower (``benchmarks/pull.py``; one of ``OBSERVERS`` from the
    bundled set trained with ``--budget bundled`` on; earlier evaluations have no figure for it)."""
    p, vel = pos[:, :-1], np.diff(pos, axis=1)  # (E, T, n, 2)
    towards = p[:, :, :, None, :] - p[:, :, None, :, :]  # [e, t, i, j] = p_i − p_j
    unit = towards / (np.linalg.norm(towards, axis=-1, keepdims=True) + 1e-9)  # 0 where j = i
    return (vel[:, :, None, :, :] * unit).sum(-1).sum(axis=(1, 3)).argmax(axis=1)


OBSERVERS = {
    "furthest_ahead": furthest_ahead,
    "moves_first": moves_first,
    "longest_path": fastest,
    "early_and_on_course": closest_to_centroid_heading,
    "most_approached": most_approached,
}


def observer_accuracies(positions: np.ndarray, leader: np.ndarray) -> dict[str, float]:
    return {name: float((rule(positions) == leader).mean()) for name, rule in OBSERVERS.items()}
