// locobench gait replay viewer: draws the geom poses recorded by bench/report/replay.py with three.js.
//
// Bundled by esbuild (`npm run build`) into ONE classic script, dist/replay.bundle.js, which the
// report copies to assets/replay.js: a page opened from file:// in Chromium can neither import an
// ES module from another file nor fetch() a JSON file (both count as cross-origin there), and
// three.js ships only ES modules. Each replay's data is therefore also a classic script
// (replays/<name>.js: window.LOCOBENCH_REPLAYS[name] = {...}) added to the page when its figure
// first comes into view; over http the viewer falls back to fetch(data-src) (the .json twin).
//
// Markup (bench/report/replay.py html()):
//   <figure class="replay" data-src="replays/x.json" data-script="replays/x.js" data-name="x" [data-frame="k"]>
//     <canvas class="replay-canvas"></canvas>
//     <div class="replay-controls"><button class="replay-play"> <input type=range class="replay-scrub">
//       <span class="replay-time"></div></figure>
// Drag on the canvas orbits around the tracked body, the wheel zooms, the slider scrubs.
// One WebGL context serves every replay of the page (browsers keep only ~16 alive): each viewer
// renders through the shared renderer and copies the picture into its own 2D canvas.
// figure.dataset.state: "idle" -> "loading" -> "ready" (frames drawn) or "error: <reason>".

import {
  BoxGeometry, CanvasTexture, CapsuleGeometry, Color, CylinderGeometry, DirectionalLight,
  HemisphereLight, LinearMipmapLinearFilter, Mesh, MeshLambertMaterial, PerspectiveCamera,
  PlaneGeometry, Quaternion, RepeatWrapping, SRGBColorSpace, Scene, SphereGeometry, Vector3,
  WebGLRenderer,
} from 'three';

const REGISTRY = (window.LOCOBENCH_REPLAYS = window.LOCOBENCH_REPLAYS || {});
const BACKGROUND = 0xdde6ee;
let shared = null; // {renderer} | {error}

function sharedRenderer() {
  if (shared) return shared;
  try {
    const canvas = document.createElement('canvas');
    const renderer = new WebGLRenderer({ canvas, antialias: true, alpha: false });
    renderer.setPixelRatio(1);
    renderer.outputColorSpace = SRGBColorSpace;
    shared = { renderer };
  } catch (e) {
    shared = { error: 'WebGL is not available in this browser (' + (e && e.message ? e.message : e) + ')' };
  }
  return shared;
}

function color(rgba) {
  return new Color().setRGB(rgba[0], rgba[1], rgba[2], SRGBColorSpace);
}

function checkerTexture(c1, c2) {
  const c = document.createElement('canvas');
  c.width = c.height = 64;
  const g = c.getContext('2d');
  const base = color(c1);
  const dark = color(c2);
  g.fillStyle = '#' + base.getHexString(SRGBColorSpace);
  g.fillRect(0, 0, 64, 64);
  g.fillStyle = '#' + dark.getHexString(SRGBColorSpace);
  g.fillRect(0, 0, 32, 32);
  g.fillRect(32, 32, 32, 32);
  const t = new CanvasTexture(c);
  t.wrapS = t.wrapT = RepeatWrapping;
  t.minFilter = LinearMipmapLinearFilter;
  t.anisotropy = 8;
  t.colorSpace = SRGBColorSpace;
  return t;
}

// A three.js mesh for one recorded geom (MuJoCo sizes; capsules and cylinders along local z).
function geomMesh(g) {
  const s = g.size;
  let geo;
  switch (g.type) {
    case 'box': geo = new BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]); break;
    case 'sphere': geo = new SphereGeometry(s[0], 24, 16); break;
    case 'ellipsoid': geo = new SphereGeometry(1, 24, 16).scale(s[0], s[1], s[2]); break;
    case 'capsule': geo = new CapsuleGeometry(s[0], 2 * s[1], 6, 16).rotateX(Math.PI / 2); break;
    case 'cylinder': geo = new CylinderGeometry(s[0], s[0], 2 * s[1], 20).rotateX(Math.PI / 2); break;
    case 'plane': geo = new PlaneGeometry(2 * s[0], 2 * s[1]); break;
    default: return null;
  }
  if (g.offset) geo.translate(g.offset[0], g.offset[1], g.offset[2]);
  const a = g.rgba[3];
  const mat = new MeshLambertMaterial({ color: color(g.rgba), transparent: a < 1, opacity: a });
  if (g.type === 'plane') { // the MJCF's checker texture if it has one, else 1 m squares of its colour
    const tile = g.tile || [2, 2];
    mat.map = g.checker ? checkerTexture(g.checker[0], g.checker[1])
      : checkerTexture(g.rgba, g.rgba.map((x, i) => (i < 3 ? 0.8 * x : x)));
    mat.map.repeat.set(2 * s[0] / tile[0], 2 * s[1] / tile[1]);
    mat.color.set(0xffffff);
  }
  return new Mesh(geo, mat);
}

const q = new Quaternion();

class Viewer {
  constructor(fig) {
    this.fig = fig;
    this.canvas = fig.querySelector('canvas');
    this.button = fig.querySelector('.replay-play');
    this.slider = fig.querySelector('.replay-scrub');
    this.timeEl = fig.querySelector('.replay-time');
    this.frame = 0;
    this.playing = false;
    this.rep = null;
    fig.dataset.state = 'idle';
    this.az = -Math.PI / 2; // seen from -y: the side view of bodies walking along +x
    this.el = 0.25;
    this.dist = 4;
  }

  load() {
    if (this.fig.dataset.state !== 'idle') return;
    this.fig.dataset.state = 'loading';
    const name = this.fig.dataset.name;
    const done = (rep) => { try { this.build(rep); } catch (e) { this.fail('bad replay data: ' + e.message); } };
    if (REGISTRY[name]) return done(REGISTRY[name]);
    const viaFetch = () => {
      fetch(this.fig.dataset.src).then((r) => {
        if (!r.ok) throw new Error('HTTP ' + r.status);
        return r.json();
      }).then(done, (e) => this.fail('cannot load ' + this.fig.dataset.src + ' (' + e.message + ')'));
    };
    if (!this.fig.dataset.script) return viaFetch();
    const s = document.createElement('script');
    s.src = this.fig.dataset.script;
    s.onload = () => (REGISTRY[name] ? done(REGISTRY[name]) : viaFetch());
    s.onerror = viaFetch;
    document.head.appendChild(s);
  }

  fail(msg) {
    this.fig.dataset.state = 'error: ' + msg;
    const g = this.canvas.getContext('2d');
    g.fillStyle = '#eee';
    g.fillRect(0, 0, this.canvas.width, this.canvas.height);
    g.fillStyle = '#a00';
    g.font = '14px sans-serif';
    g.fillText(msg.slice(0, 90), 10, 24);
    if (window.console) console.warn('locobench replay ' + this.fig.dataset.name + ': ' + msg);
  }

  build(rep) {
    const r = sharedRenderer();
    if (r.error) return this.fail(r.error);
    this.rep = rep;
    const scene = (this.scene = new Scene());
    scene.background = new Color(BACKGROUND);
    scene.add(new HemisphereLight(0xffffff, 0x667788, 1.6));
    this.light = new DirectionalLight(0xffffff, 1.8);
    scene.add(this.light, this.light.target);
    this.dyn = [];
    rep.geoms.forEach((g, i) => {
      const m = geomMesh(g);
      if (!m) return;
      if (g.pos) {
        m.position.set(g.pos[0], g.pos[1], g.pos[2]);
        m.quaternion.set(g.quat[1], g.quat[2], g.quat[3], g.quat[0]);
      }
      scene.add(m);
      const k = rep.dynamic.indexOf(i);
      if (k >= 0) this.dyn[k] = m;
    });
    // camera distance from the bodies' size at the first frame
    const f0 = rep.frames[0], t0 = rep.track[0];
    let radius = 0.3;
    rep.dynamic.forEach((gi, k) => {
      const d = Math.hypot(f0[7 * k] - t0[0], f0[7 * k + 1] - t0[1], f0[7 * k + 2] - t0[2]);
      radius = Math.max(radius, d + Math.max(...rep.geoms[gi].size.slice(0, 3)));
    });
    this.dist = Math.max(1.5, 4 * radius);
    this.camera = new PerspectiveCamera(40, 16 / 9, 0.02, 400);
    this.camera.up.set(0, 0, 1);
    this.target = new Vector3();
    this.slider.max = String(rep.frames.length - 1);
    this.slider.addEventListener('input', () => { this.pause(); this.show(+this.slider.value); });
    this.button.addEventListener('click', () => (this.playing ? this.pause() : this.play()));
    this.orbitControls();
    this.resize();
    this.show(+this.fig.dataset.frame || 0); // data-frame: the frame shown first (default 0)
    this.fig.dataset.state = 'ready';
    this.fig.dataset.frames = String(rep.frames.length);
  }

  orbitControls() {
    const c = this.canvas;
    let drag = null;
    c.style.touchAction = 'none';
    c.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY]; c.setPointerCapture(e.pointerId); });
    c.addEventListener('pointerup', () => { drag = null; });
    c.addEventListener('pointermove', (e) => {
      if (!drag) return;
      this.az -= (e.clientX - drag[0]) * 0.01;
      this.el = Math.max(-1.5, Math.min(1.5, this.el + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      this.draw();
    });
    c.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.dist = Math.max(0.3, Math.min(200, this.dist * Math.exp(e.deltaY * 0.001)));
      this.draw();
    }, { passive: false });
  }

  resize() {
    const w = Math.max(160, Math.round(this.canvas.clientWidth || this.canvas.width));
    const h = Math.round(w * 9 / 16);
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
  }

  show(i) {
    const rep = this.rep;
    this.frame = Math.max(0, Math.min(rep.frames.length - 1, i | 0));
    const f = rep.frames[this.frame];
    this.dyn.forEach((m, k) => {
      if (!m) return;
      const o = 7 * k;
      m.position.set(f[o], f[o + 1], f[o + 2]);
      m.quaternion.copy(q.set(f[o + 4], f[o + 5], f[o + 6], f[o + 3]));
    });
    const t = rep.track[this.frame];
    this.target.set(t[0], t[1], t[2]);
    this.slider.value = String(this.frame);
    const sec = (k) => (rep.frame_steps[k] * rep.control_dt).toFixed(2);
    this.timeEl.textContent = sec(this.frame) + ' s / ' + sec(rep.frames.length - 1) + ' s';
    this.draw();
  }

  draw() {
    if (!this.rep) return;
    const { renderer } = sharedRenderer();
    const w = this.canvas.width, h = this.canvas.height;
    const ce = Math.cos(this.el);
    this.camera.position.set(
      this.target.x + this.dist * ce * Math.cos(this.az),
      this.target.y + this.dist * ce * Math.sin(this.az),
      this.target.z + this.dist * Math.sin(this.el));
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.camera.lookAt(this.target);
    this.light.position.copy(this.camera.position).add(new Vector3(0, 0, this.dist));
    this.light.target.position.copy(this.target);
    renderer.setSize(w, h, false);
    renderer.render(this.scene, this.camera);
    const g = this.canvas.getContext('2d');
    g.drawImage(renderer.domElement, 0, 0, w, h);
  }

  play() {
    if (this.frame >= this.rep.frames.length - 1) this.show(0);
    this.playing = true;
    this.button.textContent = 'Pause';
    this.clock = performance.now() - this.frame * this.rep.frame_dt * 1000;
    running.add(this);
    tick();
  }

  pause() {
    this.playing = false;
    this.button.textContent = 'Play';
    running.delete(this);
  }

  step(now) {
    const n = this.rep.frames.length;
    let i = Math.floor((now - this.clock) / (this.rep.frame_dt * 1000));
    if (i >= n) { // loop
      this.clock = now;
      i = 0;
    }
    if (i !== this.frame) this.show(i);
  }
}

const running = new Set();
let ticking = false;
function tick() {
  if (ticking) return;
  ticking = true;
  requestAnimationFrame(function loop(now) {
    running.forEach((v) => v.step(now));
    if (running.size) requestAnimationFrame(loop);
    else ticking = false;
  });
}

function init() {
  const figs = Array.from(document.querySelectorAll('figure.replay[data-src]'));
  const viewers = figs.map((f) => new Viewer(f));
  window.LOCOBENCH_VIEWERS = viewers;
  // figures already on screen load at once; the others when they come within 300 px of the viewport
  const near = (f) => {
    const r = f.getBoundingClientRect();
    return r.bottom > -300 && r.top < (window.innerHeight || 800) + 300;
  };
  if ('IntersectionObserver' in window) {
    figs.forEach((f, i) => { if (near(f)) viewers[i].load(); });
    const io = new IntersectionObserver((entries) => {
      entries.forEach((e) => {
        if (e.isIntersecting || near(e.target)) {
          viewers[figs.indexOf(e.target)].load();
          io.unobserve(e.target);
        }
      });
    }, { rootMargin: '300px' });
    figs.forEach((f) => io.observe(f));
  } else {
    viewers.forEach((v) => v.load());
  }
  window.addEventListener('resize', () => viewers.forEach((v) => { if (v.rep) { v.resize(); v.draw(); } }));
}

if (document.readyState === 'loading') document.addEventListener('DOMContentLoaded', init);
else init();
