// The operator's page: one WebSocket to the ground station (state as JSON, video as JPEG binary
// messages, each acknowledged once drawn so that the server never sends a frame before the last
// one is shown), canvas plots drawn by hand (no library: the field laptop is offline).
"use strict";

const token = new URLSearchParams(location.search).get("token");
const withToken = (path) => token ? `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : path;
const $ = (id) => document.getElementById(id);

// What the tests and the operator can read back: counts of what arrived and was drawn.
const dashboard = window.dashboard = { frames: 0, states: 0, state: null, connected: false, results: [], visionBusy: 0 };

let ws = null;
let current = null;       // the state as the server's messages built it up
let pending = null;       // the newest state not drawn yet
let pictureVersions = {};
let controls = false;
let awaiting = null;      // the command this page sent last, until the mission's answer to it is in the state

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}${withToken("/ws")}`);
  ws.binaryType = "blob";
  ws.onopen = () => { setConn(true); if (document.hidden) send({ type: "video", on: false }); };
  ws.onclose = () => { setConn(false); current = null; setTimeout(connect, 1000); };
  ws.onerror = () => {};
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      onMessage(msg);
    } else {
      drawFrame(ev.data);
    }
  };
}

function setConn(up) {
  dashboard.connected = up;
  const c = $("conn");
  c.textContent = up ? "connected" : "offline";
  c.className = "conn " + (up ? "up" : "down");
}

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj));
}

function onMessage(msg) {
  if (msg.type === "state") {
    // the first state is whole; the next ones carry only the parts that changed
    dashboard.states += 1;
    current = msg.delta && current ? Object.assign(current, msg) : msg;
    pending = current;
    requestAnimationFrame(render);
  } else if (msg.type === "vision") {
    // the flight's vision is at work on a trigger's frame: the server holds video and state meanwhile
    if (msg.working) dashboard.visionBusy += 1;
    $("vision-busy").classList.toggle("hidden", !msg.working);
  } else if (msg.type === "hello") {
    setMode(msg.mode, msg.controls);
  } else if (msg.type === "result") {
    dashboard.results.push(msg);
    if (!msg.ok) awaiting = null;
    // once the mission's answer is in (render), it replaces "submitted"
    if (!msg.ok || (awaiting && !awaiting.answered)) {
      showResult(msg.ok ? `${msg.text}, waiting for the mission's answer` : `refused: ${msg.error}`,
                 msg.ok ? "" : "refused");
    }
  }
}

function setMode(mode, hasControls) {
  controls = !!hasControls;
  const m = $("mode");
  m.textContent = mode === "replay" ? "REPLAY" : "LIVE";
  m.className = "badge" + (mode === "replay" ? " replay" : "");
  $("replay-bar").classList.toggle("hidden", mode !== "replay");
  for (const b of document.querySelectorAll("#controls .cmd")) b.disabled = !controls;
}

// -- video ---------------------------------------------------------------------------------------
// A hidden tab asks for no video: nothing is encoded or decoded for a page nobody sees.
document.addEventListener("visibilitychange", () => send({ type: "video", on: !document.hidden }));
const video = $("video");
const videoCtx = video.getContext("2d");

// A frame is decoded as it comes and drawn at the next animation frame, at its own size (the canvas
// takes the frame's pixels; the style sheet shows it 640 wide): scaling it up on every draw cost the
// browser a quarter more (docs/benchmarks/dashboard.md). The acknowledgement goes once it is drawn,
// so that the server sends the next one only then: a slow browser gets fewer frames, never a queue.
let videoBitmap = null;
function drawFrame(blob) {
  createImageBitmap(blob).then((bmp) => {
    if (videoBitmap) videoBitmap.close();
    videoBitmap = bmp;
    requestAnimationFrame(paintVideo);
  }).catch(() => send({ type: "ack" }));
}

function paintVideo() {
  const bmp = videoBitmap;
  if (!bmp) return;
  videoBitmap = null;
  if (video.width !== bmp.width || video.height !== bmp.height) {
    video.width = bmp.width;
    video.height = bmp.height;
  }
  videoCtx.drawImage(bmp, 0, 0);
  bmp.close();
  dashboard.frames += 1;
  video.dataset.frames = String(dashboard.frames);
  send({ type: "ack" });
}

// -- state ---------------------------------------------------------------------------------------
function setText(id, text) {
  const el = $(id);
  if (el.textContent !== text) el.textContent = text;   // an unchanged text is not laid out again
}

function fmt(v, digits, unit) {
  if (v === null || v === undefined || Number.isNaN(v)) return "?";
  return Number(v).toFixed(digits) + (unit ? " " + unit : "");
}

function render() {
  const s = pending;
  if (!s) return;
  pending = null;
  dashboard.state = s;
  const f = s.flight || {};
  $("flight-info").textContent = [f.where || "flight", f.scenario, f.time_scale && f.time_scale !== 1 ? `x${f.time_scale}` : null,
    s.t !== null ? `t = ${fmt(s.t, 1, "s")}` : null].filter(Boolean).join(" · ");
  if (s.mode) setModeOnce(s);
  setText("state-name", s.state.name || "?");
  setText("state-why", s.state.why || "");
  renderHistory(s.state.history);
  renderList($("events"), s.events.slice(-20).reverse().map((e) => `${fmt(e.t, 1)}  ${e.text}`));
  renderOperator(s.operator || []);
  setText("outcome", s.outcome ? `outcome: ${s.outcome.outcome}: ${s.outcome.reason}` : "");
  renderNumbers(s);
  renderPictures(s);
  // the plots are redrawn only when what they show changed (the page's cost is mostly painting)
  const l = s.lidar, lastD = l.distance.length ? l.distance[l.distance.length - 1][0] : null;
  const lidarKey = `${lastD}|${l.triggers.length}|${l.safety.length}|${l.thresholds_cm}|${l.safety_cm}`;
  if (lidarKey !== drawnKeys.lidar) { drawnKeys.lidar = lidarKey; drawLidar(l, s.t); }
  const v = s.top;
  const topKey = `${v.estimate.length}|${v.truth.length}|${v.position}|${v.seen.length}|${JSON.stringify(v.decision)}|${v.boxes.length}`;
  if (topKey !== drawnKeys.top) { drawnKeys.top = topKey; drawTop(v); }
  if (s.replay) renderReplay(s.replay);
}

const drawnKeys = { lidar: null, top: null };
let modeSet = false;
function setModeOnce(s) {
  if (modeSet && controls === s.controls) return;
  modeSet = true;
  setMode(s.mode, s.controls);
}

function renderList(el, lines) {
  const key = lines.join("\n");
  if (el.dataset.key === key) return;
  el.dataset.key = key;
  el.replaceChildren(...lines.map((line) => { const li = document.createElement("li"); li.textContent = line; return li; }));
}

// The operator's commands with the mission's answer to each (a log from before the answers: the command alone).
function answerText(c, outcome, why) {
  return String(c).toUpperCase() + (outcome ? `  ${outcome}${why ? ": " + why : ""}` : "");
}

function renderOperator(list) {
  const el = $("operator");
  const key = JSON.stringify(list);
  if (el.dataset.key !== key) {
    el.dataset.key = key;
    el.replaceChildren(...list.map(([t, c, outcome, why]) => {
      const li = document.createElement("li");
      li.textContent = `${fmt(t, 1)}  ${answerText(c, outcome, why)}`;
      if (outcome) li.dataset.outcome = outcome;
      if (outcome === "refused") li.className = "refused";
      return li;
    }));
  }
  if (!awaiting || awaiting.answered) return;
  const answer = list.slice(awaiting.from).find(([, c, outcome]) => c === awaiting.command && outcome);
  if (answer) {
    awaiting.answered = true;
    showResult(answerText(answer[1], answer[2], answer[3]), answer[2]);
  }
}

function showResult(text, outcome) {
  const el = $("command-result");
  el.textContent = text;
  el.className = "small" + (outcome === "refused" ? " refused" : "");
  if (outcome) el.dataset.outcome = outcome; else delete el.dataset.outcome;
}

function renderHistory(history) {
  const el = $("history");
  const key = history.map((h) => `${h.t}${h.to}`).join();
  if (el.dataset.key === key) return;
  el.dataset.key = key;
  el.replaceChildren(...history.map((h, i) => {
    const li = document.createElement("li");
    li.textContent = `${fmt(h.t, 1)}  ${h.to}: ${h.why}`;
    li.dataset.state = h.to;
    if (i === history.length - 1) li.className = "current";
    return li;
  }));
  el.scrollTop = el.scrollHeight;
}

function renderNumbers(s) {
  const n = s.nav || {};
  setText("nav-control", n.control || "?");
  setText("nav-alt", fmt(n.altitude_m, 2, "m"));
  setText("nav-speed", `${fmt(n.vx, 2)} / ${fmt(n.vy, 2)} m/s`);
  setText("nav-vz", fmt(n.vz, 2, "m/s"));
  setText("nav-att", `${fmt(n.pitch_deg, 1)} / ${fmt(n.roll_deg, 1)} / ${fmt(n.yaw_deg !== undefined ? n.yaw_deg : n.psi_deg, 1)} deg`);
  setText("nav-battery", fmt(n.battery_pct, 0, "%") + (n.battery_low ? " LOW" : ""));
  const l = s.link || {};
  setText("link-messages", l.messages ?? "?");
  setText("link-lost", l.lost ?? "?");
  setText("link-rejected", l.rejected ?? "?");
  // The XBee in transparent mode gives its RSSI (ATDB) only in command mode, which would stop the
  // link for a second or more: unknown in flight ("groundstation xbee status" reads it on the ground).
  setText("link-rssi", l.rssi_dbm !== undefined && l.rssi_dbm !== null ? `${l.rssi_dbm} dBm`
    : "unknown in flight (XBee transparent mode; see groundstation xbee status)");
  const h = l.health || {};
  $("link-health").textContent = h.measure_rate_hz !== undefined
    ? `${h.measure_rate_hz} Hz, ${h.invalid_readings} invalid, ${h.i2c_errors} I2C err, ${h.tx_dropped} tx drop` : "?";
  const v = s.video || {};
  setText("video-latency", `${v.latency_s !== null && v.latency_s !== undefined ? fmt(v.latency_s * 1000, 0, "ms") : "?"} / ${fmt(v.fps, 1)}`);
  setText("video-stats", `drone ${fmt(v.fps, 1)} fps, ${v.frames ?? "?"} frames; shown ${fmt(v.shown_fps, 1)} fps`);
  const d = s.decision;
  setText("decision-side", d ? `${String(d.side).toUpperCase()} (bearing ${fmt(d.bearing_deg, 1)}°, confidence ${fmt(d.confidence, 2)})` : "none yet");
  setText("decision-text", d ? `${d.reason}${d.after_frame3_ms ? ` (decided ${fmt(d.after_frame3_ms, 0)} ms after frame 3)` : ""}` : "");
  setText("lidar-now", s.lidar.now !== null && s.lidar.now !== undefined ? `${s.lidar.now} cm` : "");
  setText("lidar-window", fmt(s.lidar.window_s, 0));
}

function renderPictures(s) {
  const pics = s.pictures || {};
  for (const slot of ["trigger1", "trigger2", "trigger3", "decision"]) {
    const p = pics[slot];
    const img = $(`pic-${slot}`);
    const cap = $(`cap-${slot}`);
    const version = p ? `${s.decision ? s.decision.cycle : 0}.${p.version}.${p.caption}` : null;
    if (pictureVersions[slot] === version) continue;
    pictureVersions[slot] = version;
    if (p) {
      img.src = withToken(`picture/${slot}?v=${encodeURIComponent(version)}`);
      img.onerror = () => { pictureVersions[slot] = null; };   // not written yet: try again with the next state
      if (cap) cap.textContent = p.caption;
    } else {
      img.removeAttribute("src");
      if (cap) cap.textContent = `${slot.replace("trigger", "TRIGGER ")}: not yet`;
    }
  }
}

// -- LIDAR plot ------------------------------------------------------------------------------------
function drawLidar(l, now) {
  const c = $("lidar-plot");
  const g = c.getContext("2d");
  const W = c.width, H = c.height, L = 40, R = 8, T = 8, B = 22;
  g.clearRect(0, 0, W, H);
  const t1 = now ?? 0, t0 = t1 - l.window_s;
  let top = 300;
  for (const [, cm] of l.distance) if (cm !== null) top = Math.max(top, Math.min(cm, 800));
  for (const th of l.thresholds_cm) top = Math.max(top, th + 50);
  top = Math.ceil(top / 50) * 50;
  const X = (t) => L + (t - t0) / (t1 - t0) * (W - L - R);
  const Y = (cm) => T + (1 - cm / top) * (H - T - B);
  g.strokeStyle = "#333"; g.fillStyle = "#888"; g.font = "10px sans-serif"; g.lineWidth = 1;
  for (let cm = 0; cm <= top; cm += 50) {
    g.beginPath(); g.moveTo(L, Y(cm)); g.lineTo(W - R, Y(cm)); g.stroke();
    g.fillText(String(cm), 4, Y(cm) + 3);
  }
  for (let s = Math.ceil(t0 / 5) * 5; s <= t1; s += 5) g.fillText(`${s}s`, X(s) - 8, H - 6);
  g.setLineDash([6, 4]);
  g.strokeStyle = "#ffa726";
  l.thresholds_cm.forEach((th, i) => {
    g.beginPath(); g.moveTo(L, Y(th)); g.lineTo(W - R, Y(th)); g.stroke();
    g.fillStyle = "#ffa726"; g.fillText(`T${i + 1} ${th}`, L + 4 + 56 * i, Y(th) - 2);
  });
  if (l.safety_cm) {
    g.strokeStyle = "#ef5350";
    g.beginPath(); g.moveTo(L, Y(l.safety_cm)); g.lineTo(W - R, Y(l.safety_cm)); g.stroke();
    g.fillStyle = "#ef5350"; g.fillText(`safety ${l.safety_cm}`, W - R - 60, Y(l.safety_cm) - 2);
  }
  g.setLineDash([]);
  g.strokeStyle = "#ce93d8"; g.fillStyle = "#ce93d8";
  for (const [t, i] of l.triggers) {
    if (t < t0) continue;
    g.beginPath(); g.moveTo(X(t), T); g.lineTo(X(t), H - B); g.stroke();
    g.fillText(`T${i}`, X(t) + 2, T + 10 + 10 * ((i - 1) % 3));
  }
  g.strokeStyle = "#4fc3f7"; g.lineWidth = 2;
  g.beginPath();
  let drawn = 0, open = false;
  for (const [t, cm] of l.distance) {
    if (cm === null || t < t0) { open = false; continue; }
    const y = Y(Math.min(cm, top));
    if (open) g.lineTo(X(t), y); else g.moveTo(X(t), y);
    open = true; drawn += 1;
  }
  g.stroke();
  g.strokeStyle = "#ef5350"; g.lineWidth = 2;
  for (const [t, cm] of l.safety) {
    const x = X(t), y = Y(cm);
    g.beginPath(); g.moveTo(x - 4, y - 4); g.lineTo(x + 4, y + 4); g.moveTo(x + 4, y - 4); g.lineTo(x - 4, y + 4); g.stroke();
  }
  c.dataset.points = String(drawn);
}

// -- top view ------------------------------------------------------------------------------------
function drawTop(v) {
  const c = $("top-view");
  const g = c.getContext("2d");
  const W = c.width, H = c.height, pad = 16;
  g.clearRect(0, 0, W, H);
  const pts = [v.start, [v.start[0], v.start[1] + 0.5], [v.start[0], v.start[1] - 0.5]];
  for (const b of v.boxes) pts.push(b.lo, b.hi);
  for (const p of v.estimate) pts.push(p);
  for (const p of v.truth) pts.push(p);
  for (const p of v.seen) pts.push(p);
  const goal = v.goal_x ?? (v.goal_m !== null && v.goal_m !== undefined ? v.start[0] + v.goal_m : null);
  if (goal !== null) pts.push([goal, v.start[1]]);
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const k = Math.min((W - 2 * pad) / Math.max(x1 - x0, 0.5), (H - 2 * pad) / Math.max(y1 - y0, 0.5));
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const X = (x) => W / 2 + (x - cx) * k;
  const Y = (y) => H / 2 - (y - cy) * k;     // y (left) up
  g.fillStyle = "#555";
  for (const b of v.boxes) {
    g.fillStyle = b.role === "frontal" ? "#8d6e63" : "#555";
    g.fillRect(X(b.lo[0]), Y(b.hi[1]), (b.hi[0] - b.lo[0]) * k, (b.hi[1] - b.lo[1]) * k);
  }
  if (goal !== null) {
    g.strokeStyle = "#66bb6a"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(X(goal), pad / 2); g.lineTo(X(goal), H - pad / 2); g.stroke();
    g.fillStyle = "#66bb6a"; g.font = "10px sans-serif"; g.fillText("goal", X(goal) + 3, 12);
  }
  const line = (path, colour, width) => {
    if (path.length < 2) return;
    g.strokeStyle = colour; g.lineWidth = width;
    g.beginPath(); g.moveTo(X(path[0][0]), Y(path[0][1]));
    for (const [x, y] of path) g.lineTo(X(x), Y(y));
    g.stroke();
  };
  line(v.estimate, "#4fc3f7", 3);
  g.setLineDash([4, 3]);
  line(v.truth, "#ffffff", 1.5);     // on top, dashed: where the two agree both stay visible
  g.setLineDash([]);
  g.fillStyle = "#ffa726";
  for (const [x, y] of v.seen) { g.beginPath(); g.arc(X(x), Y(y), 4, 0, 2 * Math.PI); g.fill(); }
  const d = v.decision;
  if (d && d.bearing_deg !== null && d.bearing_deg !== undefined) {
    const a = (d.heading_deg + d.bearing_deg) * Math.PI / 180, len = 1.0;
    arrow(g, X(d.x), Y(d.y), X(d.x + len * Math.cos(a)), Y(d.y + len * Math.sin(a)), "#ce93d8");
  }
  const [px, py, hd] = v.position;
  const a = hd * Math.PI / 180;
  arrow(g, X(px), Y(py), X(px + 0.3 * Math.cos(a)), Y(py + 0.3 * Math.sin(a)), "#4fc3f7");
  g.fillStyle = "#4fc3f7"; g.beginPath(); g.arc(X(px), Y(py), 5, 0, 2 * Math.PI); g.fill();
}

function arrow(g, x0, y0, x1, y1, colour) {
  g.strokeStyle = colour; g.fillStyle = colour; g.lineWidth = 2.5;
  g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke();
  const a = Math.atan2(y1 - y0, x1 - x0), s = 9;
  g.beginPath(); g.moveTo(x1, y1);
  g.lineTo(x1 - s * Math.cos(a - 0.4), y1 - s * Math.sin(a - 0.4));
  g.lineTo(x1 - s * Math.cos(a + 0.4), y1 - s * Math.sin(a + 0.4));
  g.closePath(); g.fill();
}

// -- controls ------------------------------------------------------------------------------------
for (const b of document.querySelectorAll("#controls .cmd")) {
  b.addEventListener("click", () => {
    const command = b.dataset.command;
    if (command === "emergency") { $("confirm").classList.remove("hidden"); return; }
    sendCommand({ type: "command", command });
  });
}
$("confirm-yes").addEventListener("click", () => {
  $("confirm").classList.add("hidden");
  sendCommand({ type: "command", command: "emergency", confirm: true });
});

// The mission's answer is looked for among the commands logged after this click.
function sendCommand(msg) {
  awaiting = { command: msg.command, from: ((current && current.operator) || []).length, answered: false };
  send(msg);
}
$("confirm-no").addEventListener("click", () => $("confirm").classList.add("hidden"));

// -- replay --------------------------------------------------------------------------------------
let scrubbing = false;
function renderReplay(r) {
  setText("rp-time", `${fmt(r.t, 1)} / ${fmt(r.end, 1)} s${r.playing ? "" : " (paused)"}`);
  if (!scrubbing && r.end > r.start) $("rp-scrub").value = String(Math.round(1000 * (r.t - r.start) / (r.end - r.start)));
  $("rp-scrub").dataset.start = r.start; $("rp-scrub").dataset.end = r.end;
}
$("rp-play").addEventListener("click", () => send({ type: "replay", action: "play" }));
$("rp-pause").addEventListener("click", () => send({ type: "replay", action: "pause" }));
$("rp-next").addEventListener("click", () => send({ type: "replay", action: "next_state" }));
$("rp-prev").addEventListener("click", () => send({ type: "replay", action: "previous_state" }));
$("rp-rate").addEventListener("change", (e) => send({ type: "replay", action: "rate", t: Number(e.target.value) }));
const scrub = $("rp-scrub");
scrub.addEventListener("input", () => { scrubbing = true; });
scrub.addEventListener("change", () => {
  scrubbing = false;
  const start = Number(scrub.dataset.start || 0), end = Number(scrub.dataset.end || 0);
  send({ type: "replay", action: "seek", t: start + (end - start) * Number(scrub.value) / 1000 });
});

setMode("live", false);
connect();
