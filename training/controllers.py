"""Controllers by name or checkpoint path: the one place that knows which controllers exist.

``load_controller("scripted_pd")``, ``load_controller("naive")`` (the bundled checkpoint) or
``load_controller("runs/x/checkpoint.pt")``. An unknown name gives an error naming the available ones.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sim.rollout import Controller, RandomController

__all__ = ["BUNDLED_DIR", "available_controllers", "load_controller", "register_controller"]

BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"

_LOADERS: dict[str, Callable[[], Controller]] = {}


def register_controller(name: str, loader: Callable[[], Controller]) -> None:
    _LOADERS[name] = loader


def _scripted_pd() -> Controller:
    from training.scripted.scripted_pd import ScriptedPD

    return ScriptedPD()


def _leader_only() -> Controller:
    from training.scripted.catch import LeaderOnly

    return LeaderOnly()


def _bundled_checkpoint(name: str) -> Callable[[], Controller]:
    def load() -> Controller:
        return load_checkpoint_controller(BUNDLED_DIR / f"{name}.pt", name=name)

    return load


def _bundled_zheng() -> Controller:
    from training.zheng.flocking import load_genome_controller

    return load_genome_controller(BUNDLED_DIR / "zheng.json")


def _oracle() -> Controller:
    from training.scripted.oracle import load_oracle

    return load_oracle()


def _centroid_leader() -> Controller:
    from training.scripted.centroid_leader import load_centroid_leader

    return load_centroid_leader()


register_controller("random", RandomController)
register_controller("scripted_pd", _scripted_pd)
register_controller("oracle", _oracle)
register_controller("leader_only", _leader_only)  # the catch trials' team (training.scripted.catch)
register_controller("centroid_leader", _centroid_leader)  # a hand-made team under the information constraints
for _name in ("naive", "ours", "cotrained", "robust"):
    register_controller(_name, _bundled_checkpoint(_name))
register_controller("zheng", _bundled_zheng)

_BUNDLED_FILES = {"naive": "naive.pt", "ours": "ours.pt", "cotrained": "cotrained.pt", "robust": "robust.pt",
                  "zheng": "zheng.json"}


def available_controllers() -> list[str]:
    """Names that load right now (bundled artifacts that are missing are left out)."""
    names = []
    for name in _LOADERS:
        file = _BUNDLED_FILES.get(name)
        if file is None or (BUNDLED_DIR / file).is_file():
            names.append(name)
    return names


def load_checkpoint_controller(path: Path, name: str | None = None) -> Controller:
    from training.team.policy import PolicyController

    return PolicyController.from_checkpoint(path, name=name)


def load_controller(name_or_path: str) -> Controller:
    """A controller by bundled name or by path to a checkpoint (``.pt``) or genome (``.json``)."""
    if name_or_path in _LOADERS:
        if name_or_path not in available_controllers():
            raise ValueError(
                f"controller {name_or_path!r} is not available yet (its bundled artifact "
                f"{BUNDLED_DIR / _BUNDLED_FILES[name_or_path]} is missing); available: {', '.join(available_controllers())}")
        return _LOADERS[name_or_path]()
    path = Path(name_or_path)
    if path.suffix in (".pt", ".json") or path.exists():
        if not path.is_file():
            raise ValueError(f"no checkpoint at {path}; give a bundled controller name ({', '.join(available_controllers())}) or the path of a checkpoint file")
        if path.suffix == ".json":
            from training.zheng.flocking import load_genome_controller

            return load_genome_controller(path)
        return load_checkpoint_controller(path)
    raise ValueError(f"unknown controller {name_or_path!r}; available: {', '.join(available_controllers())} or a checkpoint path")
