"""Experiment validation: every bad file gets a clear error and starts no run; run ids."""
from __future__ import annotations

import copy
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench import cli
from bench.run import runner
from bench.run.spec import (
    EXPERIMENTS_DIR,
    ExperimentError,
    budget_for,
    load_experiment,
    parse_experiment,
)

TINY = "tests.test_runner:tiny"
GOOD = {
    "name": "good", "description": "d", "tasks": ["gym/InvertedPendulum-v5", "gym/Pendulum-v1"],
    "methods": [{"method": TINY, "label": "a"}, {"method": TINY, "label": "b", "config": {"step": 1.0},
                                                  "tasks": ["gym/Pendulum-v1"]}],
    "seeds": 3,
    "profiles": {
        "smoke": {"budget": {"env_steps": 1000, "eval_every": 500, "eval_episodes": 2},
                  "task_budgets": {"gym/Pendulum-v1": {"env_steps": 2000}},
                  "method_scale": {"b": 0.5}, "seeds": 2},
        "quick": {"budget": {"env_steps": 5000, "wall_s": 60}, "tasks": ["gym/Pendulum-v1"], "seeds": [2]},
    },
}


def mutate(path: str, value) -> dict:
    """GOOD with the dotted ``path`` set to ``value`` (``...`` deletes it)."""
    d = copy.deepcopy(GOOD)
    *head, last = [int(p) if p.isdigit() else p for p in path.split(".")]
    node = d
    for p in head:
        node = node[p]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return d


BAD = [
    # (description, experiment dict, substrings the message must contain)
    ("unknown top-level key", {**GOOD, "nmae": "x"}, ["nmae", "allowed keys", "profiles"]),
    ("missing tasks", mutate("tasks", ...), ["tasks", "required"]),
    ("unknown task", mutate("tasks.1", "thesis/walker3d"), ["tasks[1]", "thesis/walker3d", "thesis/walker2d"]),
    ("unknown method", mutate("methods.0.method", "no_such_method"), ["methods[0].method", "no_such_method", "ppo"]),
    ("bad plugin path", mutate("methods.0.method", "tests.nothing_here:obj"), ["methods[0].method", "nothing_here"]),
    ("unknown config key", mutate("methods.1.config", {"stepp": 2}), ["methods[1].config", "stepp", "step"]),
    ("unknown method-entry key", mutate("methods.0.lable", "x"), ["methods[0]", "lable", "label"]),
    ("seeds wrong type", mutate("seeds", "five"), ["seeds", "five"]),
    ("seeds zero", mutate("seeds", 0), ["seeds", "0"]),
    ("negative seed", mutate("seeds", [0, -1]), ["seeds", "-1", "0 <= seed"]),
    ("duplicate seeds", mutate("seeds", [1, 1]), ["seeds", "duplicate seed 1"]),
    ("duplicate tasks", mutate("tasks", ["gym/Pendulum-v1", "gym/Pendulum-v1"]), ["tasks", "duplicate", "Pendulum"]),
    ("duplicate labels", mutate("methods.1.label", "a"), ["methods", "duplicate label 'a'"]),
    ("zero env_steps", mutate("profiles.smoke.budget.env_steps", 0), ["env_steps", "0", "greater than 0"]),
    ("float env_steps", mutate("profiles.smoke.budget.env_steps", 1.5), ["env_steps", "1.5", "integer"]),
    ("string env_steps", mutate("profiles.smoke.budget.env_steps", "1e6"), ["env_steps", "1e6"]),
    ("negative wall_s", mutate("profiles.quick.budget.wall_s", -3), ["wall_s", "-3"]),
    ("zero eval_episodes", mutate("profiles.smoke.budget.eval_episodes", 0), ["eval_episodes", "0"]),
    ("unknown budget key", mutate("profiles.smoke.budget.env_step", 10), ["env_step", "allowed keys", "env_steps"]),
    ("unknown profile", mutate("profiles.fast", {"budget": {"env_steps": 1}}), ["profiles", "fast", "smoke"]),
    ("task budget for unknown task", mutate("profiles.smoke.task_budgets", {"gym/Ant-v5": {"env_steps": 5}}),
     ["task_budgets", "gym/Ant-v5"]),
    ("scale of unknown label", mutate("profiles.smoke.method_scale", {"zz": 2.0}), ["method_scale", "zz", "'a'"]),
    ("scale to zero steps", mutate("profiles.smoke.method_scale", {"a": 0.0001}),
     ["method_scale", "makes env_steps 0"]),
    ("method tasks outside experiment", mutate("methods.1.tasks", ["gym/Hopper-v5"]),
     ["methods[1].tasks", "gym/Hopper-v5"]),
    ("profile restricts to unknown label", mutate("profiles.quick.methods", ["c"]), ["profiles.quick.methods", "'c'"]),
    ("profile seed not in experiment", mutate("profiles.quick.seeds", [7]), ["profiles.quick.seeds", "7"]),
    ("bad experiment name", mutate("name", "../escape"), ["name", "../escape"]),
    ("EA on a task without a Body", mutate("methods.0.method", "ea"),
     ["methods[0].tasks", "'ea'", "gym/InvertedPendulum-v5", "has no Body", "thesis/walker2d"]),
    ("EA value out of range", {**mutate("tasks", ["thesis/double_pendulum"]),
                               "methods": [{"method": "ea", "config": {"population": 1}}],
                               "profiles": {"smoke": {"budget": {"env_steps": 1000}}}},
     ["methods[0].config", "'population'=1", ">= 2"]),
    ("EA budget below one evaluation", {**mutate("tasks", ["thesis/double_pendulum"]),
                                        "methods": [{"method": "ea"}],
                                        "profiles": {"smoke": {"budget": {"env_steps": 5000}}}},
     ["profiles.smoke", "thesis/double_pendulum", "'env_steps'=5000", "horizon 6000", "= 6000"]),
    ("PPO value out of range", {**mutate("tasks", ["thesis/double_pendulum"]),
                                "methods": [{"method": "ppo", "config": {"sigma_mode": "fixed"}}],
                                "profiles": {"smoke": {"budget": {"env_steps": 1000}}}},
     ["methods[0].config", "sigma_mode", "fixed"]),
    ("hybrid with a bad EA key", {**mutate("tasks", ["thesis/double_pendulum"]),
                                  "methods": [{"method": "hybrid", "config": {"ea": {"popsize": 10}}}],
                                  "profiles": {"smoke": {"budget": {"env_steps": 1000}}}},
     ["methods[0].config", "popsize", "population"]),
    ("cell of unknown task", mutate("profiles.smoke.cells", [{"task": "gym/Ant-v5", "methods": ["a"]}]),
     ["profiles.smoke.cells[0].task", "gym/Ant-v5", "gym/Pendulum-v1"]),
    ("cell of unknown label", mutate("profiles.smoke.cells", [{"task": "gym/Pendulum-v1", "methods": ["zz"]}]),
     ["profiles.smoke.cells[0].methods", "'zz'", "'a'"]),
    ("cell overridden twice", mutate("profiles.smoke.cells", [{"task": "gym/Pendulum-v1", "methods": ["a"]},
                                                              {"task": "gym/Pendulum-v1", "methods": ["b", "a"]}]),
     ["profiles.smoke.cells[1].methods", "'a'", "already overridden"]),
    ("cell with more seeds than the experiment", mutate("profiles.smoke.cells",
                                                        [{"task": "gym/Pendulum-v1", "methods": ["a"], "seeds": 4}]),
     ["profiles.smoke.cells[0].seeds", "4", "3 seeds"]),
    ("cell with a duplicate seed", mutate("profiles.smoke.cells",
                                          [{"task": "gym/Pendulum-v1", "methods": ["a"], "seeds": [1, 1]}]),
     ["profiles.smoke.cells[0].seeds", "duplicate seed 1"]),
    ("cell with zero env_steps", mutate("profiles.smoke.cells",
                                        [{"task": "gym/Pendulum-v1", "methods": ["a"], "env_steps": 0}]),
     ["env_steps", "greater than 0"]),
    ("cell with an unknown key", mutate("profiles.smoke.cells", [{"task": "gym/Pendulum-v1", "methods": ["a"],
                                                                   "steps": 5}]),
     ["steps", "allowed keys", "env_steps"]),
    ("SB3 with an RNN", {**GOOD, "methods": [{"method": "sb3_ppo", "config": {"policy": "rnn"}}]},
     ["methods[0].config", "'policy'='rnn'", "ffnn"]),
]


@pytest.mark.parametrize("desc,doc,needles", BAD, ids=[b[0] for b in BAD])
def test_bad_experiment_is_rejected_before_any_run(tmp_path, desc, doc, needles):
    with pytest.raises(ExperimentError) as ei:
        parse_experiment(doc, "bad.yaml")
    msg = str(ei.value)
    for n in needles:
        assert n in msg, f"{desc}: {n!r} not in {msg}"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    results = tmp_path / "results"
    assert cli.main(["run", str(path), "--profile", "smoke", "--results", str(results), "--no-progress"]) == 2
    assert not results.exists()


def test_unknown_profile_and_missing_file(tmp_path, capsys):
    path = tmp_path / "good.yaml"
    path.write_text(yaml.safe_dump(GOOD))
    assert cli.main(["run", str(path), "--profile", "thesis", "--results", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "profile='thesis'" in err and "['quick', 'smoke']" in err and not (tmp_path / "r").exists()
    with pytest.raises(ExperimentError, match="no_such_experiment.*known names"):
        load_experiment("no_such_experiment")
    (tmp_path / "broken.yaml").write_text("name: [unclosed")
    with pytest.raises(ExperimentError, match="not valid YAML"):
        load_experiment(tmp_path / "broken.yaml")


def test_good_experiment_expands_with_budgets_scales_and_subsets():
    exp = parse_experiment(GOOD)
    smoke = runner.expand(exp, "smoke")
    cells = sorted((s.task, s.label, s.seed, s.budget["env_steps"]) for s in smoke)
    assert cells == sorted([
        ("gym/InvertedPendulum-v5", "a", 0, 1000), ("gym/InvertedPendulum-v5", "a", 1, 1000),
        ("gym/Pendulum-v1", "a", 0, 2000), ("gym/Pendulum-v1", "a", 1, 2000),
        ("gym/Pendulum-v1", "b", 0, 1000), ("gym/Pendulum-v1", "b", 1, 1000)])
    assert [s.seed for s in smoke][:3] == [0, 0, 0]  # seed-major
    assert all(s.budget["eval_every"] == (250 if s.label == "b" else 500) and s.budget["wall_s"] is None
               for s in smoke)
    b = [s for s in smoke if s.label == "b"][0]
    assert b.config == {"step": 1.0} and b.overrides == {"step": 1.0} and b.method == TINY
    quick = runner.expand(exp, "quick")
    assert {(s.task, s.seed) for s in quick} == {("gym/Pendulum-v1", 2)} and len(quick) == 2
    assert quick[0].budget == {"env_steps": 5000, "wall_s": 60.0, "eval_every": 10_000, "eval_episodes": 5}
    prof = exp.profile("smoke")
    assert budget_for(prof, "gym/Pendulum-v1", "b")["env_steps"] == 1000


def test_cells_give_some_cells_their_own_seeds_and_budget():
    """A profile's ``cells`` block: 3 seeds for one (task, label), absolute budget (no method_scale),
    the other cells unchanged; seed-major order kept."""
    doc = mutate("profiles.smoke.cells", [{"task": "gym/Pendulum-v1", "methods": ["b"], "seeds": 3,
                                            "env_steps": 7000, "eval_every": 700, "why": "decide a claim"}])
    specs = runner.expand(parse_experiment(doc), "smoke")
    cells = {}
    for s in specs:
        cells.setdefault((s.task, s.label), []).append(s)
    assert [s.seed for s in cells[("gym/Pendulum-v1", "b")]] == [0, 1, 2]
    assert all(s.budget["env_steps"] == 7000 and s.budget["eval_every"] == 700 and s.budget["eval_episodes"] == 2
               for s in cells[("gym/Pendulum-v1", "b")])     # not x0.5 (method_scale b) and not 2000
    assert [s.seed for s in cells[("gym/Pendulum-v1", "a")]] == [0, 1]
    assert cells[("gym/Pendulum-v1", "a")][0].budget["env_steps"] == 2000
    assert [s.seed for s in specs] == sorted(s.seed for s in specs)
    # the other cells' run ids are untouched by the block
    before = _ids(GOOD)
    after = _ids(doc)
    assert {k: v for k, v in after.items() if k[1] != "b"} == {k: v for k, v in before.items() if k[1] != "b"}


def test_shipped_profiles_seeds():
    """quick: the two double-pendulum rows on 10 seeds the 5-seed pilot did not use, the rest on 0-2;
    thesis: every cell on 0-4 (the thesis's 5 runs)."""
    exp = load_experiment(EXPERIMENTS_DIR / "thesis.yaml")
    by = {}
    for s in runner.expand(exp, "quick"):
        by.setdefault((s.task, s.label), set()).add(s.seed)
    dp = "thesis/double_pendulum"
    assert by[(dp, "ea")] == by[(dp, "ppo")] == set(range(5, 15))
    assert all(seeds == {0, 1, 2} for k, seeds in by.items() if k not in {(dp, "ea"), (dp, "ppo")})
    assert {s.seed for s in runner.expand(exp, "thesis")} == set(range(5))


def _ids(doc, profile="smoke") -> dict:
    return {(s.task, s.label, s.seed): s.run_id for s in runner.expand(parse_experiment(doc), profile)}


def test_run_id_changes_with_config_seed_budget_only():
    base = _ids(GOOD)
    assert len(set(base.values())) == len(base) and all(len(r) == 16 for r in base.values())
    assert _ids(GOOD) == base
    # not part of a run's numbers: names, description, other profiles, other rows
    assert _ids({**GOOD, "name": "renamed", "description": "other"}) == base
    assert _ids(mutate("profiles.quick.budget.env_steps", 7)) == base
    assert _ids(mutate("profiles.smoke.method_scale", {"b": 0.5})) == base
    other = _ids(mutate("methods.1.config", {"step": 0.7}))
    assert {k for k in base if other[k] != base[k]} == {k for k in base if k[1] == "b"}
    # default value spelled out = same resolved config = same id
    assert _ids(mutate("methods.0.config", {"step": 0.5})) == base
    seeds = _ids(mutate("seeds", [0, 5, 2]))
    assert {k for k in seeds if k in base and seeds[k] == base[k]} == {k for k in base if k[2] == 0}
    assert {k for k in seeds if k[2] == 5}
    # Pendulum's env_steps comes from task_budgets, so only the other task's runs change with the default
    for field, value in (("env_steps", 1001), ("eval_every", 490), ("eval_episodes", 3), ("wall_s", 100)):
        changed = _ids(mutate(f"profiles.smoke.budget.{field}", value))
        assert {k for k in base if changed[k] != base[k]} == {k for k in base if k[0] == "gym/InvertedPendulum-v5"
                                                               or field != "env_steps"}, field
    s = runner.expand(parse_experiment(GOOD), "smoke")[0]
    vers = dict(s.versions)
    assert runner.run_id(s.task, s.method, s.label, s.config, s.seed, s.budget, vers) == s.run_id
    for k in ("locobench", "mujoco", "task", "method"):
        bumped = {**vers, k: vers[k] + "+1"}
        assert runner.run_id(s.task, s.method, s.label, s.config, s.seed, s.budget, bumped) != s.run_id, k
    assert runner.run_id(s.task, s.method, "other", s.config, s.seed, s.budget, vers) != s.run_id


@pytest.mark.parametrize("name", sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.yaml")))
def test_shipped_experiments_validate_and_expand(name):
    exp = load_experiment(name)
    for profile in exp.profiles:
        specs = runner.expand(exp, profile)
        assert specs and len({s.run_id for s in specs}) == len(specs)


@pytest.mark.parametrize("argv", [[], ["run"], ["status"], ["leaderboard"], ["report"], ["perf"], ["perf", "ea"],
                                  ["perf", "ppo"], ["tasks"], ["methods"]])
def test_every_help_prints_and_exits_zero(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv + ["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: locobench") and "%%" not in out


def test_appendix_b_budgets_resolve_per_task_from_one_table():
    from algorithms.ppo import APPENDIX_B, appendix_b_budget

    exp = load_experiment("thesis")
    prof = exp.profiles["thesis"]
    assert prof.budget.env_steps == "appendix_b" and prof.budget.eval_points == 200
    for task, (iterations, trajectories, steps) in APPENDIX_B.items():
        b = budget_for(prof, task, "ppo")
        assert b["env_steps"] == iterations * trajectories * steps == appendix_b_budget(task)
        assert b["eval_every"] == b["env_steps"] // 200 and "eval_points" not in b
    assert budget_for(prof, "thesis/walker2d", "ppo")["env_steps"] == 960_000_000
    # method_scale applies to the resolved numbers: sb3_sac gets 0.3% of walker2d's 960M
    assert budget_for(prof, "thesis/walker2d", "sb3_sac") == {"env_steps": 2_880_000, "wall_s": None,
                                                               "eval_every": 14_400, "eval_episodes": 10}
    # a reference task has no appendix B budget: refused before any compute, naming the thesis tasks
    doc = mutate("profiles.smoke.budget", {"env_steps": "appendix_b"})
    with pytest.raises(ExperimentError, match=r"appendix_b.*thesis/double_pendulum"):
        runner.expand(parse_experiment(doc), "smoke")
