"""Robust hiding (controller ``robust``): a team trained against a population of observers that adapt.

The paper's stage 3 trains against one frozen Scalable-LSTM and its team fools that network only: an
observer of the same architecture, trained afresh on the team's episodes, finds the leader again
(``leaderid observe``). This stage keeps the paper's information constraints (followers never see
the goal, no communication; the observers see positions only, the leader in the random display slot
the environment drew) and changes what the team is trained against:

- a **population** of observers of both architectures (the paper's Scalable-LSTM and the stronger
  ``SetObserver``), each trained on every new rollout while the team trains;
- a **replay** of past teams' episodes in the observers' training data, so the team cannot escape
  by moving away from what the observers learned last;
- **re-initialisation**: every ``reset_every`` updates one observer (round robin) starts from
  scratch and is trained on the replay for ``warmup_steps`` steps before the team faces it again,
  so that the team is always also facing an observer that learned it afresh, as the test does;
- a **dense hiding reward**: per step the share of probability that the observers give the true
  leader above chance (``prob``), its log-probability above chance (``logprob``), or the paper's
  indicator ``−1[argmax = leader]`` (``indicator``), taken over the population by its maximum
  (the observer that finds the leader best sets the penalty) or its mean.

Every update also records each observer's accuracy on the new rollout *before* it trains on it:
an on-line measure of how well an adapting observer finds the leader of the current team.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from sim.display import leader_slots, to_display
from training.adversary.networks import Adversary, build_adversary
from training.adversary.train import adversary_loss
from training.team.ppo import Rollout

__all__ = ["RobustConfig", "ObserverPopulation", "hiding_penalty", "REWARDS", "AGGREGATES", "OBSERVER_LR"]

REWARDS = ("prob", "logprob", "indicator")
AGGREGATES = ("max", "mean")
OBSERVER_LR = {"scalable_lstm": 5e-3, "set_observer": 1e-3}
"""Adam learning rates of the population's observers (constant; ``leaderid observe`` starts its
SetObserver at 3e-3 and decays it, a schedule for training to convergence, not for tracking a team)."""


@dataclass(frozen=True)
class RobustConfig:
    hiding_weight: float = 1.0
    """λ: the hiding penalty per step (at most λ per step, as the paper's indicator)."""
    reward: str = "prob"
    """How a step is penalised: ``prob``, ``logprob`` or ``indicator`` (see the module's docstring)."""
    aggregate: str = "max"
    """Over the population: ``max`` (the best observer sets the penalty) or ``mean``."""
    observers: tuple[str, ...] = ("scalable_lstm", "set_observer")
    """Architectures of the population, one observer each."""
    observer_steps: int = 4
    """Gradient steps of every observer per team update."""
    observer_batch: int = 128
    """Episodes per observer gradient step, drawn from the replay (the newest rollout included)."""
    replay: int = 8
    """Rollouts kept for the observers' training (each ``n_envs`` episodes): past teams' episodes."""
    reset_every: int = 20
    """Team updates between re-initialisations of one observer (round robin); 0 never resets."""
    warmup_steps: int = 60
    """Gradient steps a re-initialised observer takes on the replay before it rewards again."""
    init: str | None = None
    """Start the team from this checkpoint (e.g. a Naive MARL run's); None trains from scratch."""
    blind_followers: bool = False
    """Train the blind-follower variant (``TeamPolicy(followers_know_leader=False)``: followers are not
    told who leads, so only the leader's own actions can give it away), not the paper's policy."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {self.reward!r}")
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}, got {self.aggregate!r}")
        unknown = [o for o in self.observers if o not in OBSERVER_LR]
        if not self.observers or unknown:
            raise ValueError(f"observers must be a non-empty list of {', '.join(OBSERVER_LR)}, got {list(self.observers)!r}")
        if self.hiding_weight < 0:
            raise ValueError(f"hiding_weight must be >= 0, got {self.hiding_weight!r}")
        for name in ("observer_steps", "observer_batch", "replay"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.reset_every < 0 or self.warmup_steps < 0:
            raise ValueError("reset_every and warmup_steps must be >= 0")
        if not isinstance(self.blind_followers, bool):
            raise ValueError(f"blind_followers must be true or false, got {self.blind_followers!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RobustConfig:
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown robust setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        data = dict(data)
        if "observers" in data:
            data["observers"] = tuple(data["observers"])
        return cls(**data)


def hiding_penalty(logits: torch.Tensor, leader: torch.Tensor, reward: str) -> torch.Tensor:
    """Per-step penalty in [0, 1] of one observer: ``logits`` (B, T, n), ``leader`` (B,) slots → (B, T).

    ``prob``: (p − 1/n)⁺ · n/(n − 1), with p the probability the observer gives the true leader;
    ``logprob``: (log p − log 1/n)⁺ / log n; ``indicator``: 1 where the observer's pick is the leader.
    All are 0 for an observer at or below chance and 1 for one that is sure of the leader.
    """
    n = logits.shape[-1]
    if reward == "indicator":
        return (logits.argmax(-1) == leader[:, None]).to(logits.dtype)
    logp = torch.log_softmax(logits, dim=-1).gather(-1, leader[:, None, None].expand(-1, logits.shape[1], 1)).squeeze(-1)
    if reward == "prob":
        return ((logp.exp() - 1.0 / n) * n / (n - 1)).clamp(min=0.0)
    if reward == "logprob":
        return ((logp + math.log(n)) / math.log(n)).clamp(min=0.0)
    raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {reward!r}")


@dataclass
class _Member:
    name: str
    model: Adversary
    optim: torch.optim.Optimizer
    resets: int = 0


@dataclass
class ObserverPopulation:
    """The observers, their replay and their training; the PPO stage's reward hook and update hook.

    Call order per team update (``training.team.ppo.train_ppo``): ``__call__(rollout)`` gives the hiding
    reward of the rollout (and stores it in the replay), then ``on_update(update, rollout)`` trains
    the observers on the replay and re-initialises one when it is due.
    """

    cfg: RobustConfig
    members: list[_Member] = field(default_factory=list)
    history: list[dict[str, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        torch.manual_seed(self.cfg.seed + 31)
        self.gen = torch.Generator().manual_seed(self.cfg.seed + 37)
        self.members = [self._fresh(name) for name in self.cfg.observers]
        self._replay_x: list[torch.Tensor] = []
        self._replay_y: list[torch.Tensor] = []
        self._replay: list[tuple[torch.Tensor, torch.Tensor]] | None = None
        self._last: dict[str, float] = {}

    def _fresh(self, name: str) -> _Member:
        model = build_adversary(name)
        return _Member(name, model, torch.optim.Adam(model.parameters(), lr=OBSERVER_LR[name]))

    # -- the reward hook ------------------------------------------------------------------------
    @torch.no_grad()
    def __call__(self, ro: Rollout) -> torch.Tensor:
        """Hiding reward (T, B) of a finished rollout: −λ · the population's penalty after each step."""
        x = to_display(ro.positions, ro.display_order)  # (B, T+1, n, 2): the leader in a random slot
        y = leader_slots(ro.display_order)
        penalties, stats = [], {}
        for i, m in enumerate(self.members):
            m.model.eval()
            logits = m.model(x)[:, 1:]  # prediction after each step, from the frames up to it
            penalties.append(hiding_penalty(logits, y, self.cfg.reward))
            # Accuracy on a rollout the observer has not trained on yet: the adapting observer's view.
            stats[f"observer{i}_{m.name}/final_accuracy"] = float((logits[:, -1].argmax(-1) == y).float().mean())
            stats[f"observer{i}_{m.name}/step20_accuracy"] = float((logits[:, 19].argmax(-1) == y).float().mean())
        stack = torch.stack(penalties)  # (K, B, T)
        pen = stack.max(0).values if self.cfg.aggregate == "max" else stack.mean(0)
        stats["hiding/penalty"] = float(pen.mean())
        self._last = stats
        self._replay_x.append(x.detach().clone())
        self._replay_y.append(y.clone())
        del self._replay_x[:-self.cfg.replay], self._replay_y[:-self.cfg.replay]
        self._replay = None  # concatenated again at the next observer step
        return -self.cfg.hiding_weight * pen.t().to(ro.positions.dtype)

    # -- the update hook ------------------------------------------------------------------------
    def on_update(self, update: int, ro: Rollout) -> dict[str, float]:
        if self.cfg.reset_every and update > 0 and update % self.cfg.reset_every == 0:
            k = (update // self.cfg.reset_every - 1) % len(self.members)
            old = self.members[k]
            self.members[k] = self._fresh(old.name)
            self.members[k].resets = old.resets + 1
            self._train(self.members[k], self.cfg.warmup_steps)
        for m in self.members:
            self._train(m, self.cfg.observer_steps)
        self.history.append({"update": update, **self._last})
        return dict(self._last)

    def _batch(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self._replay is None:  # once per rollout, not once per gradient step; one group per team size
            groups: dict[int, list[tuple[torch.Tensor, torch.Tensor]]] = {}
            for x, y in zip(self._replay_x, self._replay_y, strict=True):
                groups.setdefault(x.shape[2], []).append((x, y))
            self._replay = [(torch.cat([x for x, _ in g]), torch.cat([y for _, y in g])) for g in groups.values()]
        x, y = self._replay[0]
        if len(self._replay) > 1:  # training cycles team sizes: a batch is one size, drawn by its share of the replay
            share = torch.tensor([float(g[0].shape[0]) for g in self._replay])
            x, y = self._replay[int(torch.multinomial(share, 1, generator=self.gen))]
        idx = torch.randint(0, x.shape[0], (min(self.cfg.observer_batch, x.shape[0]),), generator=self.gen)
        xb = x[idx].clone()
        flip = torch.rand(len(idx), generator=self.gen) < 0.5  # the task is symmetric about x = 0
        xb[flip, ..., 0] *= -1.0
        return xb, y[idx]

    def _train(self, m: _Member, steps: int) -> None:
        if not self._replay_x:
            return
        m.model.train()
        for _ in range(steps):
            xb, yb = self._batch()
            loss = adversary_loss(m.model(xb), yb)
            m.optim.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(m.model.parameters(), 1.0)
            m.optim.step()
        m.model.eval()

    def summary(self) -> dict[str, Any]:
        """The last updates' on-line accuracies (mean of the last 10) and each observer's resets."""
        tail = self.history[-10:]
        keys = sorted({k for row in tail for k in row if k != "update"})
        return {"config": asdict(self.cfg), "last10": {k: sum(r[k] for r in tail) / len(tail) for k in keys},
                "resets": {f"observer{i}_{m.name}": m.resets for i, m in enumerate(self.members)}}

    def save(self, folder: Path) -> None:
        from training.adversary.networks import save_adversary

        folder.mkdir(parents=True, exist_ok=True)
        for i, m in enumerate(self.members):
            save_adversary(folder / f"observer{i}_{m.name}.pt", m.model, metrics={"resets": m.resets})
        (folder / "observer_history.json").write_text(json.dumps(self.history))
        (folder / "population.json").write_text(json.dumps(self.summary(), indent=2))
