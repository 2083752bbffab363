"""Controllers that answer leaderid's call wrong, each in one way, for the checks' tests
(``tests.training.own_controllers:NAME``), and one that answers it right."""

from __future__ import annotations

import torch

from training.scripted.scripted_pd import ScriptedPD


class Good(ScriptedPD):
    name = "good"


def make_good() -> Good:
    return Good()


good_instance = Good()


class WrongShape:
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.zeros(obs.shape[0], dtype=torch.int64)


class FloatActions:
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.zeros(obs.shape[:2])


class OutOfRange:
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.full(obs.shape[:2], 7, dtype=torch.int64)


class FixedSize:
    """Written for six agents only."""

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.zeros(obs.shape[0], 6, dtype=torch.int64)


class GlobalRandom:
    """Draws from torch's global random state instead of the generator it is given."""

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.randint(0, 5, obs.shape[:2])


class Raises:
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        raise RuntimeError("no policy loaded")


class NeedsArguments:
    def __init__(self, checkpoint: str) -> None:
        self.checkpoint = checkpoint

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.zeros(obs.shape[:2], dtype=torch.int64)


NOT_A_CONTROLLER = 42
