"""``leaderid observe``: the fresh-observer test of hiding.

An observer is trained *from scratch* on the team's own episodes (positions only, the leader in a
random slot; a validation split with early stopping), then tested on fresh episodes of the same
team. Its accuracy at the final step and at step 20, with 95 % Wilson intervals, is the hiding
figure: a team hides its leader only if an observer that adapts to it cannot find the leader.
Observers: the paper's Scalable-LSTM and the stronger ``SetObserver`` (``training/adversary/networks.py``),
and, for a learned team, the ``whitebox`` observer that knows its follower head and needs no training
(``training/adversary/whitebox.py``): the limit an observer that learns the followers' policy tends to.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["ObserveConfig", "OBSERVERS", "EXECUTIONS", "SET_OBSERVER_LR", "observe", "observe_episodes", "observer_train_config", "wilson"]

OBSERVERS = ("scalable_lstm", "set_observer")
"""The observers trained afresh (``all``); ``whitebox`` is asked for by name."""
EXECUTIONS = ("greedy", "sampled")
SET_OBSERVER_LR = 3e-3
"""The fresh SetObserver's Adam learning rate at its first epoch."""


@dataclass(frozen=True)
class ObserveConfig:
    train_episodes: int = 3000
    """Episodes of the team the observer learns from (20 % of them held out for early stopping)."""
    test_episodes: int = 1000
    """Fresh episodes (other seeds) the accuracy is measured on."""
    n_agents: int = 6
    goal_at_top: bool = False
    """Goals as in the study's videos (y = 0.9); otherwise the paper's region."""
    seed: int = 0
    early_step: int = 20
    """The second reported accuracy: from frames 0..early_step (a 2-s look at the team)."""
    max_epochs: int = 200
    """Training stops earlier when the validation loss has not improved for a while."""
    execution: str = "greedy"
    """How a learned team acts: its most likely actions (``greedy``, as every evaluation) or actions drawn
    from its policy (``sampled``)."""

    def __post_init__(self) -> None:
        if self.execution not in EXECUTIONS:
            raise ValueError(f"execution must be one of {', '.join(EXECUTIONS)}, got {self.execution!r}")


def observer_train_config(model: str, cfg: ObserveConfig):
    from training.adversary.train import TrainConfig

    if model == "scalable_lstm":
        return TrainConfig(model=model, epochs=cfg.max_epochs, batch_size=50, lr=5e-3, lr_decay=0.99, patience=20,
                           mirror=True, seed=cfg.seed)
    if model == "set_observer":
        # lr 3e-3 decaying 0.95 per epoch (it was 1e-3 and 0.98): on the bundled Robust team (goal at the
        # top, 1000 episodes) it reaches in 30 epochs what the old rates reached in 60, and more at
        # step 20 (`python benchmarks/bench_observer.py`; the README's fresh-observer section).
        return TrainConfig(model=model, epochs=cfg.max_epochs, batch_size=64, lr=SET_OBSERVER_LR, lr_decay=0.95,
                           patience=10, mirror=True, seed=cfg.seed)
    raise ValueError(f"unknown observer {model!r}; choose {', '.join(OBSERVERS)} or all")


def wilson(correct: int, total: int) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion (``training.intervals.wilson_interval``)."""
    from training.intervals import wilson_interval

    return wilson_interval(int(correct), int(total))


def observe_episodes(train, test, observers: tuple[str, ...], cfg: ObserveConfig, progress: bool = True) -> dict[str, Any]:
    """Train every observer on ``train`` episodes and measure it on ``test`` episodes."""
    from training.adversary.train import evaluate_adversary, train_adversary

    out: dict[str, Any] = {}
    for name in observers:
        res = train_adversary(train, observer_train_config(name, cfg), test=None, progress=progress)
        ev = evaluate_adversary(res.model, test)
        n = ev["episodes"]
        step = min(cfg.early_step, len(ev["accuracy_per_step"]) - 1)
        acc, acc_early = ev["accuracy"], ev["accuracy_per_step"][step]
        out[name] = {"accuracy": acc, "ci95": wilson(round(acc * n), n),
                     f"accuracy_step{cfg.early_step}": acc_early, f"ci95_step{cfg.early_step}": wilson(round(acc_early * n), n),
                     "params": res.model.num_params(), "epochs_run": res.metrics["epochs_run"],
                     "best_epoch": res.metrics["best_epoch"], "train_accuracy": res.metrics["train_accuracy"],
                     "val_accuracy": res.metrics["val_accuracy"], "train_seconds": res.metrics["train_seconds"]}
    return out


def _team(controller, cfg: ObserveConfig, observers: tuple[str, ...]):
    """The controller to roll out: a learned team (sampling, if asked) where the white-box observer or
    sampled execution needs one, else ``controller`` as given."""
    from training.team.policy import PolicyController

    if "whitebox" not in observers and cfg.execution == "greedy":
        return controller
    if isinstance(controller, str):
        from training.controllers import load_controller

        controller = load_controller(controller)
    if not isinstance(controller, PolicyController):
        why = "the white-box observer" if "whitebox" in observers else "sampled execution"
        raise ValueError(f"{why} needs a learned team (naive, ours, cotrained, robust or a policy checkpoint), "
                         f"not {getattr(controller, 'name', type(controller).__name__)!r}")
    if cfg.execution == "sampled":
        controller = PolicyController(controller.policy, greedy=False, name=controller.name)
    return controller


def observe(controller, cfg: ObserveConfig, observers: tuple[str, ...] = OBSERVERS, progress: bool = True) -> dict[str, Any]:
    """The fresh-observer test of one controller (name, checkpoint path or object)."""
    from training.adversary.data import make_datasets

    unknown = [o for o in observers if o not in (*OBSERVERS, "whitebox")]
    if unknown or not observers:
        raise ValueError(f"unknown observer(s) {unknown or observers!r}; choose from {', '.join(OBSERVERS)}, whitebox")
    name = controller if isinstance(controller, str) else getattr(controller, "name", "?")
    team = _team(controller, cfg, observers)
    fresh = tuple(o for o in observers if o != "whitebox")
    data = make_datasets(team, train=cfg.train_episodes if fresh else 1, test=cfg.test_episodes, n_agents=cfg.n_agents,
                         seed=cfg.seed, goal_at_top=cfg.goal_at_top)
    out = observe_episodes(data.train, data.test, fresh, cfg, progress)
    if "whitebox" in observers:
        from training.adversary.whitebox import whitebox_observer

        wb = whitebox_observer(team.policy, data.test, cfg.execution, cfg.early_step, cfg.seed)
        out["whitebox"] = {k: v for k, v in wb.items() if k not in ("observer", "execution", "accuracy_per_step")}
    from sim.rollout import episode_metrics

    # The team's task figures on the same test episodes (under the execution asked for: a sampling team
    # is scored on what it did while sampling).
    return {"controller": name, **asdict(cfg), "chance": 1.0 / cfg.n_agents, "task": episode_metrics(data.test),
            "observers": out}
