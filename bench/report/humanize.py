"""Numbers for people: env steps as "2.8M", CIs and p-values to a few digits, and the long
lists of per-seed numbers that claims' reasons carry turned into short readable lists."""
from __future__ import annotations

import math
import re

#: A list of three or more numbers joined by "/", as claims print per-seed steps.
_WALL = re.compile(r"\d[\d,]*(?:\.\d+)?(?:/\d[\d,]*(?:\.\d+)?){2,}")
#: An integer of 10,000 or more written with thousands separators.
_BIG = re.compile(r"(?<![\d.])\d{1,3}(?:,\d{3})+(?![\d.,]*\d)")


def _finite(x) -> bool:
    try:
        return x is not None and math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def steps(n, digits: int = 2) -> str:
    """An env-step count: 940, 15k, 150k, 2.8M, 1.2B ("-" when unknown)."""
    if not _finite(n):
        return "-"
    n = float(n)
    for size, suffix in ((1e9, "B"), (1e6, "M"), (1e3, "k")):
        if abs(n) >= size:
            v = n / size
            return f"{v:.{digits}g}{suffix}" if v < 10 ** digits else f"{v:.0f}{suffix}"
    return f"{n:.0f}"


def seconds(s) -> str:
    """A duration: 42 s, 3.5 min, 2.1 h."""
    if not _finite(s):
        return "-"
    s = float(s)
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def num(x, digits: int = 3) -> str:
    """A value to ``digits`` significant digits, thousands separated when large ("-" when unknown)."""
    if not _finite(x):
        return "-"
    x = float(x)
    if abs(x) >= 10 ** digits:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def ci(value, low, high, digits: int = 2) -> str:
    """``0.98 [0.91, 1.00]``; the value alone without a CI; "-" without a value."""
    if not _finite(value):
        return "-"
    s = f"{float(value):.{digits}f}"
    if _finite(low) and _finite(high):
        s += f" [{float(low):.{digits}f}, {float(high):.{digits}f}]"
    return s


def pvalue(p) -> str:
    """``p = 0.007``, ``p = 4.3e-05``, ``p < 1e-10``; "" when there is none."""
    if not _finite(p):
        return ""
    p = float(p)
    if p < 1e-10:
        return "p < 1e-10"
    return f"p = {p:.2g}" if p < 0.001 else f"p = {p:.3g}"


def percent(f) -> str:
    """A fraction as a percentage to two significant digits: 0.016 -> 1.6%."""
    if not _finite(f):
        return "-"
    return f"{100 * float(f):.2g}%"


def _as_number(s: str) -> float:
    return float(s.replace(",", ""))


def text(s: str) -> str:
    """``s`` with every "a/b/c/..." list of numbers written as "a, b, c, ..." in short form and every
    integer of 10,000 or more as env steps ("1,875,000" -> "1.9M")."""
    if not s:
        return ""

    def wall(m: re.Match) -> str:
        parts = m.group(0).split("/")
        big = all(_as_number(p) >= 1000 for p in parts)
        return "(" + ", ".join(steps(_as_number(p)) if big else p for p in parts) + ")"

    s = _WALL.sub(wall, s)
    return _BIG.sub(lambda m: steps(_as_number(m.group(0))) if _as_number(m.group(0)) >= 10_000 else m.group(0), s)


def shorten(s: str, limit: int = 240) -> str:
    """``s`` cut at a clause boundary near ``limit`` characters, marked with an ellipsis."""
    if len(s) <= limit:
        return s
    cut = max(s.rfind("; ", 0, limit), s.rfind(". ", 0, limit), s.rfind(", ", 0, limit))
    return (s[:cut] if cut > limit // 2 else s[:limit].rsplit(" ", 1)[0]).rstrip(" ,;.") + " …"
