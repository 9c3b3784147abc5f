// The participant page: injected first into viser's client page (app/web/viser_page.py).
//
// The server owns the avatar: this script only reports which movement keys are held
// (with the event times), the mouse-look face yaw, focus changes and Enter/Start. It
// switches off viser's own camera controls: movement keys are stopped in the capture
// phase before viser sees them, and a transparent layer over the view takes every
// pointer and wheel event (pointer lock gives mouse-look).
(() => {
  "use strict";
  // Close codes after which the page must not reconnect: the server names them on our tag.
  const FINAL_CLOSE = new Set(((document.currentScript && document.currentScript.dataset.closeFinal) || "")
    .split(",").filter(Boolean).map(Number));
  const match = location.pathname.match(/^\/p\/([A-Za-z0-9_-]{16,64})\/?$/);
  if (!match) return;
  const token = match[1];
  const wsProto = location.protocol === "https:" ? "wss:" : "ws:";
  const base = `${wsProto}//${location.host}/p/${token}`;
  const params = new URLSearchParams(location.search);
  const measure = params.get("measure") === "1";
  // The page's own words in both languages come from the server (app/i18n.py) on our tag;
  // each screen names the participant's language and carries them again.
  let ALL_TEXTS = {};
  try { ALL_TEXTS = JSON.parse((document.currentScript && document.currentScript.dataset.texts) || "{}"); } catch (e) { ALL_TEXTS = {}; }
  const startLang = params.get("lang") || document.documentElement.lang || "en";

  // This page load's own name: the server refuses the 3D view of a tab that another tab
  // has taken over, so two tabs never keep kicking each other's view off.
  const tab = Array.from(crypto.getRandomValues(new Uint8Array(12)), (b) => b.toString(16).padStart(2, "0")).join("");

  // viser's client reads its websocket from ?websocket=; set it before viser starts.
  const q = new URLSearchParams();
  q.set("websocket", base + "/viser/" + tab);
  if (measure) q.set("measure", "1");
  if (params.get("lang")) q.set("lang", params.get("lang"));
  history.replaceState(null, "", location.pathname + "?" + q.toString());

  const KEYMAP = {
    KeyW: "W", ArrowUp: "W", KeyA: "A", ArrowLeft: "A",
    KeyS: "S", ArrowDown: "S", KeyD: "D", ArrowRight: "D",
  };
  const FACE_LIMIT = Math.PI / 2;
  const MOUSE_GAIN = 0.0025; // rad per pixel

  const state = {
    ws: null, screen: "waiting", title: "", lines: [], button: null, viewReady: false, progress: "", cues: [],
    held: new Set(), sent: "", face: 0, faceSent: 0, faceTimer: null,
    retry: 0, final: false, measure: { keydowns: [], changes: [], frames: 0 },
    lang: startLang, texts: ALL_TEXTS[startLang] || ALL_TEXTS.en || {}, phase: "", trial: 0,
    preflight: null, telemetry: null,
  };
  state.tab = tab;
  const tx = (key, fallback) => state.texts[key] || fallback || "";
  const { webglRenderer, quantile, tone } = window.haiHelpers;  // static/participant_helpers.js, loaded first
  window.__hai = state; // read by the tests and `hai bench server`

  // --- measurement mode (bench): detect changed frames --------------------------------
  if (measure) {
    const orig = HTMLCanvasElement.prototype.getContext;
    HTMLCanvasElement.prototype.getContext = function (type, attrs) {
      if (typeof type === "string" && type.startsWith("webgl")) {
        attrs = Object.assign({}, attrs || {}, { preserveDrawingBuffer: true });
      }
      return orig.call(this, type, attrs);
    };
  }

  // --- the key/control websocket ---------------------------------------------------------
  function send(msg) {
    if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify(msg));
  }

  function heldLetters() {
    const s = new Set([...state.held].map((c) => KEYMAP[c]));
    return "WASD".split("").filter((k) => s.has(k)).join("");
  }

  function sendKeys(t) {
    const keys = heldLetters();
    if (keys === state.sent) return;
    state.sent = keys;
    send({ type: "keys", keys, t: Math.max(0, t), now: performance.now() });
  }

  function connect() {
    const ws = new WebSocket(base + "/ws?tab=" + tab);
    state.ws = ws;
    ws.onopen = () => {
      state.retry = 0;
      state.sent = "";
      sendKeys(performance.now());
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
      if (FINAL_CLOSE.has(ev.code) || state.final) {
        state.final = true;
        return;
      }
      show({ screen: "waiting", title: tx("js.lost", "Connection lost"), lines: [tx("js.reconnecting", "Reconnecting\u2026")], button: null });
      state.retry = Math.min(state.retry + 1, 5);
      setTimeout(connect, 500 * state.retry);
    };
  }

  function onServer(m) {
    if (m.type === "screen") {
      if (m.lang) state.lang = m.lang;
      if (m.texts) state.texts = m.texts;
      if (state.screen === "running" && m.screen !== "running") sendTelemetry();
      if (m.screen === "running" && (m.phase !== state.phase || m.trial !== state.trial)) state.telemetry = null;
      if (m.phase !== undefined) { state.phase = m.phase; state.trial = m.trial; }
      if (m.screen === "takeover" || m.screen === "refused") {
        state.final = true;
        // Leave viser's page, at once: its client would reconnect its view for ever, and
        // while its WebGL context lives the new tab's own can stall in Chromium (software
        // GL: 8 of 24 take-overs stalled ~5 s when this page left 300 ms later, 1 of 24 when
        // it left at once). The page we go to says the same and offers to continue here.
        show(m);
        location.replace(`/p/${token}/elsewhere`);
        return;
      }
      if ((m.screen === "questionnaire" || m.screen === "end" || m.screen === "consent") && m.url) {
        state.final = true;
        show(m);
        setTimeout(() => location.assign(m.url), 300);
        return;
      }
      show(m);
    } else if (m.type === "progress") {
      setProgress(m.progress);
    } else if (m.type === "view") {
      state.viewReady = !!m.ready;
      render();
    } else if (m.type === "error") {
      console.warn("server refused a message:", m.reason);
    } else if (m.type === "pong") {
      state.rtt = performance.now() - m.now;
    } else if (m.type === "cue") {
      cue(m.cue);
    }
  }

  // A short, neutral cue, the same in every condition: a soft tone and a brief mark at
  // the centre (reached) or a dimmed edge (bumped). The server logs the event itself.
  function cue(kind) {
    if (!ui || (kind !== "reached" && kind !== "bumped")) return;
    const mark = ui.cue;
    mark.dataset.cue = kind;
    mark.textContent = kind === "reached" ? "\u2713" : "";
    mark.classList.remove("hai-cue-on");
    void mark.offsetWidth;  // restart the fade
    mark.classList.add("hai-cue-on");
    tone(kind);
    state.cues.push(kind);  // what the page showed, for the browser tests
  }

  // --- what the participant sees -----------------------------------------------------
  let ui = null;

  function el(tag, cls, parent) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (parent) parent.appendChild(e);
    return e;
  }

  function buildUi() {
    const root = el("div", "hai-root", document.body);
    const look = el("div", "hai-look", root);
    const hud = el("div", "hai-hud", root);
    const progress = el("div", "hai-progress", hud);
    const hint = el("div", "hai-hint", hud);
    const cueMark = el("div", "hai-cue", root);
    cueMark.setAttribute("aria-hidden", "true");
    const withdraw = el("a", "hai-withdraw", root);
    withdraw.href = `/p/${token}/withdraw`;
    withdraw.addEventListener("click", () => { withdraw.href = `/p/${token}/withdraw?lang=${encodeURIComponent(state.lang)}`; });
    const screen = el("div", "hai-screen", root);
    const card = el("div", "hai-card", screen);
    const title = el("h1", "hai-title", card);
    const lines = el("div", "hai-lines", card);
    const button = el("button", "hai-button", card);
    button.type = "button";
    const wait = el("p", "hai-wait", card);
    button.addEventListener("click", (e) => { e.stopPropagation(); startPhase(); });
    ui = { root, look, hud, progress, hint, screen, card, title, lines, button, wait, withdraw, cue: cueMark };

    look.addEventListener("click", () => {
      if (state.screen === "running" && document.pointerLockElement !== look) {
        const p = look.requestPointerLock();
        if (p && p.catch) p.catch(() => {});
      }
    });
    for (const type of ["mousedown", "mouseup", "pointerdown", "pointerup", "contextmenu", "dblclick"]) {
      look.addEventListener(type, (e) => { e.preventDefault(); e.stopPropagation(); });
    }
    look.addEventListener("wheel", (e) => { e.preventDefault(); e.stopPropagation(); }, { passive: false });
    document.addEventListener("mousemove", (e) => {
      if (document.pointerLockElement !== look) return;
      state.face = Math.max(-FACE_LIMIT, Math.min(FACE_LIMIT, state.face - e.movementX * MOUSE_GAIN));
      queueFace();
    });
    render();
  }

  function queueFace() {
    if (state.faceTimer !== null) return;
    state.faceTimer = requestAnimationFrame(() => {
      state.faceTimer = null;
      if (Math.abs(state.face - state.faceSent) > 1e-4) {
        state.faceSent = state.face;
        send({ type: "face", yaw: state.face });
      }
    });
  }

  function setProgress(text) {
    state.progress = text || "";
    if (ui) ui.progress.textContent = state.progress;
  }

  function show(m) {
    state.screen = m.screen;
    state.title = m.title || "";
    state.lines = m.lines || [];
    state.button = m.button || null;
    state.measuring = m.measuring || state.measuring;
    state.useKeyboard = m.use_keyboard || state.useKeyboard;
    if (m.screen !== "preflight") state.waitText = "";
    if (m.progress !== undefined) state.progress = m.progress;
    if (m.screen !== "running" && document.pointerLockElement) document.exitPointerLock();
    render();
  }

  function render() {
    if (!ui) return;
    ui.progress.textContent = state.progress;
    ui.hint.textContent = tx("js.hint");
    ui.withdraw.textContent = tx("js.withdraw", "Withdraw");
    document.documentElement.lang = state.lang;
    const running = state.screen === "running";
    ui.screen.style.display = running ? "none" : "flex";
    ui.root.dataset.screen = state.screen;
    if (running) return;
    ui.title.textContent = state.title || (state.screen === "waiting" ? tx("js.wait", "Please wait") : "");
    ui.lines.replaceChildren(...(state.lines.length ? state.lines : state.screen === "waiting" ? [tx("js.connecting", "Connecting\u2026")] : []).map((t) => {
      const p = document.createElement("p");
      p.textContent = t;
      return p;
    }));
    const canStart = !!state.button && state.viewReady;
    ui.button.style.display = state.button ? "inline-block" : "none";
    ui.button.textContent = state.button || "";
    ui.button.disabled = !canStart;
    ui.wait.textContent = state.button && !state.viewReady ? tx("js.loading", "Loading\u2026") : (state.waitText || "");
  }

  function startPhase(byKey) {
    if (!state.button || !state.viewReady) return;
    if (state.screen === "preflight") {
      if (byKey === true) runPreflight();
      else { state.waitText = state.useKeyboard || ""; render(); }
      return;
    }
    send({ type: "start" });
  }

  // --- the preflight check: WebGL, window size, the keyboard, frame rate in the field scene --
  function runPreflight() {
    if (state.preflight) return;
    state.preflight = { running: true };
    state.waitText = state.measuring || "";
    state.button = null;
    render();
    const renderer = webglRenderer();
    const t0 = performance.now();
    let frames = 0;
    const step = (now) => {
      frames++;
      if (now - t0 < 3000) { requestAnimationFrame(step); return; }
      const fps = (frames - 1) / ((now - t0) / 1000);
      state.preflight = { webgl: renderer !== null, width: innerWidth, height: innerHeight, keyboard: true, fps, renderer: renderer || "" };
      send({ type: "preflight", ...state.preflight });
    };
    requestAnimationFrame(step);
  }

  // --- telemetry of each phase: frame rate, renderer, window, pointer lock and focus time -----
  function telemetryState() {
    if (!state.telemetry) state.telemetry = { intervals: [], total: 0, locked: 0, focused: 0, last: performance.now(), lastFrame: null };
    return state.telemetry;
  }
  function sendTelemetry() {
    const tm = state.telemetry;
    if (!tm || !state.phase || !["familiarization", "practice", "trial"].includes(state.phase)) return;
    const fps = tm.intervals.filter((d) => d > 0).map((d) => 1000 / d).sort((a, b) => a - b);
    send({
      type: "telemetry", phase: state.phase, trial: state.trial,
      fps_p5: quantile(fps, 0.05), fps_p50: quantile(fps, 0.5),
      webgl_renderer: webglRendererCached(), user_agent: navigator.userAgent.slice(0, 400),
      device_pixel_ratio: window.devicePixelRatio || 1, window_width: innerWidth, window_height: innerHeight,
      pointer_lock_share: tm.total > 0 ? Math.min(1, tm.locked / tm.total) : 0,
      focus_share: tm.total > 0 ? Math.min(1, tm.focused / tm.total) : 0,
    });
  }
  let rendererCache;
  function webglRendererCached() {
    if (rendererCache === undefined) rendererCache = webglRenderer() || "";
    return rendererCache;
  }
  function frameTick(now) {
    if (state.screen === "running") {
      const tm = telemetryState();
      if (tm.lastFrame !== null && tm.intervals.length < 200000) tm.intervals.push(now - tm.lastFrame);
      tm.lastFrame = now;
    } else if (state.telemetry) {
      state.telemetry.lastFrame = null;
    }
    requestAnimationFrame(frameTick);
  }
  setInterval(() => {
    const now = performance.now();
    if (state.screen !== "running") { if (state.telemetry) state.telemetry.last = now; return; }
    const tm = telemetryState();
    const dt = now - tm.last;
    tm.last = now;
    tm.total += dt;
    if (ui && document.pointerLockElement === ui.look) tm.locked += dt;
    if (document.hasFocus()) tm.focused += dt;
  }, 200);
  setInterval(() => { if (state.screen === "running") sendTelemetry(); }, 2000);

  // --- keyboard, focus -------------------------------------------------------------------
  window.addEventListener("keydown", (e) => {
    if (e.code in KEYMAP) {
      e.preventDefault();
      e.stopImmediatePropagation();
      if (!state.held.has(e.code)) {
        state.held.add(e.code);
        if (measure) state.measure.keydowns.push(e.timeStamp);
        sendKeys(e.timeStamp);
      }
      return;
    }
    if (e.key === "Enter") {
      e.preventDefault();
      e.stopImmediatePropagation();
      startPhase(true);
      return;
    }
    // viser has other camera shortcuts (e.g. Q/E, Shift): none of them may reach it.
    if (e.key !== "Escape" && e.key !== "Tab") e.stopImmediatePropagation();
  }, true);

  window.addEventListener("keyup", (e) => {
    if (e.code in KEYMAP) {
      e.preventDefault();
      e.stopImmediatePropagation();
      state.held.delete(e.code);
      sendKeys(e.timeStamp);
      return;
    }
    if (e.key !== "Escape" && e.key !== "Tab") e.stopImmediatePropagation();
  }, true);

  function lostFocus() {
    state.held.clear();
    sendKeys(performance.now());
    send({ type: "focus", focused: false });
  }
  window.addEventListener("blur", lostFocus);
  window.addEventListener("focus", () => send({ type: "focus", focused: true }));
  document.addEventListener("visibilitychange", () => {
    if (document.visibilityState === "hidden") lostFocus();
    else send({ type: "focus", focused: true });
  });

  // --- measurement: the first changed frame after each key-down ---------------------
  function watchFrames() {
    const probe = document.createElement("canvas");
    probe.width = 48;
    probe.height = 27;
    const ctx = probe.getContext("2d", { willReadFrequently: true });
    let last = null;
    // A frame counts as changed when enough of the probe's pixels moved clearly: the
    // camera turning or walking does that, re-render noise (dithering, a shadow texel) not.
    const MIN_DELTA = 12;
    const MIN_PIXELS = Math.ceil(0.005 * probe.width * probe.height);
    const tick = () => {
      state.measure.frames = (state.measure.frames || 0) + 1;
      let view = null;
      for (const c of document.querySelectorAll("#root canvas")) {
        if (!view || c.width * c.height > view.width * view.height) view = c;
      }
      if (view && view.width > 0) {
        ctx.drawImage(view, 0, 0, probe.width, probe.height);
        const px = ctx.getImageData(0, 0, probe.width, probe.height).data;
        if (last !== null) {
          let moved = 0;
          for (let i = 0; i < px.length; i += 4) {
            if (Math.abs(px[i] - last[i]) > MIN_DELTA || Math.abs(px[i + 1] - last[i + 1]) > MIN_DELTA ||
                Math.abs(px[i + 2] - last[i + 2]) > MIN_DELTA) moved++;
          }
          if (moved >= MIN_PIXELS) state.measure.changes.push(performance.now());
        }
        last = px;
      }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  // viser's control panel (scene tree, websocket URL with the token, "Reset View") and its
  // notifications are not for participants: keep only the path from #root to the canvas.
  // (Its class names are generated, so this goes by structure, not by selector.)
  function keepOnlyCanvas() {
    const root = document.getElementById("root");
    const canvas = root && root.querySelector("canvas");
    if (!canvas) return;
    for (let node = canvas.parentElement; node && node !== root; node = node.parentElement) {
      const parent = node.parentElement;
      if (!parent) break;
      if (node.style.width !== "100%") {
        node.style.width = "100%";
        node.style.flex = "1 1 100%";
      }
      for (const sib of parent.children) {
        if (sib !== node && sib.tagName !== "STYLE" && sib.style.display !== "none") sib.style.display = "none";
      }
    }
  }

  function init() {
    new MutationObserver(keepOnlyCanvas).observe(document.body, { childList: true, subtree: true });
    buildUi();
    connect();
    requestAnimationFrame(frameTick);
    if (measure) watchFrames();
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
