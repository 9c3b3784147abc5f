// The served Replay page's 3D views (app/replay/page.py): viser's own client in each
// <iframe data-rp-viser>, playing the trial's viser recording (?playbackPath=), kept at
// the page's timeline. viser's player has no API for this; it has a time field in its
// playback bar, which is what a user would type into, so we type into it (the frames are
// of our origin). Its bar and its notices are hidden: the page's timeline is the one control.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("hai-replay-data").textContent);
  const t0 = D.t[0];
  const HIDE = "[data-rp-hidden]{display:none!important}.mantine-Notifications-root{display:none!important}";
  const views = Array.from(document.querySelectorAll("iframe[data-rp-viser]")).map((frame) => ({ frame, input: null, shown: null }));
  const state = { index: 0, views, pending: false };
  window.__replay3d = state;

  // viser's time field: the number input in the playback bar, beside its slider.
  function timeInput(doc) {
    const slider = doc.querySelector(".mantine-Slider-root");
    const bar = slider && slider.closest(".mantine-Paper-root");
    const input = bar && bar.querySelector("input.mantine-NumberInput-input");
    if (input && !bar.hasAttribute("data-rp-hidden")) {
      const style = doc.createElement("style");
      style.textContent = HIDE;
      doc.head.appendChild(style);
      bar.setAttribute("data-rp-hidden", "");
    }
    return input;
  }

  function apply(v) {
    let doc;
    try { doc = v.frame.contentDocument; } catch (e) { return; }
    if (!doc) return;
    if (!v.input || !v.input.isConnected) v.input = timeInput(doc);
    if (!v.input || v.shown === state.index) return;
    // Just past the row's logged time: the player applies every message at or before it.
    const t = (D.t[state.index] - t0 + 0.001).toFixed(4);
    const setValue = Object.getOwnPropertyDescriptor(v.frame.contentWindow.HTMLInputElement.prototype, "value").set;
    setValue.call(v.input, t);
    v.input.dispatchEvent(new v.frame.contentWindow.Event("input", { bubbles: true }));
    v.shown = state.index;
  }

  // A scrub moves the 3D views at once. While playing they follow at most every
  // state.followMs: each move re-renders two WebGL views on this page's own thread, so
  // following every tick where the GPU is slow would starve the timeline's animation
  // frames (and the timeline keeps time). The interval is four times what the last move
  // held the thread up (to the second animation frame after it), at least 200 ms. A move
  // that held it up longer than SLOW_MS (software WebGL, e.g. headless Chromium) means
  // the views are set aside while playing (content-visibility: even an idle viser renders
  // a frame a second, which there costs a third of the thread) and catch up on pause;
  // the note under them says so. A stale 3D view beside a moving timeline would mislead.
  const SLOW_MS = 250;
  state.followMs = 200;
  state.slow = false;
  state.lastApplied = 0;
  function flush() {
    state.pending = false;
    const t = performance.now();
    state.lastApplied = t;
    views.forEach(apply);
    // The players render in the next frame; the one after it starts when they are done.
    requestAnimationFrame(() => requestAnimationFrame(() => {
      const cost = performance.now() - t;
      state.followMs = Math.max(200, 4 * cost);
      state.slow = cost > SLOW_MS;
    }));
  }
  function schedule() {
    if (state.pending) return;
    const playing = window.__replay && window.__replay.playing;
    if (playing && state.slow) return;
    state.pending = true;
    const wait = playing ? Math.max(0, state.followMs - (performance.now() - state.lastApplied)) : 0;
    setTimeout(() => requestAnimationFrame(flush), wait);
  }
  document.addEventListener("hai-replay-index", (ev) => {
    state.index = ev.detail;
    schedule();
  });
  function setAside(on) {
    document.querySelectorAll(".rp-3d figure").forEach((f) => {
      if (on) {
        const r = f.getBoundingClientRect();
        f.style.containIntrinsicSize = `${r.width}px ${r.height}px`;
        f.style.contentVisibility = "hidden";
      } else f.style.contentVisibility = "";
    });
    const note = document.getElementById("rp-3d-note");
    if (note) note.textContent = on ? "3D views set aside while playing: this browser renders WebGL slowly. They show the tick on pause." : "";
  }
  // Play/Pause (button, space bar, the end of the trial).
  document.addEventListener("hai-replay-playing", (ev) => setTimeout(() => {
    setAside(ev.detail && state.slow);
    schedule();
  }, 0));
  // Until each player has loaded its recording (and has a time field), keep trying.
  const poll = setInterval(() => {
    views.forEach(apply);
    if (views.every((v) => v.shown !== null)) clearInterval(poll);
  }, 200);
})();
