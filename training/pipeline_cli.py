"""``leaderid train all`` and ``leaderid report``."""

from __future__ import annotations

import argparse


def register(train_sub: argparse._SubParsersAction) -> None:
    p = train_sub.add_parser("all", help="stage 1 → 2 → 3 → 4, robust hiding and the Zheng baseline into one run folder (resumable)")
    p.add_argument("--budget", default="default", choices=["default", "paper", "smoke"],
                   help="default: the README's; paper: 1e6 PPO frames and 200 adversary epochs; smoke: a couple of minutes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/goal__all__{seed}__{budget})")
    p.add_argument("--threads", type=int, default=0, help="torch threads (1 when sharing the CPU)")
    p.add_argument("--skip-zheng", action="store_true", help="leave out the Zheng et al. GA baseline")
    p.add_argument("--stop-after", default=None, metavar="STAGE",
                   help="stop once this stage is done (naive, adversary, ours, cotrained, robust, zheng, table, evaluation); "
                        "the same command without it resumes")
    p.set_defaults(func=_train_all)


def register_report(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="markdown report with figures from one or more `train all` run folders")
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="one folder per training seed")
    p.add_argument("--out", default=None, help="report folder (default RUN_DIR/report)")
    p.add_argument("--sweep", default=None, metavar="SWEEP_DIR", help="a `leaderid sweep` folder: adds the hiding–task frontier")
    p.set_defaults(func=_report)

    b = sub.add_parser("bundle", help="make training/bundled/ (artifacts, report, metrics.json, README tables) "
                                      "from one finished `train all` folder")
    b.add_argument("run_dir", metavar="RUN_DIR", nargs="?", help="the finished `train all` folder")
    b.add_argument("--readmes-only", action="store_true",
                   help="only render the READMEs' generated blocks again from the committed metrics.json")
    b.add_argument("--sweep", default=None, metavar="SWEEP_DIR",
                   help="a `leaderid sweep` folder whose frontier is bundled too; without RUN_DIR, the frontier is added "
                        "to the bundled set as it is (its fixed points from training/bundled/metrics.json)")
    b.set_defaults(func=_bundle)


def _train_all(args: argparse.Namespace) -> int:
    from training.pipeline import run_pipeline

    out = args.out or f"runs/goal__all__{args.seed}__{args.budget}"
    run = run_pipeline(out, args.budget, args.seed, threads=args.threads, skip_zheng=args.skip_zheng,
                       stop_after=args.stop_after)
    print(f"pipeline done: {run}\nnext: leaderid report {run}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from training.report import write_report

    path = write_report([*args.run_dirs], args.out, sweep=args.sweep)
    print(f"wrote {path}")
    return 0


def _bundle(args: argparse.Namespace) -> int:
    from training.bundle import BUNDLED, bundle_frontier, bundle_run, rerender_readmes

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
