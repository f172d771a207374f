"""Gait filmstrips: offscreen renders of the best policy per (task, method label) as a PNG strip
and an animated GIF (reports/<experiment>-<profile>/).

Weights come from ``policy.npz`` (loaded with ``allow_pickle=False``); arrays
with keys ``flat/layers/recurrent`` rebuild a
:class:`algorithms.policies.NetworkPolicy`, an SB3 MlpPolicy ``state_dict`` (the
SB3 baselines) runs through :class:`SB3ArrayPolicy`. Extra per-niche weights, where
a method stores them as ``policy-<name>.npz`` next to ``policy.npz``, get their
own strip. A policy that cannot be rebuilt is listed with the reason.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from bench.analysis.aggregate import Tables  # noqa: E402

NETWORK_KEYS = {"flat", "layers", "recurrent"}


class SB3ArrayPolicy:
    """The deterministic action of a saved Stable-Baselines3 MlpPolicy, in numpy.

    ``policy.npz`` of the SB3 rows holds the policy's ``state_dict`` (plus VecNormalize's
    ``obs_rms.mean/var``). The forward matches SB3's ``predict(deterministic=True)``:
    PPO: Tanh MLP (``mlp_extractor.policy_net``), ``action_net``, clipped to the action box;
    SAC: ReLU MLP (``actor.latent_pi``), ``actor.mu``, tanh, rescaled to the box; TD3: ReLU
    ``actor.mu`` with a final tanh, rescaled. Observations are normalised as in
    :class:`algorithms.sb3.SB3Policy` (clip 10, epsilon 1e-8).
    """

    def __init__(self, arrays: dict[str, np.ndarray], low: np.ndarray, high: np.ndarray,
                 clip_obs: float = 10.0, epsilon: float = 1e-8) -> None:
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self.clip_obs, self.epsilon = clip_obs, epsilon
        self.rms = (arrays["obs_rms.mean"], arrays["obs_rms.var"]) if "obs_rms.mean" in arrays else None
        if "action_net.weight" in arrays:
            self.kind, prefix, self.act_fn = "ppo", "mlp_extractor.policy_net", np.tanh
            self.head = [(arrays["action_net.weight"], arrays["action_net.bias"])]
        elif "actor.latent_pi.0.weight" in arrays:
            self.kind, prefix, self.act_fn = "sac", "actor.latent_pi", _relu
            self.head = [(arrays["actor.mu.weight"], arrays["actor.mu.bias"])]
        elif "actor.mu.0.weight" in arrays:
            self.kind, prefix, self.act_fn = "td3", "actor.mu", _relu
            self.head = []
        else:
            raise ValueError(f"policy.npz has keys {sorted(arrays)}; neither a NetworkPolicy ({sorted(NETWORK_KEYS)}) "
                             "nor an SB3 PPO/SAC/TD3 MlpPolicy state_dict")
        idx = sorted({int(k[len(prefix) + 1:].split(".")[0]) for k in arrays
                      if k.startswith(prefix + ".") and k.endswith(".weight")})
        self.layers = [(arrays[f"{prefix}.{i}.weight"], arrays[f"{prefix}.{i}.bias"]) for i in idx]

    def initial_state(self) -> None:
        return None

    def act(self, obs: np.ndarray, state: Any = None) -> tuple[np.ndarray, None]:
        x = np.asarray(obs, dtype=np.float64)
        if self.rms is not None:
            x = np.clip((x - self.rms[0]) / np.sqrt(self.rms[1] + self.epsilon), -self.clip_obs, self.clip_obs)
            x = x.astype(np.float32).astype(np.float64)
        n = len(self.layers)
        for i, (w, b) in enumerate(self.layers):
            x = w @ x + b
            if self.kind != "td3" or i < n - 1:
                x = self.act_fn(x)
        for w, b in self.head:
            x = w @ x + b
        if self.kind == "ppo":
            return np.clip(x, self.low, self.high), None
        x = np.tanh(x)  # SAC squashes the mean; TD3's last layer is tanh-activated
        return self.low + 0.5 * (x + 1.0) * (self.high - self.low), None


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def load_policy(path: str | Path, task_name: str | None = None) -> Any:
    """A NetworkPolicy, or an :class:`SB3ArrayPolicy` (needs ``task_name`` for the action box), from
    an ``.npz``; raises ValueError naming what is missing."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if NETWORK_KEYS <= set(arrays):
        from algorithms.policies import NetworkPolicy
        return NetworkPolicy.from_arrays(arrays)
    if task_name is None:
        raise ValueError(f"{Path(path).name} has keys {sorted(arrays)}; a NetworkPolicy needs {sorted(NETWORK_KEYS)}")
    from tasks.registry import get_task

    env = get_task(task_name).make_env()
    try:
        low, high = env.action_space.low, env.action_space.high
    finally:
        env.close()
    return SB3ArrayPolicy(arrays, low, high)


def rollout_frames(task_name: str, policy: Any, n_frames: int = 8, every: int = 25, width: int = 240,
                   height: int = 180, seed: int = 0) -> list[np.ndarray]:
    """Frames of one deterministic episode: at reset, then every ``every`` steps (stops at episode end)."""
    from tasks.registry import get_task

    env = get_task(task_name).make_env(render_mode="rgb_array", width=width, height=height)
    try:
        obs, _ = env.reset(seed=seed)
        state = policy.initial_state()
        frames = [np.asarray(env.render())]
        step, done = 0, False
        while len(frames) < n_frames and not done:
            action, state = policy.act(obs, state)
            obs, _, term, trunc, _ = env.step(action)
            done = term or trunc
            step += 1
            if step % every == 0 or done:
                frames.append(np.asarray(env.render()))
        return frames
    finally:
        env.close()


def write_strip(frames: list[np.ndarray], png: str | Path, gif: str | Path | None = None, fps: int = 6) -> Path:
    """Frames side by side as one PNG (and an animated GIF of the same frames)."""
    import imageio.v2 as imageio

    strip = np.concatenate([np.asarray(f, dtype=np.uint8) for f in frames], axis=1)
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(png, strip)
    if gif is not None:
        imageio.mimsave(gif, [np.asarray(f, dtype=np.uint8) for f in frames], duration=1.0 / fps, loop=0)
    return png


def best_runs(tables: Tables) -> list[Any]:
    """The run with the highest final return per (task, label)."""
    if tables.runs.empty:
        return []
    idx = tables.runs.groupby(["task", "label"])["final_return_mean"].idxmax()
    return list(tables.runs.loc[idx].itertuples())


def render_best_policies(tables: Tables, out_dir: str | Path, n_frames: int = 8, every: int = 25,
                         width: int = 240, height: int = 180) -> list[dict]:
    """Render every best policy; returns one dict per policy: title, png, gif, or a note why not."""
    out_dir = Path(out_dir)
    results: list[dict] = []
    for r in best_runs(tables):
        run_dir = Path(r.run_dir)
        files = sorted(run_dir.glob("policy*.npz"))
        base = f"{r.task.replace('/', '_')}-{r.label}"
        if not files:
            results.append({"note": f"{r.task} {r.label} seed {r.seed}: no policy.npz stored"})
            continue
        for f in files:
            tag = f.stem[len("policy"):].lstrip("-")
            title = f"{r.task} - {r.label} (seed {r.seed}, final return {r.final_return_mean:,.1f})" + \
                (f" - {tag}" if tag else "")
            try:
                policy = load_policy(f, r.task)
                frames = rollout_frames(r.task, policy, n_frames, every, width, height)
            except Exception as e:
                results.append({"note": f"{title}: skipped ({type(e).__name__}: {e})"})
                continue
            name = base + (f"-{tag}" if tag else "")
            png = write_strip(frames, out_dir / f"{name}.png", out_dir / f"{name}.gif")
            results.append({"title": title, "png": str(png), "gif": str(out_dir / f"{name}.gif"),
                            "frames": len(frames)})
    return results
