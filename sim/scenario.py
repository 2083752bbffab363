"""The leader–follower goal task: a frozen description plus its pure pieces (sampling, obs, reward).

Internally the leader is always agent 0. Anything shown to an observer uses a random display order
(``display_permutation``) so that the internal index never leaks.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import torch

from sim.physics import PhysicsParams

__all__ = ["LeaderFollowerConfig", "sample_starts", "sample_goals", "observe", "progress_reward", "success_parts",
           "display_permutation", "team_success", "OBS_DIM"]

OBS_DIM = 6  # own velocity (2), own position (2), goal - own position (2; zeros for followers)
DISPLAY_LAYOUTS = ("shuffle", "swap")
BONUS_TESTS = ("team", "strict")


@dataclass(frozen=True)
class LeaderFollowerConfig:
    """One leader that knows the goal, n - 1 followers that do not; a fixed-length episode."""

    n_agents: int = 6
    steps: int = 50
    start_x: tuple[float, float] = (-0.25, 0.25)
    start_y: tuple[float, float] = (-1.0, -0.9)
    goal_x: tuple[float, float] = (-1.0, 1.0)
    goal_y: tuple[float, float] = (0.0, 0.9)
    goal_at_top: bool = False
    """Test sets for people: goal y fixed at ``top_y`` so that episodes take about as long to watch."""
    top_y: float = 0.9
    top_goal_share: float = 0.0
    """Share of training episodes whose goal is drawn as for goal_at_top (a mixed training set)."""
    success_threshold: float = 0.12
    """The reference's bonus radius (every agent within it: "strict success"). As a test it is nearly
    out of reach: six discs of radius 0.05 barely fit inside it."""
    centroid_radius: float = 0.15
    """Success test: the team's centroid within this of the goal at the last step ..."""
    agent_radius: float = 0.25
    """... and every agent within agent_radius·√(n/6) of it (0.25 at n = 6, 0.354 at n = 12)."""
    reward_scale: float = 100.0
    success_bonus: float = 50.0
    bonus_test: str = "team"
    """When every agent gets +success_bonus: on each step at which the team passes the success test
    (``team``, this project's default), or at which every agent is within ``success_threshold``
    (``strict``, the reference's). The strict test is so rarely met (even by the oracle, 0.36 at
    n = 6) that the reference's bonus almost never fires and teaches nothing about ending together
    at the goal; with ``team`` the bonus rewards exactly what the success test measures."""
    display_layout: str = "shuffle"
    """How agents are laid out for an observer: ``shuffle`` (a random permutation of every agent) or
    ``swap`` (the authors' data: internal order with the leader swapped into a random slot, the
    followers otherwise in order)."""
    physics: PhysicsParams = field(default_factory=PhysicsParams)

    def __post_init__(self) -> None:
        if self.display_layout not in DISPLAY_LAYOUTS:
            raise ValueError(f"display_layout must be one of {', '.join(DISPLAY_LAYOUTS)}, got {self.display_layout!r}")
        if self.bonus_test not in BONUS_TESTS:
            raise ValueError(f"bonus_test must be one of {', '.join(BONUS_TESTS)}, got {self.bonus_test!r}")
        if not isinstance(self.n_agents, int) or self.n_agents < 2:
            raise ValueError(f"n_agents must be an integer >= 2 (one leader and at least one follower), got {self.n_agents!r}")
        if not 0.0 <= self.top_goal_share <= 1.0:
            raise ValueError(f"top_goal_share must be in [0, 1], got {self.top_goal_share!r}")
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps!r}")

    @property
    def agent_radius_n(self) -> float:
        """The per-agent radius of the success test at this team size (grows with √n: the team's area)."""
        return self.agent_radius * (self.n_agents / 6) ** 0.5

    def replace(self, **changes) -> LeaderFollowerConfig:
        data = {k: getattr(self, k) for k in self.__dataclass_fields__}
        data.update(changes)
        return LeaderFollowerConfig(**data)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> LeaderFollowerConfig:
        data = json.loads(text)
        data.setdefault("bonus_test", "strict")  # written before the field existed: the reference's bonus
        data["physics"] = PhysicsParams(**data.get("physics", {}))
        for key in ("start_x", "start_y", "goal_x", "goal_y"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)


def _uniform(shape: tuple[int, ...], bounds: tuple[float, float], gen: torch.Generator,
             dtype: torch.dtype) -> torch.Tensor:
    low, high = bounds
    return low + (high - low) * torch.rand(shape, generator=gen, dtype=dtype)


def sample_starts(cfg: LeaderFollowerConfig, batch: int, gen: torch.Generator,
                  dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Start positions ``(batch, n, 2)``, drawn on the CPU so that every device sees the same ones."""
    x = _uniform((batch, cfg.n_agents), cfg.start_x, gen, dtype)
    y = _uniform((batch, cfg.n_agents), cfg.start_y, gen, dtype)
    return torch.stack([x, y], dim=-1)


def sample_goals(cfg: LeaderFollowerConfig, batch: int, gen: torch.Generator,
                 dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Goals ``(batch, 2)``: the training region, or x uniform at y = top_y for goal-at-top sets."""
    x = _uniform((batch,), cfg.goal_x, gen, dtype)
    if cfg.goal_at_top:
        y = torch.full((batch,), cfg.top_y, dtype=dtype)
    else:
        y = _uniform((batch,), cfg.goal_y, gen, dtype)
        if cfg.top_goal_share > 0:
            top = torch.rand((batch,), generator=gen) < cfg.top_goal_share
            y = torch.where(top, torch.full_like(y, cfg.top_y), y)
    return torch.stack([x, y], dim=-1)


def observe(pos: torch.Tensor, vel: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Per-agent observations ``(B, n, 6)``: [vel, pos, goal - pos], the goal term for agent 0 only."""
    rel = torch.zeros_like(pos)
    rel[:, 0] = goal - pos[:, 0]
    return torch.cat([vel, pos, rel], dim=-1)


def goal_distance(pos: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Distance of every agent to its episode's goal, ``(B, n)``."""
    return (pos - goal.unsqueeze(-2)).norm(dim=-1)


def success_parts(pos, goal, cfg: LeaderFollowerConfig):
    """The two halves of the success test on positions ``(..., n, 2)`` and goals ``(..., 2)`` (torch or
    numpy): whether the centroid is within ``centroid_radius``, whether every agent is within ``agent_radius_n``."""
    centroid_off = pos.mean(-2) - goal
    agent_off = pos - goal[..., None, :]
    centroid_ok = (centroid_off ** 2).sum(-1) ** 0.5 < cfg.centroid_radius
    agents_ok = ((agent_off ** 2).sum(-1) ** 0.5 < cfg.agent_radius_n).all(-1)
    return centroid_ok, agents_ok


def team_success(pos, goal, cfg: LeaderFollowerConfig):
    """The success test on final positions ``(..., n, 2)`` and goals ``(..., 2)`` (torch or numpy):
    centroid within ``centroid_radius`` and every agent within ``agent_radius_n`` of the goal."""
    centroid_ok, agents_ok = success_parts(pos, goal, cfg)
    return centroid_ok & agents_ok


def progress_reward(prev_dist: torch.Tensor, dist: torch.Tensor, cfg: LeaderFollowerConfig,
                    first_step: bool, team_ok: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-agent reward ``(B, n)`` after a step, and whether the bonus fired ``(B,)``.

    Progress is reward_scale × (previous − current distance), 0 on the first step as in the
    reference; every agent gets success_bonus on each step at which the team passes the bonus test
    (``cfg.bonus_test``): the success test ``team_ok`` (``team_success`` of the new positions), or
    every agent within ``success_threshold`` (the reference's).
    """
    fired = team_ok if cfg.bonus_test == "team" else (dist < cfg.success_threshold).all(dim=-1)
    progress = torch.zeros_like(dist) if first_step else cfg.reward_scale * (prev_dist - dist)
    return progress + cfg.success_bonus * fired.unsqueeze(-1).to(dist.dtype), fired


def display_permutation(batch: int, n: int, gen: torch.Generator, layout: str = "shuffle") -> torch.Tensor:
    """Random display order ``(batch, n)``: slot j shows internal agent ``perm[:, j]``.

    ``shuffle``: a uniform random permutation. ``swap``: the identity with the leader (internal 0)
    exchanged with a uniform random slot, as in the authors' adversary data."""
    if layout == "swap":
        slot = torch.randint(0, n, (batch,), generator=gen)
        perm = torch.arange(n).expand(batch, n).clone()
        rows = torch.arange(batch)
        perm[rows, 0] = slot
        perm[rows, slot] = 0
        return perm
    return torch.argsort(torch.rand((batch, n), generator=gen), dim=-1)
