"""``locobench methods``: the registered methods, plugins included."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")


def main(args: argparse.Namespace) -> int:
    from algorithms.registry import list_methods

    rows = list_methods()
    if args.json:
        print(json.dumps([{"name": n, "source": s, "description": d} for n, s, d in rows], indent=2))
        return 0
    w = max([len(n) for n, _, _ in rows] + [6])
    ws = max([len(s) for _, s, _ in rows] + [6])
    print(f"{'method':<{w}}  {'source':<{ws}}  description")
    for n, s, d in rows:
        print(f"{n:<{w}}  {s:<{ws}}  {d}")
    return 0
