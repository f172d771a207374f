"""A deterministic 1/N of an experiment's runs, for batch schedulers and separate machines.

``locobench run EXP --profile P --shard I/N`` runs shard ``I`` of ``N`` (1-based: ``1/4`` ..
``4/4``), so a Slurm array job (``--array=1-N`` and ``--shard $SLURM_ARRAY_TASK_ID/N``) or N
machines split a matrix without Ray; ``locobench merge`` then gathers their results folders.

The split depends only on the expanded runs and the committed rate table: runs are
weighted by their expected seconds (env-step budget / the table's rate for the cell; the
budget itself where the table has no rate) and dealt longest first to the least loaded
shard (the LPT rule, ties broken by run id), so the N shards are disjoint, cover the matrix
and finish at about the same time -- when every shard is started from the same commit with the
same rate table (``bench/experiments/rates.json``, which ``locobench perf rates`` rewrites). Each
shard prints a digest of the whole split (:func:`assignment_digest`): equal digests on every shard
mean one split.
"""
from __future__ import annotations

import heapq
import re
from collections.abc import Sequence
from typing import Any

_SHARD = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


class ShardError(ValueError):
    """A ``--shard`` value that is not ``I/N`` with 1 <= I <= N."""


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)``, 1 <= I <= N; anything else raises :class:`ShardError` naming the rule."""
    m = _SHARD.match(str(text))
    if m is None:
        raise ShardError(f"--shard {text!r} is not I/N (e.g. 1/4: the first of four shards)")
    i, n = int(m.group(1)), int(m.group(2))
    if n < 1 or not 1 <= i <= n:
        raise ShardError(f"--shard {text!r}: I must lie in 1..N and N >= 1 (got I={i}, N={n})")
    return i, n


def expected_seconds(specs: Sequence[Any], table: Any | None) -> dict[str, float]:
    """Per run id, the weight the split balances: budget / rate where ``table`` has a rate for the
    cell, else the env-step budget itself scaled by the slowest known rate (so unknown cells are
    weighted as the slowest measured kind rather than as free)."""
    rates = {}
    for s in specs:
        r = None if table is None else table.rate(s.task, s.label, s.method)
        rates[s.run_id] = r if r and r > 0 else None
    known = [r for r in rates.values() if r]
    fallback = min(known) if known else 1.0
    return {s.run_id: int(s.budget["env_steps"]) / (rates[s.run_id] or fallback) for s in specs}


def assign(specs: Sequence[Any], n: int, table: Any | None = None) -> dict[str, int]:
    """Run id -> shard (1..n): longest expected first to the least loaded shard (ties: lower shard)."""
    if n < 1:
        raise ShardError(f"N={n} shards: N must be >= 1")
    weight = expected_seconds(specs, table)
    order = sorted(weight, key=lambda rid: (-weight[rid], rid))
    heap = [(0.0, k) for k in range(1, n + 1)]
    out: dict[str, int] = {}
    for rid in order:
        load, k = heapq.heappop(heap)
        out[rid] = k
        heapq.heappush(heap, (load + weight[rid], k))
    return out


def select_shard(specs: Sequence[Any], index: int, n: int, table: Any | None = None) -> list[Any]:
    """The runs of shard ``index`` of ``n``, in the order of ``specs``."""
    if not 1 <= index <= n:
        raise ShardError(f"shard {index}/{n}: I must lie in 1..N")
    where = assign(specs, n, table)
    return [s for s in specs if where[s.run_id] == index]


def shard_loads(specs: Sequence[Any], n: int, table: Any | None = None) -> list[float]:
    """Expected seconds per shard (1..n), for the plan line a shard prints."""
    weight, where = expected_seconds(specs, table), assign(specs, n, table)
    loads = [0.0] * n
    for rid, k in where.items():
        loads[k - 1] += weight[rid]
    return loads


def assignment_digest(specs: Sequence[Any], n: int, table: Any | None = None) -> str:
    """12 hex digits naming the whole split of ``specs`` into ``n`` shards (every shard prints it)."""
    import hashlib

    where = assign(specs, n, table)
    return hashlib.sha256(repr(sorted(where.items())).encode()).hexdigest()[:12]
