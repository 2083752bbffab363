"""The identity-hiding reward of stage 3 and the adapting adversary of stage 4 (co-training).

After each rollout an adversary looks at the team exactly as an outside observer would: positions
only, with the leader in the random display slot the environment drew. At every step t it names
the agent it believes leads, from the positions up to t; μ_t = −1 when that is the true leader,
else 0, given to every agent and scaled by λ_μ. In co-training the adversary also keeps learning
from the newest trajectories, so the team faces an observer that adapts.
"""

from __future__ import annotations

import torch
from torch import nn

from sim.display import leader_slots, to_display
from training.adversary.train import adversary_loss
from training.team.ppo import Rollout

__all__ = ["SIGNALS", "identity_hiding_reward", "IdentityHidingReward", "AdversaryCoTrainer"]

SIGNALS = ("indicator", "prob")
"""``identity_hiding_reward``'s ``signal``: the paper's indicator first (the default)."""


def _check_signal(signal: str) -> None:
    if signal not in SIGNALS:
        raise ValueError(f"hiding signal must be one of {', '.join(SIGNALS)}, got {signal!r}")


@torch.no_grad()
def identity_hiding_reward(adversary: nn.Module, positions: torch.Tensor, display_order: torch.Tensor,
                           lam: float = 1.0, signal: str = "indicator") -> torch.Tensor:
    """μ (T, B): −λ where the adversary's prediction after step t+1 names the true leader (``indicator``,
    the paper's), or −λ times the probability it gives the true leader above chance (``prob``: a signal
    that still varies when the adversary names the leader on almost every step).

    The adversary maps display-order positions (B, T+1, n, 2) to logits (B, T+1, n), each step's
    logits depending only on positions so far; the reward of step t uses the prediction made from
    positions 0..t+1 (the state the step led to).
    """
    _check_signal(signal)
    was_training = adversary.training
    adversary.eval()
    logits = adversary(to_display(positions, display_order))[:, 1:]  # (B, T, n)
    adversary.train(was_training)
    slots = leader_slots(display_order).unsqueeze(1)  # (B, 1)
    if signal == "prob":
        p = torch.softmax(logits, dim=-1).take_along_dim(slots.unsqueeze(-1), dim=-1).squeeze(-1)  # (B, T)
        return -lam * (p - 1.0 / logits.shape[-1]).clamp(min=0.0).t().to(positions.dtype)
    caught = logits.argmax(dim=-1) == slots
    return -lam * caught.t().to(positions.dtype)


class IdentityHidingReward:
    """The PPO reward hook: a finished rollout → μ (T, B) from a (frozen) adversary."""

    def __init__(self, adversary: nn.Module, lam: float = 1.0, signal: str = "indicator") -> None:
        _check_signal(signal)  # at construction: a bad signal fails before training starts
        self.adversary = adversary
        self.lam = lam
        self.signal = signal

    def __call__(self, ro: Rollout) -> torch.Tensor:
        return identity_hiding_reward(self.adversary, ro.positions, ro.display_order, self.lam, self.signal)


class AdversaryCoTrainer:
    """Stage 4: after each PPO update, a few supervised steps of the adversary on that rollout."""

    def __init__(self, adversary: nn.Module, lr: float = 5e-3, steps: int = 2, batch: int = 256, seed: int = 0) -> None:
        self.adversary = adversary
        self.optim = torch.optim.Adam(adversary.parameters(), lr=lr)
        self.steps = steps
        self.batch = batch
        self.gen = torch.Generator().manual_seed(seed)
        self.history: list[dict[str, float]] = []

    def __call__(self, update: int, ro: Rollout) -> None:
        pos = to_display(ro.positions, ro.display_order)  # (B, T+1, n, 2)
        label = leader_slots(ro.display_order)
        self.adversary.train()
        loss = acc = torch.tensor(0.0)
        for _ in range(self.steps):
            mb = torch.randperm(pos.shape[0], generator=self.gen)[: self.batch]
            logits = self.adversary(pos[mb])  # (b, T+1, n): cross-entropy at every step
            loss = adversary_loss(logits, label[mb])
            self.optim.zero_grad(set_to_none=True)
            loss.backward()
            self.optim.step()
            with torch.no_grad():
                acc = (logits[:, -1].argmax(-1) == label[mb]).float().mean()
        self.adversary.eval()
        self.history.append({"update": update, "adversary_loss": float(loss.detach()), "adversary_final_accuracy": float(acc)})
