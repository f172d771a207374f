"""Typed method configs (algorithms/config.py and the per-method models).

The resolved configs must equal the hand-written checks' (tests/config_expected.json, recorded before the
models), type for type, because run ids hash them; every bound and choice of every model is refused with
a message naming the field, the value and the bound; docs/METHODS.md is what the models generate.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import Field

from algorithms import config as C
from algorithms.base import Method, TaskNotSupported
from algorithms.registry import get_method
from tasks.registry import get_task

ROOT = Path(__file__).resolve().parents[1]
EXPECTED = json.loads((ROOT / "tests" / "config_expected.json").read_text())
BUILTIN = ("ppo", "ea", "hybrid", "sb3_ppo", "sb3_sac", "sb3_td3")
TASKS = ("thesis/double_pendulum", "thesis/walker2d", "thesis/quadruped", "thesis/humanoid", "gym/Walker2d-v5")
PENDULUM = get_task("thesis/double_pendulum")
#: Overrides recorded per method in tests/config_expected.json (defaults, a choice, numbers written as ints).
OVERRIDES = {"ppo": [{}, {"policy": "rnn", "sigma_mode": "param"}, {"lr": 1, "n_envs": 4, "adam_betas": [0.9, 0.99]}],
             "ea": [{}, {"policy": "rnn"}, {"population": 16, "sigma": 2}],
             "hybrid": [{}, {"candidate_budget": "each", "ea_fraction": 0.6},
                        {"ea": {"population": 16}, "ppo": {"lr": 1e-3}}],
             "sb3_ppo": [{}], "sb3_sac": [{}, {"learning_starts": 1000}], "sb3_td3": [{}]}


def _resolved(method: str, task: str, overrides: dict) -> dict:
    try:
        return get_method(method).resolve_config(get_task(task), copy.deepcopy(overrides))
    except TaskNotSupported:
        return {"__error__": "TaskNotSupported"}


def _shipped_run_ids() -> dict[str, list]:
    """``experiment/profile`` -> its expanded RunSpecs, for the shipped experiments."""
    from bench.run import runner

    return {f"{e}/{p}": runner.expand(e, p) for e, p in
            (("thesis", "smoke"), ("thesis", "quick"), ("thesis", "thesis"), ("smoke", "smoke"))}


def snapshot() -> dict:
    """How tests/config_expected.json was made (with the code of the commit it names; never rerun it to
    update the file: it records the hand-written checks the models replaced)."""
    configs = [{"method": m, "task": t, "overrides": ov, "resolved": _resolved(m, t, ov)}
               for m in BUILTIN for t in TASKS for ov in OVERRIDES[m]]
    digests = {k: hashlib.sha256(",".join(s.run_id for s in specs).encode()).hexdigest()
               for k, specs in _shipped_run_ids().items()}
    return {"configs": configs, "run_id_digests": digests}


def _same(a: Any, b: Any, path: str = "") -> str | None:
    """Where ``a`` and ``b`` differ in value or type (1 is not 1.0, a tuple is not a list), else None."""
    if type(a) is not type(b):
        return f"{path}: {a!r} ({type(a).__name__}) != {b!r} ({type(b).__name__})"
    if isinstance(a, dict):
        if list(a) != list(b) and set(a) != set(b):
            return f"{path}: keys differ by {sorted(set(a) ^ set(b))}"
        return next((r for k in a if (r := _same(a[k], b[k], f"{path}.{k}"))), None)
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} != {len(b)} items"
        return next((r for i, (x, y) in enumerate(zip(a, b)) if (r := _same(x, y, f"{path}[{i}]"))), None)
    return None if a == b else f"{path}: {a!r} != {b!r}"


def _with_backward(method: str, cfg: dict) -> dict:
    """The recorded config plus the key added since: PPO's ``backward`` (default 'auto'), also in the hybrid's."""
    if "__error__" in cfg:
        return cfg
    if method == "ppo":
        return {**cfg, "backward": "auto"}
    if method == "hybrid":
        return {**cfg, "ppo": {**cfg["ppo"], "backward": "auto"}}
    return cfg


def _without_backward(method: str, cfg: dict) -> dict:
    if method == "ppo":
        return {k: v for k, v in cfg.items() if k != "backward"}
    if method == "hybrid":
        return {**cfg, "ppo": {k: v for k, v in cfg["ppo"].items() if k != "backward"}}
    return cfg


@pytest.mark.parametrize("case", EXPECTED["configs"], ids=lambda c: f"{c['method']}-{c['task']}-{c['overrides']}")
def test_resolved_config_equals_the_hand_written_checks(case):
    got = _resolved(case["method"], case["task"], case["overrides"])
    assert _same(got, _with_backward(case["method"], case["resolved"])) is None


def test_module_functions_are_the_models():
    from algorithms import ea, hybrid, ppo, sb3

    walker = get_task("thesis/walker2d")
    assert ppo.default_config(walker) == get_method("ppo").default_config(walker) == ppo.resolve_config(walker, {})
    assert ea.default_config() == ea.resolve_config(None, {}) == get_method("ea").default_config(walker)
    assert hybrid.resolve_config(walker, {}) == get_method("hybrid").resolve_config(walker, {})
    assert set(ppo.CONFIG_DOC) == set(ppo.default_config(walker)) and all(ppo.CONFIG_DOC.values())
    assert set(hybrid.CONFIG_DOC) == set(hybrid.default_config(walker)) and all(hybrid.CONFIG_DOC.values())
    assert set(sb3.CONFIG_DOC) == {k for m in ("sb3_ppo", "sb3_sac", "sb3_td3")
                                   for k in get_method(m).default_config(walker)}


def test_shipped_run_ids_unchanged_but_for_backward():
    """Every shipped run's id, recomputed from its resolved config without PPO's new ``backward`` key, is the
    id recorded before the models (so the models changed nothing else a run id hashes)."""
    from bench.run import runner

    for key, specs in _shipped_run_ids().items():
        ids = [runner.run_id(s.task, s.method, s.label, _without_backward(s.method, s.config), s.seed, s.budget,
                             s.versions) for s in specs]
        assert hashlib.sha256(",".join(ids).encode()).hexdigest() == EXPECTED["run_id_digests"][key], key


@pytest.mark.xfail("run_id_config" not in {f.name for f in dataclasses.fields(Method)}, strict=True,
                   reason="PPO's new key 'backward' is in the resolved config; Method.run_id_config (issue 24, "
                          "PPO's learner) keeps it out of the run ids")
def test_shipped_run_ids_unchanged():
    for key, specs in _shipped_run_ids().items():
        digest = hashlib.sha256(",".join(s.run_id for s in specs).encode()).hexdigest()
        assert digest == EXPECTED["run_id_digests"][key], key


# -- every bound and choice is refused, naming the field and the bound -----------------------------------

def _models() -> list[type[C.MethodConfig]]:
    return [get_method(m).config_model for m in BUILTIN]


def _bad_scalar(meta: list, is_int: bool) -> list[tuple[Any, str]]:
    """Values just outside each numeric bound in ``meta``, with the bound's text."""
    step = 1 if is_int else 0.5
    out = []
    for m in meta:
        for cls, attr, sym, bad in ((C.at.Ge, "ge", ">=", lambda x: x - step), (C.at.Gt, "gt", ">", lambda x: x),
                                    (C.at.Le, "le", "<=", lambda x: x + step), (C.at.Lt, "lt", "<", lambda x: x)):
            if isinstance(m, cls):
                x = getattr(m, attr)
                out.append((int(bad(x)) if is_int else float(bad(x)), f"{sym} {x}"))
    return out


def _violations(model: type[C.MethodConfig], name: str, default: Any) -> list[tuple[Any, str]]:
    """(bad value, text the message must contain) for every bound and choice of field ``name``."""
    f = model.model_fields[name]
    lits = C.choices(f.annotation)
    if lits is not None:
        return [("no-such-choice", f"allowed values: {lits}")]
    args, _ = C._union_args(C._strip(f.annotation)[0])
    out: list[tuple[Any, str]] = []
    for a in args:
        base, meta = C._strip(a)
        meta = meta + list(f.metadata)
        if base in (int, float):
            out += _bad_scalar(meta, base is int)
            out.append((True, f"must be {C.allowed_text(f)}"))  # a bool is not a number
        elif base is bool:
            out.append((1, "boolean"))
        elif typing.get_origin(base) in (list, tuple):
            item_base, item_meta = C._strip(C._items(base)[0])
            for bad, text in _bad_scalar(item_meta, item_base is int):
                out.append(([bad, *default[1:]], text))
            out += [([default[0]], f"at least {m.min_length} items") for m in meta if isinstance(m, C.at.MinLen)]
        elif typing.get_origin(base) is dict:
            out.append(([], "must be a mapping"))
    return out


def _cases():
    for model in _models():
        defaults = model.defaults_for(PENDULUM)
        for name in model.model_fields:
            for bad, text in _violations(model, name, defaults[name]):
                yield pytest.param(model, name, bad, text, id=f"{model.method_name}.{name}={bad!r}")


@pytest.mark.parametrize("model, name, bad, text", list(_cases()))
def test_every_bound_is_refused_naming_field_value_and_bound(model, name, bad, text):
    with pytest.raises(ValueError) as e:
        model.resolve(PENDULUM, {name: bad})
    msg = str(e.value)
    assert f"config {name!r}={bad!r}" in msg and text in msg, msg


def test_every_numeric_field_has_a_bound_case():
    """The generated cases cover each bounded field (a field whose bounds the generator missed fails here)."""
    covered = {(m.method_name, n) for m, n, _, _ in (p.values for p in _cases())}
    for model in _models():
        for name, f in model.model_fields.items():
            if C.bounds(f) or C.choices(f.annotation) is not None:
                assert (model.method_name, name) in covered


def test_unknown_key_is_refused_naming_every_allowed_key():
    for name in BUILTIN:
        with pytest.raises(KeyError) as e:
            get_method(name).resolve_config(PENDULUM, {"no_such_key": 1})
        msg = str(e.value)
        assert "no_such_key" in msg and "allowed keys" in msg
        assert all(repr(k) in msg for k in get_method(name).config_model.model_fields)


@pytest.mark.parametrize("method, bad, text", [
    ("ppo", {"sigma_min": 1.0, "sigma_max": 0.5}, "'sigma_min'=1.0 must be < 'sigma_max'=0.5"),
    ("ppo", {"sigma_mode": "network", "sigma_start": 2.0}, "'sigma_start'=2.0 must lie in (sigma_min, sigma_max)"),
    ("ppo", {"layers": [6, 8, 2]}, "must start with obs_dim=6 and end with act_dim=1"),
    ("ea", {"population": 200, "extinction_size": 100}, "'population'=200 exceeds 'extinction_size'=100"),
    ("hybrid", {"ppo": {"policy": "rnn"}}, "'ppo.policy'='rnn' differs from the hybrid's 'policy'='ffnn'"),
    ("hybrid", {"ppo": {"sigma_mode": "network"}}, "'ppo.sigma_mode'='network' is not allowed for the hybrid"),
    ("hybrid", {"ea": {"population": 1}}, "ea: config 'population'=1 must be an integer >= 2"),
    ("hybrid", {"ppo": {"backward": "numpy"}},
     "'backward'='numpy' is not allowed; allowed values: ['auto', 'autograd', 'manual']"),
])
def test_cross_field_rules(method, bad, text):
    with pytest.raises(ValueError) as e:
        get_method(method).resolve_config(PENDULUM, bad)
    assert text in str(e.value), str(e.value)


def test_backward_key():
    ppo = get_method("ppo")
    assert ppo.resolve_config(PENDULUM, {})["backward"] == "auto"
    for v in ("auto", "autograd", "manual"):
        assert ppo.resolve_config(PENDULUM, {"backward": v})["backward"] == v
    with pytest.raises(ValueError, match=r"'backward'='numpy' is not allowed; allowed values: \['auto', 'autograd', "
                                         r"'manual'\]"):
        ppo.resolve_config(PENDULUM, {"backward": "numpy"})


def test_values_stay_as_written():
    """Validation does not coerce: an int stays an int (run ids hash what the experiment wrote), numpy ints pass."""
    cfg = get_method("ppo").resolve_config(PENDULUM, {"lr": 1, "minibatch": np.int64(32)})
    assert type(cfg["lr"]) is int and cfg["minibatch"] == 32
    with pytest.raises(ValueError, match="'minibatch'=32.0 must be an integer >= 1"):
        get_method("ppo").resolve_config(PENDULUM, {"minibatch": 32.0})
    with pytest.raises(ValueError, match="'lr'='1e-4' must be a number >= 0"):  # YAML 1.1 reads 1e-4 as a string
        get_method("ppo").resolve_config(PENDULUM, {"lr": "1e-4"})


def test_ea_refuses_a_task_without_a_body():
    with pytest.raises(TaskNotSupported, match="has no Body"):
        get_method("ea").resolve_config(get_task("gym/Walker2d-v5"), {})
    with pytest.raises(TaskNotSupported):
        get_method("hybrid").resolve_config(get_task("gym/Walker2d-v5"), {})


# -- plugins ------------------------------------------------------------------------------------------

class StepConfig(C.MethodConfig):
    """A plugin's typed config."""

    method_name = "stepper"
    step: C.Float = Field(0.1, gt=0, description="step size")
    width: C.Int = C.per_task("the task's act_dim", 1, ge=1, description="actions per step")

    @classmethod
    def task_defaults(cls, task):
        return {"width": int(task.act_dim)}


def _train(task, budget, seed, config, log):
    raise AssertionError("not called")


TYPED = Method(name="stepper", train=_train, config_model=StepConfig, description="typed plugin")


def test_plugin_config_model_gives_defaults_checks_and_docs(capsys):
    from algorithms.registry import load_path
    from bench.cli import main

    walker = get_task("thesis/walker2d")
    assert TYPED.default_config(walker) == {"step": 0.1, "width": 6}
    assert TYPED.resolve_config(walker, {"step": 0.5}) == {"step": 0.5, "width": 6}
    with pytest.raises(ValueError, match=r"method 'stepper': config 'step'=0 must be a number > 0"):
        TYPED.resolve_config(walker, {"step": 0})
    with pytest.raises(KeyError, match=r"unknown config key 'stepp'; allowed keys: \['step', 'width'\]"):
        TYPED.resolve_config(walker, {"stepp": 1})
    renamed = load_path("tests.test_config:TYPED", name="other")  # registered under another name: same model
    assert renamed.config_model.__qualname__ == "StepConfig"
    assert renamed.default_config(walker) == {"step": 0.1, "width": 6}
    assert main(["methods", "--config", "tests.test_config:TYPED"]) == 0
    out = capsys.readouterr().out
    assert "step (number) = 0.1  [> 0]" in out and "width (integer) = per task: the task's act_dim  [>= 1]" in out
    assert "actions per step" in out


def test_plain_dict_plugin_is_listed_with_keys_and_defaults(capsys):
    from bench.cli import main

    assert main(["methods", "--config", "tests.test_contract:PLUGIN"]) == 0
    out = capsys.readouterr().out
    assert "no config model" in out and "step = 0.1" in out


# -- CLI and docs --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", BUILTIN)
def test_methods_config_prints_every_field(name, capsys):
    from bench.cli import main

    assert main(["methods", "--config", name]) == 0
    out = capsys.readouterr().out
    model = get_method(name).config_model
    for key, f in model.model_fields.items():
        assert f"  {key} (" in out and f.description in out, key


def test_methods_config_with_a_task_prints_its_defaults(capsys):
    from bench.cli import main

    assert main(["methods", "--config", "ppo", "--task", "thesis/walker2d", "--json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["layers"]["default"] == "[21, 64, 32, 32, 6]" and rows["lr"]["default"] == "5e-05"
    assert rows["backward"]["allowed"] == "'auto', 'autograd', 'manual'"
    assert main(["methods", "--config", "ppo"]) == 0
    assert "layers (list of integers) = per task: appendix B layers" in capsys.readouterr().out
    assert main(["methods", "--config", "no_such_method"]) == 2
    assert "unknown method 'no_such_method'" in capsys.readouterr().err
    assert main(["methods"]) == 0  # the list, unchanged
    assert capsys.readouterr().out.splitlines()[0].split() == ["method", "source", "description"]


@pytest.mark.parametrize("name", BUILTIN)
def test_markdown_table_has_one_row_per_field(name):
    model = get_method(name).config_model
    rows = C.markdown_table(model).strip().splitlines()[2:]
    assert [r.split(" | ")[0].removeprefix("| ") for r in rows] == list(model.model_fields)


def test_methods_doc_is_generated_from_the_models():
    """docs/METHODS.md is exactly what the models generate; regenerate with `make methods-doc`."""
    assert (ROOT / "docs" / "METHODS.md").read_text() == C.methods_markdown()
