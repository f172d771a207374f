"""Typed method configs: one pydantic model per method, from which defaults, checks and docs come.

A method's config is a flat mapping of keys to plain values (numbers, strings, lists, null, and for a
composed method the mappings of its parts). A :class:`MethodConfig` subclass declares every key once:
its type, its default, its bounds (``ge``/``gt``/``le``/``lt``, ``Literal`` choices) and one line of
doc (``Field(description=...)``); keys whose default depends on the task say so with :func:`per_task`
and get their values from :meth:`MethodConfig.task_defaults`. From the model come

* :meth:`MethodConfig.defaults_for` -- the defaults for a task (``Method.default_config``);
* :meth:`MethodConfig.resolve` -- the defaults with an experiment's overrides on top, checked: an
  unknown key is refused naming the allowed keys (``KeyError``), a bad value naming the field, the
  value and the allowed values or bounds (``ValueError``), a cross-field rule by the model's own
  validators (which see the task as ``info.context["task"]``);
* :func:`field_rows` / :func:`markdown_table` -- ``locobench methods --config NAME`` and docs/METHODS.md.

:meth:`MethodConfig.resolve` returns the merged mapping as written, not the model's coerced values
(an ``lr: 1`` stays the int 1): run ids hash the resolved config, so validation must not move them.
Plugins use the same mechanism through ``Method(..., config_model=TheirConfig)``.
"""
from __future__ import annotations

import types
import typing
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal

import annotated_types as at
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
)

from algorithms.base import merge_config

__all__ = [
    "PER_TASK",
    "Bool",
    "Float",
    "Int",
    "MethodConfig",
    "field_rows",
    "markdown_table",
    "methods_markdown",
    "per_task",
    "show",
]

#: ``json_schema_extra`` key of a field whose default depends on the task (the note says how).
PER_TASK = "per_task"


def _plain_scalar(v: Any) -> Any:
    """numpy scalars as Python ones (a config built in code may carry them); anything else unchanged."""
    item = getattr(v, "item", None)
    if item is not None and type(v).__module__ == "numpy" and getattr(v, "shape", None) == ():
        return item()
    return v


#: An integer (not a bool, not a float such as 2.0: a count written as 2.0 is a mistake in a config).
Int = Annotated[int, BeforeValidator(_plain_scalar), Strict()]
#: A real number (an int is accepted; a bool or a string such as YAML's "1e-4" is refused).
Float = Annotated[float, BeforeValidator(_plain_scalar), Strict()]
#: true or false (not 0/1).
Bool = Annotated[bool, Strict()]


def per_task(note: str, default: Any = None, **kw: Any) -> Any:
    """A field whose default comes from :meth:`MethodConfig.task_defaults`; ``note`` says how (docs)."""
    return Field(default, json_schema_extra={PER_TASK: note}, **kw)


class MethodConfig(BaseModel):
    """Base of a method's config model: fields in the order of the resolved mapping."""

    model_config = ConfigDict(extra="forbid")

    #: The method's name in messages ("ppo: config 'lr'=...").
    method_name: ClassVar[str] = "method"

    @classmethod
    def task_defaults(cls, task: Any) -> dict:
        """The values of the :func:`per_task` fields for ``task`` (override in a model that has any)."""
        return {}

    @classmethod
    def defaults_for(cls, task: Any) -> dict:
        """Every key's default for ``task`` (a fresh mapping; lists copied)."""
        out = {name: _copy(f.get_default(call_default_factory=True)) for name, f in cls.model_fields.items()}
        per = cls.task_defaults(task)
        unknown = set(per) - set(out)
        if unknown:
            raise TypeError(f"{cls.__name__}.task_defaults returned keys that are not fields: {sorted(unknown)}")
        out.update(per)
        return out

    @classmethod
    def finish(cls, task: Any, cfg: dict) -> dict:
        """Hook after validation: checks that need the task's objects (raise ``TaskNotSupported``) and
        composed parts (the hybrid resolves its ``ea`` and ``ppo`` configs here). Returns the config."""
        return cfg

    @classmethod
    def resolve(cls, task: Any, overrides: Mapping[str, Any] | None, label: str | None = None) -> dict:
        """The defaults for ``task`` with ``overrides`` on top, checked; the merged mapping as written."""
        label = label or cls.method_name
        cfg = merge_config(label, cls.defaults_for(task), overrides)
        try:
            cls.model_validate(cfg, context={"task": task})
        except ValidationError as e:
            raise ValueError("; ".join(problems(cls, e, label, cfg))) from None
        return cls.finish(task, cfg)


def _copy(v: Any) -> Any:
    if isinstance(v, list):
        return [_copy(x) for x in v]
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    return v


# -- describing a field: its type, bounds and choices ------------------------------------------------

def _strip(tp: Any) -> tuple[Any, list]:
    """``tp`` without ``Annotated`` wrappers, and the wrappers' metadata (a ``Field(...)``'s included)."""
    meta: list = []
    while typing.get_origin(tp) is Annotated:
        tp, *m = typing.get_args(tp)
        for x in m:
            meta.extend([x, *getattr(x, "metadata", [])])
    return tp, meta


def _union_args(tp: Any) -> tuple[list, bool]:
    """The non-None members of ``tp`` (a union or a single type) and whether None is allowed."""
    origin = typing.get_origin(tp)
    args = list(typing.get_args(tp)) if origin is typing.Union or origin is types.UnionType else [tp]
    return [a for a in args if a is not type(None)], type(None) in args


def choices(tp: Any) -> list | None:
    """The values of a field type that is a ``Literal`` (or null or one); None for any other type."""
    args, _ = _union_args(_strip(tp)[0])
    inner = [_strip(a)[0] for a in args]
    if not inner or any(typing.get_origin(a) is not Literal for a in inner):
        return None
    return [v for a in inner for v in typing.get_args(a)]


def _items(tp: Any) -> list:
    """The item types of a list or tuple type."""
    return [a for a in typing.get_args(tp) if a is not Ellipsis]


def type_name(tp: Any) -> str:
    """A short reader's name of a field type: ``integer``, ``null or number``, ``list of integers``, ``2 numbers``."""
    if choices(tp) is not None:
        return "choice"
    args, nullable = _union_args(_strip(tp)[0])
    return " or ".join((["null"] if nullable else []) + [_one_type_name(_strip(a)[0]) for a in args])


def _one_type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:  # one member of a union with other types
        return " or ".join(repr(v) for v in typing.get_args(tp))
    if origin in (list, tuple):
        items = _items(tp)
        what = _one_type_name(_strip(items[0])[0]) if items else "value"
        return f"{len(items)} {what}s" if origin is tuple and len(items) > 1 else f"list of {what}s"
    if origin in (dict, Mapping) or tp in (dict, Mapping):
        return "mapping"
    return {bool: "boolean", int: "integer", float: "number", str: "string"}.get(tp, getattr(tp, "__name__", str(tp)))


_BOUNDS = ((at.Ge, "ge", ">="), (at.Gt, "gt", ">"), (at.Le, "le", "<="), (at.Lt, "lt", "<"))


def _bound_texts(meta: list) -> list[str]:
    """Numeric bounds among ``meta`` as text (``['>= 0', '< 1']``)."""
    return [f"{sym} {getattr(m, attr)}" for m in meta for cls, attr, sym in _BOUNDS if isinstance(m, cls)]


def bounds(field: Any) -> str:
    """The field's bounds as text: numeric, length, per item (``'> 0 and < 1'``, ``'at least 2 items, each >= 1'``)."""
    args, _ = _union_args(_strip(field.annotation)[0])
    meta = list(field.metadata) + _strip(field.annotation)[1] + [m for a in args for m in _strip(a)[1]]
    parts = [" and ".join(_bound_texts(meta))]
    parts += [f"at least {m.min_length} items" for m in meta if isinstance(m, at.MinLen)]
    parts += [f"at most {m.max_length} items" for m in meta if isinstance(m, at.MaxLen)]
    items = [i for a in args if typing.get_origin(a) in (list, tuple) for i in _items(a)]
    each = sorted({b for i in items for b in _bound_texts(_strip(i)[1])}, key=lambda b: b[0] != ">")
    parts.append("each " + " and ".join(each) if each else "")
    return ", ".join(p for p in parts if p)


def allowed_text(field: Any) -> str:
    """What a field allows, for messages: ``one of ['mc', 'gae']``, ``null or an integer >= 1``, ..."""
    lits = choices(field.annotation)
    if lits is not None:
        _, nullable = _union_args(_strip(field.annotation)[0])
        return f"one of {lits + [None] if nullable else lits}"
    args, nullable = _union_args(_strip(field.annotation)[0])
    names = [_one_type_name(_strip(a)[0]) for a in args]
    what = " or ".join(n if n[0] in "0123456789'" else ("an " if n[0] in "aeiou" else "a ") + n for n in names)
    b = bounds(field).replace("at least", "with at least", 1)
    return ("null or " if nullable else "") + what + (" " + b if b else "")


def problems(model: type[MethodConfig], err: ValidationError, label: str, cfg: Mapping[str, Any]) -> list[str]:
    """One line per bad field of ``cfg``: ``label: config 'key'=value ...`` naming the allowed values or
    bounds (the whole value: an error inside a list names the list)."""
    seen, out = set(), []
    for e in err.errors():
        key = e["loc"][0] if e["loc"] else None
        field = model.model_fields.get(key) if isinstance(key, str) else None
        if field is None:  # a model validator's cross-field rule: its own message
            text = f"{label}: {e['msg'].removeprefix('Value error, ')}"
        else:
            value = cfg.get(key, e["input"])
            lits = choices(field.annotation)
            if lits is not None and e["type"] == "literal_error":
                text = f"{label}: config {key!r}={value!r} is not allowed; allowed values: {lits}"
            else:
                text = f"{label}: config {key!r}={value!r} must be {allowed_text(field)}"
        if text not in seen:
            seen.add(text)
            out.append(text)
    return out


# -- docs: field rows, markdown tables --------------------------------------------------------------

def show(v: Any) -> str:
    """A value as a config file writes it (null, true, quoted strings)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, str) else str(v)


def field_rows(model: type[MethodConfig], task: Any = None) -> list[dict]:
    """One row per field: ``key``, ``type``, ``default`` (for ``task``, or the per-task note), ``allowed``, ``doc``."""
    task_vals = model.defaults_for(task) if task is not None else {}
    rows = []
    for name, f in model.model_fields.items():
        note = (f.json_schema_extra or {}).get(PER_TASK) if isinstance(f.json_schema_extra, dict) else None
        if task is not None:
            default = show(task_vals[name])
        elif note:
            default = f"per task: {note}"
        else:
            default = show(f.get_default(call_default_factory=True))
        lits = choices(f.annotation)
        allowed = ", ".join(show(v) for v in lits) if lits is not None else bounds(f)
        rows.append({"key": name, "type": type_name(f.annotation), "default": default,
                     "allowed": allowed, "doc": f.description or ""})
    return rows


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_table(model: type[MethodConfig], task: Any = None) -> str:
    """The model's fields as a markdown table (key, type, default, allowed, description)."""
    lines = ["| key | type | default | allowed | description |", "|---|---|---|---|---|"]
    for r in field_rows(model, task):
        lines.append("| " + " | ".join(_cell(r[k]) for k in ("key", "type", "default", "allowed", "doc")) + " |")
    return "\n".join(lines) + "\n"


#: The built-in methods documented in docs/METHODS.md, in its order.
DOCUMENTED = ("ppo", "ea", "hybrid", "sb3_ppo", "sb3_sac", "sb3_td3")

_METHODS_HEADER = """# Method configs

Every key an experiment's `config:` may set, per built-in method: its type, its default, what it
allows and what it means. A key not listed is refused before any compute, and so is a value outside
what the table allows (the message names the key, the value and the allowed values).
`locobench methods --config NAME [--task TASK]` prints the same, with the defaults of one task.

Generated from the config models (`algorithms/*_config.py`) by `algorithms.config.methods_markdown()`;
regenerate with `make methods-doc` (tests/test_config.py checks that this file is up to date).
"""


def methods_markdown() -> str:
    """docs/METHODS.md: one section per built-in method with its config table."""
    from algorithms.registry import get_method

    parts = [_METHODS_HEADER]
    for name in DOCUMENTED:
        m = get_method(name)
        parts.append(f"\n## `{name}`\n\n{m.description}.\n\n{markdown_table(m.config_model)}")
    return "".join(parts)


if __name__ == "__main__":  # python -m algorithms.config > docs/METHODS.md
    print(methods_markdown(), end="")
