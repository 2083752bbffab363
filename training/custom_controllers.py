"""Loading a researcher's own controller (``module:attribute`` or a ``leaderid.controllers`` entry
point; see ``training.controller_refs``) and checking it before anything is built from it.

The checks run once, when the controller is loaded, because a wrong answer found later costs more:
a stimulus set built half-way, a study with videos of a team that cannot be rolled out again
(the site re-rolls episodes for the AI comparison and the probe trials, which needs the same
episode from the same seed). A controller must

- answer ``act(obs, generator)`` for observations ``(B, n, 6)`` of a reset environment with an
  integer tensor ``(B, n)`` of actions in 0..4, for more than one team size;
- be deterministic under a seed: two rollouts with the same seed are equal.
"""

from __future__ import annotations

import contextlib
import importlib
from typing import Any

import numpy as np
import torch

from sim.env import LeaderFollowerEnv
from sim.physics import N_ACTIONS
from sim.rollout import Controller, rollout
from sim.scenario import LeaderFollowerConfig

__all__ = ["check_controller", "import_reference", "load_custom"]

CHECK_SIZES = (3, 6)
CHECK_BATCH = 4
CHECK_SEED = 20_240_601


def import_reference(reference: str) -> Any:
    """The object a ``module:attribute`` reference names."""
    module_name, attribute = reference.split(":", 1)
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"controller {reference!r}: importing {module_name!r} failed ({exc}); "
                         f"install the package that holds it or put its folder on PYTHONPATH") from exc
    found: Any = module
    for part in attribute.split("."):
        if not hasattr(found, part):
            raise ValueError(f"controller {reference!r}: {module_name} has no attribute "
                             f"{attribute!r} (it has: {', '.join(n for n in dir(module) if not n.startswith('_'))})")
        found = getattr(found, part)
    return found


def _instantiate(found: Any, reference: str) -> Any:
    if callable(getattr(found, "act", None)) and not isinstance(found, type):
        return found
    if callable(found):
        try:
            made = found()
        except TypeError as exc:
            raise ValueError(f"controller {reference!r} is a class or function that needs "
                             f"arguments ({exc}); point at a controller object, or at a class or "
                             f"function that makes one with no arguments") from exc
        if callable(getattr(made, "act", None)):
            return made
        raise ValueError(f"controller {reference!r}: calling it returned {type(made).__name__}, "
                         f"which has no act(obs, generator) method")
    raise ValueError(f"controller {reference!r} is a {type(found).__name__}, not a controller: it "
                     f"needs an act(obs, generator) method (see sim.rollout.Controller)")


def check_controller(controller: Any, reference: str) -> None:
    """Raise ValueError saying exactly what the controller answers wrong."""
    where = f"controller {reference!r}"
    for n in CHECK_SIZES:
        env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=n), CHECK_BATCH)
        obs = env.reset(CHECK_SEED)
        try:
            actions = controller.act(obs, env.generator)
        except Exception as exc:  # noqa: BLE001 - whatever it raises, say where
            raise ValueError(f"{where}: act(obs, generator) raised {type(exc).__name__}: {exc} "
                             f"for observations of shape {tuple(obs.shape)} ({n} agents)") from exc
        if not isinstance(actions, torch.Tensor):
            raise ValueError(f"{where}: act(obs, generator) returned {type(actions).__name__}; it "
                             f"must return a torch.Tensor of integer actions")
        if tuple(actions.shape) != (CHECK_BATCH, n):
            raise ValueError(f"{where}: act(obs, generator) returned shape {tuple(actions.shape)} "
                             f"for observations {tuple(obs.shape)}; it must return (batch, "
                             f"n_agents) = {(CHECK_BATCH, n)}, one action per agent")
        if actions.dtype.is_floating_point or actions.dtype in (torch.bool, torch.complex64):
            raise ValueError(f"{where}: act(obs, generator) returned dtype {actions.dtype}; "
                             f"actions are integers 0..{N_ACTIONS - 1} (torch.int64)")
        low, high = int(actions.min()), int(actions.max())
        if low < 0 or high >= N_ACTIONS:
            raise ValueError(f"{where}: act(obs, generator) returned actions from {low} to {high}; "
                             f"they must be in 0..{N_ACTIONS - 1}")
    config = LeaderFollowerConfig(n_agents=CHECK_SIZES[-1])
    try:
        first, second = (rollout(controller, config, 2, CHECK_SEED) for _ in range(2))
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"{where}: a rollout of {config.steps} steps failed: "
                         f"{type(exc).__name__}: {exc}") from exc
    if not (np.array_equal(first.positions, second.positions)
            and np.array_equal(first.actions, second.actions)):
        raise ValueError(f"{where} is not deterministic under a seed: two rollouts with seed "
                         f"{CHECK_SEED} differ; draw random numbers only from the generator "
                         f"act() is given (torch.rand(..., generator=generator)), never from the "
                         f"global random state")


def load_custom(reference: str, name: str) -> Controller:
    """The controller a ``module:attribute`` reference names, made and checked."""
    controller = _instantiate(import_reference(reference), reference)
    if not isinstance(getattr(controller, "name", None), str):
        with contextlib.suppress(AttributeError):  # a name is only for the episode files
            controller.name = name
    check_controller(controller, reference)
    return controller
