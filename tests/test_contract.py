"""A plugin method defined here trains through the contract, loaded by entry point and by module path."""
import numpy as np
import pytest

from algorithms import registry
from algorithms.base import EVAL_SEED_BASE, Budget, Method, RunLog, TrainedPolicy, evaluate_policy
from algorithms.policies import NetworkPolicy, PolicySpec
from tasks.registry import get_task


def hill_climb(task, budget, seed, config, log):
    """Random-search hill climbing on the mean network (a test plugin)."""
    rng = np.random.default_rng(seed)
    spec = PolicySpec((task.obs_dim, 8, task.act_dim))
    best, best_ret = spec.xavier(rng), -np.inf
    env = budget.make_env(seed)
    while not budget.spent():
        cand = best + config.get("step", 0.1) * rng.standard_normal(spec.n_params)
        pol = NetworkPolicy(spec, cand)
        obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(pol.act(obs, None)[0])
            ret += r
            done = term or trunc
        if ret > best_ret:
            best, best_ret = cand, ret
        log.scalars(best_return=best_ret)
        log.maybe_evaluate(NetworkPolicy(spec, best))
    env.close()
    return NetworkPolicy(spec, best)


PLUGIN = Method(name="hill_climb", train=hill_climb, default_config=lambda task: {"step": 0.1},
                description="test plugin: hill climbing")


def _train_through_contract(method: Method):
    task = get_task("thesis/double_pendulum")
    b = Budget(env_steps=2000, eval_every=500, eval_episodes=1).bind(lambda s: task.make_env(s))
    log = RunLog(b, evaluator=lambda pol: evaluate_policy(lambda s: task.make_env(s), pol, [EVAL_SEED_BASE]))
    pol = method.train(task, b, 0, method.resolve_config(task, {}), log)
    assert isinstance(pol, TrainedPolicy)
    assert b.meter.count >= 2000 and len(log.curve) >= 2 and log.scalar_rows
    final = log.evaluate(pol)
    assert np.isfinite(final["return_mean"]) and final["return_mean"] > 0
    return pol


def test_plugin_by_module_path():
    m = registry.get_method(f"{__name__}:PLUGIN")
    assert m.train is hill_climb and m.resolve_config(None, {"step": 0.2}) == {"step": 0.2}
    with pytest.raises(KeyError, match="stepp"):
        m.resolve_config(None, {"stepp": 1})
    _train_through_contract(m)
    bare = registry.get_method(f"{__name__}:hill_climb")   # a bare train function is wrapped
    assert bare.train is hill_climb and bare.description.startswith("Random-search")


def _installed_plugin(tmp_path, monkeypatch, dist_name: str, entry_point: str) -> None:
    """A real distribution on sys.path whose entry_points.txt has ``entry_point`` (importlib.metadata)."""
    dist = tmp_path / f"{dist_name.replace('-', '_')}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist_name}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{registry.ENTRY_POINT_GROUP}]\n{entry_point}\n")
    monkeypatch.syspath_prepend(str(tmp_path))


def test_plugin_by_entry_point(tmp_path, monkeypatch):
    """A real distribution on sys.path whose entry_points.txt names the plugin (importlib.metadata)."""
    _installed_plugin(tmp_path, monkeypatch, "locobench-test-plugin", f"hill_climb_ep = {__name__}:PLUGIN")
    assert "hill_climb_ep" in registry._entry_points()
    m = registry.get_method("hill_climb_ep")
    assert m.name == "hill_climb_ep" and m.train is hill_climb
    assert ("hill_climb_ep", f"plugin {__name__}:PLUGIN", "test plugin: hill climbing") in registry.list_methods()
    _train_through_contract(m)


def test_builtins_registered():
    names = {n for n, _, _ in registry.list_methods()}
    assert {"ppo", "sb3_ppo", "sb3_sac", "sb3_td3"} <= names
    with pytest.raises(registry.UnknownMethodError, match="no_such_method"):
        registry.get_method("no_such_method")


def _positive_step(task, config):
    if not config["step"] > 0:
        raise ValueError(f"config 'step'={config['step']!r} must be > 0")


CHECKED = Method(name="hill_climb_checked", train=hill_climb, default_config=lambda task: {"step": 0.1},
                 check=_positive_step, check_budget=lambda t, c, b: None, version="7",
                 description="test plugin with a check")


def test_plugin_keeps_its_check_under_any_name(tmp_path, monkeypatch):
    """By module path (named by the path) and under an entry-point alias, the Method is the same but its name."""
    _installed_plugin(tmp_path, monkeypatch, "locobench-alias", f"some_alias = {__name__}:CHECKED")
    for name in (f"{__name__}:CHECKED", "some_alias"):
        m = registry.get_method(name)
        assert m.name == name and m.check is _positive_step and m.check_budget is CHECKED.check_budget
        assert (m.version, m.description, m.accepts_any_config) == ("7", "test plugin with a check", False)
        with pytest.raises(ValueError, match="'step'=-1 must be > 0"):
            m.resolve_config(None, {"step": -1})
        with pytest.raises(KeyError, match="stepp"):
            m.resolve_config(None, {"stepp": 1})


def test_a_bare_train_function_takes_no_config_keys():
    bare = registry.get_method(f"{__name__}:hill_climb")
    assert bare.resolve_config(None, {}) == {}
    with pytest.raises(KeyError, match=r"'step'; allowed keys: \[\]"):
        bare.resolve_config(None, {"step": 0.2})
