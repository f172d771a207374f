"""The example plugin (examples/locobench-cem): entry point -> runner -> leaderboard row.

Instead of a slow ``pip install -e``, the test writes the dist-info that pip
would write (METADATA + entry_points.txt copied from the plugin's pyproject)
into a temporary directory on sys.path, so discovery goes through the real
``importlib.metadata`` entry-point machinery.
"""
from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "examples" / "locobench-cem"


@pytest.fixture
def installed_plugin(tmp_path, monkeypatch):
    meta = tomllib.loads((PLUGIN / "pyproject.toml").read_text())
    eps = meta["project"]["entry-points"]["locobench.algorithms"]
    dist = tmp_path / "site" / f"locobench_cem-{meta['project']['version']}.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: locobench-cem\nVersion: {meta['project']['version']}\n")
    (dist / "entry_points.txt").write_text("[locobench.algorithms]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    monkeypatch.syspath_prepend(str(PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    yield
    sys.modules.pop("locobench_cem", None)


def test_plugin_trains_through_the_runner_and_gets_a_leaderboard_row(installed_plugin, tmp_path):
    from algorithms.registry import get_method, list_methods
    from bench.analysis import aggregate, leaderboard

    assert get_method("cem").name == "cem"
    assert any(n == "cem" and s.startswith("plugin") for n, s, _ in list_methods())
    exp = tmp_path / "cem-test.yaml"
    exp.write_text("""
name: cem-test
tasks: [thesis/double_pendulum]
methods:
  - method: cem
    config: {population: 4}
seeds: 2
profiles:
  smoke:
    budget: {env_steps: 1500, eval_every: 500, eval_episodes: 1}
""")
    runner = pytest.importorskip("bench.run.runner")
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "results", backend="inline", progress=False)
    assert set(res.states.values()) == {"done"}, res.states
    tables = aggregate.load_for_spec(tmp_path / "results", str(exp), "smoke")
    assert len(tables.runs) == 2 and tables.excluded.empty
    assert (tables.runs.env_steps == 1500).all()  # the metered budget was spent, and not exceeded
    df, _ = leaderboard.leaderboard_table(tables, reps=200)
    row = df[df.label == "cem"].iloc[0]
    assert row["rank"] == 1 and row["tasks"] == "1/1"
    assert row["thesis/double_pendulum lo"] <= row["thesis/double_pendulum IQM"] <= row["thesis/double_pendulum hi"]


def test_plugin_check_refuses_bad_values_before_any_run(installed_plugin):
    from bench.run.spec import ExperimentError, parse_experiment
    doc = {"name": "cem-bad", "tasks": ["thesis/double_pendulum"],
           "methods": [{"method": "cem", "config": {"population": 1, "elite_frac": 0.25}}],
           "seeds": 1, "profiles": {"smoke": {"budget": {"env_steps": 100}}}}
    with pytest.raises(ExperimentError, match=r"methods\[0\]\.config.*'population'=1 must be an integer >= 2"):
        parse_experiment(doc, "cem-bad.yaml")
