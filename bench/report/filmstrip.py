"""Gait filmstrips: offscreen renders of the best policy per (task, method label) as a PNG strip
and an animated GIF (reports/<experiment>-<profile>/).

Weights come from ``policy.npz`` (loaded with ``allow_pickle=False``); arrays
with keys ``flat/layers/recurrent`` rebuild a
:class:`algorithms.policies.NetworkPolicy`. Extra per-niche weights, where a
method stores them as ``policy-<name>.npz`` next to ``policy.npz``, get their
own strip. Policies that cannot be rebuilt (e.g. SB3) are skipped with a note.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from bench.analysis.aggregate import Tables  # noqa: E402

NETWORK_KEYS = {"flat", "layers", "recurrent"}


def load_policy(path: str | Path) -> Any:
    """A NetworkPolicy from an ``.npz``; raises ValueError naming what is missing."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if not NETWORK_KEYS <= set(arrays):
        raise ValueError(f"{Path(path).name} has keys {sorted(arrays)}; a NetworkPolicy needs {sorted(NETWORK_KEYS)}")
    from algorithms.policies import NetworkPolicy
    return NetworkPolicy.from_arrays(arrays)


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
                policy = load_policy(f)
                frames = rollout_frames(r.task, policy, n_frames, every, width, height)
            except Exception as e:
                results.append({"note": f"{title}: skipped ({type(e).__name__}: {e})"})
                continue
            name = base + (f"-{tag}" if tag else "")
            png = write_strip(frames, out_dir / f"{name}.png", out_dir / f"{name}.gif")
            results.append({"title": title, "png": str(png), "gif": str(out_dir / f"{name}.gif"),
                            "frames": len(frames)})
    return results
