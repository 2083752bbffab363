"""``leaderid observe``: the fresh-observer test of hiding.

An observer is trained *from scratch* on the team's own episodes (positions only, the leader in a
random slot; a validation split with early stopping), then tested on fresh episodes of the same
team. Its accuracy at the final step and at step 20, with 95 % Wilson intervals, is the hiding
figure: a team hides its leader only if an observer that adapts to it cannot find the leader.
Observers: the paper's Scalable-LSTM and the stronger ``SetObserver`` (``training/adversaries.py``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["ObserveConfig", "OBSERVERS", "observe", "observe_episodes", "observer_train_config", "wilson"]

OBSERVERS = ("scalable_lstm", "set_observer")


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


def observer_train_config(model: str, cfg: ObserveConfig):
    from training.adversary_train import TrainConfig

    if model == "scalable_lstm":
        return TrainConfig(model=model, epochs=cfg.max_epochs, batch_size=50, lr=5e-3, lr_decay=0.99, patience=20,
                           mirror=True, seed=cfg.seed)
    if model == "set_observer":
        return TrainConfig(model=model, epochs=cfg.max_epochs, batch_size=64, lr=1e-3, lr_decay=0.98, patience=10,
                           mirror=True, seed=cfg.seed)
    raise ValueError(f"unknown observer {model!r}; choose {', '.join(OBSERVERS)} or all")


def wilson(correct: int, total: int) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion."""
    from scipy.stats import binomtest

    ci = binomtest(int(correct), int(total)).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def observe_episodes(train, test, observers: tuple[str, ...], cfg: ObserveConfig, progress: bool = True) -> dict[str, Any]:
    """Train every observer on ``train`` episodes and measure it on ``test`` episodes."""
    from training.adversary_train import evaluate_adversary, train_adversary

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


def observe(controller, cfg: ObserveConfig, observers: tuple[str, ...] = OBSERVERS, progress: bool = True) -> dict[str, Any]:
    """The fresh-observer test of one controller (name, checkpoint path or object)."""
    from training.adversary_data import make_datasets

    data = make_datasets(controller, train=cfg.train_episodes, test=cfg.test_episodes, n_agents=cfg.n_agents,
                         seed=cfg.seed, goal_at_top=cfg.goal_at_top)
    return {"controller": controller if isinstance(controller, str) else getattr(controller, "name", "?"),
            **asdict(cfg), "chance": 1.0 / cfg.n_agents,
            "observers": observe_episodes(data.train, data.test, observers, cfg, progress)}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("observe", help="fresh-observer test: train observers from scratch on a team's episodes, "
                                       "report how often they find its leader")
    p.add_argument("--controller", required=True, help="bundled name or checkpoint/genome path")
    p.add_argument("--n-agents", type=int, default=6)
    p.add_argument("--goal-at-top", action="store_true", help="goals as in the study's videos (y = 0.9)")
    p.add_argument("--train-episodes", type=int, default=ObserveConfig.train_episodes)
    p.add_argument("--test-episodes", type=int, default=ObserveConfig.test_episodes)
    p.add_argument("--observer", default="all", choices=[*OBSERVERS, "all"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-epochs", type=int, default=ObserveConfig.max_epochs,
                   help=f"at most this many epochs per observer; early stopping usually ends sooner "
                        f"(default {ObserveConfig.max_epochs})")
    p.add_argument("--threads", type=int, default=0, help="torch threads (1 when sharing the CPU)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_observe)


def _observe(args: argparse.Namespace) -> int:
    if args.max_epochs < 1:
        raise ValueError(f"--max-epochs must be >= 1, got {args.max_epochs}")
    if args.train_episodes < 10 or args.test_episodes < 1:
        raise ValueError(f"need --train-episodes >= 10 and --test-episodes >= 1, got {args.train_episodes} and "
                         f"{args.test_episodes}")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    cfg = ObserveConfig(train_episodes=args.train_episodes, test_episodes=args.test_episodes, n_agents=args.n_agents,
                        goal_at_top=args.goal_at_top, seed=args.seed, max_epochs=args.max_epochs)
    observers = OBSERVERS if args.observer == "all" else (args.observer,)
    result = observe(args.controller, cfg, observers, progress=not args.json)
    if args.json:
        print(json.dumps(result))
        return 0
    goals = "goal at top" if cfg.goal_at_top else "paper's region"
    print(f"{args.controller}: n = {cfg.n_agents}, {goals}, "
          f"observers trained on {cfg.train_episodes} episodes, tested on {cfg.test_episodes} (chance {1 / cfg.n_agents:.3f})")
    for name, r in result["observers"].items():
        lo, hi = r["ci95"]
        lo20, hi20 = r[f"ci95_step{cfg.early_step}"]
        print(f"  {name:14s} final step {r['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]   step {cfg.early_step} "
              f"{r[f'accuracy_step{cfg.early_step}']:.3f} [{lo20:.3f}, {hi20:.3f}]   ({r['params']:,} params, "
              f"{r['epochs_run']} epochs)")
    return 0
