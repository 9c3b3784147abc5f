// The participant's page: draws the field and moves the participant's own view from their
// input every display frame; the server (the one websocket) decides everything else.
//
// - Own motion: keys, a gamepad or treadmill (Gamepad API), a headset's controllers and the
//   headset itself, integrated here with the server's kinematics (kinematics.js) on the
//   server's 50 ms grid, so the pose drawn is the pose the server logs from the same input.
// - The robot and the target come in the server's 20 Hz `state` stream; the robot is drawn
//   interpolated INTERP s in the past, between two ticks it has received.
// - Input changes go to the server with their event times; the server's clock probes are
//   answered at once, and after each tick the page reports what it drew at that tick's time.
import { integrate } from "/static/client/kinematics.js";
import { buildScene, headPose, headYaw, THREE } from "/static/client/scene.js";
import { readPad, readXrSticks, combine } from "/static/client/input.js";
import { carryHead, lerpHead, offerVr, viewerMatrix, vrScreen } from "/static/client/xr.js";
import { buildUi, cue, quantile, webglRenderer, setProgress, show } from "/static/client/screens.js";

const CONFIG = JSON.parse(document.getElementById("hai-config").textContent);
const FINAL_CLOSE = new Set(CONFIG.closeFinal);
const BATCH = CONFIG.drawnBatch; // how the page's reports of what it drew go together (app/live/wire.py)
const DESC = CONFIG.scene, KIN = DESC.kinematics;
const DT = 0.05;
const INTERP = 0.1; // s: the robot is drawn two ticks in the past, between received states
const UNHEARD_WAIT = 1.0; // s: how long a state that has not heard of a change yet is not taken for the pose
const KEYMAP = { KeyW: "W", ArrowUp: "W", KeyA: "A", ArrowLeft: "A", KeyS: "S", ArrowDown: "S", KeyD: "D", ArrowRight: "D" };
const MOUSE_GAIN = 0.0025; // rad per pixel
const STICK_EVERY = 1 / 30; // s between stick messages while it moves
const PREFLIGHT_WINDOW = 3.0; // s of drawn frames the preflight's frame rate is measured over

const match = location.pathname.match(/^\/p\/([A-Za-z0-9_-]{16,64})\/?$/);
const token = match ? match[1] : "";
const params = new URLSearchParams(location.search);
const measure = params.get("measure") === "1";
const lang0 = document.documentElement.lang || "en";
const tab = Array.from(crypto.getRandomValues(new Uint8Array(12)), (b) => b.toString(16).padStart(2, "0")).join("");
const nowS = () => performance.now() / 1000;

const state = {
  ws: null, screen: "waiting", title: "", lines: [], button: null, viewReady: false, progress: "", cues: [],
  held: new Set(), keys: "", stick: { fwd: 0, turn: 0 }, stickSent: { fwd: 0, turn: 0 }, stickAt: 0,
  face: 0, faceSent: 0, retry: 0, final: false, lang: lang0, texts: CONFIG.texts[lang0] || CONFIG.texts.en || {},
  phase: "", trial: 0, preflight: null, telemetry: null, tab,
  measure: { keydowns: [], changes: [], frames: 0 },
  // The server's clock minus the page's (s), and the round trip; from the server's probes.
  offset: null, rtt: 0,
  // Own motion: the pose at the last grid point `anchor.t` (page s), what was held then,
  // and the input changes since. `seg` is the server's segment the pose belongs to.
  seg: -1, running: false, anchor: null, events: [], lastInput: -1e9, drawn: [], reports: [], out: [], outSince: 0,
  robots: [], target: null, xr: false, seq: 0, inputLog: [], lastHeld: { keys: "", fwd: 0, turn: 0 },
};
window.__hai = state; // read by the tests and `hai bench server`
const tx = (key, fallback) => state.texts[key] || fallback || "";

// --- the 3D view ------------------------------------------------------------------------------
const canvas = document.getElementById("hai-view");
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: measure });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
renderer.xr.enabled = true;
renderer.xr.setReferenceSpaceType("local-floor");
const view = buildScene(DESC);
state.camera = view.camera; // read by the tests: where the view looks
const vrText = vrScreen(THREE, view.body);
function resize() {
  renderer.setSize(innerWidth, innerHeight, false);
  view.fitAspect(innerWidth / Math.max(innerHeight, 1));
}
addEventListener("resize", resize);
resize();
renderer.xr.addEventListener("sessionstart", () => { state.xr = true; document.body.classList.add("hai-in-vr"); });
renderer.xr.addEventListener("sessionend", () => { state.xr = false; document.body.classList.remove("hai-in-vr"); resize(); });

// --- the websocket -----------------------------------------------------------------------------
function send(msg) {
  if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify(msg));
}
const ui = buildUi(state, tx, token, () => startPhase(false));

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss:" : "ws:"}//${location.host}/p/${token}/ws?tab=${tab}`);
  state.ws = ws;
  ws.onopen = () => {
    state.retry = 0;
    const t = performance.now();
    send({ type: "keys", keys: state.keys, t, now: t });
    send({ type: "stick", fwd: state.stick.fwd, turn: state.stick.turn, t, now: t });
    send({ type: "face", yaw: state.face });
  };
  ws.onmessage = (ev) => {
    let m;
    try { m = JSON.parse(ev.data); } catch (e) { return; }
    onServer(m);
  };
  ws.onclose = (ev) => {
    if (state.ws !== ws) return;
    state.ws = null;
    if (FINAL_CLOSE.has(ev.code) || state.final) { state.final = true; return; }
    show(state, ui, tx, { screen: "waiting", title: tx("js.lost", "Connection lost"), lines: [tx("js.reconnecting", "Reconnecting\u2026")], button: null });
    state.retry = Math.min(state.retry + 1, 5);
    setTimeout(connect, 500 * state.retry);
  };
}

function onServer(m) {
  if (m.type === "state") onState(m);
  else if (m.type === "clock") send({ type: "clock", server: m.server, now: performance.now() });
  else if (m.type === "sync") { state.offset = m.offset / 1000; state.rtt = m.rtt / 1000; }
  else if (m.type === "screen") onScreen(m);
  else if (m.type === "progress") setProgress(state, ui, m.progress);
  else if (m.type === "cue") cue(state, ui, m.cue);
  else if (m.type === "error") console.warn("server refused a message:", m.reason);
  else if (m.type === "pong") state.rttPing = performance.now() - m.now;
}

function onScreen(m) {
  if (m.lang) state.lang = m.lang;
  if (m.texts) state.texts = m.texts;
  if (state.screen === "running" && m.screen !== "running") sendTelemetry();
  if (m.screen === "running" && (m.phase !== state.phase || m.trial !== state.trial)) state.telemetry = null;
  if (m.phase !== undefined) { state.phase = m.phase; state.trial = m.trial; }
  if (m.screen === "takeover" || m.screen === "refused") {
    state.final = true;
    show(state, ui, tx, m);
    location.replace(`/p/${token}/elsewhere`); // the page we go to says the same, and offers to continue here
    return;
  }
  if ((m.screen === "questionnaire" || m.screen === "end" || m.screen === "consent") && m.url) {
    state.final = true;
    show(state, ui, tx, m);
    setTimeout(() => location.assign(m.url), 300);
    return;
  }
  if (m.screen !== "running" && document.pointerLockElement) document.exitPointerLock();
  // A preflight screen after a check was sent: the check did not pass and may be tried again.
  if (m.screen === "preflight" && state.preflight && !state.preflight.running) state.preflight = null;
  show(state, ui, tx, m);
}

// The server's tick: where the robot is, the target, and the pose it logged.
function onState(m) {
  const arrived = nowS();
  if (state.offset === null && m.t !== null) state.offset = m.t / 1000 - arrived; // until the first probe
  const tPage = m.t !== null ? m.t / 1000 - state.offset : arrived;
  state.running = m.running;
  state.target = m.target;
  if (m.seg !== state.seg || !state.anchor) {
    // A new segment: the flow set the pose (a new step, a start, a resume): take it.
    state.seg = m.seg;
    state.face = m.running ? state.face : 0;
    state.anchor = { t: m.running ? Math.min(tPage, arrived) : arrived, pose: m.pose.slice(), held: currentHeld() };
    state.events = [];
    state.robots = [];
    state.drawn = [];
    sendReports(); // the last segment's rows still want theirs
    state.reports = [];
  } else if (m.running && m.tick !== null && tPage <= arrived) {
    reconcile(m, tPage); // the server's pose at the tick, and this page's input since
  }
  state.robots.push([m.t !== null ? tPage : arrived, m.robot]);
  while (state.robots.length > 40) state.robots.shift();
  if (m.tick !== null && m.running) report(m, m.t !== null ? m.t / 1000 : serverTime(arrived));
}

// What was drawn at the tick's time (between the two frames around it), for the tick's row.
// A tick usually arrives before the frame after its time is drawn: its report waits for it.
// And when the participant stands still and has for a round trip, the page and the log
// must show the same pose: a difference is the prediction's (the page blocked the avatar
// against a robot drawn a little behind the server's), and the logged pose wins. (Never
// while moving: there the difference depends on the clocks' alignment, not on the poses.)
function report(m, tServer) {
  state.reports.push([m, tServer]);
  while (state.reports.length > 40) state.reports.shift(); // no frame for 2 s (the longest a row waits): the rows go without
  flushReports();
}

function flushReports() {
  while (state.reports.length && state.lastFrame >= state.reports[0][1]) {
    const [m, tServer] = state.reports.shift();
    const d = drawnAt(tServer);
    if (d) queueReport(m, d);
  }
  if (state.out.length && nowS() - state.outSince >= BATCH.s) sendReports();
}

// Reports go together (a few ticks' worth, or after BATCH.s): each message costs the
// server more than its contents, and the rows wait for them anyway.
function queueReport(m, d) {
  if (!state.out.length) state.outSince = nowS();
  state.out.push({ seg: m.seg, tick: m.tick, pose: d.pose, robot: d.robot, head: d.head, age: Math.min(60, Math.max(0, d.age)) });
  if (state.out.length >= BATCH.n) sendReports();
}

function sendReports() {
  if (state.out.length) send({ type: "drawn", reports: state.out });
  state.out = [];
}

// A frame's time on the server's clock is fixed when it is drawn (`s`, with the offset then in
// force): a later, better offset must not move a tick onto frames drawn on the old timeline.
const serverTime = (t) => t + (state.offset ?? 0);

// What was drawn at server time t. Frames further apart than KIN.frame_stall are a stall: the
// participant saw the frame before it, frozen.
function drawnAt(t) {
  const h = state.drawn;
  let before = null, after = null; // the real frames (not the input's bends) around t
  for (const e of h) {
    if (e.bend) continue;
    if (e.s <= t) before = e;
    else { after = e; break; }
  }
  if (!before || !after) return null;
  if (after.t - before.t > KIN.frame_stall) return { pose: before.pose, robot: before.robot, head: before.head, age: t - before.s };
  for (let i = h.length - 1; i > 0; i--) {
    const a = h[i - 1], b = h[i];
    if (a.s <= t && t <= b.s) {
      const w = b.s > a.s ? (t - a.s) / (b.s - a.s) : 0;
      const lerp = (u, v) => u + (v - u) * w;
      const lerpAngle = (u, v) => u + Math.atan2(Math.sin(v - u), Math.cos(v - u)) * w;
      return {
        pose: [lerp(a.pose[0], b.pose[0]), lerp(a.pose[1], b.pose[1]), lerpAngle(a.pose[2], b.pose[2]), lerpAngle(a.pose[3], b.pose[3])],
        robot: a.robot && b.robot ? [lerp(a.robot[0], b.robot[0]), lerp(a.robot[1], b.robot[1]), lerpAngle(a.robot[2], b.robot[2])] : null,
        head: lerpHead(a.head, b.head, w),
        age: t - before.s,
      };
    }
  }
  return null;
}

function robotAt(t) {
  const r = state.robots;
  if (!r.length) return null;
  if (t <= r[0][0]) return r[0][1];
  for (let i = r.length - 1; i > 0; i--) {
    const [ta, a] = r[i - 1], [tb, b] = r[i];
    if (ta <= t && t <= tb) {
      if (!a || !b) return b;
      const w = tb > ta ? (t - ta) / (tb - ta) : 1;
      return [a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w, a[2] + Math.atan2(Math.sin(b[2] - a[2]), Math.cos(b[2] - a[2])) * w];
    }
  }
  return r[r.length - 1][1];
}

// --- own motion -------------------------------------------------------------------------------
function currentHeld() {
  return { keys: state.keys, fwd: state.stick.fwd, turn: state.stick.turn };
}

// Every input change is numbered; the server acknowledges in each tick's state the last one
// it had integrated (`ack`), and the page re-predicts from that state with the changes after
// it (`reconcile`): two integrators would drift apart by the clocks' small misalignments.
function inputChanged(t) {
  // The drawn path bends where the input changes: keep the pose there, so that what the
  // page reports for a tick between two frames is on the path it drew, not across a bend.
  if (state.running && state.screen === "running" && state.anchor && state.drawn.length) {
    const last = state.drawn[state.drawn.length - 1];
    if (t > last.t) {
      const pose = poseAt(t, last.robot);
      state.drawn.push({ t, s: serverTime(t), pose: [pose[0], pose[1], pose[2], last.pose[3] + (pose[2] - last.pose[2])], robot: last.robot, head: carryHead(last.head, last.pose, pose), bend: true });
    }
  }
  state.lastInput = t;
  state.seq += 1;
  const held = currentHeld();
  state.inputLog.push({ seq: state.seq, t, held, prev: state.lastHeld });
  state.lastHeld = held;
  while (state.inputLog.length > 200) state.inputLog.shift();
  if (state.anchor) state.events.push([Math.max(t, state.anchor.t), held]);
}

function reconcile(m, tPage) {
  const log = state.inputLog;
  let i = 0;
  while (i < log.length && log[i].seq <= m.ack) i++;
  // A change made before this tick that the server had not heard of yet (it is on its way,
  // a one-way delay): the tick's pose lacks it, and the server will put it where it
  // happened once it arrives. Re-predicting from this pose would move the view back by what
  // the change did since and then jump forward again (6 cm at a 150 ms round trip): keep
  // this page's own prediction until a state has it. (A change older than the server's
  // rewind can reach is lost to that; then the server's pose is taken as it is.)
  if (log.slice(i).some((e) => e.t < tPage && tPage - e.t <= UNHEARD_WAIT)) return;
  const held = i > 0 ? log[i - 1].held : (i < log.length ? log[i].prev : currentHeld());
  state.anchor = { t: tPage, pose: m.pose.slice(), held };
  state.events = log.slice(i).map((e) => [Math.max(e.t, tPage), e.held]);
}

// The pose now: the anchor moved along the 50 ms grid exactly as the server integrates it
// (the same sub-steps between the same points), then on to `now`.
function poseAt(now, robot) {
  const a = state.anchor;
  if (!a) return [...DESC.start];
  if (!state.running || state.screen !== "running") { a.t = now; a.held = currentHeld(); state.events = []; return a.pose; }
  const xy = robot ? [robot[0], robot[1]] : null;
  while (now - a.t >= DT) {
    const end = a.t + DT;
    const evs = state.events.filter((e) => e[0] <= end);
    [a.pose, a.held] = integrate(a.pose, a.held, evs, a.t, end, KIN, xy);
    state.events = state.events.filter((e) => e[0] > end);
    a.t = end;
  }
  return integrate(a.pose, a.held, state.events, a.t, now, KIN, xy)[0];
}

function frame() {
  const now = nowS();
  const robot = state.offset !== null ? robotAt(now - INTERP) : null;
  pollSticks(now);
  const pose = poseAt(now, robot);
  view.setView(pose, state.face, state.xr);
  view.setRobot(robot);
  view.setTarget(state.screen === "running" || state.screen === "paused" ? state.target : null);
  state.vrScreen = vrText.update(state.xr && state.screen !== "running", state.title, state.vrLines || state.lines, state.button ? tx("js.vr_trigger", "Pull the trigger to continue") : "");
  renderer.render(view.scene, view.camera);
  const viewer = state.xr ? viewerMatrix(renderer) : null;
  const head = viewer ? headPose(view.body, viewer) : null;
  const faceWorld = head ? headYaw(head) : pose[2] + state.face;
  if (head) sendFace(Math.atan2(Math.sin(faceWorld - pose[2]), Math.cos(faceWorld - pose[2])));
  const s = serverTime(now);
  state.drawn.push({ t: now, s, pose: [pose[0], pose[1], pose[2], Math.atan2(Math.sin(faceWorld), Math.cos(faceWorld))], robot, head });
  state.lastFrame = s; // on the server's clock, as the frame was placed: the reports wait for it
  while (state.drawn.length > 240) state.drawn.shift();
  flushReports();
  if (!state.viewReady) { state.viewReady = true; state.drawnSince = now; show(state, ui, tx, {}); }
  frameTelemetry(performance.now());
}
renderer.setAnimationLoop(frame); // also drives the headset's frames in VR

// --- input ------------------------------------------------------------------------------------
function heldLetters() {
  const s = new Set([...state.held].map((c) => KEYMAP[c]));
  return "WASD".split("").filter((k) => s.has(k)).join("");
}

// Input takes effect when the page handles it (not at the event's own time stamp, which a
// busy page can handle a frame or more later): so the view never jumps back to put a key
// where it was pressed, and the server, which puts the change at the same time, neither.
function sendKeys(tMs) {
  const keys = heldLetters();
  if (keys === state.keys) return;
  state.keys = keys;
  inputChanged(tMs / 1000);
  send({ type: "keys", keys, t: Math.max(0, tMs), now: performance.now(), seq: state.seq });
}

function pollSticks(now) {
  const pad = readPad(navigator);
  const xr = state.xr ? readXrSticks(renderer.xr.getSession()) : null;
  const s = combine(pad, xr);
  if (s.fwd === state.stick.fwd && s.turn === state.stick.turn) return;
  state.stick = s;
  inputChanged(now);
  if (now - state.stickAt >= STICK_EVERY || (s.fwd === 0 && s.turn === 0)) flushStick(now);
  else setTimeout(() => flushStick(nowS()), (STICK_EVERY - (now - state.stickAt)) * 1000);
}

function flushStick(now) {
  const s = state.stick;
  if (s.fwd === state.stickSent.fwd && s.turn === state.stickSent.turn) return;
  state.stickSent = { ...s };
  state.stickAt = now;
  send({ type: "stick", fwd: s.fwd, turn: s.turn, t: state.lastInput * 1000, now: performance.now(), seq: state.seq });
}

function sendFace(yaw) {
  state.face = Math.max(-KIN.face_limit, Math.min(KIN.face_limit, yaw));
  if (Math.abs(state.face - state.faceSent) > 1e-4) { state.faceSent = state.face; send({ type: "face", yaw: state.face }); }
}

addEventListener("keydown", (e) => {
  if (e.code in KEYMAP) {
    e.preventDefault();
    if (!state.held.has(e.code)) {
      state.held.add(e.code);
      if (measure) state.measure.keydowns.push(e.timeStamp);
      sendKeys(performance.now());
    }
  } else if (e.key === "Enter") {
    e.preventDefault();
    startPhase(true);
  }
}, true);
addEventListener("keyup", (e) => {
  if (e.code in KEYMAP) { e.preventDefault(); state.held.delete(e.code); sendKeys(performance.now()); }
}, true);
ui.look.addEventListener("click", () => {
  if (state.screen === "running" && document.pointerLockElement !== ui.look) {
    const p = ui.look.requestPointerLock();
    if (p && p.catch) p.catch(() => {});
  }
});
document.addEventListener("mousemove", (e) => {
  if (document.pointerLockElement === ui.look && !state.xr) sendFace(state.face - e.movementX * MOUSE_GAIN);
});
function lostFocus() {
  state.held.clear();
  sendKeys(performance.now());
  send({ type: "focus", focused: false });
}
addEventListener("blur", lostFocus);
addEventListener("focus", () => send({ type: "focus", focused: true }));
document.addEventListener("visibilitychange", () => {
  if (document.visibilityState === "hidden") lostFocus();
  else send({ type: "focus", focused: true });
});

function startPhase(byKey) {
  if (!state.button || !state.viewReady) return;
  if (state.screen === "preflight") {
    if (byKey === true) runPreflight();
    else { state.waitText = state.useKeyboard || ""; show(state, ui, tx, {}); }
    return;
  }
  send({ type: "start" });
}

// --- preflight and telemetry --------------------------------------------------------------------
// The frame rate is what the page drew in the field scene over the PREFLIGHT_WINDOW before
// the check ends (never counted from the key press, when nothing has been drawn yet).
function runPreflight() {
  if (state.preflight) return;
  state.preflight = { running: true };
  state.waitText = state.measuring || "";
  state.button = null;
  show(state, ui, tx, {});
  const done = () => {
    const now = performance.now();
    const recent = state.frameTimes.filter((t) => t >= now - PREFLIGHT_WINDOW * 1000);
    const fps = recent.length > 1 ? (recent.length - 1) / ((recent[recent.length - 1] - recent[0]) / 1000) : 0;
    state.preflight = { webgl: true, width: innerWidth, height: innerHeight, keyboard: true, fps, renderer: webglRenderer(renderer) };
    send({ type: "preflight", ...state.preflight });
  };
  const drawnFor = nowS() - (state.drawnSince || nowS());
  setTimeout(done, Math.max(0, PREFLIGHT_WINDOW - drawnFor) * 1000 + 50);
}

state.frameTimes = [];
function frameTelemetry(now) {
  state.frameTimes.push(now);
  if (state.frameTimes.length > 1200) state.frameTimes.splice(0, 600);
  state.measure.frames++;
  if (state.screen === "running") {
    const tm = telemetryState();
    if (tm.lastFrame !== null && tm.intervals.length < 200000) tm.intervals.push(now - tm.lastFrame);
    tm.lastFrame = now;
  } else if (state.telemetry) state.telemetry.lastFrame = null;
  if (measure) watchFrame();
}
function telemetryState() {
  if (!state.telemetry) state.telemetry = { intervals: [], total: 0, locked: 0, focused: 0, last: performance.now(), lastFrame: null };
  return state.telemetry;
}
function sendTelemetry() {
  const tm = state.telemetry;
  if (!tm || !["familiarization", "practice", "trial"].includes(state.phase)) return;
  const fps = tm.intervals.filter((d) => d > 0).map((d) => 1000 / d).sort((a, b) => a - b);
  send({
    type: "telemetry", phase: state.phase, trial: state.trial,
    fps_p5: quantile(fps, 0.05), fps_p50: quantile(fps, 0.5),
    webgl_renderer: webglRenderer(renderer), user_agent: navigator.userAgent.slice(0, 400),
    device_pixel_ratio: window.devicePixelRatio || 1, window_width: innerWidth, window_height: innerHeight,
    pointer_lock_share: tm.total > 0 ? Math.min(1, tm.locked / tm.total) : 0,
    focus_share: tm.total > 0 ? Math.min(1, tm.focused / tm.total) : 0,
  });
}
setInterval(() => {
  const now = performance.now();
  if (state.screen !== "running") { if (state.telemetry) state.telemetry.last = now; return; }
  const tm = telemetryState();
  const dt = now - tm.last;
  tm.last = now;
  tm.total += dt;
  if (document.pointerLockElement === ui.look) tm.locked += dt;
  if (document.hasFocus()) tm.focused += dt;
}, 200);
setInterval(() => { if (state.screen === "running") sendTelemetry(); }, 2000);

// --- measurement (bench): the first changed frame after each key-down ---------------------------
const probe = measure ? Object.assign(document.createElement("canvas"), { width: 48, height: 27 }) : null;
const probeCtx = probe ? probe.getContext("2d", { willReadFrequently: true }) : null;
let lastPx = null;
function watchFrame() {
  probeCtx.drawImage(canvas, 0, 0, probe.width, probe.height);
  const px = probeCtx.getImageData(0, 0, probe.width, probe.height).data;
  if (lastPx !== null) {
    let moved = 0;
    for (let i = 0; i < px.length; i += 4) {
      if (Math.abs(px[i] - lastPx[i]) > 12 || Math.abs(px[i + 1] - lastPx[i + 1]) > 12 || Math.abs(px[i + 2] - lastPx[i + 2]) > 12) moved++;
    }
    if (moved >= Math.ceil(0.005 * probe.width * probe.height)) state.measure.changes.push(performance.now());
  }
  lastPx = px;
}

// --- VR: the "Enter VR" button, only where the browser offers immersive VR (xr.js) -----------------
offerVr(renderer, ui.root, tx, () => { if (state.screen !== "running") startPhase(true); });

if (token) connect();
