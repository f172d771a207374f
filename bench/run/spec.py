"""Experiment files: pydantic models, loading, and up-front validation.

An experiment is a YAML file (``bench/experiments/<name>.yaml``) naming tasks,
methods (with config overrides), seeds and per-profile budgets. Everything is
checked before any run starts -- unknown keys, task and method names, config
keys, types, budgets, duplicates -- and every problem is reported at once in an
:class:`ExperimentError` whose lines name the field, its value and what is allowed.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

EXPERIMENTS_DIR = Path(__file__).resolve().parents[1] / "experiments"
PROFILES = ("smoke", "quick", "thesis")
#: Training seeds must keep the evaluation seeds EVAL_SEED_BASE + 1000*seed + i below 2**31.
MAX_SEED = 1_000_000

PosInt = Annotated[int, Field(strict=True, gt=0)]
PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1)]


class ExperimentError(ValueError):
    """An invalid experiment file; ``problems`` lists one message per bad field."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source, self.problems = source, list(problems)
        super().__init__(f"invalid experiment {source}:\n" + "\n".join(f"  - {p}" for p in self.problems))


class _Strict(BaseModel):
    """Rejects unknown keys with a message listing the allowed ones."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            allowed = sorted(cls.model_fields)
            unknown = [k for k in data if k not in cls.model_fields]
            if unknown:
                raise ValueError(f"unknown key(s) {unknown}; allowed keys: {allowed}")
        return data


def _seeds_shape(v: Any) -> Any:
    """Seeds are a positive count or a list of integers; one clear message otherwise."""
    ok = (isinstance(v, int) and not isinstance(v, bool) and v > 0) or (
        isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) for x in v))
    if v is not None and not ok:
        raise ValueError("must be a positive integer (a count: seeds 0..n-1) or a non-empty list of integers")
    return v


class BudgetModel(_Strict):
    """A run budget (see :class:`algorithms.base.Budget`)."""

    env_steps: PosInt
    wall_s: PosFloat | None = None
    eval_every: PosInt = 10_000
    eval_episodes: PosInt = 5


#: ``env_steps: appendix_b`` in a profile: each thesis task's budget from appendix B
#: (:func:`algorithms.ppo.appendix_b_budget`, the one place that holds those numbers).
APPENDIX_B = "appendix_b"


class BudgetOverride(_Strict):
    """Per-task fields merged onto the profile's default budget.

    ``env_steps`` may be ``appendix_b`` (the task's thesis budget); ``eval_points`` sets
    ``eval_every`` to ``env_steps // eval_points`` once ``env_steps`` is known.
    """

    env_steps: PosInt | Literal["appendix_b"] | None = None
    wall_s: PosFloat | None = None
    eval_every: PosInt | None = None
    eval_points: PosInt | None = None
    eval_episodes: PosInt | None = None
    checkpoint_every: PosInt | None = None


class ProfileBudget(_Strict):
    """A profile's default budget: :class:`BudgetModel` plus ``appendix_b`` and ``eval_points``."""

    env_steps: PosInt | Literal["appendix_b"]
    wall_s: PosFloat | None = None
    eval_every: PosInt = 10_000
    eval_points: PosInt | None = None
    eval_episodes: PosInt = 5
    #: env steps between mid-run checkpoints of methods that opt in (null: about ten minutes of work at
    #: the committed rates, bench.run.runner.checkpoint_every); not part of the run's budget or id
    checkpoint_every: PosInt | None = None


class CellOverride(BudgetOverride):
    """One block of cells (a task and some method labels) with its own budget and seed count.

    Applied last: its budget fields replace the cell's resolved budget (``method_scale`` does not apply
    to them), and ``seeds`` replaces the profile's seed count for these cells only. A profile spends
    its time where a claim can be decided this way (e.g. 10 seeds and a learning-curve budget for the
    two double-pendulum rows, fewer seeds and short budgets elsewhere).
    """

    task: Name
    methods: Annotated[list[Name], Field(min_length=1)]
    seeds: Annotated[list[Annotated[int, Field(strict=True)]], Field(min_length=1)] | PosInt | None = None
    #: why these cells differ from the profile (kept in the experiment file for its readers)
    why: str = ""

    _check_seeds = field_validator("seeds", mode="before")(_seeds_shape)


class ProfileModel(_Strict):
    """Budgets of one profile, and optionally a subset of the matrix it runs."""

    budget: ProfileBudget
    #: task -> fields overriding ``budget`` for that task
    task_budgets: dict[str, BudgetOverride] = {}
    #: label -> factor on ``env_steps``, ``eval_every`` and ``wall_s`` for that method row
    method_scale: dict[str, PosFloat] = {}
    #: restrict this profile to these tasks / labels / seeds (default: all)
    tasks: list[Name] | None = None
    methods: list[Name] | None = None
    seeds: list[Annotated[int, Field(strict=True)]] | PosInt | None = None
    #: per-(task, labels) budgets and seed counts, applied after everything above
    cells: list[CellOverride] = []

    _check_seeds = field_validator("seeds", mode="before")(_seeds_shape)

    def cell(self, task: str, label: str) -> CellOverride | None:
        """The override block covering (task, label), if any (validation forbids two)."""
        return next((c for c in self.cells if c.task == task and label in c.methods), None)


class MethodEntry(_Strict):
    """One leaderboard row: a method (registry name or ``module:object``) with overrides."""

    method: Name
    label: Name | None = None
    config: dict[str, Any] = {}
    tasks: list[Name] | None = None

    @property
    def row(self) -> str:
        return self.label or self.method


class Experiment(_Strict):
    """A whole experiment file."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
    description: str = ""
    tasks: Annotated[list[Name], Field(min_length=1)]
    methods: Annotated[list[MethodEntry], Field(min_length=1)]
    seeds: Annotated[list[Annotated[int, Field(strict=True)]], Field(min_length=1)] | PosInt
    profiles: dict[Literal["smoke", "quick", "thesis"], ProfileModel]

    _check_seeds = field_validator("seeds", mode="before")(_seeds_shape)

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)

    def profile(self, name: str) -> ProfileModel:
        if name not in self.profiles:
            raise ExperimentError(f"{self.name!r}", [
                f"profile={name!r} is not defined; defined profiles: {sorted(self.profiles)}"])
        return self.profiles[name]


# -- loading -------------------------------------------------------------------
def find_experiment(name_or_path: str | Path) -> Path:
    """A path to an experiment file, or the name of one in ``bench/experiments/``."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    for cand in (EXPERIMENTS_DIR / f"{name_or_path}.yaml", EXPERIMENTS_DIR / f"{name_or_path}.yml"):
        if cand.is_file():
            return cand
    known = sorted(q.stem for q in EXPERIMENTS_DIR.glob("*.y*ml"))
    raise ExperimentError(repr(str(name_or_path)), [
        f"experiment={str(name_or_path)!r} is neither a file nor a name in {EXPERIMENTS_DIR}; "
        f"known names: {known}"])


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("list[...]", "int", "constrained-int", "function-after", "function-before"):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out or "<top>"


def _pydantic_problems(err: ValidationError) -> list[str]:
    seen, out = set(), []
    for e in err.errors():
        loc = _loc(tuple(p for p in e["loc"] if not (isinstance(p, str) and "[" in p)))
        msg = e["msg"].removeprefix("Value error, ")
        inp = e.get("input")
        text = f"field {loc!r}: {msg}" if isinstance(inp, dict) else f"field {loc!r}={inp!r}: {msg}"
        if text not in seen:
            seen.add(text)
            out.append(text)
    return out


def parse_experiment(data: Any, source: str = "<dict>") -> Experiment:
    """Validate a loaded mapping: schema, then names, configs and duplicates."""
    if not isinstance(data, dict):
        raise ExperimentError(source, [f"top level must be a mapping, got {type(data).__name__}"])
    try:
        exp = Experiment.model_validate(data)
    except ValidationError as e:
        raise ExperimentError(source, _pydantic_problems(e)) from None
    problems = check_experiment(exp)
    if problems:
        raise ExperimentError(source, problems)
    return exp


def load_experiment(name_or_path: str | Path) -> Experiment:
    """Read (``yaml.safe_load``) and validate an experiment file."""
    path = find_experiment(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ExperimentError(str(path), [f"not valid YAML: {e}"]) from None
    return parse_experiment(data, str(path))


# -- semantic checks -------------------------------------------------------------
def _dupes(items: list) -> list:
    seen, d = set(), []
    for x in items:
        if x in seen and x not in d:
            d.append(x)
        seen.add(x)
    return d


def _task_or_problem(name: str, field: str, problems: list[str]):
    from tasks.registry import get_task

    try:
        return get_task(name)
    except Exception as e:  # the registry's message names the allowed tasks
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        problems.append(f"field {field!r}={name!r}: {msg}")
        return None


def check_experiment(exp: Experiment) -> list[str]:
    """Everything the schema cannot see; returns one message per problem.

    In this order: the experiment's tasks, labels and seeds; each method row (registry name, its tasks,
    its config resolved on each task); each profile (references to tasks and labels, seed subsets,
    budgets, the method's own budget check).
    """
    problems: list[str] = []
    tasks = _top_level_problems(exp, problems)
    labels = [m.row for m in exp.methods]
    resolved: dict[tuple[str, str], tuple[Any, dict]] = {}  # (label, task) -> (method, resolved config)
    for i, m in enumerate(exp.methods):
        _method_row_problems(exp, i, m, tasks, resolved, problems)
    for pname, prof in exp.profiles.items():
        _profile_problems(exp, pname, prof, labels, tasks, resolved, problems)
    return problems


def _top_level_problems(exp: Experiment, problems: list[str]) -> dict[str, Any]:
    """Duplicate or unknown tasks, duplicate labels, duplicate or out-of-range seeds; returns the
    known tasks' specs by name."""
    for d in _dupes(exp.tasks):
        problems.append(f"field 'tasks': duplicate task {d!r}")
    tasks = {}
    for i, t in enumerate(exp.tasks):
        spec = _task_or_problem(t, f"tasks[{i}]", problems)
        if spec is not None:
            tasks[t] = spec
    for d in _dupes([m.row for m in exp.methods]):
        problems.append(f"field 'methods': duplicate label {d!r} (give each entry a distinct 'label')")
    seeds = exp.seed_list
    for d in _dupes(seeds):
        problems.append(f"field 'seeds': duplicate seed {d!r}")
    for s in seeds:
        if not 0 <= s < MAX_SEED:
            problems.append(f"field 'seeds': seed {s!r} out of range; allowed: 0 <= seed < {MAX_SEED}")
    return tasks


def _method_row_problems(exp: Experiment, i: int, m: Any, tasks: dict[str, Any],
                         resolved: dict[tuple[str, str], tuple[Any, dict]], problems: list[str]) -> None:
    """Row ``i`` of ``methods``: the registry name, its ``tasks``, and its config resolved on each known
    task (into ``resolved``); the first config error per row is reported, not one per task."""
    from algorithms.base import TaskNotSupported
    from algorithms.registry import get_method

    try:
        method = get_method(m.method)
    except Exception as e:  # reported: the registry's message names the allowed methods
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        problems.append(f"field 'methods[{i}].method'={m.method!r}: {msg}")
        return
    sub = m.tasks if m.tasks is not None else exp.tasks
    for d in _dupes(m.tasks or []):
        problems.append(f"field 'methods[{i}].tasks': duplicate task {d!r}")
    for t in sub:
        if t not in exp.tasks:
            problems.append(f"field 'methods[{i}].tasks': task {t!r} is not in the experiment's "
                            f"tasks {exp.tasks}")
    for t in sub:
        if t not in tasks:
            continue
        try:
            resolved[(m.row, t)] = (method, method.resolve_config(tasks[t], m.config))
        except TaskNotSupported as e:
            problems.append(f"field 'methods[{i}].tasks' (method {m.method!r}): task {t!r} is not "
                            f"supported: {e.args[0] if e.args else e}")
            continue
        except (KeyError, ValueError) as e:  # unknown keys; the method's own check (ranges)
            problems.append(f"field 'methods[{i}].config' (method {m.method!r}, task {t!r}): "
                            f"{e.args[0] if e.args else e}")
            break
        except Exception as e:  # reported: a plugin's default_config raising is a problem of the experiment
            problems.append(f"field 'methods[{i}].config' (method {m.method!r}, task {t!r}): "
                            f"default_config failed: {type(e).__name__}: {e}")
            break


def _profile_problems(exp: Experiment, pname: str, prof: Any, labels: list[str], tasks: dict[str, Any],
                      resolved: dict[tuple[str, str], tuple[Any, dict]], problems: list[str]) -> None:
    """Profile ``pname``: its references to tasks and labels, its cells, seed subsets, and budgets."""
    pre = f"profiles.{pname}"
    seeds = exp.seed_list
    for t in prof.task_budgets:
        if t not in exp.tasks:
            problems.append(f"field '{pre}.task_budgets'={t!r}: not one of the experiment's tasks {exp.tasks}")
    for lab in prof.method_scale:
        if lab not in labels:
            problems.append(f"field '{pre}.method_scale'={lab!r}: not one of the method labels {labels}")
    _cell_problems(exp, pre, prof, labels, problems)
    for key, allowed in (("tasks", exp.tasks), ("methods", labels)):
        sub = getattr(prof, key)
        if sub is None:
            continue
        for d in _dupes(sub):
            problems.append(f"field '{pre}.{key}': duplicate entry {d!r}")
        for x in sub:
            if x not in allowed:
                problems.append(f"field '{pre}.{key}'={x!r}: not allowed; allowed: {allowed}")
    problems += _seed_subset_problems(f"{pre}.seeds", prof.seeds, seeds)
    _budget_problems(exp, pre, prof, labels, tasks, resolved, problems)


def _cell_problems(exp: Experiment, pre: str, prof: Any, labels: list[str], problems: list[str]) -> None:
    """A profile's ``cells``: known task and labels, each (task, label) overridden once, seed subsets."""
    covered: set[tuple[str, str]] = set()
    for j, c in enumerate(prof.cells):
        cp = f"{pre}.cells[{j}]"
        if c.task not in exp.tasks:
            problems.append(f"field '{cp}.task'={c.task!r}: not one of the experiment's tasks {exp.tasks}")
        for lab in c.methods:
            if lab not in labels:
                problems.append(f"field '{cp}.methods'={lab!r}: not one of the method labels {labels}")
            elif (c.task, lab) in covered:
                problems.append(f"field '{cp}.methods'={lab!r}: cell ({c.task!r}, {lab!r}) is already "
                                "overridden by an earlier entry of 'cells'")
            covered.add((c.task, lab))
        problems += _seed_subset_problems(f"{cp}.seeds", c.seeds, exp.seed_list)


def _budget_problems(exp: Experiment, pre: str, prof: Any, labels: list[str], tasks: dict[str, Any],
                     resolved: dict[tuple[str, str], tuple[Any, dict]], problems: list[str]) -> None:
    """Every (task, label)'s budget at this profile, and the method's own budget check where it runs."""
    for t in exp.tasks:
        for lab in labels:
            try:
                budget = budget_for(prof, t, lab)
            except ValueError as e:
                problems.append(f"field '{pre}' (task {t!r}, label {lab!r}): {e}")
                continue
            runs = (prof.tasks is None or t in prof.tasks) and (prof.methods is None or lab in prof.methods)
            if runs and (lab, t) in resolved:  # the method's own budget check (the hybrid's EA generations)
                method, cfg = resolved[(lab, t)]
                try:
                    method.validate_budget(tasks[t], cfg, budget)
                except ValueError as e:
                    problems.append(f"field '{pre}' (task {t!r}, label {lab!r}): {e}")


def _seed_subset_problems(field: str, want: list[int] | int | None, seeds: list[int]) -> list[str]:
    """A profile's or a cell's ``seeds`` (a count or a list) against the experiment's ``seeds``."""
    if isinstance(want, list):
        return ([f"field '{field}': duplicate seed {d!r}" for d in _dupes(want)]
                + [f"field '{field}'={x!r}: not one of the experiment's seeds {seeds}" for x in want if x not in seeds])
    if isinstance(want, int) and want > len(seeds):
        return [f"field '{field}'={want!r}: more than the experiment's {len(seeds)} seeds"]
    return []


def _apply(budget: dict[str, Any], over: BudgetOverride | None) -> None:
    """Set the budget fields that ``over`` gives (a task's or a cell's override)."""
    if over is not None:
        budget.update({k: v for k in BudgetOverride.model_fields if (v := getattr(over, k)) is not None})


def _resolve(budget: dict[str, Any], task: str) -> None:
    """Replace ``env_steps: appendix_b`` by the task's thesis budget and ``eval_points`` by ``eval_every``."""
    if budget.get("env_steps") == APPENDIX_B:
        from algorithms.ppo import APPENDIX_B as TABLE, appendix_b_budget

        if task not in TABLE:
            raise ValueError(f"env_steps: {APPENDIX_B} is defined for the thesis tasks {sorted(TABLE)}, not {task!r}")
        budget["env_steps"] = appendix_b_budget(task)
    points = budget.pop("eval_points", None)
    if points is not None:
        budget["eval_every"] = max(1, int(budget["env_steps"]) // int(points))


def budget_for(profile: ProfileModel, task: str, label: str) -> dict[str, Any]:
    """The resolved budget of one cell: default, then task fields, then the label's scale.

    The scale multiplies ``env_steps``, ``eval_every`` (so every row gets the same
    number of evaluation points) and ``wall_s``.
    """
    b = profile.budget.model_dump()
    _apply(b, profile.task_budgets.get(task))
    _resolve(b, task)
    scale = profile.method_scale.get(label)
    if scale is not None and scale != 1.0:
        for key in ("env_steps", "eval_every"):  # same number of evaluation points for every row
            b[key] = int(round(b[key] * scale))
            if b[key] <= 0:
                raise ValueError(f"method_scale {scale!r} makes {key} {b[key]}; must stay > 0")
        if b["wall_s"] is not None:
            b["wall_s"] = float(b["wall_s"]) * scale
    _apply(b, profile.cell(task, label))   # absolute values: the scale does not apply to them
    _resolve(b, task)
    b.pop("checkpoint_every", None)   # when to save, not what the run computes (bench.run.runner)
    return BudgetModel(**b).model_dump()


def checkpoint_every_for(profile: ProfileModel, task: str, label: str) -> int | None:
    """The cell's ``checkpoint_every`` (the cell's, else the task's, else the profile's), or None."""
    for over in (profile.cell(task, label), profile.task_budgets.get(task), profile.budget):
        v = None if over is None else getattr(over, "checkpoint_every", None)
        if v is not None:
            return int(v)
    return None


def _take(seeds: list[int], want: list[int] | int | None) -> list[int]:
    if want is None:
        return seeds
    if isinstance(want, int):
        return seeds[:want]
    return list(want)


def profile_seeds(exp: Experiment, profile: ProfileModel, task: str | None = None,
                  label: str | None = None) -> list[int]:
    """The profile's seeds; of one cell when ``task`` and ``label`` are given (``cells`` may change them)."""
    seeds = _take(exp.seed_list, profile.seeds)
    cell = profile.cell(task, label) if task is not None and label is not None else None
    if cell is not None and cell.seeds is not None:
        return _take(exp.seed_list, cell.seeds)
    return seeds


def all_seeds(exp: Experiment, profile: ProfileModel) -> list[int]:
    """Every seed some cell of the profile may run, in the experiment's order (validation keeps every
    profile and cell seed among the experiment's)."""
    wanted = set(profile_seeds(exp, profile)).union(*(_take(exp.seed_list, c.seeds) for c in profile.cells))
    return [s for s in exp.seed_list if s in wanted]


def safe_name(s: str) -> str:
    """A string usable as a path component (for labels in file names)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s)
