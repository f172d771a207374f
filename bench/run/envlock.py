"""The pinned environment: ``requirements.lock`` against what is installed.

``make install`` installs exactly the lock (``make lock`` regenerates it), so reference
results and a user's run share one environment. :func:`drift` lists every package whose
installed version differs from the lock (or that the lock pins but is missing); the
provenance of each run records it and the report's provenance page flags it.
"""
from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

LOCK = Path(__file__).resolve().parents[2] / "requirements.lock"
_PIN = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*==\s*([^\s;#]+)")


def canonical(name: str) -> str:
    """PEP 503 name normalisation (``Foo_Bar.baz`` -> ``foo-bar-baz``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path | str = LOCK) -> dict[str, str]:
    """``{canonical name: version}`` of every ``name==version`` line of a lock file."""
    pins: dict[str, str] = {}
    for line in Path(path).read_text().splitlines():
        m = _PIN.match(line)
        if m:
            pins[canonical(m.group(1))] = m.group(2)
    return pins


def installed() -> dict[str, str]:
    """``{canonical name: version}`` of every distribution importlib.metadata sees."""
    out: dict[str, str] = {}
    for dist in metadata.distributions():
        name = dist.metadata["Name"]
        if name:
            out.setdefault(canonical(name), dist.version)
    return out


def drift(path: Path | str = LOCK, have: dict[str, str] | None = None) -> list[dict[str, str | None]]:
    """Packages pinned in the lock whose installed version differs (``installed`` None: missing).

    Returns ``[]`` when the environment matches the lock, and one row
    ``{"package": "lock", "locked": None, "installed": None}`` when there is no lock file.
    """
    path = Path(path)
    if not path.exists():
        return [{"package": "lock", "locked": None, "installed": None}]
    have = installed() if have is None else {canonical(k): v for k, v in have.items()}
    return [{"package": name, "locked": version, "installed": have.get(name)}
            for name, version in sorted(read_lock(path).items()) if have.get(name) != version]
