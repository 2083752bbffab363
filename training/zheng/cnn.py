"""The Zheng GA's co-optimised observer: a CNN that learns from the good genomes' trajectories."""

from __future__ import annotations

import torch
from torch import nn

from training.adversary.train import adversary_loss

__all__ = ["CNNObserver"]


class CNNObserver:
    """An adversary module (e.g. ``ZhengCNN``) with its optimiser: the co-optimised observer."""

    def __init__(self, model: nn.Module, lr: float = 1e-3, steps: int = 10, batch: int = 64, seed: int = 0) -> None:
        self.model = model
        self.optim = torch.optim.Adam(model.parameters(), lr=lr)
        self.steps, self.batch = steps, batch
        self.gen = torch.Generator().manual_seed(seed)
        self.updates = 0

    @torch.no_grad()
    def _final_logits(self, positions: torch.Tensor) -> torch.Tensor:
        """``(E, n)`` the model's logits at the final step, in eval mode, 2048 episodes at a time."""
        self.model.eval()
        return torch.cat([self.model(positions[i:i + 2048])[:, -1] for i in range(0, positions.shape[0], 2048)])

    @torch.no_grad()
    def cross_entropy(self, positions: torch.Tensor, leader: torch.Tensor) -> torch.Tensor:
        """``(E,)`` cross-entropy of the true leader slot at the final step."""
        return nn.functional.cross_entropy(self._final_logits(positions).double(), leader, reduction="none")

    @torch.no_grad()
    def accuracy(self, positions: torch.Tensor, leader: torch.Tensor) -> float:
        """Share of episodes whose leader the model names at the final step."""
        return float((self._final_logits(positions).argmax(-1) == leader).float().mean())

    def update(self, positions: torch.Tensor, leader: torch.Tensor) -> float:
        """``steps`` Adam steps on random minibatches of these episodes; returns the last loss."""
        self.model.train()
        loss = torch.tensor(float("nan"))
        for _ in range(self.steps):
            mb = torch.randint(positions.shape[0], (min(self.batch, positions.shape[0]),), generator=self.gen)
            loss = adversary_loss(self.model(positions[mb]), leader[mb])
            self.optim.zero_grad(set_to_none=True)
            loss.backward()
            self.optim.step()
        self.model.eval()
        self.updates += 1
        return float(loss.detach())
