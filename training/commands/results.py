"""``leaderid report`` and ``leaderid bundle``: the results of finished `train all` runs."""

from __future__ import annotations

import argparse


def report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="one folder per training seed")
    p.add_argument("--out", default=None, help="report folder (default RUN_DIR/report)")
    p.add_argument("--sweep", default=None, metavar="SWEEP_DIR", help="a `leaderid sweep` folder: adds the hiding–task frontier")


def bundle_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", nargs="?", help="the finished `train all` folder")
    p.add_argument("--readmes-only", action="store_true",
                   help="only render the READMEs' generated blocks again from the committed metrics.json")
    p.add_argument("--sweep", default=None, metavar="SWEEP_DIR",
                   help="a `leaderid sweep` folder whose frontier is bundled too; without RUN_DIR, the frontier is added "
                        "to the bundled set as it is (its fixed points from training/bundled/metrics.json)")
    p.add_argument("--seed-only", action="store_true",
                   help="RUN_DIR is another seed of the bundled chain: add (or replace) its entry in "
                        "training/bundled/seeds.json, keep its stage-2 Scalable-LSTM in training/bundled/seed_observers/ "
                        "(for the human-vs-AI export's seed spread) and render the tables over seeds again; the bundled "
                        "controllers, metrics.json and the report stay the bundled seed's")
    p.add_argument("--timing", default=None, metavar="RUN_DIR",
                   help="another finished `train all` folder (e.g. a --skip-robust chain): record its stage times beside "
                        "the bundled run's in metrics.json and the READMEs' timings table (its teams are not bundled)")


def report(args: argparse.Namespace) -> int:
    from training.report.markdown import write_report

    path = write_report([*args.run_dirs], args.out, sweep=args.sweep)
    print(f"wrote {path}")
    return 0


def bundle(args: argparse.Namespace) -> int:
    from training.pipeline.bundle import (
        BUNDLED,
        bundle_frontier,
        bundle_run,
        bundle_seed,
        bundle_timing,
        rerender_readmes,
    )

    if args.timing is not None:
        if args.run_dir is not None or args.sweep is not None or args.readmes_only or args.seed_only:
            raise ValueError("--timing RUN_DIR records one chain's stage times on its own: give it without RUN_DIR, "
                             "--sweep, --seed-only or --readmes-only")
        bundle_timing(args.timing)
        print(f"recorded the stage times of {args.timing} in {BUNDLED / 'metrics.json'}; README timings table rendered")
        return 0
    if args.seed_only:
        if args.run_dir is None or args.sweep is not None or args.readmes_only:
            raise ValueError("--seed-only takes one RUN_DIR (a finished `leaderid train all` folder of another seed) "
                             "and no --sweep or --readmes-only")
        store = bundle_seed(args.run_dir)
        print(f"recorded {args.run_dir} in {BUNDLED / 'seeds.json'} (seeds now {', '.join(store['seeds'])}); "
              "the tables over seeds rendered")
        return 0
    if args.readmes_only:
        for path in rerender_readmes():
            print(f"rendered {path}")
        return 0
    if args.run_dir is None and args.sweep is not None:
        bundle_frontier(args.sweep)
        print(f"added the frontier of {args.sweep} to {BUNDLED}: figures/report/frontier.png, report.md, metrics.json; "
              "README tables rendered")
        return 0
    if args.run_dir is None:
        raise ValueError("give RUN_DIR (a finished `leaderid train all` folder), --sweep SWEEP_DIR alone (add a sweep's "
                         "frontier to the bundled set), or --readmes-only")
    bundle_run(args.run_dir, sweep=args.sweep)
    print(f"bundled {args.run_dir} into {BUNDLED}: controllers, scalable_lstm.pt, zheng.json, figures/, metrics.json; "
          "README tables rendered")
    return 0
