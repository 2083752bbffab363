"""The controller interface, a random controller and a batched rollout that returns Episodes.

Every controller (random, scripted PD, flocking, the GNN policy) answers the same call:
``act(obs, generator) -> actions`` with ``obs`` of shape ``(B, n, 6)`` in internal order (the
leader is agent 0; see ``sim.scenario.observe``) and integer actions ``(B, n)`` in 0..4.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch

from sim.env import LeaderFollowerEnv
from sim.episodes import Episodes
from sim.physics import N_ACTIONS
from sim.scenario import LeaderFollowerConfig

__all__ = ["Controller", "RandomController", "rollout", "episode_metrics"]


@runtime_checkable
class Controller(Protocol):
    name: str

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Actions ``(B, n)`` (int64, 0..4) for observations ``(B, n, 6)``, leader at index 0."""
        ...


class RandomController:
    """Uniformly random discrete actions for every agent."""

    name = "random"

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        b, n, _ = obs.shape
        return torch.randint(0, N_ACTIONS, (b, n), generator=generator).to(obs.device)


@torch.no_grad()
def rollout(controller: Controller, config: LeaderFollowerConfig, n_episodes: int, seed: int, *,
            device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32) -> Episodes:
    """Run ``n_episodes`` full episodes as one batch and return them in display order."""
    env = LeaderFollowerEnv(config, n_episodes, device=device, dtype=dtype)
    obs = env.reset(seed)
    pos = [env.pos]
    vel = [env.vel]
    acts = []
    for _ in range(config.steps):
        a = controller.act(obs, env.generator)
        acts.append(a)
        obs = env.step(a).obs
        pos.append(env.pos)
        vel.append(env.vel)
    perm = env.display_order.cpu()  # (E, n): slot j shows internal agent perm[:, j]

    def to_display(x: torch.Tensor) -> np.ndarray:  # x: (E, T, n, ...) internal order
        idx = perm.view(perm.shape[0], 1, perm.shape[1], *([1] * (x.dim() - 3)))
        return torch.gather(x.cpu(), 2, idx.expand_as(x.cpu())).numpy()

    positions = to_display(torch.stack(pos, 1)).astype(np.float32)
    velocities = to_display(torch.stack(vel, 1)).astype(np.float32)
    actions = to_display(torch.stack(acts, 1)).astype(np.int8)
    leader = torch.argmin(perm, dim=1).numpy().astype(np.int64)  # the slot showing internal agent 0
    labels = np.tile(np.arange(1, config.n_agents + 1, dtype=np.int64), (n_episodes, 1))
    return Episodes(positions, velocities, actions, env.goal.cpu().numpy().astype(np.float32), leader, labels,
                    getattr(controller, "name", type(controller).__name__), int(seed), config.to_json())


def episode_metrics(ep: Episodes) -> dict[str, float | None]:
    """The task metrics of a set of episodes, computed from positions and goals alone.

    success_rate: every agent within the threshold at the last step. mean_return: per-agent return
    (progress reward plus success bonus, as in training). mean_steps_to_goal: the first step at which
    the whole team is within the threshold, over the episodes that get there (None if none do).
    task_reward: the primary task reward of the paper, per-agent progress reward summed over the
    episode (without the bonus). agent_success_rate / leader_success_rate: share of agents / of
    leaders within the threshold at the last step (looser views of the same outcome).
    """
    cfg = LeaderFollowerConfig.from_json(ep.config_json) if ep.config_json != "{}" else LeaderFollowerConfig(n_agents=ep.n_agents)
    dist = np.linalg.norm(ep.positions - ep.goal[:, None, None, :], axis=-1)  # (E, T+1, n)
    team_in = (dist < cfg.success_threshold).all(axis=-1)[:, 1:]  # (E, T) after each step
    # The reference gives 0 progress on the first step, so progress sums to d_1 - d_T.
    progress = cfg.reward_scale * (dist[:, 1] - dist[:, -1])  # (E, n)
    bonus = cfg.success_bonus * team_in.sum(axis=1, keepdims=True)
    reached = team_in.any(axis=1)
    first = np.argmax(team_in, axis=1) + 1
    return {
        "success_rate": float(team_in[:, -1].mean()),
        "mean_return": float((progress + bonus).mean()),
        "mean_steps_to_goal": float(first[reached].mean()) if reached.any() else None,
        "task_reward": float(progress.mean()),
        "agent_success_rate": float((dist[:, -1] < cfg.success_threshold).mean()),
        "leader_success_rate": float((dist[np.arange(ep.n_episodes), -1, ep.leader] < cfg.success_threshold).mean()),
        "episodes": int(ep.n_episodes),
    }
