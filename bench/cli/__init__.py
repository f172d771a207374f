"""The ``locobench`` command line: one subcommand per module, imported lazily.

Each subcommand module exposes ``add_arguments(parser)`` and ``main(args) -> int``.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("bench.cli.run_cli", "run an experiment matrix (seeds x methods x tasks) at a profile"),
    "plan": ("bench.cli.plan_cli", "expected env steps and wall time of an experiment, before any compute"),
    "status": ("bench.cli.status_cli", "show done/running/failed/pending runs of an experiment"),
    "leaderboard": ("bench.analysis.leaderboard", "rank methods on an experiment's results (IQM with 95% CIs)"),
    "report": ("bench.report.report", "write the PDF report of an experiment's results"),
    "perf": ("bench.perf.perf", "throughput benchmarks against a baseline measured in the same run"),
    "tasks": ("bench.cli.tasks_cli", "list the registered tasks with their sizes"),
    "methods": ("bench.cli.methods_cli", "list the registered methods, plugins included"),
}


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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "_missing", None):
        print(f"locobench {args.command}: not available in this build ({args._missing} is missing)", file=sys.stderr)
        return 2
    return int(args._main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
