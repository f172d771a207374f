"""``locobench merge SRC... --into DEST``: gather results folders of shards or machines into one."""
from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sources", nargs="+", metavar="SRC",
                   help="results roots to merge (each the --results folder of a `locobench run`, e.g. of one --shard)")
    p.add_argument("--into", required=True, metavar="DEST",
                   help="the results root to merge into (created if missing; may be one of the sources)")


def main(args: argparse.Namespace) -> int:
    from bench.run.merge import MergeError, merge

    try:
        res = merge(args.into, args.sources)
    except MergeError as e:
        print(f"locobench merge: {e}", file=sys.stderr)
        return 2
    for src, why in sorted(res.skipped.items()):
        print(f"skipped {src}: {why}", file=sys.stderr)
    print(f"merged into {args.into}: {res.summary()}")
    return 0
