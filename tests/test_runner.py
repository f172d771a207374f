"""The matrix runner: records, failures, kill -9 + resume, corrupt records, backends.

The methods here are tiny and cheap (random search over linear policies on
gym/InvertedPendulum-v5); they use ``budget.make_env`` and ``log.maybe_evaluate``
like the real ones, and are referenced as ``tests.test_runner:<name>`` paths.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from algorithms.base import Method  # noqa: E402
from bench.run import runner, store  # noqa: E402

TASK = "gym/InvertedPendulum-v5"


class LinearPolicy:
    def __init__(self, w: np.ndarray) -> None:
        self.w = np.asarray(w, np.float64)

    def initial_state(self):
        return None

    def act(self, obs, state):
        return np.clip(np.array([float(self.w @ obs)], np.float32), -3.0, 3.0), state

    def to_arrays(self):
        return {"w": self.w.copy()}


def _search(task, budget, seed, config, log):
    rng = np.random.default_rng(seed)
    env = budget.make_env(seed)
    best_w, best_r = np.zeros(task.obs_dim), -np.inf
    episode = 0
    while not budget.spent():
        w = best_w + config["step"] * rng.standard_normal(task.obs_dim)
        obs, _ = env.reset(seed=seed * 10_000 + episode)
        episode += 1
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(LinearPolicy(w).act(obs, None)[0])
            total += r
            done = term or trunc
        if total > best_r:
            best_w, best_r = w, total
        log.scalars(best=best_r, episode=episode)
        log.maybe_evaluate(LinearPolicy(best_w), episode=episode)
    log.extra("history", {"episode": episode, "best": best_r})
    return LinearPolicy(best_w)


tiny = Method(name="tiny", train=_search, default_config=lambda task: {"step": 0.5}, version="1")


def _boom(task, budget, seed, config, log):
    budget.make_env(seed).reset(seed=seed)
    raise RuntimeError("boom from the tiny method")


boom = Method(name="boom", train=_boom)


def _nan(task, budget, seed, config, log):
    log.scalars(loss=1.0)
    log.scalars(loss=float("nan"))
    return LinearPolicy(np.zeros(task.obs_dim))


nan_method = Method(name="nan", train=_nan)


def _crash(task, budget, seed, config, log):
    os.kill(os.getpid(), signal.SIGKILL)  # a segfault / OOM kill of the run's process


crash = Method(name="crash", train=_crash)


def experiment(tmp: Path, methods=None, seeds=2, env_steps=1500, name="tiny") -> Path:
    doc = {
        "name": name, "description": "runner test matrix", "tasks": [TASK],
        "methods": methods or [{"method": "tests.test_runner:tiny", "label": "tiny"},
                               {"method": "tests.test_runner:tiny", "label": "tiny_big", "config": {"step": 1.0}}],
        "seeds": seeds,
        "profiles": {"smoke": {"budget": {"env_steps": env_steps, "eval_every": 500, "eval_episodes": 2}}},
    }
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def curves(results: Path, exp: Path) -> dict[str, pd.DataFrame]:
    out = {}
    for s in runner.expand(exp, "smoke"):
        df = pd.read_parquet(store.run_dir(results, s.experiment, "smoke", s.run_id) / "curve.parquet")
        out[s.run_id] = df.drop(columns=["wall_s"]).reset_index(drop=True)
    return out


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "bench.cli", *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300, **kw)


def test_inline_run_writes_the_contract_layout(tmp_path):
    exp = experiment(tmp_path, seeds=1)
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="inline", progress=False)
    assert res.ok and len(res.executed) == 2
    for s in runner.expand(exp, "smoke"):
        rd = store.run_dir(tmp_path / "r", "tiny", "smoke", s.run_id)
        assert store.read_state(rd) == "done"
        spec = json.loads((rd / "spec.json").read_text())
        assert spec["run_id"] == s.run_id == rd.name and spec["label"] == s.label
        assert set(spec["budget"]) == {"env_steps", "wall_s", "eval_every", "eval_episodes"}
        assert set(spec["versions"]) == {"locobench", "mujoco", "task", "method"}
        status = json.loads((rd / "status.json").read_text())
        curve = pd.read_parquet(rd / "curve.parquet")
        main = curve[curve.curve == "main"]
        assert main.iloc[-1].return_mean == pytest.approx(status["final_return_mean"])
        # the final policy on validation seeds (what a best-of-K selection among runs may look at)
        assert np.isfinite(status["final_validation_mean"])
        assert main.env_steps.is_monotonic_increasing and main.iloc[0].env_steps < 500
        assert len(main) >= 4  # start, every 500 steps up to 1500, final
        scal = pd.read_parquet(rd / "scalars.parquet")
        assert {"env_steps", "wall_s", "best", "episode"} <= set(scal.columns) and len(scal) > 5
        assert pd.read_parquet(rd / "extras" / "history.parquet").episode.iloc[0] == scal.episode.iloc[-1]
        with np.load(rd / "policy.npz", allow_pickle=False) as z:
            assert z["w"].shape == (4,)
        prov = json.loads((rd / "provenance.json").read_text())
        assert prov["env_steps"] >= 1500 and prov["steps_per_s"] == pytest.approx(prov["env_steps"] / prov["wall_s"])
        assert prov["packages"]["numpy"] == np.__version__ and prov["host"]["cpu"]
        assert "commit" in prov["git"] and prov["start"] <= prov["end"]
    # a second invocation skips everything
    again = runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="inline", progress=False)
    assert again.executed == [] and set(again.states.values()) == {"done"}


def test_failures_are_recorded_and_do_not_stop_the_matrix(tmp_path):
    exp = experiment(tmp_path, seeds=1, methods=[
        {"method": "tests.test_runner:boom", "label": "boom"},
        {"method": "tests.test_runner:nan_method", "label": "nan"},
        {"method": "tests.test_runner:tiny", "label": "tiny"}])
    out = cli("run", str(exp), "--profile", "smoke", "--results", str(tmp_path / "r"), "--jobs", "2",
              "--no-progress")
    assert out.returncode == 1, out.stderr
    by_label = {s.label: store.run_dir(tmp_path / "r", "tiny", "smoke", s.run_id) for s in runner.expand(exp, "smoke")}
    assert store.read_state(by_label["tiny"]) == "done"
    b = json.loads((by_label["boom"] / "status.json").read_text())
    assert b["state"] == "failed" and "boom from the tiny method" in b["error"]
    assert "RuntimeError" in b["traceback"] and "_boom" in b["traceback"]
    n = json.loads((by_label["nan"] / "status.json").read_text())
    assert n["state"] == "failed" and n["diverged"] is True and "TrainingDiverged" in n["error"] and "nan" in n["error"]
    assert store.read_state(by_label["boom"]) == "failed"
    assert "FAILED" in out.stderr


def test_a_dying_worker_is_recorded_as_failed_and_the_rest_finish(tmp_path):
    exp = experiment(tmp_path, seeds=1, methods=[{"method": "tests.test_runner:crash", "label": "crash"},
                                                 {"method": "tests.test_runner:tiny", "label": "tiny"}])
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", jobs=2, progress=False)
    by_label = {s.label: s.run_id for s in runner.expand(exp, "smoke")}
    assert res.failed == [by_label["crash"]] and res.states[by_label["tiny"]] == "done"
    st = store.read_status(store.run_dir(tmp_path / "r", "tiny", "smoke", by_label["crash"]))
    assert st["state"] == "failed" and "worker process died" in st["error"]
    assert len(res.executed) == 2


def test_kill_9_mid_matrix_then_resume_matches_uninterrupted(tmp_path):
    exp = experiment(tmp_path, seeds=2, env_steps=2000)
    specs = runner.expand(exp, "smoke")
    res_k, res_ref = tmp_path / "killed", tmp_path / "ref"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "bench.cli", "run", str(exp), "--profile", "smoke",
                             "--results", str(res_k), "--jobs", "1", "--no-progress"], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = res_k / "tiny" / "smoke" / "runs"
    deadline = time.time() + 120
    while time.time() < deadline and not list(runs.glob("*/status.json")):
        time.sleep(0.05)
    time.sleep(0.3)  # into the next run
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    n_done = sum(store.read_state(d) == "done" for d in runs.iterdir())
    assert 1 <= n_done < len(specs), "the kill must land mid-matrix"
    time.sleep(1.5)  # the orphaned worker notices its parent died and exits
    out = cli("run", str(exp), "--profile", "smoke", "--results", str(res_k), "--jobs", "2", "--no-progress")
    assert out.returncode == 0, out.stderr
    assert sorted(d.name for d in runs.iterdir()) == sorted(s.run_id for s in specs)
    assert all(store.read_state(d) == "done" for d in runs.iterdir())
    assert not [p for p in runs.rglob("*.tmp")]
    runner.run_matrix(exp, "smoke", results=res_ref, backend="inline", progress=False)
    a, b = curves(res_k, exp), curves(res_ref, exp)
    assert a.keys() == b.keys()
    for k in a:
        pd.testing.assert_frame_equal(a[k], b[k])


@pytest.mark.parametrize("damage", ["truncate_parquet", "delete_status", "garbage_status", "bad_npz"])
def test_corrupt_record_is_detected_and_redone(tmp_path, damage):
    exp = experiment(tmp_path, seeds=1)
    results = tmp_path / "r"
    runner.run_matrix(exp, "smoke", results=results, backend="inline", progress=False)
    before = curves(results, exp)
    victim = runner.expand(exp, "smoke")[0]
    rd = store.run_dir(results, "tiny", "smoke", victim.run_id)
    if damage == "truncate_parquet":
        p = rd / "curve.parquet"
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    elif damage == "delete_status":
        (rd / "status.json").unlink()
    elif damage == "garbage_status":
        (rd / "status.json").write_text("{not json")
    else:
        (rd / "policy.npz").write_bytes(b"PK\x03\x04garbage")
    assert store.read_state(rd) == "corrupt"
    res = runner.run_matrix(exp, "smoke", results=results, backend="inline", progress=False)
    assert res.executed == [victim.run_id]
    assert store.read_state(rd) == "done"
    after = curves(results, exp)
    for k in before:
        pd.testing.assert_frame_equal(before[k], after[k])


def test_locked_run_shows_running_and_is_not_taken(tmp_path):
    exp = experiment(tmp_path, seeds=1)
    spec = runner.expand(exp, "smoke")[0]
    rd = store.run_dir(tmp_path / "r", "tiny", "smoke", spec.run_id)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; sys.path.insert(0, %r); from bench.run.store import RunLock; "
        "from pathlib import Path; lock = RunLock(Path(%r)).acquire(); print('locked', flush=True); time.sleep(60)")
        % (str(REPO), str(rd))], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="inline", progress=False)
        assert res.skipped_running == [spec.run_id] and len(res.executed) == 1
        out = cli("status", str(exp), "--profile", "smoke", "--results", str(tmp_path / "r"), "--json")
        st = json.loads(out.stdout)
        assert st["counts"]["running"] == 1 and st["counts"]["done"] == 1
        assert {r["run_id"]: r["state"] for r in st["runs"]}[spec.run_id] == "running"
    finally:
        holder.kill()
        holder.wait()
    assert store.read_state(rd) == "pending"  # the dead holder's lock is gone


def test_dry_run_and_status_table(tmp_path):
    exp = experiment(tmp_path, seeds=2)
    results = tmp_path / "r"
    out = cli("run", str(exp), "--profile", "smoke", "--results", str(results), "--dry-run")
    assert out.returncode == 0, out.stderr
    specs = runner.expand(exp, "smoke")
    for s in specs:
        assert s.run_id in out.stdout
    assert "4 pending" in out.stdout and not results.exists()
    runner.run_matrix(exp, "smoke", results=results, backend="inline", progress=False, only_method=["tiny_big"])
    out = cli("status", str(exp), "--profile", "smoke", "--results", str(results))
    assert out.returncode == 0, out.stderr
    rows = {tuple(line.split()[:2]): line.split()[2:] for line in out.stdout.splitlines()[2:]}
    assert rows[(TASK, "tiny_big")][:5] == ["2", "0", "0", "0", "0"]
    assert rows[(TASK, "tiny")][:5] == ["0", "0", "0", "2", "0"]
    with pytest.raises(Exception, match="only-method='nope'"):
        runner.run_matrix(exp, "smoke", results=results, backend="inline", progress=False, only_method=["nope"])


def test_ray_backend_matches_local(tmp_path):
    pytest.importorskip("ray")
    import ray

    exp = experiment(tmp_path, seeds=1)
    runner.run_matrix(exp, "smoke", results=tmp_path / "local", backend="local", jobs=2, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(REPO)}})
    try:
        res = runner.run_matrix(exp, "smoke", results=tmp_path / "ray", backend="ray", jobs=2, progress=False)
    finally:
        ray.shutdown()
    assert res.ok and len(res.executed) == 2
    a, b = curves(tmp_path / "local", exp), curves(tmp_path / "ray", exp)
    for k in a:
        pd.testing.assert_frame_equal(a[k], b[k])


def test_real_methods_smoke_matrix(tmp_path):
    """The built-in methods through the runner on the cheapest thesis task (skips rows not written yet)."""
    from algorithms.registry import list_methods

    have = {n for n, _, _ in list_methods()}
    rows = [{"method": m, "label": m} for m in ("ea", "ppo", "hybrid", "sb3_ppo") if m in have]
    # the hybrid's EA phase must fit one whole generation (2 x 6000 steps) plus its validation reserve
    # (2 x 1 x 6000): K = 1, f = 0.8 (its config is checked against the budget, issue 13)
    hyb = {"n_candidates": 1, "validation_episodes": 1, "ea_fraction": 0.8, "ea": {"population": 2}}
    rows = [dict(r, config=hyb) if r["method"] == "hybrid" else r for r in rows]
    # SB3 at its RL Zoo sizes spent most of this test (~100 s each of 130 s here) on updates: smaller
    # rollouts, fewer epochs and nets keep the runner path, the budget planning and the curves under test
    sb3_ppo = {"n_steps": 512, "n_epochs": 2}
    rows = [dict(r, config=sb3_ppo) if r["method"] == "sb3_ppo" else r for r in rows]
    if "sb3_sac" in have:
        rows.append({"method": "sb3_sac", "label": "sb3_sac",
                     "config": {"learning_starts": 100, "net_arch": [64, 64], "batch_size": 64}})
    if not rows:
        pytest.skip("no built-in methods registered yet")
    doc = {"name": "real", "tasks": ["thesis/double_pendulum"], "methods": rows, "seeds": 1,
           # 12000 = two double-pendulum episodes: the EA (hard budget) evaluates whole episodes only
           "profiles": {"smoke": {"budget": {"env_steps": 12_000, "eval_every": 6000, "eval_episodes": 1},
                                  "method_scale": {"hybrid": 10.0, "sb3_ppo": 0.5,
                                                   **({"sb3_sac": 0.1} if "sb3_sac" in have else {})}}}}
    exp = tmp_path / "real.yaml"
    exp.write_text(yaml.safe_dump(doc))
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", jobs=2, progress=False)
    errors = {r: store.read_status(store.run_dir(tmp_path / "r", "real", "smoke", r)).get("error")
              for r in res.failed}
    assert res.ok, errors
    for s in runner.expand(exp, "smoke"):
        rd = store.run_dir(tmp_path / "r", "real", "smoke", s.run_id)
        prov = json.loads((rd / "provenance.json").read_text())
        # hard budgets (issue 13): every method stays within its budget (the hybrid keeps a worst-case
        # reserve for its validation episodes, the EA and SB3 spend only whole episodes / rollouts)
        from algorithms import ppo
        slack = 16 * 6000 if ppo.VERSION == "1" and s.method in ("ppo", "hybrid") else 0  # PPO before its hard budget
        assert 0 < prov["env_steps"] <= s.budget["env_steps"] + slack, s.label
        curve = pd.read_parquet(rd / "curve.parquet")
        assert (curve.curve == "main").sum() >= 2, s.label
        if s.method == "ea":
            assert (rd / "extras" / "niches.parquet").exists()


def test_ray_missing_gives_a_clear_error(tmp_path, monkeypatch):
    exp = experiment(tmp_path, seeds=1)
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(RuntimeError, match=r"optional dependency ray.*locobench\[ray\]"):
        runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="ray", progress=False)
    assert not any(p.name == "status.json" for p in (tmp_path / "r").rglob("*"))


def _three_episodes(task, budget, seed, config, log):
    """Returns by itself after 3 episodes, long before its budget (status.json stopped_by "method")."""
    env = budget.make_env(seed)
    for episode in range(3):
        obs, _ = env.reset(seed=seed * 10_000 + episode)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(np.zeros(1, np.float32))
            done = term or trunc
    log.maybe_evaluate(LinearPolicy(np.zeros(task.obs_dim)))
    return LinearPolicy(np.zeros(task.obs_dim))


three_episodes = Method(name="three_episodes", train=_three_episodes)


def test_status_json_says_what_ended_training(tmp_path):
    """env_steps_used is the meter, stopped_by "env_steps" (the meter reached 1500: the metered env cut the
    last episode there) or "method" (returned by itself); neither field changes the run ids."""
    exp = experiment(tmp_path, seeds=1, methods=[{"method": "tests.test_runner:tiny", "label": "tiny"},
                                                 {"method": "tests.test_runner:three_episodes", "label": "three"}])
    ids_before = [s.run_id for s in runner.expand(exp, "smoke")]
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="inline", progress=False)
    assert res.ok
    got = {}
    for s in runner.expand(exp, "smoke"):
        rd = store.run_dir(tmp_path / "r", "tiny", "smoke", s.run_id)
        st = store.read_status(rd)
        prov = json.loads((rd / "provenance.json").read_text())
        assert st["env_steps_used"] == prov["env_steps"] and "stopped_by" not in json.loads((rd / "spec.json").read_text())
        got[s.label] = (st["env_steps_used"], st["stopped_by"])
    assert got["tiny"] == (1500, "env_steps")
    assert got["three"][1] == "method" and 3 <= got["three"][0] < 1500
    assert [s.run_id for s in runner.expand(exp, "smoke")] == ids_before


def test_a_run_stopped_by_wall_s_says_so_in_status(tmp_path):
    """A profile with env_steps 960,000,000 and wall_s 0.5: the run stops on the wall clock after a few
    thousand steps; status.json and `locobench status` say "stopped by wall_s at <used> of 960,000,000"."""
    from bench.analysis.aggregate import score_problem

    doc = {"name": "wall", "tasks": [TASK], "methods": [{"method": "tests.test_runner:tiny", "label": "tiny"}],
           "seeds": 1, "profiles": {"smoke": {"budget": {"env_steps": 960_000_000, "wall_s": 0.5,
                                                         "eval_every": 480_000_000, "eval_episodes": 1}}}}
    exp = tmp_path / "wall.yaml"
    exp.write_text(yaml.safe_dump(doc))
    results = tmp_path / "r"
    assert runner.run_matrix(exp, "smoke", results=results, backend="inline", progress=False).ok
    (spec,) = runner.expand(exp, "smoke")
    rd = store.run_dir(results, "wall", "smoke", spec.run_id)
    st = store.read_status(rd)
    used = st["env_steps_used"]
    assert st["state"] == "done" and st["stopped_by"] == "wall_s" and 0 < used < 960_000_000
    assert used == json.loads((rd / "provenance.json").read_text())["env_steps"]
    out = cli("status", str(exp), "--profile", "smoke", "--results", str(results))
    assert out.returncode == 0, out.stderr
    assert f"done (stopped by wall_s at {used:,} of 960,000,000 env steps)" in out.stdout
    js = json.loads(cli("status", str(exp), "--profile", "smoke", "--results", str(results), "--json").stdout)
    (row,) = js["runs"]
    assert (row["stopped_by"], row["env_steps_used"], row["budget_env_steps"]) == ("wall_s", used, 960_000_000)
    # a record from before these fields reads as it did: done, no stop reason shown
    old = {k: v for k, v in st.items() if k not in ("env_steps_used", "stopped_by")}
    store.atomic_write_bytes(rd / store.STATUS, store.json_bytes(old))
    assert store.unfinished_reason(rd) is None and score_problem(rd) is None
    js = json.loads(cli("status", str(exp), "--profile", "smoke", "--results", str(results), "--json").stdout)
    (row,) = js["runs"]
    assert row["state"] == "done" and row["stopped_by"] is None and row["summary"] == "done"
    out = cli("status", str(exp), "--profile", "smoke", "--results", str(results))
    assert out.returncode == 0 and "stopped by" not in out.stdout


def _env_probe(task, budget, seed, config, log):
    """Records the run process's LOCOBENCH_JOBS and OMP_NUM_THREADS (as extras/env.parquet)."""
    budget.make_env(seed).reset(seed=seed)
    log.extra("env", {"jobs": os.environ.get("LOCOBENCH_JOBS", "<unset>"),
                      "omp": os.environ.get("OMP_NUM_THREADS", "<unset>")})
    return LinearPolicy(np.zeros(4))


env_probe = Method(name="env_probe", train=_env_probe)


@pytest.mark.parametrize("backend", ["local", "inline"])
def test_run_specs_scopes_the_worker_count_and_restores_os_environ(tmp_path, monkeypatch, backend):
    """The run sees LOCOBENCH_JOBS = --jobs; the caller's os.environ is the same after the call (it was set
    and never restored: a later vector env in this process divided its cores by a stale job count)."""
    monkeypatch.delenv("LOCOBENCH_JOBS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    for k in ("MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.delenv(k, raising=False)
    exp = experiment(tmp_path, seeds=1, methods=[{"method": "tests.test_runner:env_probe", "label": "probe"}])
    runner.expand(exp, "smoke")  # imports the task and method modules (some libraries set variables on import)
    before = dict(os.environ)
    res = runner.run_matrix(exp, "smoke", results=tmp_path / "r", jobs=3, backend=backend, progress=False)
    assert res.ok
    lib = {"PYGAME_HIDE_SUPPORT_PROMPT", "PYOPENGL_PLATFORM"}  # set by pygame / mujoco when a run imports them
    assert {k: v for k, v in os.environ.items() if k not in lib} == {k: v for k, v in before.items() if k not in lib}
    (spec,) = runner.expand(exp, "smoke")
    env = pd.read_parquet(store.run_dir(tmp_path / "r", "tiny", "smoke", spec.run_id) / "extras" / "env.parquet")
    assert env["jobs"].tolist() == ["3"]  # passed to the run process even by a forkserver started earlier
    if backend == "inline":  # a user's OMP_NUM_THREADS is kept (a forkserver keeps the value it started with)
        assert env["omp"].tolist() == ["7"]


def test_scoped_environ_restores_set_and_unset_keys(monkeypatch):
    monkeypatch.setenv("LOCOBENCH_T_A", "user")
    monkeypatch.delenv("LOCOBENCH_T_B", raising=False)
    with runner.scoped_environ({"LOCOBENCH_T_A": "1", "LOCOBENCH_T_B": "2"}, override=("LOCOBENCH_T_B",)):
        assert os.environ["LOCOBENCH_T_A"] == "user" and os.environ["LOCOBENCH_T_B"] == "2"
    assert os.environ["LOCOBENCH_T_A"] == "user" and "LOCOBENCH_T_B" not in os.environ
    with pytest.raises(RuntimeError), runner.scoped_environ({"LOCOBENCH_T_B": "3"}, override=("LOCOBENCH_T_B",)):
        raise RuntimeError("the block failed")
    assert "LOCOBENCH_T_B" not in os.environ


def test_an_inline_run_restores_the_global_generators_and_torch_threads(tmp_path):
    """The runner seeds random, numpy and torch and sets one torch thread for the run only: the caller's
    generator states and thread count are the same afterwards (they were left seeded and at 1 thread)."""
    import random

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(2 if threads != 2 else 3)
    want_threads = torch.get_num_threads()
    random.seed(123)
    np.random.seed(123)
    torch.manual_seed(123)
    before = random.random(), np.random.random(), float(torch.rand(1))
    random.seed(123)
    np.random.seed(123)
    torch.manual_seed(123)
    try:
        exp = experiment(tmp_path, seeds=1, methods=[{"method": "tests.test_runner:tiny", "label": "tiny"}])
        assert runner.run_matrix(exp, "smoke", results=tmp_path / "r", backend="inline", progress=False).ok
        assert torch.get_num_threads() == want_threads
        assert (random.random(), np.random.random(), float(torch.rand(1))) == before
    finally:
        torch.set_num_threads(threads)
