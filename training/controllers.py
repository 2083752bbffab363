"""Controllers by name or checkpoint path: the one place that knows which controllers exist.

``load_controller("scripted_pd")``, ``load_controller("naive")`` (the bundled checkpoint),
``load_controller("runs/x/checkpoint.pt")``, or a researcher's own controller from outside the
package: ``load_controller("my_team.policy:controller")``, the name of a ``leaderid.controllers``
entry point, or a condition's short name registered for either (``training.controller_refs``);
those are checked when loaded (``training.custom_controllers``). An unknown name gives an error
naming the available ones.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sim.rollout import Controller, RandomController
from training import controller_refs as refs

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
    """Names that load right now (bundled artifacts that are missing are left out), then the
    installed ``leaderid.controllers`` entry points and the registered condition names."""
    names = []
    for name in _LOADERS:
        file = _BUNDLED_FILES.get(name)
        if file is None or (BUNDLED_DIR / file).is_file():
            names.append(name)
    extra = refs.entry_point_names() + sorted(refs.aliases())
    return names + [n for n in dict.fromkeys(extra) if n not in names]


def load_checkpoint_controller(path: Path, name: str | None = None) -> Controller:
    from training.team.policy import PolicyController

    return PolicyController.from_checkpoint(path, name=name)


def _load_reference(reference: str, name: str) -> Controller | None:
    """A ``module:attribute`` or entry-point controller, checked; None for anything else."""
    from training.custom_controllers import load_custom

    if refs.is_module_reference(reference):
        return load_custom(reference, name)
    found = refs.entry_point(reference)
    if found is not None:
        return load_custom(found.value, name)
    return None


def load_controller(name_or_path: str) -> Controller:
    """A controller by bundled name, by path to a checkpoint (``.pt``) or genome (``.json``), by
    ``module:attribute``, by entry-point name, or by a condition name registered for one of them."""
    reference = refs.resolve_alias(name_or_path)
    if reference is not None:
        if name_or_path in _LOADERS:
            raise ValueError(f"controller name {name_or_path!r} is bundled with leaderid, but a "
                             f"study gives it to {reference!r}; give that one another name")
        name, name_or_path = name_or_path, reference
    else:
        name = name_or_path
    custom = _load_reference(name_or_path, name) if name_or_path not in _LOADERS else None
    if custom is not None:
        return custom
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
        return load_checkpoint_controller(path, name=name if name != name_or_path else None)
    raise ValueError(f"unknown controller {name_or_path!r}; available: {', '.join(available_controllers())}, "
                     f"a checkpoint path, or module:attribute of your own controller")
