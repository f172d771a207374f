"""Stable-Baselines3 baselines (PPO, SAC, TD3) through the locobench method contract.

Each trains on the budget's metered envs (``budget.make_vec_env``), evaluates via
``log.maybe_evaluate`` with a deterministic wrapper around ``model.predict``,
and never passes the step budget (the harness's hard budget). SB3's PPO collects
whole rollouts of ``n_steps * n_envs`` steps and checks ``total_timesteps`` only
between them, so we pass the whole rollouts that fit: ``total_timesteps =
floor(remaining / (n_steps n_envs)) n_steps n_envs`` (every step spent is learned
from; up to one rollout of the budget stays unspent; a budget below one rollout is
refused before any compute). SAC/TD3 step ``n_envs`` envs at a time: ``total_timesteps
= floor(remaining / n_envs) n_envs``, and since SB3 collects ``train_freq`` steps before it
checks ``total_timesteps``, the callback ends collection when the next step would pass the
budget inside such a collection (with the default ``train_freq`` 1 that never triggers and
the run ends exactly on ``total_timesteps``). A wall-clock limit stops at the next step.
So SB3 never reaches the meter's refusal; where its last step lands on the budget, the metered env's
end of every episode there (``budget_truncated``) is SB3's own end of ``learn`` and is not passed on
(:func:`algorithms.metering.strip_budget_ends`): SB3 sees the env exactly as before the meter enforced
the budget, and its numbers are unchanged.

Mid-run checkpoints (``checkpoints=True``): at the start of each SB3 collection (PPO: after a rollout and
its train(); SAC/TD3: after every ``train_freq`` steps and their gradient steps), once ``checkpoint_every``
env steps passed, the run's whole state is offered (:mod:`algorithms.sb3_checkpoint`: model, optimizers,
replay buffer, counters, VecNormalize, every env mid-episode, the process RNGs). A resumed run rebuilds
model and envs as before, puts the state back and continues ``learn`` with ``reset_num_timesteps=False``
and the saved ``total_timesteps``, so it ends with an uninterrupted run's numbers bit for bit. Envs in
subprocesses (``SubprocVecEnv``) are not captured: such a run saves no checkpoint (provenance's
``checkpoint_unsupported`` says why).

Defaults are RL Zoo's MuJoCo hyper-parameters (rl-baselines3-zoo
``hyperparams/{ppo,sac,td3}.yml``, the generic MuJoCo entries): PPO n_steps
2048, batch 64, 10 epochs, gae 0.95, gamma 0.99, lr 3e-4, clip 0.2, observation
and reward normalisation (VecNormalize); SAC learning_starts 10000, batch 256,
buffer 1e6, auto entropy; TD3 learning_starts 10000, Gaussian action noise 0.1,
net [400, 300], lr 1e-3, batch 256. Rule for small budgets: learning_starts is
capped at 10% of the step budget (``min(learning_starts, env_steps // 10)``), so
a short run still spends 90% of its steps learning. Every value is a config key.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from algorithms.base import Budget, BudgetError, Method, RunLog
from algorithms.registry import register
from algorithms.torch_private import torch_scope
from algorithms.sb3_config import MODELS

VERSION = "2"  # 2: hard budget (PPO whole rollouts that fit; SAC/TD3 never past it)

#: One line per config key of any of the three (from the config models, :mod:`algorithms.sb3_config`).
CONFIG_DOC: dict[str, str] = {name: f.description or "" for model in MODELS.values()
                              for name, f in model.model_fields.items()}
_SPECIAL = ("policy", "n_envs", "subprocess_envs", "net_arch", "normalize", "action_noise_std")


class SB3Policy:
    """Deterministic :class:`~algorithms.base.TrainedPolicy` around an SB3 model (``predict(deterministic=True)``).

    With VecNormalize the observation statistics are applied before ``predict``.
    """

    def __init__(self, model: Any, obs_rms: Any = None, clip_obs: float = 10.0, epsilon: float = 1e-8) -> None:
        self.model, self.obs_rms, self.clip_obs, self.epsilon = model, obs_rms, clip_obs, epsilon

    def initial_state(self) -> None:
        return None

    def _norm(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        return np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                       -self.clip_obs, self.clip_obs).astype(np.float32)

    def act(self, obs: np.ndarray, state: Any) -> tuple[np.ndarray, None]:
        a, _ = self.model.predict(self._norm(np.asarray(obs)), deterministic=True)
        return np.asarray(a), None

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {k: v.detach().cpu().double().numpy() for k, v in self.model.policy.state_dict().items()}
        if self.obs_rms is not None:
            out["obs_rms.mean"] = np.asarray(self.obs_rms.mean, dtype=np.float64)
            out["obs_rms.var"] = np.asarray(self.obs_rms.var, dtype=np.float64)
        return out

    def frozen(self) -> "SB3Policy":
        """A copy whose obs statistics no longer follow training (for the returned policy)."""
        import copy
        return SB3Policy(self.model, copy.deepcopy(self.obs_rms), self.clip_obs, self.epsilon)


def _resolve(kind: str, task: Any, config: dict | None) -> dict:
    """``sb3_<kind>``'s defaults with ``config`` on top, checked by its config model."""
    return MODELS[kind].resolve(task, config)


def _train(kind: str, task: Any, budget: Budget, seed: int, config: dict, log: RunLog) -> SB3Policy:
    from stable_baselines3.common.logger import Logger

    cfg = _resolve(kind, task, config)
    saved = log.checkpoint.restore()   # a resumed run: its state at its last collection boundary
    total = int(saved["total"]) if saved is not None else _planned_total(kind, cfg, budget)
    venv, norm = _make_venv(kind, cfg, budget, seed)
    model = _make_model(kind, cfg, venv, budget, seed)
    # SB3's default logger (utils.configure_logger -> logger.configure(None, [""])) makes an empty
    # tempdir/SB3-<date> folder per run; a Logger with no output formats keeps the values
    # (name_to_value, read by _log_scalars) and writes nothing anywhere
    model.set_logger(Logger(folder=None, output_formats=[]))
    if saved is not None:
        _restore(model, venv, saved)
    policy = SB3Policy(model, norm.obs_rms if norm is not None else None)
    offer = _checkpointer(kind, log, model, venv, total)
    try:
        # a resumed run continues SB3's own counters (reset_num_timesteps=False: no env reset, the same
        # total_timesteps, so the same progress schedule) from the boundary its checkpoint saved
        model.learn(total_timesteps=total - int(model.num_timesteps),
                    callback=_hook(kind, cfg, budget, log, policy, offer, resumed=saved is not None),
                    reset_num_timesteps=saved is None, progress_bar=False)
        _log_scalars(model, log)
    finally:
        venv.close()
    return policy.frozen()


def _planned_total(kind: str, cfg: dict, budget: Budget) -> int:
    """SB3's ``total_timesteps``: the whole rollouts (PPO) or steps of all envs (SAC/TD3) that fit in what
    the budget leaves; a budget below one is refused before any compute."""
    n_envs = int(cfg["n_envs"])
    remaining = int(budget.env_steps) - budget.meter.count
    chunk = int(cfg["n_steps"]) * n_envs if kind == "ppo" else n_envs   # steps SB3 takes between budget checks
    total = remaining // chunk * chunk
    if total <= 0:
        raise BudgetError(f"sb3_{kind}: budget 'env_steps'={budget.env_steps} leaves {remaining} steps, fewer than "
                          f"one {'rollout (n_steps x n_envs' if kind == 'ppo' else 'step of all envs (n_envs'} "
                          f"= {chunk})")
    return total


def _make_venv(kind: str, cfg: dict, budget: Budget, seed: int) -> tuple[Any, Any]:
    """The metered training envs (and PPO's VecNormalize, or None): SB3's own DummyVecEnv / SubprocVecEnv
    (the reference baseline), not the batched thesis vector env."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = _planned_ends(budget.make_vec_env(int(cfg["n_envs"]), 1000 * int(seed),
                                             subprocess=cfg["subprocess_envs"], batched=False))
    norm = None
    if kind == "ppo" and cfg["normalize"]:
        venv = norm = VecNormalize(venv, gamma=float(cfg["gamma"]))
    return venv, norm


def _hook(kind: str, cfg: dict, budget: Budget, log: RunLog, policy: SB3Policy, offer: Any,
          resumed: bool) -> Any:
    """The SB3 callback of a run: evaluate after each update (PPO: at each rollout start; SAC/TD3: each step);
    stop on the wall limit and (SAC/TD3) before a ``train_freq`` collection would pass the budget; offer a
    checkpoint at each collection start (``offer``, None: off). A resumed run's first collection start is
    the boundary its checkpoint saved, after that boundary's scalars and evaluation: it does nothing."""
    from stable_baselines3.common.callbacks import BaseCallback

    n_envs = int(cfg["n_envs"])
    wall_over = budget.wall_over   # (remembers "wall_s" as the budget's stopped_by)

    class Hook(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.resumed = resumed

        def _on_rollout_start(self) -> None:
            if self.resumed:
                self.resumed = False
                return
            if kind == "ppo":
                _log_scalars(self.model, log)   # the last train() call's losses (SB3 dumps them later)
                log.maybe_evaluate(policy, iteration=int(self.model._n_updates // max(1, int(cfg["n_epochs"]))))
            if offer is not None:
                offer()

        def _on_step(self) -> bool:
            if kind != "ppo":
                if self.num_timesteps % 1000 < n_envs:
                    _log_scalars(self.model, log)
                log.maybe_evaluate(policy)
            if wall_over():
                return False
            if kind != "ppo" and budget.meter.count + n_envs > budget.env_steps:
                # SB3 goes on collecting until train_freq steps are in; stop if this collection is not done
                return int(self.locals.get("num_collected_steps", 0)) >= int(cfg["train_freq"])
            return True   # PPO: total_timesteps ends SB3's own loop on the last whole rollout that fits

    return Hook()


def _checkpointer(kind: str, log: RunLog, model: Any, venv: Any, total: int) -> Any:
    """``offer()`` for the hook's boundaries: ``log.checkpoint.offer`` of the run's whole state
    (:mod:`algorithms.sb3_checkpoint`). None when checkpoints are off, or when the envs' state cannot be
    captured (SubprocVecEnv, an env of unknown parts): then the run saves none and its provenance says why
    (``checkpoint_unsupported``) instead of resuming to other numbers."""
    from algorithms import sb3_checkpoint as ck

    if not log.checkpoint.enabled:
        return None
    try:
        ck.vec_state(venv)
    except ck.NotCapturable as e:
        log.checkpoint.unsupported = f"sb3_{kind} saves no checkpoints: {e}"
        return None

    def state() -> dict:
        return {"total": int(total), "model": ck.model_state(model), "venv": ck.vec_state(venv),
                "rng": ck.rng_state()}
    return lambda: log.checkpoint.offer(state)


def _restore(model: Any, venv: Any, saved: dict) -> None:
    """Put a checkpoint's state into a model and envs built as the saved run built them; the process RNGs
    last (building the model seeded them)."""
    from algorithms import sb3_checkpoint as ck

    ck.load_model_state(model, saved["model"])
    ck.load_vec_state(venv, saved["venv"])
    ck.load_rng_state(saved["rng"])


def _make_model(kind: str, cfg: dict, venv: Any, budget: Budget, seed: int) -> Any:
    """The SB3 model of ``kind`` on ``venv``: the config's SB3 keyword arguments, the small-budget rule
    for ``learning_starts`` and TD3's Gaussian action noise."""
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = {k: v for k, v in cfg.items() if k not in _SPECIAL}
    kwargs["policy_kwargs"] = {"net_arch": list(cfg["net_arch"])}
    if kind in ("sac", "td3"):
        # small-budget rule: at most 10% of the budget is random warm-up
        kwargs["learning_starts"] = int(min(int(cfg["learning_starts"]), budget.env_steps // 10))
    if kind == "td3":
        act_dim = int(np.prod(venv.action_space.shape))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(act_dim), float(cfg["action_noise_std"]) * np.ones(act_dim))
    algo = {"ppo": PPO, "sac": SAC, "td3": TD3}[kind]
    return algo("MlpPolicy", venv, seed=int(seed), device="cpu", verbose=0, **kwargs)


def _planned_ends(venv: Any) -> Any:
    """``venv`` wrapped so that the episodes the budget alone ended at SB3's last planned step are not
    ended (SB3 plans ``total_timesteps`` within the budget and bootstraps its last rollout itself)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from algorithms.metering import strip_budget_ends

    class PlannedEnds(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            dones, infos = strip_budget_ends(dones, infos)
            return obs, rewards, dones, infos

    return PlannedEnds(venv)


def _log_scalars(model: Any, log: RunLog) -> None:
    vals = {k.replace("/", "_"): float(v) for k, v in getattr(model.logger, "name_to_value", {}).items()
            if k.startswith("train/") and isinstance(v, (int, float, np.floating)) and np.isfinite(v)}
    if vals:
        log.scalars(**vals)


def _method(kind: str, desc: str) -> Method:
    def train(task: Any, budget: Budget, seed: int, config: dict, log: RunLog) -> SB3Policy:
        # tiny nets: one torch thread (threads only add overhead and non-determinism); SB3 seeds torch's
        # global RNG itself (``seed=``), and the scope restores the caller's thread count and RNG state
        with torch_scope(threads=1):
            return _train(kind, task, budget, seed, config, log)
    train.__doc__ = desc
    return register(Method(name=f"sb3_{kind}", train=train, config_model=MODELS[kind], description=desc,
                           version=VERSION, checkpoints=True))


SB3_PPO = _method("ppo", "Stable-Baselines3 PPO, RL Zoo MuJoCo defaults")
SB3_SAC = _method("sac", "Stable-Baselines3 SAC, RL Zoo MuJoCo defaults")
SB3_TD3 = _method("td3", "Stable-Baselines3 TD3, RL Zoo MuJoCo defaults")
