"""The controller interface, a random controller and a batched rollout that returns Episodes.

Every controller (random, scripted PD, flocking, the GNN policy) answers the same call:
``act(obs, generator) -> actions`` with ``obs`` of shape ``(B, n, 6)`` in internal order (the
leader is agent 0; see ``sim.scenario.observe``) and integer actions ``(B, n)`` in 0..4.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch

from sim.display import leader_slots, to_display
from sim.env import LeaderFollowerEnv
from sim.episodes import Episodes
from sim.physics import N_ACTIONS
from sim.scenario import LeaderFollowerConfig, team_success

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

    def shown(frames: list[torch.Tensor]) -> np.ndarray:
        return to_display(torch.stack(frames).cpu(), perm).numpy()

    positions = shown(pos).astype(np.float32)
    velocities = shown(vel).astype(np.float32)
    actions = shown(acts).astype(np.int8)
    leader = leader_slots(perm).numpy().astype(np.int64)
    labels = np.tile(np.arange(1, config.n_agents + 1, dtype=np.int64), (n_episodes, 1))
    return Episodes(positions, velocities, actions, env.goal.cpu().numpy().astype(np.float32), leader, labels,
                    getattr(controller, "name", type(controller).__name__), int(seed), config.to_json())


def episode_metrics(ep: Episodes) -> dict[str, float | None]:
    """The task metrics of a set of episodes, computed from positions and goals alone.

    success_rate: the success test at the last step (team centroid within 0.15 of the goal and every
    agent within 0.25·√(n/6); ``sim.scenario.team_success``). strict_success_rate: every agent within
    the reference's 0.12 bonus radius at the last step. leader_at_goal_rate: share of episodes whose
    leader ends within 0.25·√(n/6). agent_at_goal_rate: share of agents that do.
    mean_final_distance: agent–goal distance at the last step, over agents and episodes.
    task_reward: the paper's primary task reward, per-agent progress reward summed over the episode
    (without the bonus). mean_return: the same plus the +50 bonus steps (``cfg.bonus_test``), as in
    training.
    mean_steps_to_goal: the first step at which the success test holds, over the episodes that get
    there (None if none do).
    """
    cfg = ep.scenario()
    pos = ep.positions.astype(np.float64)
    goal = ep.goal.astype(np.float64)
    dist = np.linalg.norm(pos - goal[:, None, None, :], axis=-1)  # (E, T+1, n)
    strict_in = (dist < cfg.success_threshold).all(axis=-1)[:, 1:]  # (E, T) after each step
    success_in = team_success(pos[:, 1:], goal[:, None, :], cfg)  # (E, T)
    # The reference gives 0 progress on the first step, so progress sums to d_1 - d_T.
    progress = cfg.reward_scale * (dist[:, 1] - dist[:, -1])  # (E, n)
    fired = success_in if cfg.bonus_test == "team" else strict_in
    bonus = cfg.success_bonus * fired.sum(axis=1, keepdims=True)
    reached = success_in.any(axis=1)
    first = np.argmax(success_in, axis=1) + 1
    final = dist[:, -1]  # (E, n)
    return {
        "success_rate": float(success_in[:, -1].mean()),
        "strict_success_rate": float(strict_in[:, -1].mean()),
        "leader_at_goal_rate": float((final[np.arange(ep.n_episodes), ep.leader] < cfg.agent_radius_n).mean()),
        "agent_at_goal_rate": float((final < cfg.agent_radius_n).mean()),
        "mean_final_distance": float(final.mean()),
        "task_reward": float(progress.mean()),
        "mean_return": float((progress + bonus).mean()),
        "mean_steps_to_goal": float(first[reached].mean()) if reached.any() else None,
        "episodes": int(ep.n_episodes),
    }
