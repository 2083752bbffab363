"""The ``leaderid`` command: one entry point, subcommands from each room of the project.

The whole command tree is declared here, in TREE, and built by one loop; each room keeps its
commands' arguments and handlers in its commands module (``sim/commands.py``,
``training/commands/``, ``training/render/commands.py``, ``app/commands.py``,
``app/researcher/commands.py``); heavy imports happen inside the handlers, so ``leaderid --help``
stays quick.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import NamedTuple

from app import commands as site
from app.docs_reference import commands as docs
from app.researcher import commands as researcher
from app.researcher.prolific import commands as prolific
from sim import commands as simulator
from training.commands import adversary, results, rollouts, train
from training.render import commands as render

Arguments = Callable[[argparse.ArgumentParser], None]
Handler = Callable[[argparse.Namespace], int]


class Group(NamedTuple):
    """A command that only holds sub-commands; ``metavar`` names them in the help."""

    path: str
    help: str
    metavar: str
    arguments: Arguments | None = None


class Command(NamedTuple):
    """A command that runs: ``arguments`` adds its options, ``handler`` runs it."""

    path: str
    help: str
    arguments: Arguments
    handler: Handler


# The whole tree, in the order of the help text; a group comes before its sub-commands.
TREE: tuple[Group | Command, ...] = (
    Group("sim", "simulator tools", "SIM_COMMAND"),
    Command("sim bench", "batched step vs a per-agent Python loop, timed in the same run",
            simulator.bench_arguments, simulator.bench),
    Command("episodes", "roll out a controller and write episodes (.npz)",
            rollouts.episodes_arguments, rollouts.episodes),
    Command("evaluate", "team success, return, steps to goal and task reward of a controller",
            rollouts.evaluate_arguments, rollouts.evaluate),
    Group("train", "training stages", "STAGE"),
    Command("train naive", "stage 1: Naive MARL, PPO on the task reward",
            train.naive_arguments, train.train_naive),
    Command("train ours", "stage 3: PPO on task reward + identity-hiding reward from a frozen adversary",
            train.ours_arguments, train.train_identity),
    Command("train cotrained", "stage 4: like stage 3 while the adversary keeps learning (co-training)",
            train.cotrained_arguments, train.train_identity),
    Command("train robust", "robust hiding: PPO against a population of observers that keep learning",
            train.robust_arguments, train.train_robust),
    Command("train imitate", "behaviour cloning (with DAgger) of a teacher team into the paper's policy network",
            train.imitate_arguments, train.train_imitate),
    Command("train zheng", "Zheng et al.: GA-tuned private flocking co-optimised against a CNN observer",
            train.zheng_arguments, train.train_zheng),
    Command("train all", "stage 1 → 2 → 3 → 4, robust hiding and the Zheng baseline into one run folder "
                         "(resumable)",
            train.all_arguments, train.train_all),
    Command("report", "markdown report with figures from one or more `train all` run folders",
            results.report_arguments, results.report),
    Command("bundle", "make training/bundled/ (artifacts, report, metrics.json, README tables) "
                      "from one finished `train all` folder",
            results.bundle_arguments, results.bundle),
    Group("adversary", "train and evaluate adversaries that name the leader; Table I", "ADVERSARY_COMMAND"),
    Command("adversary train", "train an adversary on a controller's episodes (run folder with checkpoint)",
            adversary.train_arguments, adversary.train),
    Command("adversary evaluate", "accuracy of an adversary on fresh episodes of a controller",
            adversary.evaluate_arguments, adversary.evaluate),
    Command("adversary table", "train all adversaries on Naive MARL and Scripted PD: Table I + figures",
            adversary.table_arguments, adversary.table),
    Command("observe", "fresh-observer test: train observers from scratch on a team's episodes, "
                       "report how often they find its leader",
            adversary.observe_arguments, adversary.observe),
    Command("sweep", "run a sweep file's training runs through Ray (resumable), one run folder each",
            train.sweep_arguments, train.sweep),
    Group("stimuli", "stimulus sets (videos + manifest) for a human study", "STIMULI_COMMAND"),
    Command("stimuli build", "roll out each algorithm on test goals, render question and review videos, "
                             "write DIR/manifest.json",
            render.build_arguments, render.build),
    Command("stimuli check", "validate a stimulus set (manifest and media files) and summarise it",
            render.check_arguments, render.check),
    Command("render", "render one episode of an episode file: both videos, poster, path plot, snapshot strip",
            render.render_arguments, render.render),
    Command("serve", "run the study site (migrates, builds the default study's videos if missing)",
            site.serve_arguments, site.serve),
    Command("migrate", "bring the study database to the latest schema", site.migrate_arguments, site.migrate),
    Command("doctor", "check a production configuration (secrets, HTTPS, database, Redis, videos, "
                      "disk, clock) and say what to fix",
            site.doctor_arguments, site.doctor),
    Command("backup", "archive the running site: database snapshot, secrets, stimulus sets, study files",
            site.backup_arguments, site.backup),
    Command("restore", "restore a backup archive into an empty data folder and database",
            site.restore_arguments, site.restore),
    Command("export", "write a study's CSV files, data dictionary and plots (or a bundle of them)",
            researcher.export_arguments, researcher.export),
    Group("mturk", "MTurk HITs of a study: create-hit, list, review, approve, bonus, block-repeat", "ACTION",
          researcher.mturk_arguments),
    Command("mturk create-hit", "post an ExternalQuestion HIT",
            researcher.mturk_create_hit_arguments, researcher.mturk_create_hit),
    Command("mturk list", "the study's HITs and assignments, checked against the database",
            researcher.mturk_study_arguments, researcher.mturk_list),
    Command("mturk approve", "approve submitted assignments the database confirms",
            researcher.mturk_approve_arguments, researcher.mturk_approve),
    Command("mturk review", "reconcile the assignments with the site (table and CSV), as prolific review",
            researcher.mturk_review_arguments, researcher.mturk_review),
    Command("mturk bonus", "pay bonuses from the paid score, recorded so none is paid twice "
                           "(dry run without --pay)",
            researcher.mturk_bonus_arguments, researcher.mturk_bonus),
    Command("mturk block-repeat", "grant the study's took-part qualification to all its workers",
            researcher.mturk_study_arguments, researcher.mturk_block_repeat),
    Group("prolific", "the study on Prolific: create, publish, pause, resume, stop, status, review, "
                      "approve, bonus", "ACTION", prolific.group_arguments),
    Command("prolific create", "make the study's draft on Prolific (--dry-run prints its JSON)",
            prolific.create_arguments, prolific.create),
    Command("prolific publish", "publish the draft", prolific.study_arguments, prolific.transition),
    Command("prolific pause", "pause the study", prolific.study_arguments, prolific.transition),
    Command("prolific resume", "start a paused study again", prolific.study_arguments, prolific.transition),
    Command("prolific stop", "stop the study for good", prolific.study_arguments, prolific.transition),
    Command("prolific status", "Prolific's counts beside the site's own; places to add",
            prolific.study_arguments, prolific.status),
    Command("prolific review", "reconcile every submission with the site (table and CSV)",
            prolific.review_arguments, prolific.review),
    Command("prolific approve", "approve the reconciled submissions (dry run without --pay)",
            prolific.approve_arguments, prolific.approve),
    Command("prolific bonus", "bonuses from the paid score, recorded so none is paid twice "
                              "(dry run without --pay)",
            prolific.bonus_arguments, prolific.bonus),
    Group("docs", "the documentation site's generated pages", "DOCS_COMMAND"),
    Command("docs reference", "write docs/reference/ from the code (--check: name the stale pages)",
            docs.reference_arguments, docs.reference),
)


def _subcommands(parser: argparse.ArgumentParser, dest: str, metavar: str) -> argparse._SubParsersAction:
    sub = parser.add_subparsers(dest=dest, metavar=metavar)
    sub.required = True
    return sub


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="leaderid", description=__doc__.splitlines()[0])
    groups = {(): _subcommands(parser, "command", "COMMAND")}
    for entry in TREE:
        *parent, name = entry.path.split()
        p = groups[tuple(parent)].add_parser(name, help=entry.help)
        if entry.arguments is not None:
            entry.arguments(p)
        if isinstance(entry, Group):
            groups[(*parent, name)] = _subcommands(p, f"{name}_command", entry.metavar)
        else:
            p.set_defaults(func=entry.handler)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError) as exc:
        # Convention of the project: bad input raises ValueError (or a subclass) with a message
        # that says what was wrong and how to fix it; the CLI prints it without a traceback.
        print(f"leaderid {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
