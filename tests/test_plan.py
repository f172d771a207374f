"""The planner: LPT makespan by hand, rate lookup, errors before compute, and an estimate
checked against a measured run (within a factor of 2)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.cli import main as cli  # noqa: E402
from bench.run import plan, runner  # noqa: E402


def test_lpt_makespan_by_hand():
    # 7, 5, 4, 3, 3 on 2 slots: 7 | 5 -> 7 | 5+4=9 -> 7+3=10 | 9 -> 10 | 9+3=12
    assert plan.lpt_makespan([3, 5, 7, 3, 4], 2) == 12
    assert plan.lpt_makespan([3, 5, 7], 1) == 15
    assert plan.lpt_makespan([3, 5, 7], 8) == 7


class _S:
    def __init__(self, task, label, method, steps):
        self.task, self.label, self.method, self.budget = task, label, method, {"env_steps": steps}


def test_make_plan_arithmetic_and_missing_rates():
    table = plan.RateTable(rates={"t": {"a": 1000.0, "b": 100.0}}, machine={"cores": 2}, jobs=2)
    specs = [_S("t", "a", "a", 10_000), _S("t", "a", "a", 10_000), _S("t", "b", "b", 1_000)]
    p = plan.make_plan(specs, table)
    assert p.env_steps == 21_000
    assert {(c.label, c.seconds) for c in p.cells} == {("a", 20.0), ("b", 10.0)}
    assert p.wall_s == pytest.approx(30.0 / 2)            # shared as measured: 2 runs at once
    assert plan.make_plan(specs, table, backend="ray", jobs=3).wall_s == 10.0   # one run per slot
    q = plan.make_plan(specs + [_S("t", "c", "c", 5)], table)
    assert q.wall_s is None and q.missing == [("t", "c")]
    assert "no rate for 1 cell" in plan.summary_line(q)
    with pytest.raises(ValueError, match="allowed"):
        plan.make_plan(specs, table, backend="slurm")


def test_plan_errors_exit_2_without_traceback(tmp_path, capsys):
    bad = tmp_path / "rates.json"
    bad.write_text("{not json")
    assert cli(["plan", "smoke", "--profile", "smoke", "--rates", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "unreadable" in err and "Traceback" not in err
    assert cli(["plan", "smoke", "--profile", "smoke", "--rates", str(tmp_path / "none.json")]) == 2
    assert "perf rates" in capsys.readouterr().err
    assert cli(["plan", "smoke", "--profile", "smoke", "--jobs", "0"]) == 2


def test_the_repository_rate_table_covers_the_thesis_matrix():
    table = plan.load_rates()
    assert table.machine.get("cores") and table.jobs >= 1
    for prof in ("smoke", "quick", "thesis"):
        p = plan.make_plan(runner.expand("thesis", prof), table)
        assert p.missing == [], f"rates.json has no rate for {p.missing} ({prof})"
        assert p.wall_s and p.wall_s > 0


def test_estimate_within_a_factor_of_two_of_a_measured_run(tmp_path, capsys):
    """Rates measured on one profile's run (seed 0) predict another profile's run of the same budget
    (seed 1) within 2x. (Predicting a larger budget from a small run over-counts the fixed per-run
    costs inside the measured wall time; under load that alone reached 2.2x.)

    Both go through the local backend (a fresh process per run, as ``locobench run`` does), so the
    measured rate carries the same start-up and evaluation costs as the run it predicts."""
    exp = {"name": "planprobe", "tasks": ["thesis/double_pendulum"], "methods": [{"method": "ea"}], "seeds": 2,
           "profiles": {"smoke": {"seeds": [0], "budget": {"env_steps": 80_000, "eval_every": 80_000, "eval_episodes": 1}},
                        "quick": {"seeds": [1], "budget": {"env_steps": 80_000, "eval_every": 80_000, "eval_episodes": 1}}}}
    path = tmp_path / "planprobe.yaml"
    path.write_text(yaml.safe_dump(exp))
    results, rates = tmp_path / "results", tmp_path / "rates.json"
    assert runner.run_matrix(str(path), "smoke", results=results, jobs=1, progress=False).ok
    assert cli(["perf", "rates", str(path), "--profile", "smoke", "--results", str(results), "--jobs", "1",
                "--out", str(rates)]) == 0
    table = plan.load_rates(rates)
    assert table.jobs == 1 and table.rates["thesis/double_pendulum"]["ea"] > 0
    expected = plan.make_plan(runner.expand(str(path), "quick"), table).wall_s
    t0 = time.monotonic()
    assert runner.run_matrix(str(path), "quick", results=results, jobs=1, progress=False).ok
    measured = time.monotonic() - t0
    assert 0.5 <= expected / measured <= 2.0, (expected, measured)
    capsys.readouterr()
    assert cli(["plan", str(path), "--profile", "quick", "--rates", str(rates)]) == 0
    out = capsys.readouterr().out
    assert "thesis/double_pendulum" in out and "80,000" in out and "expected wall time" in out


def test_calibration_gives_every_cell_a_budget_its_method_accepts():
    """`perf rates --measure --steps N` below one EA evaluation (double pendulum: horizon 6000 x 1
    episode) raises the EA cell's calibration budget to the smallest one its check_budget accepts
    (it used to fail at train time and leave the cell without a rate)."""
    from bench.perf.rates import calibration_specs
    from bench.run import runner

    specs = runner.expand("thesis", "smoke")
    cal = {(s.task, s.label): s.budget["env_steps"] for s in calibration_specs(specs, 1500)}
    assert 6000 <= cal[("thesis/double_pendulum", "ea")] <= 20_000   # one worst-case evaluation, <= the cell's
    assert 2000 <= cal[("thesis/walker2d", "ea")] < 2500              # x1.25 steps from 1500
    assert cal[("thesis/double_pendulum", "ppo")] == 1500            # PPO accepts any positive budget
