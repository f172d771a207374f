"""The ``locobench`` command line: every subcommand's arguments, and their validation, in one place.

Each subcommand module exposes ``add_arguments(parser)`` and ``main(args) -> int``.
:func:`main` checks the shared arguments once, before any subcommand runs: the
experiment file parses and defines ``--profile``, ``--reps``/``--jobs`` are >= 1,
``--task`` is a registered task. A bad one exits 2 with a message naming it and the
allowed values, and nothing is written.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("bench.cli.run_cli", "run an experiment matrix (seeds x methods x tasks) at a profile"),
    "plan": ("bench.cli.plan_cli", "expected env steps and wall time of an experiment, before any compute"),
    "merge": ("bench.cli.merge_cli", "gather the results folders of shards or machines into one, refusing conflicts"),
    "status": ("bench.cli.status_cli", "show done/running/failed/pending runs of an experiment"),
    "leaderboard": ("bench.cli.leaderboard_cli", "rank methods on an experiment's results (IQM with 95% CIs)"),
    "claims": ("bench.cli.claims_cli", "check the thesis's claims on an experiment's results, with the evidence"),
    "report": ("bench.cli.report_cli", "write an experiment's report, a web page and the PDF, and its reference folder"),
    "compare": ("bench.cli.compare_cli", "does a new run agree with a reference folder? claim by claim, cell by cell"),
    "perf": ("bench.perf.perf", "throughput benchmarks against a baseline measured in the same run"),
    "tasks": ("bench.cli.tasks_cli", "list the registered tasks with their sizes"),
    "methods": ("bench.cli.methods_cli",
                "list the registered methods, plugins included (--config NAME: one method's config keys)"),
}


def add_spec_arguments(p: argparse.ArgumentParser) -> None:
    """EXP, --profile and --results: which spec's results a subcommand works on."""
    p.add_argument("experiment", metavar="EXP",
                   help="experiment name (bench/experiments/<name>.yaml) or path to its YAML file")
    p.add_argument("--profile", required=True, help="budget profile defined by the experiment (smoke, quick, thesis)")
    p.add_argument("--results", default="results", help="results root (default: ./results)")


def add_reps_argument(p: argparse.ArgumentParser) -> None:
    from bench.analysis.stats import DEFAULT_REPS

    p.add_argument("--reps", type=int, default=DEFAULT_REPS,
                   help=f"bootstrap replications, >= 1 (default: {DEFAULT_REPS})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="locobench",
        description="Reproducible benchmark and study harness for locomotion learning in MuJoCo "
                    "(Kammerland & Hjohlman 2018).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_.replace("%", "%%"), description=help_)  # help is %-formatted
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
            p.set_defaults(_missing=module)
            continue
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


class UsageError(ValueError):
    """A bad command-line value; the message names it and the allowed values."""


def validate(args: argparse.Namespace) -> None:
    """Check the shared arguments once for every subcommand; raises UsageError or ExperimentError."""
    for opt in ("reps", "jobs"):
        v = getattr(args, opt, None)
        if v is not None and v < 1:
            raise UsageError(f"--{opt}={v} is not allowed; it must be an integer >= 1")
    if getattr(args, "experiment", None) is not None and getattr(args, "profile", None) is not None:
        from bench.run.spec import load_experiment

        load_experiment(args.experiment).profile(args.profile)  # ExperimentError names the allowed profiles
    task = getattr(args, "task", None)
    if isinstance(task, str):
        from tasks.registry import get_task

        try:
            get_task(task)
        except Exception as e:  # TaskArgumentError lists the available tasks
            raise UsageError(f"--task={task!r}: {e}") from None
        if getattr(args, "which", None) == "ea" and not task.startswith("thesis/"):
            from tasks.registry import list_tasks

            raise UsageError(f"--task={task!r}: the EA needs a thesis body; allowed values: "
                             f"{[t.name for t in list_tasks() if t.kind == 'thesis']}")


def main(argv: list[str] | None = None) -> int:
    from bench.run.spec import ExperimentError

    args = build_parser().parse_args(argv)
    if getattr(args, "_missing", None):
        print(f"locobench {args.command}: not available in this build ({args._missing} is missing)", file=sys.stderr)
        return 2
    try:
        validate(args)
        return int(args._main(args) or 0)
    except (UsageError, ExperimentError) as e:
        print(f"locobench {args.command}: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of our stdout went away (e.g. `| head`): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
