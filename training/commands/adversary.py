"""``leaderid adversary train|evaluate|table`` (stage 2) and ``leaderid observe``: observers that name the leader."""

from __future__ import annotations

import argparse
import json

from training.adversary.fresh import EXECUTIONS, OBSERVERS, ObserveConfig

MODEL_CHOICES = ("scalable_lstm", "lstm", "cnn")
EVAL_SEED = 1_000_000  # = TEST_SEED_OFFSET: the held-out test seed of a seed-0 training run


def _threads_argument(p: argparse.ArgumentParser, text: str = "torch CPU threads (default 1)") -> None:
    """``--threads`` of the adversary commands; each handler checks and applies it with `_threads`."""
    p.add_argument("--threads", type=int, default=1, help=text)


def train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", choices=MODEL_CHOICES, default="scalable_lstm", help="architecture (default scalable_lstm)")
    p.add_argument("--controller", help="team to watch: bundled name (naive, scripted_pd, ...) or checkpoint path")
    p.add_argument("--data", help="instead of --controller: a folder with train.npz and test.npz (e.g. an earlier run)")
    p.add_argument("--episodes", type=int, default=1000, help="training episodes, 20%% of them for validation (default 1000)")
    p.add_argument("--test-episodes", type=int, default=100, help="held-out test episodes (default 100)")
    p.add_argument("--n-agents", type=int, default=6, help="team size (default 6)")
    p.add_argument("--goal-at-top", action="store_true", help="roll out with test goals (y = 0.9) instead of the training region")
    p.add_argument("--seed", type=int, default=0, help="seed of the data (test set: seed + 1000000) and of training")
    p.add_argument("--epochs", type=int, default=200, help="at most this many epochs (default 200)")
    p.add_argument("--batch-size", type=int, default=20, help="episodes per step (default 20)")
    p.add_argument("--lr", type=float, default=5e-3, help="Adam learning rate (default 5e-3, x0.99 per epoch)")
    p.add_argument("--patience", type=int, default=20, help="early stopping: epochs without a better validation loss")
    p.add_argument("--hidden", type=int, default=None, help="Scalable-LSTM / LSTM hidden size (default 12)")
    p.add_argument("--mirror", action="store_true", help="augment: flip x of a random half of every batch")
    p.add_argument("--step-weights", choices=["uniform", "linear"], default="uniform",
                   help="cross-entropy weight per step: uniform (the paper) or linear in t (late steps count more)")
    p.add_argument("--permute-slots", action="store_true", help="augment: shuffle agent slots per episode (helps lstm, cnn)")
    p.add_argument("--extra-tests", default="goal_at_top,n3-10",
                   help="also test on held-out goal-at-top episodes and other team sizes (default goal_at_top,n3-10; "
                        "'' for none); fixed-size models skip other sizes")
    p.add_argument("--out", help="run folder (default runs/adversary__MODEL__SEED__TIME)")
    _threads_argument(p, "torch CPU threads (default 1; the models are small)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="scalable_lstm (bundled), random, or an adversary checkpoint path")
    p.add_argument("--controller", required=True, help="bundled controller name, checkpoint path, or an episodes .npz file")
    p.add_argument("--episodes", type=int, default=100, help="episodes to roll out (default 100)")
    p.add_argument("--n-agents", type=int, default=6, help="team size (default 6)")
    p.add_argument("--goal-at-top", action="store_true", help="test goals (y = 0.9)")
    p.add_argument("--seed", type=int, default=EVAL_SEED, help=f"rollout seed (default {EVAL_SEED}: never a training episode of a seed-0 run)")
    _threads_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (keys accuracy, accuracy_per_step, params, ...)")


def table_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/adversary_table", help="output folder (default runs/adversary_table)")
    p.add_argument("--controllers", default="naive,scripted_pd", help="comma-separated teams (default naive,scripted_pd)")
    p.add_argument("--settings", default="paper,improved",
                   help="training settings, comma-separated (default paper,improved: the authors' 1000 episodes, "
                        "200 epochs, batch 20, and this project's 4000 episodes, batch 50, early stopping)")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every setting's training-set size (default 1)")
    p.add_argument("--test-episodes", type=int, default=500, help="held-out episodes per goal set (default 500)")
    p.add_argument("--epochs", type=int, default=200, help="at most this many epochs per model (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of data and training (default 0)")
    _threads_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _threads(n: int) -> None:
    import torch

    if n < 1:
        raise ValueError(f"--threads must be >= 1, got {n}")
    torch.set_num_threads(n)


def train(args: argparse.Namespace) -> int:
    from training.adversary.data import load_datasets, make_datasets
    from training.adversary.train import TrainConfig, run_training
    from training.runs import make_run_dir

    _threads(args.threads)
    if (args.controller is None) == (args.data is None):
        raise ValueError("give exactly one of --controller NAME_OR_PATH or --data DIR")
    if args.episodes < 2 or args.test_episodes < 1:
        raise ValueError(f"need --episodes >= 2 and --test-episodes >= 1, got {args.episodes} and {args.test_episodes}")
    if args.data:
        data = load_datasets(args.data)
    else:
        data = make_datasets(args.controller, train=args.episodes, test=args.test_episodes, n_agents=args.n_agents,
                             seed=args.seed, goal_at_top=args.goal_at_top)
    kwargs = {} if args.hidden is None or args.model == "cnn" else {"hidden": args.hidden}
    cfg = TrainConfig(model=args.model, model_kwargs=kwargs, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                      patience=args.patience, seed=args.seed, mirror=args.mirror,
                      permute_slots=args.permute_slots, step_weights=args.step_weights)
    extra = _extra_tests(args) if args.controller else {}
    run_dir = make_run_dir("adversary", args.model, args.seed, args.out)
    result = run_training(data, cfg, run_dir, progress=not args.no_progress, extra_tests=extra)
    m = result.metrics
    print(f"{args.model} ({m['params']} params) on {data.train.controller}, n={data.train.n_agents}: "
          f"test accuracy {m['test_accuracy']:.3f} on {m['test_episodes']} episodes, validation {m['val_accuracy']:.3f}, "
          f"{m['epochs_run']} epochs (best {m['best_epoch']}) in {m['train_seconds']:.0f} s")
    for name in extra:
        if m.get(f"test_accuracy_{name}") is not None:
            print(f"  test accuracy {name}: {m[f'test_accuracy_{name}']:.3f}")
    print(f"checkpoint: {run_dir / 'checkpoint.pt'}")
    return 0


def _extra_tests(args: argparse.Namespace) -> dict:
    """Held-out episodes named in --extra-tests: goal_at_top and nA-B (team sizes A..B)."""
    from training.adversary.data import TEST_SEED_OFFSET, rollout_episodes

    seed = args.seed + TEST_SEED_OFFSET
    tests = {}
    for item in (x.strip() for x in args.extra_tests.split(",") if x.strip()):
        if item == "goal_at_top":
            tests[item] = rollout_episodes(args.controller, args.test_episodes, n_agents=args.n_agents, seed=seed + 1,
                                           goal_at_top=True)
            continue
        try:
            low, _, high = item.removeprefix("n").partition("-")
            sizes = range(int(low), int(high or low) + 1)
        except ValueError:
            raise ValueError(f"--extra-tests: cannot read {item!r}; use goal_at_top and/or nA-B like n3-10") from None
        for n in sizes:
            if args.model == "scalable_lstm" or n == args.n_agents:
                tests[f"n{n}"] = rollout_episodes(args.controller, args.test_episodes, n_agents=n, seed=seed,
                                                  goal_at_top=args.goal_at_top)
    return tests


def evaluate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sim.episodes import load_episodes
    from training.adversary.data import rollout_episodes
    from training.adversary.networks import load_adversary
    from training.adversary.train import evaluate_adversary

    _threads(args.threads)
    model = load_adversary(args.model)
    if args.controller.endswith(".npz") and Path(args.controller).is_file():
        episodes = load_episodes(args.controller)
    else:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        episodes = rollout_episodes(args.controller, args.episodes, n_agents=args.n_agents, seed=args.seed,
                                    goal_at_top=args.goal_at_top)
    m = evaluate_adversary(model, episodes)
    if args.json:
        print(json.dumps({"model": args.model, "controller": args.controller, "n_agents": episodes.n_agents,
                          "goal_at_top": args.goal_at_top, "seed": args.seed, **m}))
        return 0
    per_step = m["accuracy_per_step"]
    print(f"adversary {args.model} ({model.name}, {m['params']} params) on {args.controller}, n={m['n_agents']}, "
          f"{m['episodes']} episodes")
    print(f"  final-step accuracy  {m['accuracy']:.3f}  (chance {1 / m['n_agents']:.3f})")
    if len(per_step) > 1:
        marks = [t for t in (0, 5, 10, 20, 30, 40, len(per_step) - 1) if t < len(per_step)]
        print("  accuracy per step    " + "  ".join(f"t={t}: {per_step[t]:.2f}" for t in marks))
    else:
        print("  (this model predicts at the final step only)")
    return 0


def table(args: argparse.Namespace) -> int:
    from pathlib import Path

    from training.adversary.table import TableConfig, write_table

    _threads(args.threads)
    controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if not controllers:
        raise ValueError("--controllers needs at least one controller name")
    from training.controllers import available_controllers

    missing = [c for c in controllers if c not in available_controllers() and not c.endswith((".pt", ".json"))]
    if missing:
        raise ValueError(f"controllers not available: {', '.join(missing)}; available: {', '.join(available_controllers())}")
    from training.adversary.table import TABLE_SETTINGS

    settings = tuple(x.strip() for x in args.settings.split(",") if x.strip())
    unknown = [x for x in settings if x not in TABLE_SETTINGS]
    if unknown or not settings:
        raise ValueError(f"unknown --settings {', '.join(unknown) or '(none)'}; choose from {', '.join(TABLE_SETTINGS)}")
    if args.scale <= 0:
        raise ValueError(f"--scale must be positive, got {args.scale}")
    cfg = TableConfig(controllers=controllers, settings=settings, test_episodes=args.test_episodes,
                      seed=args.seed, epochs=args.epochs, scale=args.scale)
    write_table(args.out, cfg, progress=not args.no_progress)
    print((Path(args.out) / "table.md").read_text())
    print(f"wrote Table I, team_size.png, temporal.png, example_episode.png and CSVs to {args.out}")
    return 0


def observe_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", required=True, help="bundled name or checkpoint/genome path")
    p.add_argument("--n-agents", type=int, default=6)
    p.add_argument("--goal-at-top", action="store_true", help="goals as in the study's videos (y = 0.9)")
    p.add_argument("--train-episodes", type=int, default=ObserveConfig.train_episodes)
    p.add_argument("--test-episodes", type=int, default=ObserveConfig.test_episodes)
    p.add_argument("--observer", default="all", choices=[*OBSERVERS, "whitebox", "all"],
                   help="an observer trained afresh, both (all, the default), or whitebox: the follower head of a "
                        "learned team asks which agent did not follow it (no training)")
    p.add_argument("--execution", default="greedy", choices=EXECUTIONS,
                   help="a learned team's actions: its most likely (greedy, the default, as every evaluation) or drawn "
                        "from its policy (sampled)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-epochs", type=int, default=ObserveConfig.max_epochs,
                   help=f"at most this many epochs per observer; early stopping usually ends sooner "
                        f"(default {ObserveConfig.max_epochs})")
    p.add_argument("--threads", type=int, default=0, help="torch threads (1 when sharing the CPU)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def observe(args: argparse.Namespace) -> int:
    from training.adversary.fresh import observe as fresh_observe

    if args.max_epochs < 1:
        raise ValueError(f"--max-epochs must be >= 1, got {args.max_epochs}")
    if args.train_episodes < 10 or args.test_episodes < 1:
        raise ValueError(f"need --train-episodes >= 10 and --test-episodes >= 1, got {args.train_episodes} and "
                         f"{args.test_episodes}")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    cfg = ObserveConfig(train_episodes=args.train_episodes, test_episodes=args.test_episodes, n_agents=args.n_agents,
                        goal_at_top=args.goal_at_top, seed=args.seed, max_epochs=args.max_epochs,
                        execution=args.execution)
    observers = OBSERVERS if args.observer == "all" else (args.observer,)
    result = fresh_observe(args.controller, cfg, observers, progress=not args.json)
    if args.json:
        print(json.dumps(result))
        return 0
    goals = "goal at top" if cfg.goal_at_top else "paper's region"
    trained = f"observers trained on {cfg.train_episodes} episodes, " if observers != ("whitebox",) else ""
    print(f"{args.controller}: n = {cfg.n_agents}, {goals}, {args.execution} team, "
          f"{trained}tested on {cfg.test_episodes} (chance {1 / cfg.n_agents:.3f})")
    task = result["task"]
    print(f"  task on the test episodes: success {task['success_rate']:.3f}, leader at goal {task['leader_at_goal_rate']:.3f}")
    for name, r in result["observers"].items():
        lo, hi = r["ci95"]
        lo20, hi20 = r[f"ci95_step{cfg.early_step}"]
        print(f"  {name:14s} final step {r['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]   step {cfg.early_step} "
              f"{r[f'accuracy_step{cfg.early_step}']:.3f} [{lo20:.3f}, {hi20:.3f}]   ("
              + (f"{args.execution} team, actions recovered from positions {r['action_recovery']:.4f})" if name == "whitebox"
                 else f"{r['params']:,} params, {r['epochs_run']} epochs)"))
    return 0
