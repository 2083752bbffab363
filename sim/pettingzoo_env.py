"""A single-environment PettingZoo ``ParallelEnv`` adapter, for RL tools users already have.

Agents are ``leader`` and ``follower_1`` … ``follower_{n-1}``. Each observation is the agent's own
6 numbers ([vel, pos, goal − pos], the goal term zero for followers) followed by the [vel, pos] of
every other agent (leader first, then followers in index order). Episodes end by truncation after
``config.steps`` steps.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sim.env import LeaderFollowerEnv
from sim.physics import N_ACTIONS
from sim.scenario import OBS_DIM, LeaderFollowerConfig

__all__ = ["LeaderFollowerParallelEnv", "parallel_env"]


class LeaderFollowerParallelEnv(ParallelEnv):
    metadata = {"name": "leaderid_leader_follower_v0", "render_modes": []}

    def __init__(self, config: LeaderFollowerConfig | None = None) -> None:
        self.config = config or LeaderFollowerConfig()
        n = self.config.n_agents
        self.possible_agents = ["leader"] + [f"follower_{i}" for i in range(1, n)]
        self.agents: list[str] = []
        self._env = LeaderFollowerEnv(self.config, 1, dtype=torch.float64)
        self._obs_dim = OBS_DIM + 4 * (n - 1)

    @functools.cache  # noqa: B019 - one space object per agent, as PettingZoo expects
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(self._obs_dim,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(N_ACTIONS)

    def _observations(self, obs: torch.Tensor) -> dict[str, np.ndarray]:
        team = obs[0].numpy()  # (n, 6)
        out = {}
        for i, name in enumerate(self.possible_agents):
            others = np.delete(team[:, :4], i, axis=0).reshape(-1)
            out[name] = np.concatenate([team[i], others]).astype(np.float32)
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**31))
        obs = self._env.reset(seed)
        self.agents = list(self.possible_agents)
        return self._observations(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("the episode is over; call reset()")
        missing = set(self.possible_agents) - set(actions)
        if missing:
            raise ValueError(f"actions needed for every agent; missing {sorted(missing)}")
        a = torch.tensor([[int(actions[name]) for name in self.possible_agents]])
        res = self._env.step(a)
        obs = self._observations(res.obs)
        rewards = {name: float(res.reward[0, i]) for i, name in enumerate(self.possible_agents)}
        truncated = bool(res.done[0])
        terms = {name: False for name in self.possible_agents}
        truncs = {name: truncated for name in self.possible_agents}
        infos = {name: {"team_success": bool(res.success[0])} for name in self.possible_agents}
        if truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        return self._env.observation()[0].numpy().reshape(-1)


def parallel_env(**kwargs) -> LeaderFollowerParallelEnv:
    return LeaderFollowerParallelEnv(LeaderFollowerConfig(**kwargs))
