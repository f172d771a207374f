"""The Stable-Baselines3 ``VecEnv`` adapter of :class:`tasks.vector.ThesisVectorEnv`.

The class is built on first use (:func:`sb3_class`; ``tasks.vector.SB3VecEnv`` and ``tasks.vector.to_sb3``
re-export it), so importing this module or :mod:`tasks.vector` imports neither SB3 nor torch.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from tasks.vector import BUDGET_EXHAUSTED, BUDGET_TRUNCATED, ThesisVectorEnv

_SB3_DOC = """A Stable-Baselines3 ``VecEnv`` over a SAME_STEP :class:`ThesisVectorEnv` (``SB3VecEnv(venv)``).

    ``step_wait`` returns (obs, rewards float64, dones, infos): a done env's obs is its next episode's
    first, its info has ``terminal_observation`` and ``TimeLimit.truncated`` (truncated and not
    terminated), as ``DummyVecEnv``/``SubprocVecEnv``; ``reset()`` uses the seeds given by ``seed()``
    once, else continues every env's stream. Closing it closes the vector env.
    """



_CLASS: list[type] = []  # the class, once built


def sb3_class() -> type:
    """The ``SB3VecEnv`` class (a subclass of SB3's ``VecEnv``), built once."""
    if not _CLASS:
        from stable_baselines3.common.vec_env import VecEnv
        _CLASS.append(_make_sb3_class(VecEnv))
    return _CLASS[0]


def __getattr__(name: str) -> Any:
    if name == "SB3VecEnv":
        return sb3_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _step_infos(names: list[str], dones: np.ndarray, term: np.ndarray, trunc: np.ndarray,
                infos: dict[str, Any]) -> list[dict]:
    """SB3's per-env info dicts of a vector env step: the reward terms (a done env's from ``final_info``),
    ``TimeLimit.truncated``, ``terminal_observation`` and the budget flags."""
    cols = [infos[k].tolist() for k in names] if names and names[0] in infos else None
    final = infos.get("final_info", {})
    fcols = [final[k].tolist() for k in names] if names and names[0] in final else None
    out = []
    for i in range(len(dones)):
        src = fcols if dones[i] else cols
        info = {} if src is None else {k: c[i] for k, c in zip(names, src)}
        info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        if BUDGET_EXHAUSTED in infos:   # the step at which the meter's budget ran out
            info[BUDGET_EXHAUSTED] = True
            if infos[BUDGET_TRUNCATED][i]:
                info[BUDGET_TRUNCATED] = True
        if dones[i]:
            info["terminal_observation"] = infos["final_obs"][i]
        out.append(info)
    return out


def _make_sb3_class(VecEnv: type) -> type:
    class _SB3VecEnv(VecEnv):
        __doc__ = _SB3_DOC

        def __init__(self, venv: ThesisVectorEnv) -> None:
            if not isinstance(venv, ThesisVectorEnv):
                raise TypeError(f"SB3VecEnv wraps a ThesisVectorEnv, got {type(venv).__name__}")
            if venv.autoreset_mode is not AutoresetMode.SAME_STEP:
                raise ValueError(f"SB3VecEnv needs autoreset_mode SAME_STEP, the vector env has "
                                 f"{venv.autoreset_mode.value}")
            self.venv = venv
            super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
            self._actions: np.ndarray | None = None

        def reset(self) -> np.ndarray:
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
            obs, _ = self.venv.reset(seed=seeds)
            self._reset_seeds()
            self._reset_options()
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
            obs, rew, term, trunc, infos = self.venv.step(self._actions)
            dones = term | trunc
            for i in np.flatnonzero(dones).tolist():
                self.reset_infos[i] = {}
            return obs, rew, dones, _step_infos(self.venv.term_names, dones, term, trunc, infos)

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            raise AttributeError("SB3VecEnv: the sub-envs of a ThesisVectorEnv have no attributes to set")

        def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list:
            raise AttributeError(f"SB3VecEnv: the sub-envs of a ThesisVectorEnv have no method {method_name!r}")

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

    _SB3VecEnv.__name__ = _SB3VecEnv.__qualname__ = "SB3VecEnv"
    _SB3VecEnv.__module__ = "tasks.vector"
    return _SB3VecEnv


def to_sb3(venv: Any) -> Any:
    """An SB3 ``VecEnv`` of ``venv``: a :class:`ThesisVectorEnv` is wrapped in :class:`SB3VecEnv`; an SB3
    ``VecEnv`` (what :meth:`Budget.make_vec_env` gives for gym/ and dmc/ tasks) is returned as it is."""
    from stable_baselines3.common.vec_env import VecEnv
    if isinstance(venv, ThesisVectorEnv):
        return sb3_class()(venv)
    if isinstance(venv, VecEnv):
        return venv
    raise TypeError(f"to_sb3: expected a ThesisVectorEnv or an SB3 VecEnv, got {type(venv).__name__}")


__all__ = ["sb3_class", "to_sb3"]
