"""The seed paper's team policy: a graph-attention network with separate leader and follower heads.

Every agent's [vel, pos] goes through a shared embedding; each agent attends (one head, scaled dot
product) over the followers other than itself; [own, message] is mixed into a 64-d feature; a
follower appends the leader's embedding, the leader appends the goal embedding; one policy/value
pair of heads serves the leader, another all followers. The parameter count does not depend on n,
and followers never see the goal.

``followers_know_leader=False`` (the *blind-follower* variant, not the paper's) keeps every shape
and parameter but tells the followers nothing about who leads: each agent attends over all the
others, the leader among them, and a follower appends the mean embedding of the whole team instead
of the leader's. A follower's outputs then depend on its own state and the set of the others'
states only, so they are the same whichever agent leads: the followers' actions cannot give the
leader away, and only the leader's own actions can (``training/adversary/whitebox.py``).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from sim.physics import N_ACTIONS

__all__ = ["TeamPolicy", "PolicyController"]


def _mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, out))


class TeamPolicy(nn.Module):
    """Actor-critic over a whole team: ``obs (B, n, 6) -> logits (B, n, 5), values (B, n)``."""

    def __init__(self, embed: int = 64, hidden: int = 128, followers_know_leader: bool = True) -> None:
        super().__init__()
        self.embed, self.hidden = embed, hidden
        self.followers_know_leader = bool(followers_know_leader)
        self.f_agent = nn.Linear(4, embed)
        self.f_goal = nn.Linear(2, embed)
        self.q, self.k, self.v, self.o = (nn.Linear(embed, embed) for _ in range(4))
        self.combine = nn.Linear(2 * embed, embed)
        self.leader_pi = _mlp(2 * embed, hidden, N_ACTIONS)
        self.leader_v = _mlp(2 * embed, hidden, 1)
        self.follower_pi = _mlp(2 * embed, hidden, N_ACTIONS)
        self.follower_v = _mlp(2 * embed, hidden, 1)
        # Small last layers: near-uniform first policy, values near 0.
        for head in (self.leader_pi, self.follower_pi):
            nn.init.orthogonal_(head[-1].weight, 0.01)
            nn.init.zeros_(head[-1].bias)

    def config(self) -> dict[str, int]:
        return {"embed": self.embed, "hidden": self.hidden, "followers_know_leader": self.followers_know_leader}

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def features(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Final 128-d embeddings: leader ``(B, 128)`` and followers ``(B, n-1, 128)``."""
        leader, followers, _ = self._features(obs)
        return leader, followers

    def _features(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``features`` and the leader's row as a follower would see it in its place ``(B, 128)``."""
        b, n, _ = obs.shape
        e = F.relu(self.f_agent(obs[..., :4]))  # (B, n, E)
        g = F.relu(self.f_goal(obs[:, 0, 4:6]))  # (B, E): only the leader's row carries the goal
        q, k, v = self.q(e), self.k(e), self.v(e)
        scores = q @ k.transpose(1, 2) / math.sqrt(self.embed)  # (B, n, n)
        idx = torch.arange(n, device=obs.device)
        allowed = idx.unsqueeze(0) != idx.unsqueeze(1)  # keys: the other agents ...
        if self.followers_know_leader:
            allowed = allowed & (idx.unsqueeze(0) != 0)  # ... but the leader, whom followers see below
        attn = torch.softmax(scores.masked_fill(~allowed, -1e9), dim=-1) * allowed
        msg = self.o(attn @ v)  # a lone follower (n = 2) has nobody to attend to: message o(0)
        h = F.relu(self.combine(torch.cat([e, msg], dim=-1)))  # (B, n, E)
        leader = torch.cat([h[:, 0], g], dim=-1)
        told = e[:, :1] if self.followers_know_leader else e.mean(dim=1, keepdim=True)  # the leader's or the team's
        followers = torch.cat([h[:, 1:], told.expand(b, n - 1, self.embed)], dim=-1)
        return leader, followers, torch.cat([h[:, 0], told[:, 0]], dim=-1)

    def _heads(self, leader: torch.Tensor, followers: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = torch.cat([self.leader_pi(leader).unsqueeze(1), self.follower_pi(followers)], dim=1)
        values = torch.cat([self.leader_v(leader), self.follower_v(followers).squeeze(-1)], dim=1)
        return logits, values

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self._heads(*self.features(obs))

    def forward_mimic(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``forward`` and the follower head's logits at the leader's place ``(B, 5)``: what a follower
        would do there. Meaningful for blind followers only (``followers_know_leader=False``): there a
        follower's input is its own row and the team's mean, so the leader's row is one like any other."""
        leader, followers, leader_as_follower = self._features(obs)
        return (*self._heads(leader, followers), self.follower_pi(leader_as_follower))


class PolicyController:
    """A trained TeamPolicy behind the common controller interface (greedy by default)."""

    def __init__(self, policy: TeamPolicy, *, greedy: bool = True, name: str = "policy") -> None:
        self.policy = policy.eval()
        self.greedy = greedy
        self.name = name

    @torch.no_grad()
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        logits, _ = self.policy(obs)
        if self.greedy:
            return logits.argmax(dim=-1)
        probs = torch.softmax(logits, dim=-1).reshape(-1, N_ACTIONS)
        return torch.multinomial(probs, 1, generator=generator).view(logits.shape[:2])

    @classmethod
    def from_checkpoint(cls, path: str | Path, *, name: str | None = None, greedy: bool = True) -> PolicyController:
        from training.checkpoint import load_checkpoint, load_state_strict

        payload = load_checkpoint(path, kind="policy")
        policy = TeamPolicy(**payload["config"].get("policy", {}))
        load_state_strict(policy, payload["state_dict"], path)
        return cls(policy, greedy=greedy, name=name or payload["config"].get("algo", Path(path).stem))
