// The participant's page: draws the scene the session sends, echoes every drawn state back, answers ratings.
"use strict";
(function () {
  const key = new URLSearchParams(location.search).get("key") || "";
  const $ = (id) => document.getElementById(id);
  const DEG = Math.PI / 180;
  let ws = null, settings = null, scene = null, tick = null, drawnStamp = null, lastFrame = null;
  let phase = "connecting", audio = null, choice = null, editing = null, sent = {};
  // What the page shows, for the operator's tests and screenshots to read back.
  const shown = (window.displayShown = { phase: "connecting", frames: 0, cues: [], drawn: null, rating: null });

  function setPhase(p) { phase = p; shown.phase = p; document.body.dataset.phase = p; }
  function send(msg) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(msg)); }
  function screen(name) { for (const s of ["message", "trial", "rating"]) $(s).hidden = s !== name; }

  function connect() {
    ws = new WebSocket(`ws://${location.host}/ws?key=${encodeURIComponent(key)}`);
    ws.onopen = () => { $("link").textContent = "connected"; $("link").className = "link"; };
    ws.onclose = () => { $("link").textContent = "reconnecting…"; $("link").className = "link down"; setTimeout(connect, 500); };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "hello") { settings = m.settings; soundButton(); }
      else if (m.type === "scene") setScene(m.scene);
      else if (m.type === "tick" && scene && scene.kind === "trial" && m.key === scene.key) onTick(m);
    };
  }

  // -- screens ------------------------------------------------------------------------------
  function setScene(s) {
    const before = scene;
    scene = s;
    if (before && before.kind === "trial" && s.kind !== "trial") cue("end");
    if (s.kind === "trial") {
      if (!before || before.key !== s.key) { tick = null; drawnStamp = null; }
      $("where").textContent = `Condition ${s.code} · part ${s.index} of ${s.count}`;
      $("instruction").textContent = s.instruction;
      screen("trial");
      setPhase(s.segments.length ? s.segments[0].phase : "steer");
      $("cue").textContent = s.segments.length ? s.segments[0].text : "";
      $("left").textContent = "";
      resize();
      draw();
    } else if (s.kind === "rating") {
      $("where").textContent = `Condition ${s.code} · ratings`;
      screen("rating");
      setPhase("rating");
      showRating();
    } else {
      if (s.kind !== "rest") $("where").textContent = s.code ? `Condition ${s.code}` : "";
      $("title").textContent = s.title || "";
      $("text").textContent = s.text || "";
      $("ready").hidden = !s.can_confirm;
      $("ready").onclick = () => { send({ type: "ready" }); $("ready").hidden = true; };
      countdown(s.left || 0);
      screen("message");
      setPhase(s.kind);
    }
  }

  let counting = null;
  function countdown(left) {  // the seconds left of a ready/countdown screen, counted down here
    clearInterval(counting);
    const end = performance.now() + left * 1000;
    const show = () => {
      const s = Math.max(0, (end - performance.now()) / 1000);
      $("count").textContent = s > 0.05 ? Math.ceil(s).toString() : "";
      if (s <= 0) clearInterval(counting);
    };
    show();
    if (left > 0) counting = setInterval(show, 100);
  }

  function onTick(m) {  // the tones: when a phase begins (not when a reloaded page first sees it)
    const before = tick === null ? null : tick.phase;
    if (m.phase !== before && m.since < 0.5) {
      if (m.phase === "let_go") cue("let_go");
      else if (m.phase !== "countdown" && (before === null || before === "countdown")) cue("start");
    }
    tick = m;
    if (m.phase !== phase) setPhase(m.phase);
    $("cue").textContent = m.text;
    $("cue").className = "cue phase-" + m.phase;
    $("left").textContent = m.left >= 0.05 ? m.left.toFixed(1) + " s" : "";
  }

  // -- drawing ------------------------------------------------------------------------------
  const canvas = $("track"), ctx = canvas.getContext("2d");
  function resize() {
    const r = canvas.getBoundingClientRect(), k = window.devicePixelRatio || 1;
    canvas.width = Math.max(1, Math.round(r.width * k));
    canvas.height = Math.max(1, Math.round(r.height * k));
  }
  window.addEventListener("resize", () => { resize(); draw(); });

  function xOf(angle, w) {  // a left turn (positive angle) is drawn to the left, as the wheel turns
    const half = w / 2, scale = scene.scale_deg * DEG;
    return half - Math.max(-1.05, Math.min(1.05, angle / scale)) * half * 0.95;
  }

  function draw() {
    if (!scene || scene.kind !== "trial") return;
    const w = canvas.width, h = canvas.height, k = window.devicePixelRatio || 1, y = h / 2;
    ctx.clearRect(0, 0, w, h);
    ctx.strokeStyle = "#44505c"; ctx.lineWidth = 4 * k;
    ctx.beginPath(); ctx.moveTo(0.02 * w, y); ctx.lineTo(0.98 * w, y); ctx.stroke();
    ctx.fillStyle = "#8a949e"; ctx.font = `${16 * k}px sans-serif`; ctx.textAlign = "center";
    for (const a of [-1, -0.5, 0, 0.5, 1]) {
      const x = xOf(a * scene.scale_deg * DEG, w);
      ctx.fillRect(x - k, y - (a === 0 ? 30 : 14) * k, 2 * k, (a === 0 ? 60 : 28) * k);
      const side = a === 1 ? " left" : a === -1 ? " right" : "";  // the ends say which way the wheel turns
      ctx.fillText(`${Math.round(Math.abs(a * scene.scale_deg))}°${side}`, x, y + 52 * k);
    }
    if (scene.trial_type === "lock") {
      ctx.fillStyle = "#ff6b6b";
      for (const s of [-1, 1]) { const x = xOf(s * scene.lock_deg * DEG, w); ctx.fillRect(x - 3 * k, y - 50 * k, 6 * k, 100 * k); }
    }
    if (!tick) return;
    if (tick.target !== null) {
      ctx.strokeStyle = "#ffb000"; ctx.lineWidth = 6 * k;
      ctx.beginPath(); ctx.arc(xOf(tick.target, w), y, 34 * k, 0, 2 * Math.PI); ctx.stroke();
    }
    if (scene.show_wheel && tick.theta !== null) {
      const x = xOf(tick.theta, w);
      ctx.fillStyle = "#3fc1ff";
      ctx.beginPath(); ctx.arc(x, y, 20 * k, 0, 2 * Math.PI); ctx.fill();
      ctx.fillRect(x - 2 * k, y - 60 * k, 4 * k, 120 * k);
    }
  }

  function frame(ts) {  // every animation frame: draw a new state, echo its stamp back (which asks for the next)
    const frameMs = lastFrame === null ? 0 : ts - lastFrame;
    lastFrame = ts;
    if (scene && scene.kind === "trial" && tick && tick.w !== drawnStamp) {
      draw();
      drawnStamp = tick.w;
      shown.frames += 1;
      shown.drawn = { t: tick.t, theta: tick.theta, target: tick.target, phase: tick.phase };
      send({ type: "frame", key: tick.key, t: tick.t, theta: tick.theta, target: tick.target, w: tick.w, frame_ms: frameMs });
    } else if (scene && scene.kind === "trial") {
      send({ type: "frame" });  // nothing new drawn: ask for the next state all the same
    }
    requestAnimationFrame(frame);
  }

  // -- sound --------------------------------------------------------------------------------
  function soundButton() {
    const b = $("sound");
    if (!settings.audio) { b.hidden = true; return; }
    if (!audio) audio = new (window.AudioContext || window.webkitAudioContext)();
    b.hidden = audio.state === "running";
    b.onclick = () => audio.resume().then(() => { b.hidden = true; });
  }
  function cue(name) {
    shown.cues.push(name);
    if (!settings || !settings.audio || !audio) return;
    const osc = audio.createOscillator(), gain = audio.createGain(), t0 = audio.currentTime;
    osc.frequency.value = settings.tones_hz[name];
    gain.gain.setValueAtTime(settings.volume, t0);
    gain.gain.exponentialRampToValueAtTime(0.001, t0 + settings.tone_s);
    osc.connect(gain).connect(audio.destination);
    osc.start(t0); osc.stop(t0 + settings.tone_s);
  }

  // -- ratings ------------------------------------------------------------------------------
  function missing() { return scene.factors.find((f) => !(f.id in scene.values)); }

  function showRating() {
    const s = scene;
    $("rating-where").textContent = `Condition ${s.code}: ${s.factors.length} questions, from ${s.scale.low} to ${s.scale.high}`;
    if (editing && s.values[editing] === sent[editing]) editing = null;  // the change was saved
    const next = editing ? s.factors.find((f) => f.id === editing) : missing();
    shown.rating = { values: s.values, confirmed: s.confirmed, asking: next ? next.id : null };
    $("ask").hidden = !next || s.confirmed;
    $("review").hidden = !!next || s.confirmed;
    $("saved").hidden = !s.confirmed;
    if (next && !s.confirmed) ask(next);
    else if (!s.confirmed) review();
  }

  function ask(f) {
    const s = scene;
    if ($("ask").dataset.factor !== f.id) { choice = editing ? s.values[f.id] ?? null : null; $("ask").dataset.factor = f.id; }
    $("question").textContent = f.question;
    $("factor-label").textContent = f.label;
    const scale = $("scale"), anchors = $("anchors");
    scale.replaceChildren(); anchors.replaceChildren();
    for (let v = s.scale.low; v <= s.scale.high; v++) {
      const b = document.createElement("button");
      b.textContent = v; b.dataset.value = v; b.setAttribute("role", "radio");
      if (v === choice) b.className = "chosen";
      b.onclick = () => { choice = v; ask(f); };
      scale.appendChild(b);
    }
    for (const [lo, hi, text] of s.scale.anchors) {
      const span = document.createElement("span"), n = hi - lo + 1;
      span.textContent = text; span.style.width = `${n * 5.6 + (n - 1) * 0.4}rem`;
      anchors.appendChild(span);
    }
    $("next").disabled = choice === null;
    $("next").onclick = () => submit(f);
  }

  function submit(f) {
    if (choice === null) return;
    if (editing && choice === scene.values[f.id]) { editing = null; showRating(); return; }  // unchanged
    sent[f.id] = choice;
    send({ type: "rate", code: scene.code, prompt: scene.prompt, factor: f.id, value: choice,
           answer_id: `${Date.now().toString(36)}-${Math.random().toString(36).slice(2)}` });
    $("next").disabled = true;
  }

  function review() {
    const s = scene;
    $("review-code").textContent = s.code;
    const table = $("summary");
    table.replaceChildren();
    for (const f of s.factors) {
      const row = table.insertRow();
      row.insertCell().textContent = f.label;
      const v = row.insertCell(); v.className = "value"; v.textContent = s.values[f.id];
      const c = row.insertCell();
      if (s.allow_change) {
        const b = document.createElement("button");
        b.textContent = "Change"; b.onclick = () => { editing = f.id; delete $("ask").dataset.factor; showRating(); };
        c.appendChild(b);
      }
    }
    $("confirm").onclick = () => send({ type: "confirm", code: s.code, prompt: s.prompt });
  }

  window.addEventListener("keydown", (ev) => {
    if (!scene || scene.kind !== "rating" || scene.confirmed) return;
    const s = scene, f = editing ? s.factors.find((x) => x.id === editing) : missing();
    if (!f) { if (ev.key === "Enter") $("confirm").click(); return; }
    let v = null;
    if (/^[0-9]$/.test(ev.key)) { v = Number(ev.key); if (v === 0 && s.scale.high === 10) v = 10; }
    else if (ev.key === "ArrowRight") v = choice === null ? s.scale.low : Math.min(s.scale.high, choice + 1);
    else if (ev.key === "ArrowLeft") v = choice === null ? s.scale.low : Math.max(s.scale.low, choice - 1);
    else if (ev.key === "Enter") { submit(f); return; }
    if (v !== null && v >= s.scale.low && v <= s.scale.high) { choice = v; ask(f); }
  });

  connect();
  requestAnimationFrame(frame);
})();
