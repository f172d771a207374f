"""The whole state of a Stable-Baselines3 run at a collection boundary, for mid-run checkpoints.

:mod:`algorithms.sb3` offers this state at the start of each SB3 collection (``on_rollout_start``: PPO
after a rollout + train iteration, SAC/TD3 after every ``train_freq`` steps and their gradient steps),
where nothing is in flight but the envs' episodes. SB3 does not reset its envs there, so the state
holds every env *mid-episode*:

* the model (:func:`model_state`): every module of the policy (actor, critics, targets, log_std) and its
  optimizers, SAC's ``log_ent_coef`` and its optimizer, the replay buffer (the filled part of every
  array, ``pos``, ``full``), SB3's counters (``num_timesteps``, ``_n_updates``, ``_episode_num``,
  ``_current_progress_remaining``), ``_last_obs``, ``_last_episode_starts``, ``_last_original_obs``,
  the episode info buffers, the logger's pending values (read by the harness's scalars) and the
  action space's generator (SAC/TD3's warm-up actions);
* the vector env (:func:`vec_state`): every SB3 wrapper's data (VecNormalize's running statistics,
  return accumulators, last obs and reward), DummyVecEnv's buffers and seeds, and each sub-env's
  Gymnasium wrapper chain: the wrappers' counters and flags, the env's counters, its generators (the
  motor noise, the next reset's noise) and its whole ``MjData`` (copied with ``mj_copyData``, so the
  next physics step starts from the bits an uninterrupted run has);
* the process RNGs SB3 draws from (:func:`rng_state`): torch's (policy sampling, TD3's target noise),
  numpy's global one (minibatch order, replay sampling, TD3's Gaussian action noise) and Python's.

What cannot be captured is refused (:class:`NotCapturable`): envs in subprocesses (``SubprocVecEnv``)
and env layers holding objects other than plain data, generators, MuJoCo data or known constants
(dm_control environments, say). Such a run saves no checkpoints and says why
(``checkpoint_unsupported`` in its provenance) rather than resuming to other numbers.
"""
from __future__ import annotations

import collections
import copy
import pickle
import random
from typing import Any

import numpy as np

#: SB3 model attributes that training changes (besides modules, optimizers and buffers)
MODEL_ATTRS = ("num_timesteps", "_episode_num", "_current_progress_remaining", "_n_updates", "_last_obs",
               "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")
_PLAIN = (type(None), bool, int, float, complex, str, bytes, np.ndarray, np.generic, np.dtype)


class NotCapturable(TypeError):
    """A part of the run whose state this module cannot capture and restore exactly (the message says which)."""


# -- plain data, generators, MuJoCo data -------------------------------------------------------------

def _is_plain(v: Any) -> bool:
    """Data that a deep copy captures exactly: scalars, arrays and containers of them."""
    if isinstance(v, _PLAIN):
        return True
    if isinstance(v, (list, tuple, collections.deque)):
        return all(_is_plain(x) for x in v)
    if isinstance(v, dict):
        return all(_is_plain(k) and _is_plain(x) for k, x in v.items())
    return False


def _rng_get(g: np.random.Generator | None) -> dict | None:
    return None if g is None else copy.deepcopy(g.bit_generator.state)


def _rng_set(g: np.random.Generator | None, state: dict | None) -> np.random.Generator | None:
    """``g`` (or a new generator of the saved kind) set to ``state``; in place when ``g`` exists, so that
    whoever holds ``g`` draws the restored stream."""
    if state is None:
        return None
    if g is None or type(g.bit_generator).__name__ != state["bit_generator"]:
        g = np.random.Generator(getattr(np.random, state["bit_generator"])())
    g.bit_generator.state = copy.deepcopy(state)
    return g


def _constant_types() -> tuple[type, ...]:
    """Objects an env layer may hold that training never changes (or whose state is kept elsewhere: the
    meter is the harness's; a renderer only draws ``MjData``)."""
    import gymnasium
    import mujoco

    from algorithms.base import StepMeter
    from tasks.base import Body

    found = [gymnasium.Env, gymnasium.envs.registration.EnvSpec, mujoco.MjModel, Body, StepMeter]
    try:   # Gymnasium MuJoCo envs' renderer (reference tasks gym/...): training never renders
        from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer
        found.append(MujocoRenderer)
    except ImportError:
        pass
    return tuple(found)


def _layer_state(obj: Any, skip: tuple[str, ...] = ()) -> dict[str, tuple[str, Any]]:
    """Every instance attribute of one env layer that can change, as (kind, value): a space's generator,
    a generator, an ``MjData``, plain data; constants are left out, anything else is refused
    (:class:`NotCapturable`)."""
    import gymnasium
    import mujoco

    consts, out = _constant_types(), {}
    for k, v in vars(obj).items():
        if k in skip:
            continue
        if isinstance(v, gymnasium.spaces.Space):
            out[k] = ("space", _rng_get(v._np_random))
        elif isinstance(v, consts):
            continue
        elif isinstance(v, np.random.Generator):
            out[k] = ("rng", _rng_get(v))
        elif isinstance(v, mujoco.MjData):
            out[k] = ("mjdata", pickle.dumps(v, protocol=pickle.HIGHEST_PROTOCOL))
        elif _is_plain(v):
            out[k] = ("plain", copy.deepcopy(v))
        else:
            raise NotCapturable(f"{type(obj).__name__}.{k} is a {type(v).__name__}: its state is not captured")
    return out


def _load_layer(obj: Any, state: dict[str, tuple[str, Any]]) -> None:
    """Put :func:`_layer_state`'s values back into ``obj`` (generators and ``MjData`` in place)."""
    import mujoco

    for k, (kind, v) in state.items():
        cur = getattr(obj, k, None)
        if kind == "space":
            cur._np_random = _rng_set(cur._np_random, v)
        elif kind == "rng":
            setattr(obj, k, _rng_set(cur, v))
        elif kind == "mjdata":
            mujoco.mj_copyData(cur, cur.model, pickle.loads(v))   # every field, in place (the env's data)
        else:
            setattr(obj, k, copy.deepcopy(v))


# -- envs ----------------------------------------------------------------------------------------------

def env_state(env: Any) -> list[dict]:
    """One Gymnasium env's state: each layer of its wrapper chain, outermost first."""
    import gymnasium

    layers = [env]
    while isinstance(layers[-1], gymnasium.Wrapper):
        layers.append(layers[-1].env)
    return [_layer_state(x, skip=("env",)) for x in layers]


def load_env_state(env: Any, state: list[dict]) -> None:
    """Restore :func:`env_state` into ``env`` (the same wrapper chain, built the same way)."""
    import gymnasium

    for s in state:
        _load_layer(env, s)
        env = env.env if isinstance(env, gymnasium.Wrapper) else None


def _vec_layers(venv: Any) -> list[Any]:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

    layers = [venv]
    while isinstance(layers[-1], VecEnvWrapper):
        layers.append(layers[-1].venv)
    if not isinstance(layers[-1], DummyVecEnv):
        raise NotCapturable(f"{type(layers[-1]).__name__}: the envs' state is captured in this process only "
                            "(DummyVecEnv; set subprocess_envs: false)")
    return layers


def _running_stats(obj: Any) -> dict:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    return {k: copy.deepcopy(vars(v)) for k, v in vars(obj).items() if isinstance(v, RunningMeanStd)}


def vec_state(venv: Any) -> dict:
    """An SB3 vector env's state: every wrapper's data (VecNormalize's running statistics too), the
    DummyVecEnv's buffers and each sub-env's :func:`env_state`."""
    layers = _vec_layers(venv)
    skip = ("venv", "envs", "class_attributes")
    wrappers = []
    for x in layers:
        stats = _running_stats(x)
        wrappers.append({"data": _layer_state(x, skip=skip + tuple(stats)), "stats": stats})
    return {"layers": wrappers, "envs": [env_state(e) for e in layers[-1].envs]}


def load_vec_state(venv: Any, state: dict) -> None:
    """Restore :func:`vec_state` into ``venv`` (the same wrappers over the same envs)."""
    layers = _vec_layers(venv)
    for x, s in zip(layers, state["layers"], strict=True):
        _load_layer(x, s["data"])
        for k, v in s["stats"].items():
            vars(getattr(x, k)).update(copy.deepcopy(v))   # in place: the policy holds VecNormalize's obs_rms
    for e, s in zip(layers[-1].envs, state["envs"], strict=True):
        load_env_state(e, s)


# -- the model and the process RNGs --------------------------------------------------------------------

def _optimizers(model: Any) -> dict[str, Any]:
    """The model's optimizers by name: PPO's one, SAC/TD3's actor and critic ones, SAC's entropy one."""
    p = model.policy
    found = {"policy": getattr(p, "optimizer", None),
             "actor": getattr(getattr(p, "actor", None), "optimizer", None),
             "critic": getattr(getattr(p, "critic", None), "optimizer", None),
             "ent_coef": getattr(model, "ent_coef_optimizer", None)}
    return {k: v for k, v in found.items() if v is not None}


def _replay_state(rb: Any) -> dict | None:
    """The filled part of every array of a replay buffer, with ``pos`` and ``full`` (a buffer not yet full
    holds zeros past ``pos``; they are not stored). The arrays are views, not copies (a full 1e6 buffer is
    hundreds of MB): the checkpoint pickles the state as soon as it is made, before SB3 writes again."""
    if rb is None:
        return None
    n = rb.buffer_size if rb.full else rb.pos
    arrays = {k: v[:n] for k, v in vars(rb).items() if isinstance(v, np.ndarray)}
    return {"arrays": arrays, "pos": int(rb.pos), "full": bool(rb.full), "size": int(rb.buffer_size)}


def _load_replay(rb: Any, state: dict | None) -> None:
    if state is None:
        return
    if state["size"] != rb.buffer_size:
        raise ValueError(f"replay buffer of {rb.buffer_size} rows, the checkpoint's has {state['size']}")
    for k, v in state["arrays"].items():
        getattr(rb, k)[:len(v)] = v
    rb.pos, rb.full = state["pos"], state["full"]


def _logger_state(logger: Any) -> dict:
    return {k: copy.deepcopy(getattr(logger, k)) for k in ("name_to_value", "name_to_count", "name_to_excluded")}


def model_state(model: Any) -> dict:
    """An SB3 model's training state (module doc): modules, optimizers, entropy coefficient, replay buffer,
    counters, last observations, logger values and the action space's generator."""
    import torch

    log_ent = getattr(model, "log_ent_coef", None)
    return {"policy": {k: v.detach().clone() for k, v in model.policy.state_dict().items()},
            "optimizers": {k: copy.deepcopy(o.state_dict()) for k, o in _optimizers(model).items()},
            "log_ent_coef": None if log_ent is None else log_ent.detach().clone(),
            "attrs": {k: copy.deepcopy(getattr(model, k)) for k in MODEL_ATTRS},
            "replay": _replay_state(getattr(model, "replay_buffer", None)),
            "logger": _logger_state(model.logger),
            "action_space": _rng_get(model.action_space._np_random),
            "torch_version": torch.__version__}


def load_model_state(model: Any, state: dict) -> None:
    """Restore :func:`model_state` into ``model`` (built with the same config and seed)."""
    import torch

    model.policy.load_state_dict(state["policy"])
    opts = _optimizers(model)
    if set(opts) != set(state["optimizers"]):
        raise ValueError(f"optimizers {sorted(opts)}, the checkpoint has {sorted(state['optimizers'])}")
    for k, o in opts.items():
        o.load_state_dict(state["optimizers"][k])
    if state["log_ent_coef"] is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(state["log_ent_coef"])
    for k, v in state["attrs"].items():
        setattr(model, k, copy.deepcopy(v))
    _load_replay(getattr(model, "replay_buffer", None), state["replay"])
    for k, v in state["logger"].items():
        getattr(model.logger, k).clear()
        getattr(model.logger, k).update(copy.deepcopy(v))
    model.action_space._np_random = _rng_set(model.action_space._np_random, state["action_space"])


def rng_state() -> dict:
    """The process RNGs SB3 draws from: torch's, numpy's global one and Python's."""
    import torch

    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def load_rng_state(state: dict) -> None:
    import torch

    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
