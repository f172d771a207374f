"""Find methods by name: built-ins, entry-point plugins, and ``module:object`` paths.

Plugins register through the entry-point group ``locobench.algorithms``; the
object an entry point (or a ``module:object`` path) names may be a
:class:`~algorithms.base.Method` (kept whole, its checks included, under any
name), or a bare ``train`` function (then wrapped with no config keys: any key
is refused), or a zero-argument factory returning a ``Method``.
"""
from __future__ import annotations

import dataclasses
import importlib
from importlib import metadata
from typing import Any, Callable

from algorithms.base import Method

ENTRY_POINT_GROUP = "locobench.algorithms"

_BUILTIN: dict[str, Method] = {}
#: Built-in method modules, imported lazily on first lookup.
_BUILTIN_MODULES = ("algorithms.ea", "algorithms.ppo", "algorithms.hybrid", "algorithms.sb3")
_loaded = False


class UnknownMethodError(KeyError):
    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


def register(method: Method) -> Method:
    """Register a built-in method; duplicates are refused."""
    if method.name in _BUILTIN and _BUILTIN[method.name] is not method:
        raise ValueError(f"method {method.name!r} is already registered")
    _BUILTIN[method.name] = method
    return method


def _load_builtins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in _BUILTIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as e:  # a module not written yet must not hide the others
            if e.name != mod:
                raise


def _as_method(obj: Any, name: str) -> Method:
    """``obj`` as a Method called ``name``: a Method keeps every field (``check``, ``check_budget``,
    ``accepts_any_config``, ...) under any registered name; a bare train function gets no config keys."""
    if isinstance(obj, Method):
        return obj if obj.name == name else dataclasses.replace(obj, name=name)
    if callable(obj):
        try:
            import inspect
            n_params = len(inspect.signature(obj).parameters)
        except (TypeError, ValueError):
            n_params = 5
        if n_params == 0:
            return _as_method(obj(), name)
        return Method(name=name, train=obj, description=(obj.__doc__ or "").strip().split("\n")[0])
    raise TypeError(f"plugin {name!r}: {obj!r} is neither a Method nor a train function")


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def load_path(path: str, name: str | None = None) -> Method:
    """Load a method from a ``module:object`` path."""
    if ":" not in path:
        raise UnknownMethodError(f"method path {path!r} must look like 'package.module:object'")
    mod_name, _, attr = path.partition(":")
    obj: Any = importlib.import_module(mod_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return _as_method(obj, name or path)


def get_method(name: str) -> Method:
    """A method by registered name, entry-point name, or ``module:object`` path."""
    _load_builtins()
    if name in _BUILTIN:
        return _BUILTIN[name]
    eps = _entry_points()
    if name in eps:
        return _as_method(eps[name].load(), name)
    if ":" in name:
        return load_path(name)
    raise UnknownMethodError(
        f"unknown method {name!r}; available: {sorted(set(_BUILTIN) | set(eps))} "
        "(or a 'module:object' path to a plugin). A plugin package registers its methods under the "
        "entry-point group 'locobench.algorithms' once installed into this environment, e.g. "
        "`.venv/bin/pip install -e examples/locobench-cem` for the example 'cem'")


def list_methods() -> list[tuple[str, str, str]]:
    """(name, source, description) for every built-in and entry-point method."""
    _load_builtins()
    rows = [(m.name, "built-in", m.description) for m in _BUILTIN.values()]
    for name, ep in sorted(_entry_points().items()):
        if name in _BUILTIN:
            continue
        try:
            desc = _as_method(ep.load(), name).description
        except Exception as e:  # a broken plugin is listed, not fatal
            desc = f"(failed to load: {e})"
        rows.append((name, f"plugin {ep.value}", desc))
    return rows


MethodLike = Callable[..., Any] | Method
