"""``locobench tasks``: the registered tasks with their sizes."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--kind", choices=["thesis", "gym", "dmc"], help="only tasks of this kind")
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")


def main(args: argparse.Namespace) -> int:
    from tasks.registry import list_tasks

    specs = [t for t in list_tasks() if args.kind is None or t.kind == args.kind]
    rows = [{"name": t.name, "kind": t.kind, "obs": t.obs_dim, "act": t.act_dim, "dt": t.dt,
             "horizon": t.horizon, "layers": "x".join(map(str, t.layers)) if t.layers else "-",
             "max_return": t.max_return} for t in specs]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    cols = ["name", "kind", "obs", "act", "dt", "horizon", "layers", "max_return"]
    fmt = {c: (lambda v: "-" if v is None else (f"{v:g}" if isinstance(v, float) else str(v))) for c in cols}
    cells = [[fmt[c](r[c]) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))
    return 0
