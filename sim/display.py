"""The display order: internal-order frames as an outside observer sees them (the leader in a random slot)."""

from __future__ import annotations

import torch

__all__ = ["to_display", "leader_slots"]


def to_display(frames: torch.Tensor, display_order: torch.Tensor) -> torch.Tensor:
    """Time-major frames ``(T, B, n, ...)`` in internal order → ``(B, T, n, ...)`` in display order.

    ``display_order (B, n)``: slot j shows internal agent ``display_order[:, j]`` (``env.display_order``).
    """
    x = frames.transpose(0, 1)
    b, n = display_order.shape
    idx = display_order.view(b, 1, n, *([1] * (x.dim() - 3)))
    return torch.gather(x, 2, idx.expand_as(x))


def leader_slots(display_order: torch.Tensor) -> torch.Tensor:
    """``(B,)`` the display slot that shows internal agent 0, the leader."""
    return torch.argmin(display_order, dim=1)
