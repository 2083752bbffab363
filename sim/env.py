"""Batched leader–follower environment: ``reset(seed)`` / ``step(actions)`` over B worlds at once.

Shapes and values are checked here, at the boundary, with messages that name what was expected;
the physics underneath trusts its inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sim.physics import N_ACTIONS, step
from sim.scenario import (
    LeaderFollowerConfig,
    display_permutation,
    goal_distance,
    observe,
    progress_reward,
    sample_goals,
    sample_starts,
    team_success,
)

__all__ = ["LeaderFollowerEnv", "StepResult"]


@dataclass
class StepResult:
    obs: torch.Tensor
    """(B, n, 6) observations after the step."""
    reward: torch.Tensor
    """(B, n) per-agent reward of the step."""
    done: torch.Tensor
    """(B,) True once the fixed episode length is reached (a time limit, not a terminal state)."""
    success: torch.Tensor
    """(B,) the success test after the step (``sim.scenario.team_success``)."""


class LeaderFollowerEnv:
    """B independent copies of the task, stepped together. Agent 0 is the leader."""

    def __init__(self, config: LeaderFollowerConfig, batch_size: int, *,
                 device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        self.config = config
        self.batch_size = batch_size
        self.device = torch.device(device)
        self.dtype = dtype
        self.t = 0
        self.pos = self.vel = self.goal = self.dist = None
        self.display_order: torch.Tensor | None = None

    @property
    def n_agents(self) -> int:
        return self.config.n_agents

    def reset(self, seed: int | None = None, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """Start a new batch of episodes; same seed, same starts, goals and display order."""
        if generator is None:
            generator = torch.Generator().manual_seed(0 if seed is None else int(seed))
        self.generator = generator
        cfg, b = self.config, self.batch_size
        pos = sample_starts(cfg, b, generator, self.dtype)
        goal = sample_goals(cfg, b, generator, self.dtype)
        self.display_order = display_permutation(b, cfg.n_agents, generator, cfg.display_layout).to(self.device)
        self.pos = pos.to(self.device)
        self.goal = goal.to(self.device)
        self.vel = torch.zeros_like(self.pos)
        self.dist = goal_distance(self.pos, self.goal)
        self.t = 0
        return self.observation()

    def set_state(self, pos: torch.Tensor, vel: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Start from given positions/velocities ``(B, n, 2)`` and goals ``(B, 2)`` (tests, replays)."""
        b, n = self.batch_size, self.n_agents
        for name, value, shape in (("pos", pos, (b, n, 2)), ("vel", vel, (b, n, 2)), ("goal", goal, (b, 2))):
            if tuple(value.shape) != shape:
                raise ValueError(f"{name} must have shape {shape} (batch, n_agents, 2), got {tuple(value.shape)}")
        self.pos = pos.to(self.device, self.dtype).clone()
        self.vel = vel.to(self.device, self.dtype).clone()
        self.goal = goal.to(self.device, self.dtype).clone()
        self.dist = goal_distance(self.pos, self.goal)
        self.display_order = torch.arange(n, device=self.device).expand(b, n).clone()
        self.t = 0
        return self.observation()

    def observation(self) -> torch.Tensor:
        return observe(self.pos, self.vel, self.goal)

    def _check_actions(self, actions: torch.Tensor) -> torch.Tensor:
        expected = (self.batch_size, self.n_agents)
        if not isinstance(actions, torch.Tensor):
            raise TypeError(f"actions must be a torch.Tensor of shape {expected}, got {type(actions).__name__}")
        if tuple(actions.shape) != expected:
            raise ValueError(f"actions must have shape {expected} (batch, n_agents), got {tuple(actions.shape)}")
        if actions.dtype.is_floating_point or actions.dtype == torch.bool:
            raise TypeError(f"actions must be integers 0..{N_ACTIONS - 1}, got dtype {actions.dtype}")
        if bool(((actions < 0) | (actions >= N_ACTIONS)).any()):
            bad = actions[(actions < 0) | (actions >= N_ACTIONS)][0].item()
            raise ValueError(f"actions must be in 0..{N_ACTIONS - 1} (no-op, -x, +x, -y, +y), got {bad}")
        return actions.to(self.device)

    def step(self, actions: torch.Tensor) -> StepResult:
        if self.pos is None:
            raise RuntimeError("call reset() before step()")
        if self.t >= self.config.steps:
            raise RuntimeError(f"the episode is over after {self.config.steps} steps; call reset()")
        actions = self._check_actions(actions)
        self.pos, self.vel = step(self.pos, self.vel, actions, self.config.physics)
        dist = goal_distance(self.pos, self.goal)
        success = team_success(self.pos, self.goal, self.config)
        reward, _ = progress_reward(self.dist, dist, self.config, first_step=self.t == 0, team_ok=success)
        self.dist = dist
        self.t += 1
        done = torch.full((self.batch_size,), self.t >= self.config.steps, device=self.device)
        return StepResult(self.observation(), reward, done, success)
