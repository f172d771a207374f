"""``locobench methods``: the registered methods, plugins included; ``--config NAME``: one method's config keys."""
from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--config", metavar="NAME",
                   help="print method NAME's config keys instead: type, default, allowed values or bounds, and "
                        "what each means (a method without a config model: its keys and defaults)")
    p.add_argument("--task", help="with --config: the defaults of this task (default: the per-task rules)")


def main(args: argparse.Namespace) -> int:
    if args.config is not None:
        return _config(args)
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


def config_rows(method: object, task: object) -> list[dict]:
    """The rows ``--config`` prints: from the method's config model, else its ``default_config(task)`` keys."""
    from algorithms.config import field_rows, show

    model = getattr(method, "config_model", None)
    if model is not None:
        return field_rows(model, task)
    from bench.cli import UsageError

    try:
        defaults = method.default_config(task)
    except (AttributeError, TypeError, KeyError, ValueError) as e:  # it may need a task: say so, with the error
        raise UsageError(f"--config={method.name!r}: default_config({'None' if task is None else task.name!r}) "
                         f"failed ({type(e).__name__}: {e}); pass --task TASK") from None
    return [{"key": k, "type": "", "default": show(v), "allowed": "", "doc": ""} for k, v in defaults.items()]


def _config(args: argparse.Namespace) -> int:
    from algorithms.registry import UnknownMethodError, get_method
    from bench.cli import UsageError

    try:
        method = get_method(args.config)
    except UnknownMethodError as e:
        raise UsageError(f"--config={args.config!r}: {e}") from None
    task = None
    if args.task is not None:
        from tasks.registry import get_task
        task = get_task(args.task)
    rows = config_rows(method, task)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    where = f" on {task.name}" if task is not None else ""
    typed = getattr(method, "config_model", None) is not None
    print(f"{method.name}: {method.description}" if method.description else method.name)
    print(f"config keys{where}" + ("" if typed else " (no config model: keys and defaults only)") + ":")
    for r in rows:
        head = f"  {r['key']}" + (f" ({r['type']})" if r["type"] else "") + f" = {r['default']}"
        print(head + (f"  [{r['allowed']}]" if r["allowed"] else ""))
        if r["doc"]:
            print(f"      {r['doc']}")
    return 0
