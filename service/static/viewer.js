// hullskel viewer: a job's or a take's skeleton in 3-D, drawn on a 2-D canvas.
// Orthographic view; drag to turn, wheel to zoom.  No build step, no dependencies.
// URL: /viewer?job=ID | ?take=ID [&key=API_KEY] [&az=deg] [&el=deg] [&frame=N] [&up=x,y,z]
"use strict";

(function () {
  const COLOURS = { left: "#3b7dff", right: "#ff3b30", centre: "#2ecc40",
                    curve: "#e6c619", grid: "#2c333c", joint: "#ffffff" };
  const q = new URLSearchParams(location.search);
  const headers = q.get("key") ? { "X-API-Key": q.get("key") } : {};
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const statusEl = document.getElementById("status");
  const view = { az: num(q.get("az"), 0), el: num(q.get("el"), 10), zoom: 1 };
  const state = { frames: [], bones: [], curves: [], up: [0, 0, 1], frame: 0, playing: false,
                  fps: 30, units: "mm", basis: null, centre: [0, 0, 0], radius: 1 };

  function num(text, fallback) {
    const v = parseFloat(text);
    return Number.isFinite(v) ? v : fallback;
  }
  function setStatus(text, done) {
    statusEl.textContent = text;
    if (done) { document.body.dataset.state = done; document.title = "hullskel viewer: " + done; }
  }
  async function getJSON(url) {
    const r = await fetch(url, { headers });
    const body = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(`${r.status} ${body.title || ""}: ${body.detail || url}`);
    return body;
  }

  // ---------------------------------------------------------------- geometry
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                           a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const n = Math.hypot(a[0], a[1], a[2]) || 1; return a.map((v) => v / n); };

  function basisFor(up) {
    // h1: the world axis least aligned with up, made horizontal; h2 completes a right-handed frame
    const u = norm(up);
    const axes = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    let h = axes.reduce((best, a) => (Math.abs(dot(a, u)) < Math.abs(dot(best, u)) ? a : best));
    h = norm(h.map((v, i) => v - dot(h, u) * u[i]));
    return { u, h1: h, h2: cross(u, h) };
  }

  function project(p) {
    // screen x, screen y (up), depth; orthographic after turning by az about up and tilting by el
    const b = state.basis;
    const d = [p[0] - state.centre[0], p[1] - state.centre[1], p[2] - state.centre[2]];
    const x1 = dot(d, b.h1), x2 = dot(d, b.h2), z = dot(d, b.u);
    const az = (view.az * Math.PI) / 180, el = (view.el * Math.PI) / 180;
    const sx = Math.cos(az) * x1 + Math.sin(az) * x2;
    const depth = -Math.sin(az) * x1 + Math.cos(az) * x2;
    const sy = Math.cos(el) * z - Math.sin(el) * depth;
    const scale = (0.42 * Math.min(canvas.width, canvas.height) * view.zoom) / state.radius;
    return [canvas.width / 2 + sx * scale, canvas.height / 2 - sy * scale,
            Math.sin(el) * z + Math.cos(el) * depth];
  }

  function side(name) {
    if (name.startsWith("left_")) return "left";
    if (name.startsWith("right_")) return "right";
    return "centre";
  }

  function fit() {
    const pts = [];
    for (const f of state.frames) if (f) for (const v of Object.values(f)) pts.push(v);
    for (const c of state.curves) for (const v of c) pts.push(v);
    if (!pts.length) return;
    const lo = [0, 1, 2].map((i) => Math.min(...pts.map((p) => p[i])));
    const hi = [0, 1, 2].map((i) => Math.max(...pts.map((p) => p[i])));
    state.centre = lo.map((v, i) => (v + hi[i]) / 2);
    state.radius = Math.max(1e-9, ...hi.map((v, i) => (v - lo[i]) / 2));
  }

  // ---------------------------------------------------------------- drawing
  function line(a, b, colour, width) {
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.beginPath();
    ctx.moveTo(a[0], a[1]);
    ctx.lineTo(b[0], b[1]);
    ctx.stroke();
  }

  function drawGrid(joints) {
    // a floor grid under the lowest joint, 10 cells across the subject's extent
    const b = state.basis;
    const pts = Object.values(joints);
    const floor = Math.min(...pts.map((p) => dot(p, b.u)));
    const step = (2 * state.radius) / 10;
    const c1 = dot(state.centre, b.h1), c2 = dot(state.centre, b.h2);
    const at = (s, t) => [0, 1, 2].map((i) => b.u[i] * floor + b.h1[i] * (c1 + s) + b.h2[i] * (c2 + t));
    for (let i = -5; i <= 5; i++) {
      line(project(at(i * step, -5 * step)), project(at(i * step, 5 * step)), COLOURS.grid, 1);
      line(project(at(-5 * step, i * step)), project(at(5 * step, i * step)), COLOURS.grid, 1);
    }
  }

  function draw() {
    canvas.width = window.innerWidth;
    canvas.height = Math.max(100, window.innerHeight - 40);
    ctx.fillStyle = "#15181d";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    const joints = state.frames[state.frame];
    if (!state.basis || !joints) return;
    drawGrid(joints);
    if (state.frames.length === 1) {
      for (const c of state.curves) {
        for (let i = 1; i < c.length; i++) line(project(c[i - 1]), project(c[i]), COLOURS.curve, 1.5);
      }
    }
    // far bones first, so near ones are drawn over them
    const bones = state.bones.filter(([a, b]) => joints[a] && joints[b]).map(([a, b]) => {
      const pa = project(joints[a]), pb = project(joints[b]);
      return { pa, pb, depth: (pa[2] + pb[2]) / 2, colour: COLOURS[side(b)] };
    }).sort((x, y) => y.depth - x.depth);
    for (const bone of bones) line(bone.pa, bone.pb, bone.colour, 5);
    for (const [name, p] of Object.entries(joints)) {
      const s = project(p);
      ctx.fillStyle = COLOURS[side(name)];
      ctx.beginPath();
      ctx.arc(s[0], s[1], 5, 0, 2 * Math.PI);
      ctx.fill();
    }
  }

  // ---------------------------------------------------------------- data
  async function loadJob(id) {
    let job = await getJSON(`/v1/jobs/${encodeURIComponent(id)}`);
    while (job.status === "queued" || job.status === "running") {
      setStatus(`job ${id}: ${job.status} (${job.stage}, ${Math.round(100 * job.progress)} %)`);
      job = await getJSON(`/v1/jobs/${encodeURIComponent(id)}?wait=10`);
    }
    if (job.status !== "succeeded") throw new Error(`job ${id} ${job.status}`);
    const r = job.result || {};
    state.frames = [r.joints || {}];
    state.bones = r.bones || [];
    state.curves = r.curve_skeleton || [];
    const n = Object.keys(r.joints || {}).length;
    return `job ${id}: ${n} joints, ${state.curves.length} curve-skeleton branches`;
  }

  async function loadTake(id) {
    const t = await getJSON(`/v1/takes/${encodeURIComponent(id)}/tracks`);
    state.frames = t.frames.map((f) => f.joints);
    state.bones = t.bones;
    state.fps = t.fps;
    state.units = t.units;
    state.up = t.up;
    const controls = document.getElementById("controls");
    const slider = document.getElementById("frame");
    controls.hidden = false;
    slider.max = String(Math.max(0, state.frames.length - 1));
    slider.oninput = () => { state.frame = +slider.value; showFrame(); };
    document.getElementById("play").onclick = togglePlay;
    state.frame = Math.min(state.frames.length - 1, Math.max(0, num(q.get("frame"), 0) | 0));
    slider.value = String(state.frame);
    const good = state.frames.filter((f) => f).length;
    return `take ${id}: ${good} of ${state.frames.length} frames at ${t.fps} fps`;
  }

  function rigUp() {
    // a take's tracks say the rig's up; a job's do not: &up=0,1,0 for a Y-up rig (default +Z)
    const given = (q.get("up") || "").split(",").map(Number);
    return given.length === 3 && given.every(Number.isFinite) ? given : state.up;
  }

  function showFrame() {
    document.getElementById("frameLabel").textContent =
      `${state.frame + 1}/${state.frames.length}`;
    draw();
  }

  let timer = null;
  function togglePlay() {
    state.playing = !state.playing;
    document.getElementById("play").textContent = state.playing ? "pause" : "play";
    clearInterval(timer);
    if (state.playing) {
      timer = setInterval(() => {
        state.frame = (state.frame + 1) % state.frames.length;
        document.getElementById("frame").value = String(state.frame);
        showFrame();
      }, 1000 / Math.min(60, state.fps || 30));
    }
  }

  // ---------------------------------------------------------------- interaction
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    view.az += (e.clientX - drag[0]) * 0.5;
    view.el = Math.max(-89, Math.min(89, view.el + (e.clientY - drag[1]) * 0.5));
    drag = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.zoom *= Math.exp(-e.deltaY * 0.001);
    draw();
  }, { passive: false });
  window.addEventListener("resize", draw);

  async function main() {
    draw();
    try {
      let text;
      if (q.get("take")) text = await loadTake(q.get("take"));
      else if (q.get("job")) text = await loadJob(q.get("job"));
      else throw new Error("add ?job=ID or ?take=ID to the address");
      state.basis = basisFor(rigUp());
      fit();
      if (state.frames.length > 1) showFrame(); else draw();
      setStatus(text, "ready");
    } catch (err) {
      draw();
      setStatus(String(err.message || err), "error");
    }
  }
  main();
})();
