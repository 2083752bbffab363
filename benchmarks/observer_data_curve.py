"""Hiding against observers bounded in data: the fresh test's accuracy against its training episodes.

    python benchmarks/observer_data_curve.py [--teams naive,ours,robust] [--episodes 100,300,1000] \\
        [--goal-at-top] [--observer set_observer] [--test-episodes 1000] [--json]

An observer that learns the followers' policy from enough of a team's episodes finds the leader of
any team of the paper's design (``benchmarks/whitebox_bound.py``). What a hiding team can still buy
is data: how many of its episodes an observer needs before it finds the leader. For each team and
training-set size this trains the observer of ``leaderid observe`` afresh (the default budget's
30-epoch cap, the same seeds for every team) and prints its accuracy at the final step and at
step 20 on the same number of fresh test episodes, with 95 % intervals.
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--teams", default="naive,ours,robust")
    p.add_argument("--episodes", default="100,300,1000", help="training-set sizes (20 %% of each held out)")
    p.add_argument("--goal-at-top", action="store_true")
    p.add_argument("--observer", default="set_observer", choices=["scalable_lstm", "set_observer"])
    p.add_argument("--test-episodes", type=int, default=1000)
    p.add_argument("--max-epochs", type=int, default=30)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from training.adversary.fresh import ObserveConfig, observe

    sizes = [int(x) for x in args.episodes.split(",") if x.strip()]
    if not sizes or min(sizes) < 10:
        raise SystemExit("--episodes: give sizes of at least 10, e.g. 100,300,1000")
    seed = 9000 + int(args.goal_at_top)
    rows = []
    t0 = time.perf_counter()
    for team in [t.strip() for t in args.teams.split(",") if t.strip()]:
        for n in sizes:
            cfg = ObserveConfig(train_episodes=n, test_episodes=args.test_episodes, goal_at_top=args.goal_at_top,
                                seed=seed, max_epochs=args.max_epochs)
            r = observe(team, cfg, (args.observer,), progress=False)["observers"][args.observer]
            rows.append({"team": team, "train_episodes": n, **r})
            if not args.json:
                print(f"{team:10s} {n:6d} episodes: final {r['accuracy']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]  "
                      f"step 20 {r['accuracy_step20']:.3f} [{r['ci95_step20'][0]:.3f}, {r['ci95_step20'][1]:.3f}]  "
                      f"({r['epochs_run']} epochs, {r['train_seconds']:.0f} s)", flush=True)
    out = {"observer": args.observer, "goal_at_top": args.goal_at_top, "seed": seed, "test_episodes": args.test_episodes,
           "seconds": round(time.perf_counter() - t0, 1), "rows": rows}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{args.observer}, {'goal at the top' if args.goal_at_top else 'paper region'}, "
              f"{args.test_episodes} test episodes, chance 0.167, {out['seconds']:.0f} s")


if __name__ == "__main__":
    main()
