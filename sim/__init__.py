"""Batched 2-D multi-agent particle simulator and the leader–follower goal task.

Layers: ``physics`` (pure batched step), ``scenario`` (frozen task config, sampling, observations,
reward), ``env`` (batched reset/step with boundary checks), ``rollout`` (controller interface and
batched rollouts), ``display`` (the display order of agents: internal → shown slots), ``episodes`` (records and their file format), ``pettingzoo_env`` (a standard
single-environment adapter). Imports nothing else of leaderid.
"""

from sim.env import LeaderFollowerEnv, StepResult
from sim.episodes import EpisodeFormatError, Episodes, load_episodes, save_episodes
from sim.physics import PhysicsParams
from sim.rollout import Controller, RandomController, episode_metrics, rollout
from sim.scenario import LeaderFollowerConfig

__all__ = [
    "Controller", "EpisodeFormatError", "Episodes", "LeaderFollowerConfig", "LeaderFollowerEnv",
    "PhysicsParams", "RandomController", "StepResult", "episode_metrics", "load_episodes", "rollout",
    "save_episodes",
]
