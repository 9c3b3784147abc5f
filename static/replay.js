// The replay page (app/replay/page.py): plays a logged trial from its JSON data block.
// First person with the server's pinhole (eye 1.6 m, 90 deg horizontal), top-down, a
// timeline with tasks and events, and c, a, est_c, est_a synced to it. No network.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("hai-replay-data").textContent);
  const n = D.t.length;
  const $ = (id) => document.getElementById(id);
  const first = $("rp-first"), top = $("rp-top"), plot = $("rp-plot"), marks = $("rp-marks");
  const scrub = $("rp-scrub"), play = $("rp-play"), speed = $("rp-speed"), label = $("rp-time"), status = $("rp-status");
  const W = D.field.width, H = D.field.height;
  const poles = Object.entries(D.field.poles).map(([k, p]) => ({ k: Number(k), x: p[0], y: p[1] }));
  const EVENT_COLOR = { task_start: "#555", reached: "#1a7f37", paused: "#d4a017", resumed: "#d4a017", skipped: "#b42318", focus_lost: "#7a4ea3", focus_gained: "#7a4ea3" };
  const SERIES = [["r_c", "c (robot)", "#1f6feb"], ["r_a", "a (robot)", "#d1242f"], ["est_c", "est_c", "#1f6feb"], ["est_a", "est_a", "#d1242f"]];
  const state = { index: 0, playing: false, speed: 1, frames: 0, cursorX: 0 };
  window.__replay = state;

  function targetPole(i) {
    const t = D.target[i];
    return t.startsWith("pole:") ? Number(t.slice(5)) : null;
  }

  // --- first person -----------------------------------------------------------------------
  function drawFirst(i) {
    const g = first.getContext("2d"), w = first.width, h = first.height;
    const x = D.px[i], y = D.py[i], yaw = D.pface[i] ?? D.pyaw[i];
    const f = (w / 2) / Math.tan((D.view.fov_deg * Math.PI / 180) / 2), eye = D.view.eye_height;
    const sky = g.createLinearGradient(0, 0, 0, h / 2);
    sky.addColorStop(0, "#cfe3f7"); sky.addColorStop(1, "#eef5fb");
    g.fillStyle = sky; g.fillRect(0, 0, w, h / 2);
    g.fillStyle = "#b9b39f"; g.fillRect(0, h / 2, w, h / 2);
    const cy = Math.cos(yaw), sy = Math.sin(yaw);
    const cam = (px, py) => { const dx = px - x, dy = py - y; return { depth: dx * cy + dy * sy, side: -dx * sy + dy * cy }; };
    const col = (c) => w / 2 - f * c.side / c.depth;
    const row = (c, z) => h / 2 + f * (eye - z) / c.depth;
    // The walls, 1 m high, as projected segments (clipped at 0.1 m in front of the eye).
    const corners = [[-W / 2, -H / 2], [W / 2, -H / 2], [W / 2, H / 2], [-W / 2, H / 2]];
    g.fillStyle = "#8a8d91";
    for (let k = 0; k < 4; k++) {
      const a = corners[k], b = corners[(k + 1) % 4];
      for (let s = 0; s < 40; s++) {
        const p0 = [a[0] + (b[0] - a[0]) * s / 40, a[1] + (b[1] - a[1]) * s / 40];
        const p1 = [a[0] + (b[0] - a[0]) * (s + 1) / 40, a[1] + (b[1] - a[1]) * (s + 1) / 40];
        const c0 = cam(p0[0], p0[1]), c1 = cam(p1[0], p1[1]);
        if (c0.depth < 0.1 || c1.depth < 0.1) continue;
        g.beginPath();
        g.moveTo(col(c0), row(c0, 0)); g.lineTo(col(c1), row(c1, 0)); g.lineTo(col(c1), row(c1, 1.0)); g.lineTo(col(c0), row(c0, 1.0));
        g.closePath(); g.fill();
      }
    }
    const things = [];
    const tp = targetPole(i);
    for (const p of poles) things.push({ c: cam(p.x, p.y), r: D.view.pole_radius, z: D.view.pole_height, color: p.k === tp ? "#e5322d" : "#5f87cd" });
    if (D.rx[i] !== null) {
      things.push({ c: cam(D.rx[i], D.ry[i]), r: 0.25, z: 1.2, color: "#e1e1e6", robot: true });
      if (D.target[i] === "object") things.push({ c: cam(D.target_x[i], D.target_y[i]), r: 0.1, z: 0.98, base: 0.78, color: "#e5322d" });
    }
    things.sort((a, b) => b.c.depth - a.c.depth);
    for (const o of things) {
      if (o.c.depth <= o.r) continue;
      const cx = col(o.c), half = f * o.r / o.c.depth;
      const y0 = row(o.c, o.z), y1 = row(o.c, o.base ?? 0);
      g.fillStyle = o.color; g.fillRect(cx - half, y0, 2 * half, y1 - y0);
      if (o.robot) { g.fillStyle = "#222"; g.fillRect(cx - half * 0.4, row(o.c, 1.12), half * 0.8, f * 0.1 / o.c.depth); }
    }
    g.fillStyle = "rgba(0,0,0,.55)"; g.font = "12px system-ui, sans-serif";
    g.fillText(`keys ${D.keys[i] || "-"}`, 8, h - 8);
  }

  // --- top-down -----------------------------------------------------------------------------
  function drawTop(i) {
    const g = top.getContext("2d"), w = top.width, h = top.height;
    const s = Math.min((w - 20) / W, (h - 20) / H);
    const X = (x) => w / 2 + x * s, Y = (y) => h / 2 - y * s;
    g.fillStyle = "#f6f5ef"; g.fillRect(0, 0, w, h);
    g.strokeStyle = "#8a8d91"; g.lineWidth = 2; g.strokeRect(X(-W / 2), Y(H / 2), W * s, H * s);
    const trail = (xs, ys, color) => {
      g.strokeStyle = color; g.lineWidth = 1.2; g.beginPath();
      let on = false;
      const start = Math.max(0, i - 400);
      for (let k = start; k <= i; k++) {
        if (xs[k] === null) { on = false; continue; }
        if (!on) { g.moveTo(X(xs[k]), Y(ys[k])); on = true; } else g.lineTo(X(xs[k]), Y(ys[k]));
      }
      g.stroke();
    };
    trail(D.px, D.py, "rgba(31,111,235,.45)");
    trail(D.rx, D.ry, "rgba(90,90,90,.45)");
    const tp = targetPole(i);
    for (const p of poles) {
      g.fillStyle = p.k === tp ? "#e5322d" : "#5f87cd";
      g.beginPath(); g.arc(X(p.x), Y(p.y), Math.max(3, D.view.pole_radius * s * 1.5), 0, 2 * Math.PI); g.fill();
    }
    const agent = (x, y, yaw, color) => {
      g.save(); g.translate(X(x), Y(y)); g.rotate(-yaw);
      g.fillStyle = color; g.beginPath(); g.moveTo(10, 0); g.lineTo(-6, 6); g.lineTo(-6, -6); g.closePath(); g.fill();
      g.restore();
    };
    if (D.rx[i] !== null) {
      agent(D.rx[i], D.ry[i], D.ryaw[i], "#6e7781");
      if (D.target[i] === "object") { g.fillStyle = "#e5322d"; g.fillRect(X(D.target_x[i]) - 3, Y(D.target_y[i]) - 3, 6, 6); }
    }
    agent(D.px[i], D.py[i], D.pyaw[i], "#1f6feb");
  }

  // --- timeline and plots -----------------------------------------------------------------
  const PAD = 36;
  const xOf = (k, w) => PAD + (w - PAD - 8) * (n > 1 ? k / (n - 1) : 0);
  function drawMarks(i) {
    const g = marks.getContext("2d"), w = marks.width, h = marks.height;
    g.clearRect(0, 0, w, h);
    D.tasks.forEach((t, j) => {
      g.fillStyle = j % 2 ? "#e8eef7" : "#f3f6fb";
      g.fillRect(xOf(t.start, w), 0, Math.max(1, xOf(t.end, w) - xOf(t.start, w)), h);
      g.fillStyle = "#444"; g.font = "10px system-ui, sans-serif";
      g.fillText(t.target === "object" ? `${t.task}·obj` : `${t.task}`, xOf(t.start, w) + 2, 10);
    });
    for (const [k, e] of D.events) {
      if (e === "task_start") continue;
      g.fillStyle = EVENT_COLOR[e] || "#000";
      g.fillRect(xOf(k, w) - 1, 12, 2, h - 12);
    }
    g.fillStyle = "#000"; g.fillRect(xOf(i, w) - 1, 0, 2, h);
  }
  function drawPlot(i) {
    const g = plot.getContext("2d"), w = plot.width, h = plot.height;
    g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
    const panels = [["r_c", "est_c", "control c"], ["r_a", "est_a", "acceptance a"]];
    const ph = (h - 20) / 2;
    panels.forEach(([own, est, name], p) => {
      const y0 = 10 + p * ph, Yv = (v) => y0 + (1 - (v + 1) / 2) * (ph - 14);
      g.strokeStyle = "#ddd"; g.lineWidth = 1;
      for (const v of [-1, 0, 1]) { g.beginPath(); g.moveTo(PAD, Yv(v)); g.lineTo(w - 8, Yv(v)); g.stroke(); }
      g.fillStyle = "#555"; g.font = "10px system-ui, sans-serif";
      for (const v of [-1, 0, 1]) g.fillText(String(v), 8, Yv(v) + 3);
      for (const t of D.tasks) { g.strokeStyle = "#c8d1dc"; g.beginPath(); g.moveTo(xOf(t.start, w), y0); g.lineTo(xOf(t.start, w), y0 + ph - 14); g.stroke(); }
      const line = (key, color, dash) => {
        const ys = D[key]; g.strokeStyle = color; g.lineWidth = 1.3; g.setLineDash(dash); g.beginPath();
        let on = false;
        for (let k = 0; k < n; k++) {
          if (ys[k] === null) { on = false; continue; }
          if (!on) { g.moveTo(xOf(k, w), Yv(ys[k])); on = true; } else g.lineTo(xOf(k, w), Yv(ys[k]));
        }
        g.stroke(); g.setLineDash([]);
      };
      line(own, p ? "#d1242f" : "#1f6feb", []);
      line(est, p ? "#d1242f" : "#1f6feb", [4, 3]);
      g.fillStyle = "#222"; g.font = "11px system-ui, sans-serif";
      const v = D[own][i], e = D[est][i];
      const fmt = (x) => (x === null ? "–" : x.toFixed(3));
      g.fillText(`${name}: robot ${fmt(v)} (solid), its estimate of the participant ${fmt(e)} (dashed)`, PAD + 4, y0 + 10);
    });
    state.cursorX = xOf(i, w);
    g.strokeStyle = "#000"; g.lineWidth = 1.5; g.beginPath(); g.moveTo(state.cursorX, 4); g.lineTo(state.cursorX, h - 4); g.stroke();
  }

  function show(i) {
    i = Math.max(0, Math.min(n - 1, Math.round(i)));
    state.index = i; state.t = D.t[i]; state.frames += 1;
    scrub.value = String(i);
    const task = D.tasks.find((t) => t.start <= i && i <= t.end);
    label.textContent = `${D.t[i].toFixed(2)} s · tick ${D.tick[i]}`;
    const here = D.events.filter(([k]) => k === i).map(([, e]) => e);
    status.textContent = task ? `task ${task.task} of ${D.tasks.length}: ${task.target}${here.length ? " · " + here.join(", ") : ""}` : "";
    drawFirst(i); drawTop(i); drawMarks(i); drawPlot(i);
    // The served page's 3D views follow (static/replay3d.js).
    document.dispatchEvent(new CustomEvent("hai-replay-index", { detail: i }));
  }

  // Playing keeps the wall clock: the index is where the clock says it is, so a page
  // whose frames are slow (software WebGL in the 3D views) skips ticks instead of
  // falling behind, and a pause lands on the tick of the moment it was pressed.
  let t0 = 0, i0 = 0;
  const clockIndex = () => Math.min(n - 1, i0 + Math.floor((performance.now() - t0) / 1000 * state.speed / 0.05));
  function rebase() { t0 = performance.now(); i0 = state.index; }
  function jump(i) { show(i); if (state.playing) rebase(); }
  function frame() {
    if (!state.playing) return;
    const i = clockIndex();
    if (i !== state.index) show(i);
    if (state.index >= n - 1) { setPlaying(false); return; }
    requestAnimationFrame(frame);
  }
  function setPlaying(on) {
    // The stop and start times are the clock's own, taken before drawing (a slow page's
    // drawing would otherwise count as time played).
    if (!on && state.playing) { const i = clockIndex(); state.playStopped = performance.now(); if (i !== state.index) show(i); }
    state.playing = on; play.textContent = on ? "Pause" : "Play";
    document.dispatchEvent(new CustomEvent("hai-replay-playing", { detail: on }));
    if (on) { if (state.index >= n - 1) show(0); rebase(); state.playStarted = t0; requestAnimationFrame(frame); }
  }
  function setSpeed(v) {
    if (state.playing) { show(clockIndex()); rebase(); }
    state.speed = v;
  }
  play.addEventListener("click", () => setPlaying(!state.playing));
  speed.addEventListener("change", () => setSpeed(Number(speed.value)));
  scrub.addEventListener("input", () => jump(Number(scrub.value)));
  marks.addEventListener("click", (ev) => {
    const r = marks.getBoundingClientRect(), w = marks.width;
    jump(((ev.clientX - r.left) * w / r.width - PAD) / (w - PAD - 8) * (n - 1));
  });
  document.addEventListener("keydown", (ev) => {
    if (ev.key === " ") { ev.preventDefault(); setPlaying(!state.playing); }
    else if (ev.key === "ArrowRight") jump(state.index + (ev.shiftKey ? 20 : 1));
    else if (ev.key === "ArrowLeft") jump(state.index - (ev.shiftKey ? 20 : 1));
  });
  state.seek = (t) => jump(D.t.findIndex((v) => v >= t));
  state.setSpeed = (s) => { speed.value = String(s); setSpeed(s); };
  show(0);
  state.ready = true;
})();
