"""SB3 policies saved as policy.npz act as SB3's own predict(deterministic=True) does."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from bench.report.filmstrip import SB3ArrayPolicy


@pytest.mark.parametrize("kind", ["ppo", "sac", "td3"])
def test_sb3_array_policy_matches_sb3_predict(kind):
    import stable_baselines3 as sb3
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    from algorithms.sb3 import SB3Policy

    env = gym.make("Pendulum-v1")  # action box [-2, 2]: the rescale and clip matter
    algo = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[kind]
    model = algo("MlpPolicy", env, seed=3, device="cpu", policy_kwargs={"net_arch": [32, 16]})
    rng = np.random.default_rng(0)
    rms = None
    if kind == "ppo":  # VecNormalize statistics, as the sb3_ppo rows store them
        rms = RunningMeanStd(shape=(3,))
        rms.mean, rms.var = rng.normal(size=3), rng.uniform(0.5, 2.0, size=3)
        with __import__("torch").no_grad():  # large outputs so the clip to the box is exercised
            model.policy.action_net.weight.mul_(500.0)
    ref = SB3Policy(model, rms)
    mine = SB3ArrayPolicy(ref.to_arrays(), env.action_space.low, env.action_space.high)
    assert mine.kind == kind
    obs = rng.normal(scale=3.0, size=(50, 3)).astype(np.float32)
    a_ref = np.array([ref.act(o, None)[0] for o in obs])
    a_mine = np.array([mine.act(o)[0] for o in obs])
    np.testing.assert_allclose(a_mine, a_ref, rtol=1e-5, atol=1e-5)
    if kind == "ppo":
        assert (np.abs(a_ref) == 2.0).any() and (np.abs(a_ref) < 2.0).any()


def test_unknown_keys_are_named():
    with pytest.raises(ValueError, match=r"has keys \['w'\]; neither a NetworkPolicy"):
        SB3ArrayPolicy({"w": np.zeros(2)}, np.zeros(1), np.ones(1))
