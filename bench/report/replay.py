"""Gait replays: a saved policy's deterministic evaluation episode, recorded as geom poses and
replayed in the browser by a small three.js viewer (``bench/report/web``), plus stills for the PDF.

Recording (:func:`record`). The harness's protocol, exactly: ``env = task.make_env(s)``,
``env.reset(seed=s)``, the policy's deterministic ``act`` until the episode ends, with ``s`` the
run's first evaluation seed (``algorithms.base.eval_seeds(seed, 1)[0]``), so the replayed return
is the return of the run's first evaluation episode of that policy. After the reset and after
every control step the geoms' world poses are read from MuJoCo's forward kinematics
(``data.geom_xpos``, ``data.geom_xmat`` -> quaternion with ``mju_mat2Quat``), together with
``qpos`` and the tracked body's centre of mass; the episode is then subsampled to at most
``fps`` frames per second of simulated time and at most ``max_frames`` frames (the last step is
always a frame), and every float is rounded to ``decimals`` places.

Replay JSON (``format: "locobench-replay/1"``), one file per replay::

    task, label, run_id, seed, eval_seed, policy_file, niche, candidate
    return, length (control steps), terminated, truncated, cut_at_max_steps
    control_dt, frame_dt (seconds of sim time between frames), stride (steps per frame)
    frame_steps  [k0, k1, ...]   control step of each frame (0 = after the reset)
    geoms  [{name, type, size, rgba, offset?, pos?, quat?}]   type: box|sphere|capsule|cylinder|
           ellipsoid|plane; MuJoCo sizes (half-sizes; capsule/cylinder: radius, half-length);
           pos/quat only for static geoms (the world's); quat is MuJoCo's (w, x, y, z)
    dynamic  [i, ...]            indices into geoms of the geoms that move
    frames   [[x y z qw qx qy qz  for each dynamic geom], ...]
    track    [[x y z], ...]      centre of mass of the first body's subtree per frame (camera target)
    qpos     [[...], ...]        per frame (the stills render from it)
    skipped  [{name, type, reason}]   geoms not drawn (meshes become their bounding box; hfields,
                                      invisible groups >= 3 and alpha 0 are skipped)
    extent   model.stat.extent

Browser (:func:`write_viewer`, :func:`html`). Pages opened from ``file://`` can neither
``fetch()`` a JSON file nor import an ES module from another file in Chromium (both are
cross-origin there), and three.js (0.187) ships only ES modules. So ``make web-assets``
(``npm ci && npm run build`` in ``bench/report/web``) bundles three.js and ``replay.js`` into
one classic script with esbuild (``dist/replay.bundle.js``, an IIFE), which :func:`write_viewer`
copies to ``<out>/assets/replay.js``; every replay is also written as ``replays/<name>.js``, a
classic script that registers the same JSON (``window.LOCOBENCH_REPLAYS[name] = {...}``) and that
the viewer adds to the page when the replay first scrolls into view. Over http the viewer uses
``data-src`` (the ``.json``) when no script registered the data. One WebGL context serves every
replay of the page (browsers cap live contexts at ~16): the scene is drawn into a shared
offscreen renderer and copied to each replay's own 2D canvas.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses  # noqa: E402
import html as html_mod  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

FORMAT = "locobench-replay/1"
WEB_DIR = Path(__file__).resolve().parent / "web"
#: The bundle ``make web-assets`` builds (three.js + replay.js as one classic script).
BUNDLE = WEB_DIR / "dist" / "replay.bundle.js"
MAKE_HINT = "run `make web-assets` (cd bench/report/web && npm ci && npm run build; needs node and npm)"

_GEOM_TYPES = {0: "plane", 2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box"}
_MESH, _HFIELD, _SDF = 7, 1, 8
#: A plane of size 0 is infinite in MuJoCo; it is drawn as a square of this half-size (m).
INFINITE_PLANE = 50.0


class ViewerAssetsMissing(RuntimeError):
    """The viewer's JavaScript bundle is not built (``make web-assets``)."""


@dataclasses.dataclass(frozen=True)
class ReplaySpec:
    """One replay of a report: where its JSON is and how to label it.

    ``episode_return`` is the return of the replayed episode itself (the policy's first evaluation
    episode), not the run's final mean. ``path`` is None when the replay could not be recorded;
    ``note`` then says why (:func:`html` shows the note instead of a viewer).
    """

    name: str
    title: str
    task: str
    label: str
    niche: int | None
    episode_return: float | None
    path: Path | None
    run_id: str = ""
    seed: int | None = None
    policy_file: str = "policy.npz"
    candidate: int | None = None
    length: int | None = None
    note: str | None = None

    @property
    def ok(self) -> bool:
        return self.path is not None


# --- recording -------------------------------------------------------------------------------

def _model_data(env: Any) -> tuple[Any, Any]:
    """The raw ``mujoco.MjModel``/``MjData`` of a thesis, Gymnasium MuJoCo or dm_control env."""
    u = env.unwrapped
    inner = getattr(u, "_env", None)
    if inner is not None and hasattr(inner, "physics"):
        return inner.physics.model.ptr, inner.physics.data.ptr
    if hasattr(u, "model") and hasattr(u, "data"):
        return u.model, u.data
    raise TypeError(f"{type(u).__name__} exposes no MuJoCo model/data; replays need a MuJoCo task")


def _quats(xmat: np.ndarray) -> np.ndarray:
    import mujoco

    out = np.empty((len(xmat), 4))
    for i, m in enumerate(xmat):
        mujoco.mju_mat2Quat(out[i], m)
    return out


def _r(a: Any, decimals: int) -> Any:
    """Rounded floats as plain Python lists (``-0.0`` written as ``0``)."""
    arr = np.round(np.asarray(a, dtype=np.float64), decimals) + 0.0
    return arr.tolist()


def geom_description(model: Any, decimals: int = 4) -> tuple[list[dict], list[dict], list[int]]:
    """The static description of every drawable geom: ``(geoms, skipped, model_ids)``.

    ``model_ids[j]`` is the MuJoCo geom id of ``geoms[j]``. Meshes become a box of their
    bounding box (``offset``: its centre in the geom frame); height fields, signed-distance
    geoms, geoms in groups >= 3 (hidden by MuJoCo's default visualisation) and fully transparent
    ones are skipped with the reason.
    """
    import mujoco

    geoms, skipped, ids = [], [], []
    default_rgba = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
        t = int(model.geom_type[g])
        rgba = np.array(model.geom_rgba[g], dtype=np.float64)
        mat = int(model.geom_matid[g])
        if mat >= 0 and np.allclose(model.geom_rgba[g], default_rgba):
            rgba = np.array(model.mat_rgba[mat], dtype=np.float64)
        kind = _GEOM_TYPES.get(t, "mesh" if t == _MESH else "hfield" if t == _HFIELD else f"type{t}")
        if int(model.geom_group[g]) >= 3:
            skipped.append({"name": name, "type": kind, "reason": f"group {int(model.geom_group[g])} (hidden)"})
            continue
        if rgba[3] <= 0.0:
            skipped.append({"name": name, "type": kind, "reason": "transparent (alpha 0)"})
            continue
        entry: dict[str, Any] = {"name": name}
        size = np.array(model.geom_size[g], dtype=np.float64)
        if t == _MESH:
            aabb = np.array(model.geom_aabb[g], dtype=np.float64)  # centre (3), half-sizes (3), geom frame
            entry.update(type="box", size=_r(aabb[3:], decimals), offset=_r(aabb[:3], decimals),
                         approx="mesh bounding box")
        elif t in _GEOM_TYPES:
            entry["type"] = _GEOM_TYPES[t]
            if t == 0:  # plane: half-extents x, y (0 = infinite)
                size = np.array([s if s > 0 else INFINITE_PLANE for s in size[:2]] + [float(size[2])])
            entry["size"] = _r(size, decimals)
        else:
            skipped.append({"name": name, "type": kind, "reason": "not drawable in the replay viewer"})
            continue
        entry["rgba"] = _r(rgba, 3)
        if mat >= 0 and t == 0:
            checker = _checker(model, mat, size)
            if checker is not None:
                entry.update(checker)
        geoms.append(entry)
        ids.append(g)
    return geoms, skipped, ids


def _checker(model: Any, mat: int, size: np.ndarray) -> dict | None:
    """A plane's 2D texture as the viewer draws it: two checker colours (sampled from the texture's
    first two squares) and ``tile``, the metres one texture repeat covers (MuJoCo's texrepeat)."""
    texids = np.atleast_1d(np.asarray(model.mat_texid[mat]))
    rgb_role = 1 if len(texids) > 1 else 0  # mjTEXROLE_RGB
    tex = int(texids[rgb_role]) if texids[rgb_role] >= 0 else next((int(x) for x in texids if x >= 0), -1)
    if tex < 0 or int(model.tex_type[tex]) != 0:  # 2D textures only (not cube/skybox)
        return None
    w, h, nc = int(model.tex_width[tex]), int(model.tex_height[tex]), int(model.tex_nchannel[tex])
    adr = int(model.tex_adr[tex])
    img = np.asarray(model.tex_data[adr:adr + w * h * nc]).reshape(h, w, nc)
    c1, c2 = img[h // 4, w // 4, :3] / 255.0, img[h // 4, (3 * w) // 4, :3] / 255.0
    rep = np.asarray(model.mat_texrepeat[mat], dtype=np.float64)
    if bool(model.mat_texuniform[mat]):
        tile = 1.0 / np.maximum(rep, 1e-9)
    else:
        tile = 2.0 * np.asarray(size[:2], dtype=np.float64) / np.maximum(rep, 1e-9)
    return {"checker": [_r(c1, 3), _r(c2, 3)], "tile": _r(tile, 4)}


def _frame_indices(n_states: int, control_dt: float, fps: float, max_frames: int) -> np.ndarray:
    """Which of the ``n_states`` recorded states (0 = reset) become frames; always the last one."""
    stride = max(1, int(round(1.0 / (fps * control_dt))), math.ceil(n_states / max(1, max_frames - 1)))
    idx = np.arange(0, n_states, stride)
    if idx[-1] != n_states - 1:
        idx = np.append(idx, n_states - 1)
    return idx


#: A geom whose position and orientation components vary by no more than this over the episode is
#: static: stored once in ``geoms`` rather than in every frame (far below the stored ``decimals``).
STATIC_TOLERANCE = 1e-9


def record(run_dir: str | Path | None, task: str, policy_file: str | Path = "policy.npz",
           seed: int | None = None, max_frames: int = 600, *, fps: float = 30.0, max_steps: int | None = None,
           decimals: int = 4, policy: Any = None, eval_seed: int | None = None) -> dict:
    """Roll out a saved policy for the run's first evaluation episode and return the replay dict.

    ``policy_file`` is relative to ``run_dir`` (or absolute); ``seed`` is the run seed (read from
    ``run_dir/spec.json`` when None); the episode uses ``eval_seed`` (default
    ``algorithms.base.eval_seeds(seed, 1)[0]``, the harness's first evaluation seed).
    ``policy`` (an object with ``initial_state``/``act``) replaces the file. ``max_steps`` cuts
    the episode (``cut_at_max_steps`` then true; the return is that of the cut episode).
    """
    run_dir = Path(run_dir) if run_dir is not None else None
    seed, s = _replay_seeds(run_dir, seed, eval_seed)
    pfile = Path(policy_file)
    if policy is None:
        policy, pfile = _load_replay_policy(run_dir, pfile, task)
    if max_frames < 2:
        raise ValueError(f"max_frames={max_frames!r} must be >= 2")
    ep = _roll_out(task, policy, s, max_steps, decimals)
    P, Q = np.stack(ep.xpos), np.stack(ep.xquat)  # (T+1, G, 3), (T+1, G, 4)
    n_ids, geoms = len(ep.ids), ep.geoms
    moving = (np.ptp(P, axis=0).max(axis=1) > STATIC_TOLERANCE) | \
        (np.ptp(Q, axis=0).max(axis=1) > STATIC_TOLERANCE) if n_ids else np.zeros(0, bool)
    dynamic = [j for j in range(n_ids) if moving[j]]
    for j in range(n_ids):
        if not moving[j]:
            geoms[j]["pos"], geoms[j]["quat"] = _r(P[0, j], decimals), _r(Q[0, j], decimals)
    control_dt = ep.control_dt
    idx = _frame_indices(len(P), control_dt, fps, max_frames)
    frames = np.concatenate([P[idx][:, dynamic], Q[idx][:, dynamic]], axis=2).reshape(len(idx), -1)
    return {
        "format": FORMAT, "task": task, "run_id": run_dir.name if run_dir is not None else "",
        "seed": None if seed is None else int(seed), "eval_seed": s,
        "policy_file": pfile.name if isinstance(pfile, Path) else str(pfile),
        "return": round(ep.total, 6), "length": ep.steps, "terminated": bool(ep.term), "truncated": bool(ep.trunc),
        "cut_at_max_steps": ep.cut, "control_dt": control_dt,
        "stride": int(idx[1] - idx[0]) if len(idx) > 1 else 1,
        "frame_dt": round(float((idx[1] - idx[0]) * control_dt), 9) if len(idx) > 1 else control_dt,
        "frame_steps": [int(i) for i in idx], "extent": ep.extent,
        "geoms": geoms, "dynamic": dynamic, "skipped": ep.skipped,
        "frames": _r(frames, decimals), "track": _r(np.stack(ep.track)[idx], decimals),
        "qpos": _r(np.stack(ep.qpos)[idx], decimals), "ngeom": ep.ngeom,
    }


def _replay_seeds(run_dir: Path | None, seed: int | None, eval_seed: int | None) -> tuple[int | None, int]:
    """(run seed, episode seed): the run seed from ``run_dir/spec.json`` when not given; the episode seed
    ``eval_seed``, else the harness's first evaluation seed of the run seed."""
    from algorithms.base import eval_seeds

    if seed is None and eval_seed is None:
        if run_dir is None or not (run_dir / "spec.json").is_file():
            raise ValueError("record() needs the run seed: pass seed= or a run_dir with spec.json")
        seed = int(json.loads((run_dir / "spec.json").read_text())["seed"])
    return seed, int(eval_seed) if eval_seed is not None else eval_seeds(int(seed), 1)[0]


def _load_replay_policy(run_dir: Path | None, pfile: Path, task: str) -> tuple[Any, Path]:
    """The policy saved in ``pfile`` (relative to ``run_dir`` unless absolute), and its path."""
    from bench.report.filmstrip import load_policy

    if not pfile.is_absolute() and run_dir is not None:
        pfile = run_dir / pfile
    if not pfile.is_file():
        raise FileNotFoundError(f"no policy file {pfile}")
    return load_policy(pfile, task), pfile


@dataclasses.dataclass
class _Episode:
    """One recorded episode: per state (reset first) the tracked geoms' poses, qpos and the tracked COM."""

    control_dt: float
    geoms: list[dict]
    skipped: Any
    ids: list[int]
    extent: float
    ngeom: int
    xpos: list[np.ndarray] = dataclasses.field(default_factory=list)
    xquat: list[np.ndarray] = dataclasses.field(default_factory=list)
    qpos: list[np.ndarray] = dataclasses.field(default_factory=list)
    track: list[np.ndarray] = dataclasses.field(default_factory=list)
    total: float = 0.0
    steps: int = 0
    term: bool = False
    trunc: bool = False
    cut: bool = False


def _roll_out(task: str, policy: Any, s: int, max_steps: int | None, decimals: int) -> _Episode:
    """Run ``policy`` for one episode of ``task`` from seed ``s`` (cut at ``max_steps``), recording every state."""
    from tasks.registry import get_task

    env = get_task(task).make_env(s)
    try:
        obs, _ = env.reset(seed=s)
        model, data = _model_data(env)
        geoms, skipped, ids = geom_description(model, decimals)
        ep = _Episode(float(getattr(env.unwrapped, "dt", model.opt.timestep)), geoms, skipped, ids,
                      round(float(model.stat.extent), 4), int(model.ngeom))
        ids_arr = np.asarray(ids, dtype=int)
        track_body = 1 if model.nbody > 1 else 0

        def grab() -> None:
            ep.xpos.append(np.array(data.geom_xpos[ids_arr]))
            ep.xquat.append(_quats(np.array(data.geom_xmat[ids_arr])))
            ep.qpos.append(np.array(data.qpos))
            ep.track.append(np.array(data.subtree_com[track_body]))

        grab()
        state = policy.initial_state()
        while True:
            action, state = policy.act(obs, state)
            obs, r, ep.term, ep.trunc, _ = env.step(action)
            ep.total += float(r)
            ep.steps += 1
            grab()
            if ep.term or ep.trunc:
                break
            if max_steps is not None and ep.steps >= int(max_steps):
                ep.cut = True
                break
    finally:
        env.close()
    return ep


def _js_wrapper(name: str, text: str) -> str:
    return f"(window.LOCOBENCH_REPLAYS=window.LOCOBENCH_REPLAYS||{{}})[{json.dumps(name)}]={text};\n"


def write_replay(rep: dict, out_dir: str | Path, name: str) -> Path:
    """``out_dir/replays/<name>.json`` plus the ``.js`` that registers it for ``file://`` pages."""
    d = Path(out_dir) / "replays"
    d.mkdir(parents=True, exist_ok=True)
    text = json.dumps(rep, separators=(",", ":"), allow_nan=False)
    path = d / f"{name}.json"
    path.write_text(text)
    (d / f"{name}.js").write_text(_js_wrapper(name, text))
    return path


# --- which replays a report shows -------------------------------------------------------------

def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(s)).strip("_") or "x"


def median_runs(tables: Any) -> list[Any]:
    """Per (task, label) the run with the median final return (the lower one of an even count)."""
    runs = tables.runs
    if runs is None or runs.empty:
        return []
    runs = runs[runs["final_return_mean"].notna()]
    if "state" in runs:
        runs = runs[runs["state"].fillna("done") == "done"]
    out = []
    for _, g in runs.groupby(["task", "label"], sort=True):
        g = g.sort_values(["final_return_mean", "seed"], kind="mergesort")
        out.append(g.iloc[(len(g) - 1) // 2])
    return out


_CANDIDATE_FILE = re.compile(r"^policy-candidate-(\d+)-niche-(-?\d+)\.npz$")


def candidate_files(run_dir: str | Path, candidates: Any = None) -> list[tuple[int, int, Path]]:
    """A hybrid run's ``policy-candidate-<k>-niche-<id>.npz`` files as (niche, candidate, path), by niche;
    the niche id comes from ``extras/candidates.parquet`` (``candidates``: those rows) where it lists the
    candidate, else from the file name."""
    run_dir = Path(run_dir)
    niche_of: dict[int, int] = {}
    if candidates is None and (run_dir / "extras" / "candidates.parquet").is_file():
        import pandas as pd

        candidates = pd.read_parquet(run_dir / "extras" / "candidates.parquet")
    if candidates is not None and len(candidates) and {"candidate", "niche_id"} <= set(candidates.columns):
        niche_of = {int(c): int(n) for c, n in zip(candidates["candidate"], candidates["niche_id"])}
    out = []
    for f in sorted(run_dir.glob("policy-candidate-*.npz")):
        m = _CANDIDATE_FILE.match(f.name)
        if m:
            k = int(m.group(1))
            out.append((niche_of.get(k, int(m.group(2))), k, f))
    return sorted(out)


def replays_for(tables: Any, out_dir: str | Path, *, max_frames: int = 600, fps: float = 30.0,
                max_steps: int | None = None, progress: Any = None) -> list[ReplaySpec]:
    """One replay per (task, label) -- its median run's ``policy.npz`` -- and, for hybrid runs, one per
    candidate policy, ordered by niche; written to ``out_dir/replays/``. A policy that cannot be replayed
    gives a spec with ``path=None`` and a ``note``. ``progress(i, n, title)`` is called before each."""
    out_dir = Path(out_dir)
    jobs: list[dict] = []
    for r in median_runs(tables):
        run_dir = Path(r["run_dir"])
        base = f"{_slug(r['task'].replace('/', '_'))}-{_slug(r['label'])}"
        head = f"{r['task']} - {r['label']} (seed {int(r['seed'])}, median run)"
        jobs.append(dict(name=base, head=head, r=r, run_dir=run_dir, file="policy.npz", niche=None, cand=None))
        if r.get("method") == "hybrid" or any(run_dir.glob("policy-candidate-*.npz")):
            cands = getattr(tables, "candidates", None)
            if cands is not None and len(cands) and "run_id" in cands.columns:
                cands = cands[cands["run_id"] == r["run_id"]]
            else:
                cands = None
            for niche, k, f in candidate_files(run_dir, cands):
                jobs.append(dict(name=f"{base}-niche-{niche}-candidate-{k}",
                                 head=f"{r['task']} - {r['label']} (seed {int(r['seed'])}) candidate {k}, niche {niche}",
                                 r=r, run_dir=run_dir, file=f.name, niche=niche, cand=k))
    specs = []
    for i, j in enumerate(jobs):
        r = j["r"]
        if progress is not None:
            progress(i, len(jobs), j["head"])
        common = dict(name=j["name"], task=str(r["task"]), label=str(r["label"]), niche=j["niche"],
                      run_id=str(r["run_id"]), seed=int(r["seed"]), policy_file=j["file"], candidate=j["cand"])
        try:
            rep = record(j["run_dir"], str(r["task"]), j["file"], int(r["seed"]), max_frames, fps=fps,
                         max_steps=max_steps)
        except Exception as e:  # a policy that does not load or a task without MuJoCo: listed, not fatal
            specs.append(ReplaySpec(title=j["head"], episode_return=None, path=None,
                                    note=f"{j['head']}: no replay ({type(e).__name__}: {e})", **common))
            continue
        rep.update(label=str(r["label"]), niche=j["niche"], candidate=j["cand"], title=j["head"])
        path = write_replay(rep, out_dir, j["name"])
        title = f"{j['head']} - return {rep['return']:,.1f} over {rep['length']} steps"
        specs.append(ReplaySpec(title=title, episode_return=float(rep["return"]), path=path,
                                length=int(rep["length"]), **common))
    return specs


# --- the browser viewer -------------------------------------------------------------------------

def write_viewer(out_dir: str | Path) -> Path:
    """Copy the viewer bundle (three.js + replay.js, one classic script) to ``out_dir/assets/replay.js``.

    Raises :class:`ViewerAssetsMissing` naming ``make web-assets`` when it is not built; the report
    then leaves the replays out with that note.
    """
    if not (WEB_DIR / "node_modules" / "three").is_dir() or not BUNDLE.is_file():
        raise ViewerAssetsMissing(f"the replay viewer's JavaScript is not installed ({BUNDLE} missing): {MAKE_HINT}")
    if BUNDLE.stat().st_mtime < (WEB_DIR / "replay.js").stat().st_mtime:
        raise ViewerAssetsMissing(f"{BUNDLE} is older than {WEB_DIR / 'replay.js'}: {MAKE_HINT}")
    assets = Path(out_dir) / "assets"
    assets.mkdir(parents=True, exist_ok=True)
    dst = assets / "replay.js"
    shutil.copyfile(BUNDLE, dst)
    lic = WEB_DIR / "node_modules" / "three" / "LICENSE"
    if lic.is_file():
        shutil.copyfile(lic, assets / "three.LICENSE.txt")
    return dst


def script_tag(prefix: str = "") -> str:
    """The ``<script>`` that loads the viewer (once per page, anywhere in it)."""
    return f'<script src="{html_mod.escape(prefix)}assets/replay.js"></script>'


def html(spec: ReplaySpec, prefix: str = "", frame: int | None = None) -> str:
    """The HTML of one replay: a canvas with ``data-src`` (the JSON) and ``data-script`` (its
    ``file://`` twin), play/pause, a scrub slider and a time read-out; drag orbits, the wheel zooms.
    Paths are relative to the page (``prefix`` is put in front, e.g. ``"../"``); ``frame``: the frame
    shown before play (default the first). The page needs :func:`script_tag` once."""
    esc = html_mod.escape
    if spec.path is None:
        return f'<figure class="replay replay-missing"><figcaption>{esc(spec.note or spec.title)}</figcaption></figure>'
    src = f"{prefix}replays/{spec.name}.json"
    js = f"{prefix}replays/{spec.name}.js"
    niche = "" if spec.niche is None else f' data-niche="{spec.niche}"'
    if frame is not None:
        niche += f' data-frame="{int(frame)}"'
    return (f'<figure class="replay" data-src="{esc(src)}" data-script="{esc(js)}" data-name="{esc(spec.name)}"'
            f' data-task="{esc(spec.task)}" data-label="{esc(spec.label)}"{niche}>'
            f'<canvas class="replay-canvas" width="640" height="360" aria-label="{esc(spec.title)}"></canvas>'
            f'<div class="replay-controls"><button type="button" class="replay-play">Play</button>'
            f'<input type="range" class="replay-scrub" min="0" max="0" value="0" step="1" aria-label="frame">'
            f'<span class="replay-time">0.00 s</span></div>'
            f'<figcaption>{esc(spec.title)}<br><small>Drag to orbit, wheel to zoom.</small></figcaption></figure>')


# --- stills for the PDF ---------------------------------------------------------------------------

def stills(spec: ReplaySpec | str | Path, n: int = 4, width: int = 320, height: int = 240) -> list[bytes]:
    """``n`` PNG frames of a replay at evenly spaced frames, rendered by ``mujoco.Renderer`` (the
    task's own tracking camera) from the recorded ``qpos``."""
    import imageio.v2 as imageio
    import mujoco

    from tasks.registry import get_task

    path = spec if isinstance(spec, (str, Path)) else spec.path
    if path is None:
        raise ValueError(f"replay {spec.name!r} was not recorded: {spec.note}")
    rep = json.loads(Path(path).read_text())
    qpos = np.asarray(rep["qpos"], dtype=np.float64)
    picks = np.unique(np.linspace(0, len(qpos) - 1, max(1, int(n))).round().astype(int))
    env = get_task(rep["task"]).make_env(rep.get("eval_seed"), render_mode="rgb_array", width=width, height=height)
    try:
        model, data = _model_data(env)
        out = []
        for k in picks:
            data.qpos[:] = qpos[k]
            data.qvel[:] = 0.0
            if model.nq and model.njnt:  # renormalise free/ball joint quaternions rounded in the JSON
                mujoco.mj_normalizeQuat(model, data.qpos)
            mujoco.mj_forward(model, data)
            img = np.asarray(env.render(), dtype=np.uint8)
            buf = io.BytesIO()
            imageio.imwrite(buf, img, format="png")
            out.append(buf.getvalue())
        return out
    finally:
        env.close()


__all__ = ["FORMAT", "ReplaySpec", "ViewerAssetsMissing", "candidate_files", "geom_description", "html",
           "median_runs", "record", "replays_for", "script_tag", "stills", "write_replay", "write_viewer"]
