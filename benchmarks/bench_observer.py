"""The fresh SetObserver's training settings, old against new, on the same episodes of one team.

    python benchmarks/bench_observer.py [--controller robust] [--goal-at-top] [--threads 1]

Trains the SetObserver of ``leaderid observe`` twice on the same 1000 episodes (the evaluation's
seeds: 9000 in the paper's region, 9001 with the goal at the top, as ``train all --seed 0`` uses them)
and tests both on the same 1000 fresh ones: with the settings it had until 2026-12-17 (Adam lr 1e-3
decaying 0.98 per epoch, at most 60 epochs, the default budget's cap) and with the current ones
(``training.adversary.fresh.observer_train_config``: lr 3e-3 decaying 0.95, at most 30 epochs).
Both stop early after 10 epochs without a lower validation loss. Prints, per setting, the accuracy
at the final step and at step 20 with 95 % intervals, the epochs run and the seconds, and the ratio
of the seconds (old / new, the same machine and load).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--controller", default="robust", help="controller name or checkpoint (default robust, the bundled one)")
    p.add_argument("--goal-at-top", action="store_true", help="goals at the top (seed 9001); otherwise the paper's region (9000)")
    p.add_argument("--train-episodes", type=int, default=1000)
    p.add_argument("--test-episodes", type=int, default=1000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = p.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from training.adversary.data import make_datasets
    from training.adversary.fresh import ObserveConfig, observer_train_config, wilson
    from training.adversary.train import evaluate_adversary, train_adversary

    seed = 9000 + int(args.goal_at_top)
    data = make_datasets(args.controller, train=args.train_episodes, test=args.test_episodes, n_agents=6, seed=seed,
                         goal_at_top=args.goal_at_top)
    new = observer_train_config("set_observer", ObserveConfig(seed=seed, max_epochs=30))
    old = dataclasses.replace(new, lr=1e-3, lr_decay=0.98, epochs=60)
    rows = {}
    for name, cfg in (("old (lr 1e-3, decay 0.98, <= 60 epochs)", old), ("new (lr 3e-3, decay 0.95, <= 30 epochs)", new)):
        t0 = time.perf_counter()
        res = train_adversary(data.train, cfg, progress=True)
        seconds = time.perf_counter() - t0
        ev = evaluate_adversary(res.model, data.test)
        n = ev["episodes"]
        acc, acc20 = ev["accuracy"], ev["accuracy_per_step"][20]
        rows[name] = {"accuracy": acc, "ci95": wilson(round(acc * n), n), "accuracy_step20": acc20,
                      "ci95_step20": wilson(round(acc20 * n), n), "epochs_run": res.metrics["epochs_run"],
                      "best_epoch": res.metrics["best_epoch"], "seconds": round(seconds, 1)}
    (_, a), (_, b) = rows.items()
    out = {"controller": args.controller, "goal_at_top": args.goal_at_top, "seed": seed, "threads": args.threads,
           "settings": rows, "seconds_ratio_old_over_new": round(a["seconds"] / b["seconds"], 2)}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"SetObserver on {args.controller}, {'goal at the top' if args.goal_at_top else 'paper region'}, "
          f"{args.train_episodes} training / {args.test_episodes} test episodes, {args.threads} thread(s)")
    print(f"{'settings':42s} {'final step':>22s} {'step 20':>22s} {'epochs':>7s} {'best':>5s} {'seconds':>8s}")
    for name, r in rows.items():
        print(f"{name:42s} {r['accuracy']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]   "
              f"{r['accuracy_step20']:.3f} [{r['ci95_step20'][0]:.3f}, {r['ci95_step20'][1]:.3f}] "
              f"{r['epochs_run']:7d} {r['best_epoch']:5d} {r['seconds']:8.1f}")
    print(f"seconds old / new: {out['seconds_ratio_old_over_new']:.2f}")


if __name__ == "__main__":
    main()
