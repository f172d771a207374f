"""Gait replays (bench/report/replay.py): the recorded episode is the harness's evaluation episode,
poses are MuJoCo's forward kinematics, files stay small, and the viewer draws in headless Chromium."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from algorithms.base import eval_seeds, evaluate_policy
from algorithms.policies import NetworkPolicy, PolicySpec
from bench.report import replay
from bench.run import store
from tasks.registry import get_task

DP = "thesis/double_pendulum"



def red(img: np.ndarray) -> np.ndarray:
    """Pixels of the double pendulum's first pole (red) in an RGB image."""
    return (img[..., 0] > img[..., 1] + 60) & (img[..., 0] > img[..., 2] + 60)


def blue(img: np.ndarray) -> np.ndarray:
    """Pixels of its second pole (blue)."""
    return (img[..., 2] > img[..., 0] + 60) & (img[..., 2] > img[..., 1] + 60)

def _policy(task: str, seed: int = 0, scale: float = 1.0) -> NetworkPolicy:
    spec = PolicySpec(tuple(get_task(task).layers), 0, "float64")
    return NetworkPolicy(spec, scale * spec.xavier(np.random.default_rng(seed)))


def _run_dir(root: Path, seed: int = 3, task: str = DP) -> Path:
    d = root / "run"
    d.mkdir(parents=True, exist_ok=True)
    (d / "spec.json").write_text(json.dumps({"task": task, "seed": seed}))
    (d / "policy.npz").write_bytes(store.npz_bytes(_policy(task).to_arrays()))
    return d


@pytest.fixture(scope="module")
def dp(tmp_path_factory):
    d = _run_dir(tmp_path_factory.mktemp("replay"))
    return d, replay.record(d, DP, max_steps=400)


def test_record_is_the_harness_evaluation_episode(dp):
    _, rep = dp
    assert rep["seed"] == 3 and rep["eval_seed"] == eval_seeds(3, 1)[0]
    assert rep["format"] == replay.FORMAT and rep["policy_file"] == "policy.npz"
    policy = _policy(DP)
    res = evaluate_policy(lambda s: get_task(DP).make_env(s), policy, [rep["eval_seed"]])
    if rep["cut_at_max_steps"]:  # pragma: no cover - the fixed policy falls well before 400 steps
        pytest.skip("episode cut at max_steps; the return is the cut episode's")
    assert rep["length"] == int(res.lengths[0]) and rep["terminated"]
    assert rep["return"] == pytest.approx(float(res.returns[0]), abs=1e-6)


def test_frame_count_and_geoms(dp):
    _, rep = dp
    model = get_task(DP).body().make_model()
    n = rep["length"] + 1  # the reset state plus one state per step
    stride = rep["stride"]
    assert stride == round(1 / (30 * 0.005))  # ~30 frames per second of simulated time
    assert rep["frame_steps"][0] == 0 and rep["frame_steps"][-1] == rep["length"]
    assert len(rep["frames"]) == len(rep["frame_steps"]) == len(rep["track"]) == len(rep["qpos"])
    assert len(rep["frames"]) == len(range(0, n, stride)) + (0 if (n - 1) % stride == 0 else 1)
    assert len(rep["geoms"]) == model.ngeom - len(rep["skipped"]) == rep["ngeom"] - len(rep["skipped"])
    assert {g["type"] for g in rep["geoms"]} == {"plane", "capsule", "box"}
    assert [rep["geoms"][i]["name"] for i in rep["dynamic"]] == ["cart", "pole1", "pole2"]
    assert all(len(f) == 7 * len(rep["dynamic"]) for f in rep["frames"])
    assert rep["frame_dt"] == pytest.approx(stride * 0.005)


def test_poses_are_forward_kinematics(dp):
    """Frame k's poses equal mj_forward of the state reached after frame_steps[k] steps of the episode."""
    import mujoco

    _, rep = dp
    k = len(rep["frames"]) // 2
    step = rep["frame_steps"][k]
    env = get_task(DP).make_env(rep["eval_seed"])
    policy = _policy(DP)
    obs, _ = env.reset(seed=rep["eval_seed"])
    state = policy.initial_state()
    for _ in range(step):
        a, state = policy.act(obs, state)
        obs, *_ = env.step(a)
    u = env.unwrapped
    model = get_task(DP).body().make_model()
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = u.data.qpos, u.data.qvel
    mujoco.mj_forward(model, data)
    env.close()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
    f = np.asarray(rep["frames"][k]).reshape(-1, 7)
    for j, gi in enumerate(rep["dynamic"]):
        g = names.index(rep["geoms"][gi]["name"])
        np.testing.assert_allclose(f[j, :3], data.geom_xpos[g], atol=6e-5)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
        assert min(np.abs(f[j, 3:] - quat).max(), np.abs(f[j, 3:] + quat).max()) < 6e-5
    for gi, geom in enumerate(rep["geoms"]):
        if gi not in rep["dynamic"]:
            np.testing.assert_allclose(geom["pos"], data.geom_xpos[names.index(geom["name"])], atol=6e-5)
    np.testing.assert_allclose(rep["qpos"][k], data.qpos, atol=6e-5)
    np.testing.assert_allclose(rep["track"][k], data.subtree_com[1], atol=6e-5)


def test_long_episode_is_subsampled_and_small(tmp_path):
    """A whole 2500-step quadruped episode (25 s): <= 600 frames, a few hundred kB, 4 decimals."""
    d = tmp_path / "q"
    d.mkdir()
    (d / "policy.npz").write_bytes(store.npz_bytes(_policy("thesis/quadruped", scale=0.0).to_arrays()))
    rep = replay.record(d, "thesis/quadruped", seed=0)
    assert rep["length"] == 2500 and rep["truncated"] and not rep["cut_at_max_steps"]
    assert 300 <= len(rep["frames"]) <= 600
    path = replay.write_replay(rep, tmp_path / "out", "q")
    size = path.stat().st_size
    assert size < 600_000, size
    assert all(len(repr(x).split(".")[-1]) <= 4 for x in rep["frames"][10][:14])
    js = (tmp_path / "out" / "replays" / "q.js").read_text()
    assert js.startswith('(window.LOCOBENCH_REPLAYS=window.LOCOBENCH_REPLAYS||{})["q"]={')
    short = replay.record(d, "thesis/quadruped", seed=0, max_frames=50, max_steps=1000)
    assert len(short["frames"]) <= 50 and short["cut_at_max_steps"] and short["frame_steps"][-1] == 1000


def test_html_snippet(dp, tmp_path):
    _, rep = dp
    path = replay.write_replay(rep, tmp_path, "dp-ea")
    spec = replay.ReplaySpec(name="dp-ea", title="DP <ea>", task=DP, label="ea", niche=4,
                             episode_return=rep["return"], path=path)
    h = replay.html(spec)
    assert 'data-src="replays/dp-ea.json"' in h and 'data-script="replays/dp-ea.js"' in h
    assert "<canvas" in h and 'class="replay-play"' in h and 'type="range"' in h and 'data-niche="4"' in h
    assert "DP &lt;ea&gt;" in h
    assert 'data-src="../replays/dp-ea.json"' in replay.html(spec, prefix="../")
    missing = replay.ReplaySpec(name="m", title="t", task=DP, label="ea", niche=None, episode_return=None,
                                path=None, note="no replay (ValueError: bad keys)")
    assert "data-src" not in replay.html(missing) and "bad keys" in replay.html(missing)


def test_write_viewer_names_make_web_assets(tmp_path, monkeypatch):
    monkeypatch.setattr(replay, "BUNDLE", tmp_path / "nope" / "replay.bundle.js")
    with pytest.raises(replay.ViewerAssetsMissing, match="make web-assets"):
        replay.write_viewer(tmp_path / "out")


def test_replays_for_median_run_and_candidates_by_niche(tmp_path):
    from synthetic import SynthRun, write_runs

    from bench.analysis.aggregate import load_tables

    arrays = _policy(DP).to_arrays()
    runs = [SynthRun(DP, "hybrid", s, final=f, policy=arrays, candidates=[(9, f), (2, f / 2)])
            for s, f in ((0, 100.0), (1, 300.0), (2, 200.0))]
    runs.append(SynthRun(DP, "ea", 0, final=50.0, policy={"w": np.zeros(2)}))  # does not load: a note
    write_runs(tmp_path / "results", runs)
    tables = load_tables(tmp_path / "results" / "synthetic" / "smoke", bind=False)
    for d in tables.runs[tables.runs["method"] == "hybrid"]["run_dir"]:
        for k, niche in ((0, 9), (1, 2)):
            pol = _policy(DP, seed=10 + k).to_arrays()
            (Path(d) / f"policy-candidate-{k}-niche-{niche}.npz").write_bytes(store.npz_bytes(pol))
    seen = []
    specs = replay.replays_for(tables, tmp_path / "report", max_steps=200,
                               progress=lambda i, n, t: seen.append((i, n)))
    assert seen == [(i, 4) for i in range(4)]
    by_name = {s.name: s for s in specs}
    assert list(by_name) == ["thesis_double_pendulum-ea", "thesis_double_pendulum-hybrid",
                             "thesis_double_pendulum-hybrid-niche-2-candidate-1",
                             "thesis_double_pendulum-hybrid-niche-9-candidate-0"]
    ea = by_name["thesis_double_pendulum-ea"]
    assert ea.path is None and "neither a NetworkPolicy" in ea.note and "data-src" not in replay.html(ea)
    main = by_name["thesis_double_pendulum-hybrid"]
    assert main.seed == 2  # the median of final returns 100, 300, 200
    cands = [s for s in specs if s.candidate is not None]
    assert [s.niche for s in cands] == [2, 9] and all(s.seed == 2 for s in cands)
    for s in [main, *cands]:
        rep = json.loads(s.path.read_text())
        assert s.path == tmp_path / "report" / "replays" / f"{s.name}.json"
        assert (tmp_path / "report" / "replays" / f"{s.name}.js").is_file()
        assert s.episode_return == rep["return"] and f"return {rep['return']:,.1f}" in s.title
        assert rep["eval_seed"] == eval_seeds(2, 1)[0] and rep["niche"] == s.niche
    # each candidate carries its own episode's return (different weights, different episodes)
    assert len({s.episode_return for s in [main, *cands]}) >= 2
    assert "niche 2" in cands[0].title and "candidate 1" in cands[0].title


def test_stills_are_mujoco_renders(dp, tmp_path):
    import imageio.v2 as imageio

    _, rep = dp
    path = replay.write_replay(rep, tmp_path, "s")
    pngs = replay.stills(path, n=4, width=160, height=120)
    assert len(pngs) == 4 and all(p[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    imgs = [imageio.imread(p) for p in pngs]
    assert all(i.shape == (120, 160, 3) for i in imgs)
    assert all(i.std() > 5 for i in imgs)  # not a blank frame
    assert not np.array_equal(imgs[0], imgs[-1])  # the poles fell in between


# --- the viewer in a real browser ---------------------------------------------------------------

CHROMIUM = next((shutil.which(c) for c in ("chromium", "chromium-browser", "google-chrome") if shutil.which(c)), None)


def _chromium(args: list[str], profile: Path, url: str) -> subprocess.CompletedProcess:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
           "--disable-default-apps", f"--user-data-dir={profile}", "--window-size=800,600",
           "--virtual-time-budget=3000", "--enable-logging=stderr", "--v=0", *args, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def _page(site: Path, spec: replay.ReplaySpec, frame: int | None, name: str) -> str:
    page = site / name
    page.write_text("<!doctype html><html><head><meta charset='utf-8'><style>body{margin:0;background:#fff}"
                    ".replay{margin:0}.replay-canvas{display:block;width:640px}</style></head><body>"
                    f"{replay.html(spec, frame=frame)}{replay.script_tag()}</body></html>")
    return page.as_uri()


def _screenshot(tmp_path: Path, url: str, tag: str) -> np.ndarray:
    import imageio.v2 as imageio

    shot = tmp_path / f"shot-{tag}.png"
    res = _chromium([f"--screenshot={shot}"], tmp_path / f"profile-{tag}", url)
    assert shot.is_file(), res.stderr[-3000:]
    keep = os.environ.get("LOCOBENCH_KEEP_SCREENSHOT")  # e.g. /tmp/replay.png: look at it
    if keep:
        shutil.copyfile(shot, keep.replace(".png", f"-{tag}.png"))
    return imageio.imread(shot)[..., :3].astype(int)[:360, :640]  # the canvas: the page's first 640 x 360 px


@pytest.mark.skipif(CHROMIUM is None, reason="headless browser test skipped: no chromium on PATH "
                    "(Debian: apt-get install -y chromium; .ci/run installs it)")
def test_viewer_draws_in_headless_chromium(dp, tmp_path):
    try:
        replay.write_viewer(tmp_path / "site")
    except replay.ViewerAssetsMissing as e:
        pytest.skip(f"browser test skipped: {e}")
    _, rep = dp
    path = replay.write_replay(rep, tmp_path / "site", "dp")
    spec = replay.ReplaySpec(name="dp", title="double pendulum", task=DP, label="ea", niche=None,
                             episode_return=rep["return"], path=path)
    url = _page(tmp_path / "site", spec, None, "index.html")
    dom = _chromium(["--dump-dom"], tmp_path / "profile-dom", url)
    assert 'data-state="ready"' in dom.stdout, (dom.stdout[-2000:], dom.stderr[-3000:])
    assert f'data-frames="{len(rep["frames"])}"' in dom.stdout
    console = [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    assert not [ln for ln in console if "Uncaught" in ln or "locobench replay" in ln], console
    first = _screenshot(tmp_path, url, "first")
    background = np.array([0xdd, 0xe6, 0xee])
    drawn = np.abs(first - background).sum(axis=2) > 30
    assert drawn.mean() > 0.2, drawn.mean()  # the floor and the bodies, not only the sky

    assert red(first).sum() > 200 and blue(first).sum() > 200  # pole 1 (red), pole 2 (blue)
    # the last frame (the poles have fallen): the blue pole's pixels sit lower in the picture
    last = _screenshot(tmp_path, _page(tmp_path / "site", spec, len(rep["frames"]) - 1, "last.html"), "last")
    assert blue(last).sum() > 50
    rows = np.arange(360)[:, None]
    assert (rows * blue(last)).sum() / blue(last).sum() > (rows * blue(first)).sum() / blue(first).sum() + 20
