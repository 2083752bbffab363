"""The Zheng GA's rollout: every genome of a population on its own environments, as one batch."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sim.display import leader_slots, to_display
from sim.env import LeaderFollowerEnv
from sim.scenario import LeaderFollowerConfig, team_success
from training.zheng.flocking import (
    ARRIVAL_GAIN,
    DEADBAND,
    POSITION_GAIN,
    ZhengFlocking,
    check_genes,
)

__all__ = ["PopulationRollout", "rollout_population"]


@dataclass
class PopulationRollout:
    """One batch of P·B episodes; environment e belongs to genome e // B."""

    positions: torch.Tensor
    """(P·B, T+1, n, 2) display order (what an observer sees)."""
    leader: torch.Tensor
    """(P·B,) the display slot of the leader."""
    success: torch.Tensor
    """(P, B) team success at the last step."""
    worst_distance: torch.Tensor
    """(P, B) the largest agent–goal distance at the last step."""


@torch.no_grad()
def rollout_population(genes: torch.Tensor, episodes: int, config: LeaderFollowerConfig, seed: int,
                       position_gain: float = POSITION_GAIN, arrival_gain: float = ARRIVAL_GAIN,
                       deadband: float = DEADBAND) -> PopulationRollout:
    """Roll out every genome of ``genes (P, 13)`` on ``episodes`` environments each, as one batch."""
    genes = check_genes(genes)
    p = genes.shape[0]
    controller = ZhengFlocking(genes, physics=config.physics, position_gain=position_gain, arrival_gain=arrival_gain,
                               deadband=deadband)
    env = LeaderFollowerEnv(config, p * episodes)
    obs = env.reset(seed)
    frames = [env.pos]
    for _ in range(config.steps):
        obs = env.step(controller.act(obs)).obs
        frames.append(env.pos)
    dist = (env.pos - env.goal.unsqueeze(1)).norm(dim=-1)  # (P·B, n)
    success = team_success(env.pos, env.goal, config)
    return PopulationRollout(
        positions=to_display(torch.stack(frames), env.display_order).float(),
        leader=leader_slots(env.display_order),
        success=success.view(p, episodes),
        worst_distance=dist.max(dim=-1).values.view(p, episodes),
    )


