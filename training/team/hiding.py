"""The identity-hiding reward of stage 3 and the adapting adversary of stage 4 (co-training).

After each rollout an adversary looks at the team exactly as an outside observer would: positions
only, with the leader in the random display slot the environment drew. At every step t it names
the agent it believes leads, from the positions up to t; μ_t = −1 when that is the true leader,
else 0, given to every agent and scaled by λ_μ. In co-training the adversary also keeps learning
from the newest trajectories, so the team faces an observer that adapts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from sim.display import leader_slots, to_display
from training.adversary.train import adversary_loss
from training.team.ppo import Rollout

__all__ = ["SIGNALS", "adversary_logits", "hiding_reward_from_logits", "identity_hiding_reward", "final_accuracy",
           "HidingTarget", "IdentityHidingReward", "AdversaryCoTrainer"]

SIGNALS = ("indicator", "prob")
"""``identity_hiding_reward``'s ``signal``: the paper's indicator first (the default)."""


def _check_signal(signal: str) -> None:
    if signal not in SIGNALS:
        raise ValueError(f"hiding signal must be one of {', '.join(SIGNALS)}, got {signal!r}")


@torch.no_grad()
def adversary_logits(adversary: nn.Module, positions: torch.Tensor, display_order: torch.Tensor) -> torch.Tensor:
    """The adversary's logits (B, T+1, n) over the display slots after each step, from positions (T+1, B, n, 2)."""
    was_training = adversary.training
    adversary.eval()
    logits = adversary(to_display(positions, display_order))
    adversary.train(was_training)
    return logits


def hiding_reward_from_logits(logits: torch.Tensor, display_order: torch.Tensor, lam: float = 1.0,
                              signal: str = "indicator") -> torch.Tensor:
    """μ (T, B) from the adversary's logits (B, T+1, n): see ``identity_hiding_reward``."""
    _check_signal(signal)
    logits = logits[:, 1:]  # (B, T, n): the prediction after each step
    slots = leader_slots(display_order).unsqueeze(1)  # (B, 1)
    if signal == "prob":
        p = torch.softmax(logits, dim=-1).take_along_dim(slots.unsqueeze(-1), dim=-1).squeeze(-1)  # (B, T)
        return -lam * (p - 1.0 / logits.shape[-1]).clamp(min=0.0).t()
    return -lam * (logits.argmax(dim=-1) == slots).t().float()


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
    logits = adversary_logits(adversary, positions, display_order)
    return hiding_reward_from_logits(logits, display_order, lam, signal).to(positions.dtype)


def final_accuracy(logits: torch.Tensor, display_order: torch.Tensor) -> float:
    """Share of episodes whose leader the adversary names at the last step, from its logits (B, T+1, n)."""
    return float((logits[:, -1].argmax(dim=-1) == leader_slots(display_order)).float().mean())


@dataclass(frozen=True)
class HidingTarget:
    """Steer λ_μ so that the adversary names the leader at the last step of about ``accuracy`` of the
    training episodes: after each rollout, log λ += ``rate`` · (measured accuracy − ``accuracy``), kept
    in [``low``, ``high``]. A Lagrange multiplier on "be found at most this often", in place of a λ
    chosen by hand: λ grows while the leader is found and shrinks while it hides, so the task reward
    gets the weight back once the leader has learned to hide."""

    accuracy: float
    rate: float = 0.1
    """(0.1: the rate measured in README's three-seed chain, benchmarks/adaptive_hiding.py.)"""
    low: float = 1.0
    high: float = 20.0

    def __post_init__(self) -> None:
        if not 0.0 < self.accuracy < 1.0:
            raise ValueError(f"the hiding target is an accuracy strictly between 0 and 1, got {self.accuracy}")
        if self.rate <= 0 or not 0 < self.low <= self.high:
            raise ValueError(f"the hiding target needs rate > 0 and 0 < low <= high, got rate {self.rate}, "
                             f"range {self.low}..{self.high}")

    def step(self, lam: float, accuracy: float) -> float:
        """The next rollout's λ after one whose adversary accuracy was ``accuracy``."""
        return min(self.high, max(self.low, lam * math.exp(self.rate * (accuracy - self.accuracy))))


class IdentityHidingReward:
    """The PPO reward hook: a finished rollout → μ (T, B) from a (frozen) adversary. With a ``target``,
    λ adapts after every rollout (``HidingTarget``); ``on_update`` gives each update's λ and accuracy to the log."""

    def __init__(self, adversary: nn.Module, lam: float = 1.0, signal: str = "indicator",
                 target: HidingTarget | None = None) -> None:
        _check_signal(signal)  # at construction: a bad signal fails before training starts
        if target is not None and not target.low <= lam <= target.high:
            raise ValueError(f"the starting λ_μ {lam} lies outside the hiding target's range {target.low}..{target.high}")
        self.adversary = adversary
        self.lam = lam
        self.signal = signal
        self.target = target
        self._last: dict[str, float] = {}

    def __call__(self, ro: Rollout) -> torch.Tensor:
        logits = adversary_logits(self.adversary, ro.positions, ro.display_order)
        reward = hiding_reward_from_logits(logits, ro.display_order, self.lam, self.signal).to(ro.positions.dtype)
        accuracy = final_accuracy(logits, ro.display_order)
        self._last = {"hiding/lambda": self.lam, "hiding_adversary/final_accuracy": accuracy}
        if self.target is not None:
            self.lam = self.target.step(self.lam, accuracy)
        return reward

    def on_update(self, update: int, ro: Rollout) -> dict[str, float]:
        """This update's λ and the adversary's last-step accuracy on its rollout (before λ adapted)."""
        return dict(self._last)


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
