// Yamabico's own view of a run: live over the Foxglove WebSocket protocol, or a replay of
// a recording the view server turned into JSON. Read-only: it only subscribes.
"use strict";

const SUBPROTOCOL = "foxglove.websocket.v1";
const WANTED = ["/map", "/net", "/plan", "/tf_static", "/pose/estimate", "/pose/true",
                "/wheels", "/mode"];

const S = {
  robot: { r0: 0.25, mounts: [] },
  walls: [], net: [], pieces: [], cusps: [], marks: [],
  mounts: {},           // sonar frame -> {x, y, theta}
  est: [], truth: [],   // [t, x, y, theta]
  sonar: {},            // frame -> [[t, range|null]]
  wheels: [],           // [t, v_cmd, kappa_cmd, v_meas, kappa_meas]
  modes: [],            // [t, mode, reason]
  t0: null, t1: 0, now: 0, live: false, following: true, frames: 0, messages: 0,
};

function hex(c) {
  const h = (v) => Math.round(v * 255).toString(16).padStart(2, "0");
  return "#" + h(c.r) + h(c.g) + h(c.b);
}
function yaw(q) { return 2 * Math.atan2(q.z, q.w); }
function stampSeconds(ns) { return ns / 1e9; }

function ingest(topic, t, msg) {
  S.messages += 1;
  if (S.t0 === null || t < S.t0) S.t0 = t;
  if (t > S.t1) S.t1 = t;
  if (topic === "/map") {
    S.walls = [];
    for (const e of msg.entities) for (const l of e.lines) S.walls.push(l.points.map((p) => [p.x, p.y]));
  } else if (topic === "/net") {
    S.net = [];
    for (const e of msg.entities) for (const l of e.lines) S.net.push(l.points.map((p) => [p.x, p.y]));
  } else if (topic === "/plan") {
    if (msg.deletions.length) { S.pieces = []; S.cusps = []; S.marks = []; }
    for (const e of msg.entities) {
      const meta = Object.fromEntries(e.metadata.map((kv) => [kv.key, kv.value]));
      if (e.id.startsWith("piece/")) {
        for (const l of e.lines) S.pieces.push({ kind: meta.kind, colour: hex(l.color),
                                                 points: l.points.map((p) => [p.x, p.y]) });
      } else if (e.id === "cusps" || e.id === "stops") {
        for (const s of e.spheres) S.cusps.push([s.pose.position.x, s.pose.position.y, e.id]);
      } else {
        for (const a of e.arrows) S.marks.push({ name: e.id, x: a.pose.position.x,
                                                 y: a.pose.position.y, theta: yaw(a.pose.orientation) });
      }
    }
  } else if (topic === "/tf_static") {
    for (const tr of msg.transforms) {
      S.mounts[tr.child_frame_id] = { x: tr.translation.x, y: tr.translation.y, theta: yaw(tr.rotation) };
    }
  } else if (topic === "/pose/estimate" || topic === "/pose/true") {
    const p = msg.pose;
    (topic === "/pose/estimate" ? S.est : S.truth).push([t, p.position.x, p.position.y, yaw(p.orientation)]);
    if (topic === "/pose/estimate") S.frames += 1;
  } else if (topic.startsWith("/sonar/")) {
    (S.sonar[msg.frame_id] = S.sonar[msg.frame_id] || []).push([t, msg.ranges.length ? msg.ranges[0] : null]);
  } else if (topic === "/wheels") {
    S.wheels.push([t, msg.v_command, msg.kappa_command, msg.v_feedback, msg.kappa_feedback]);
  } else if (topic === "/mode") {
    S.modes.push([t, msg.mode, msg.reason]);
  }
}

// The last item of a time-ordered list at or before t (binary search).
function at(list, t) {
  let lo = 0, hi = list.length - 1, best = -1;
  while (lo <= hi) {
    const mid = (lo + hi) >> 1;
    if (list[mid][0] <= t) { best = mid; lo = mid + 1; } else hi = mid - 1;
  }
  return best < 0 ? null : list[best];
}

function bounds() {
  let xs = [], ys = [];
  for (const ring of S.walls) for (const [x, y] of ring) { xs.push(x); ys.push(y); }
  if (!xs.length) for (const p of S.est) { xs.push(p[1]); ys.push(p[2]); }
  if (!xs.length) return [0, 0, 1, 1];
  return [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)];
}

function drawMap() {
  const c = document.getElementById("map"), g = c.getContext("2d");
  g.setTransform(1, 0, 0, 1, 0, 0);
  g.clearRect(0, 0, c.width, c.height);
  const [x0, y0, x1, y1] = bounds(), pad = 20;
  const k = Math.min((c.width - 2 * pad) / Math.max(x1 - x0, 1e-6), (c.height - 2 * pad) / Math.max(y1 - y0, 1e-6));
  const X = (x) => pad + (x - x0) * k, Y = (y) => c.height - pad - (y - y0) * k;
  const poly = (pts, close) => {
    g.beginPath();
    pts.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y))));
    if (close) g.closePath();
    g.stroke();
  };
  g.lineWidth = 1; g.strokeStyle = "#c7c7c7"; g.setLineDash([]);
  for (const l of S.net) poly(l, false);
  g.lineWidth = 2; g.strokeStyle = "#000";
  for (const r of S.walls) poly(r, true);
  g.lineWidth = 3;
  for (const p of S.pieces) {
    g.strokeStyle = p.colour; g.setLineDash(p.kind === "backward" ? [8, 5] : []);
    poly(p.points, false);
  }
  g.setLineDash([]);
  for (const [x, y, kind] of S.cusps) {
    g.strokeStyle = "#000"; g.lineWidth = 2; g.beginPath();
    if (kind === "cusps") { g.moveTo(X(x) - 5, Y(y) - 5); g.lineTo(X(x) + 5, Y(y) + 5); g.moveTo(X(x) + 5, Y(y) - 5); g.lineTo(X(x) - 5, Y(y) + 5); }
    else g.arc(X(x), Y(y), 4, 0, 2 * Math.PI);
    g.stroke();
  }
  g.font = "12px sans-serif";
  for (const m of S.marks) {
    g.fillStyle = m.name === "S0" || m.name === "G0" ? "#17becf" : "#000";
    g.beginPath(); g.arc(X(m.x), Y(m.y), 5, 0, 2 * Math.PI); g.fill();
    g.fillStyle = "#000"; g.fillText(m.name, X(m.x) + 7, Y(m.y) - 7);
  }
  const t = S.now;
  const trail = (list, colour, dash) => {
    const pts = []; for (const p of list) { if (p[0] > t) break; pts.push([p[1], p[2]]); }
    if (pts.length < 2) return;
    g.strokeStyle = colour; g.lineWidth = 1.5; g.setLineDash(dash); poly(pts, false); g.setLineDash([]);
  };
  trail(S.truth, "#2ca02c", []);
  trail(S.est, "#d62728", [4, 3]);
  const est = at(S.est, t);
  if (est) {
    g.strokeStyle = "#ff7f0e"; g.lineWidth = 1;
    for (const [frame, m] of Object.entries(S.mounts)) {
      const s = at(S.sonar[frame] || [], t);
      if (!s || s[1] === null) continue;
      const c0 = Math.cos(est[3]), s0 = Math.sin(est[3]);
      const mx = est[1] + c0 * m.x - s0 * m.y, my = est[2] + s0 * m.x + c0 * m.y, a = est[3] + m.theta;
      g.beginPath(); g.moveTo(X(mx), Y(my)); g.lineTo(X(mx + s[1] * Math.cos(a)), Y(my + s[1] * Math.sin(a))); g.stroke();
    }
  }
  const marker = (p, colour) => {
    if (!p) return;
    g.strokeStyle = colour; g.lineWidth = 2;
    g.beginPath(); g.arc(X(p[1]), Y(p[2]), Math.max(3, S.robot.r0 * k), 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.moveTo(X(p[1]), Y(p[2]));
    g.lineTo(X(p[1] + S.robot.r0 * Math.cos(p[3])), Y(p[2] + S.robot.r0 * Math.sin(p[3]))); g.stroke();
  };
  marker(at(S.truth, t), "#2ca02c");
  marker(est, "#d62728");
}

function drawTraces() {
  const c = document.getElementById("traces"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!S.wheels.length) return;
  const t0 = S.wheels[0][0], t1 = Math.max(S.wheels[S.wheels.length - 1][0], t0 + 1e-3);
  const h = c.height / 2, pad = 30;
  const X = (t) => pad + (t - t0) / (t1 - t0) * (c.width - 2 * pad);
  const panel = (row, col, scale, colour, label) => {
    const top = row * h, Y = (v) => top + h / 2 - v / scale * (h / 2 - 10);
    g.strokeStyle = "#eee"; g.beginPath(); g.moveTo(pad, Y(0)); g.lineTo(c.width - pad, Y(0)); g.stroke();
    g.strokeStyle = colour; g.lineWidth = 1; g.beginPath();
    let pen = false;
    for (const w of S.wheels) {
      if (w[col] === null) { pen = false; continue; }
      pen ? g.lineTo(X(w[0]), Y(w[col])) : g.moveTo(X(w[0]), Y(w[col])); pen = true;
    }
    g.stroke(); g.fillStyle = "#333"; g.fillText(label, pad + 4, top + 12);
  };
  const vmax = Math.max(0.1, ...S.wheels.map((w) => Math.abs(w[1])));
  panel(0, 1, vmax * 1.2, "#1f77b4", "speed v [m/s]: commanded (blue), measured (orange)");
  panel(0, 3, vmax * 1.2, "#ff7f0e", "");
  panel(1, 2, 3.0, "#1f77b4", "curvature kappa [1/m]");
  panel(1, 4, 3.0, "#ff7f0e", "");
  g.strokeStyle = "#000"; g.beginPath(); g.moveTo(X(S.now), 0); g.lineTo(X(S.now), c.height); g.stroke();
}

function publishState() {
  const est = at(S.est, S.now), mode = at(S.modes, S.now);
  const b = document.body.dataset;
  b.state = S.messages ? "ready" : "waiting";
  b.planPieces = String(S.pieces.length);
  b.walls = String(S.walls.length);
  b.frames = String(S.frames);
  b.robotX = est ? est[1].toFixed(4) : "";
  b.robotY = est ? est[2].toFixed(4) : "";
  b.mode = mode ? mode[1] : "";
  const m = document.getElementById("mode");
  m.textContent = mode ? mode[1] : "-"; m.className = "mode " + (mode ? mode[1] : "");
  document.getElementById("reason").textContent = mode ? mode[2] : "";
  document.getElementById("clock").textContent = "t = " + (S.t0 === null ? 0 : S.now - S.t0).toFixed(2) + " s";
}

function render() { drawMap(); drawTraces(); publishState(); }

// Pixels of the map canvas in a colour (tests ask the page what it drew).
function countColour(hexColour) {
  const c = document.getElementById("map"), d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  const r = parseInt(hexColour.slice(1, 3), 16), g = parseInt(hexColour.slice(3, 5), 16), b = parseInt(hexColour.slice(5, 7), 16);
  let n = 0;
  for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - r) < 8 && Math.abs(d[i + 1] - g) < 8 && Math.abs(d[i + 2] - b) < 8 && d[i + 3] > 200) n++;
  return n;
}
window.viewer = { state: S, render, countColour };

function slider() { return document.getElementById("slider"); }
function follow() {
  if (S.following) S.now = S.t1;
  slider().value = S.t1 > S.t0 ? String(Math.round(1000 * (S.now - S.t0) / (S.t1 - S.t0))) : "1000";
}

function connectLive(url) {
  S.live = true;
  document.getElementById("source").textContent = "live: " + url;
  const ws = new WebSocket(url, [SUBPROTOCOL]);
  ws.binaryType = "arraybuffer";
  const topics = {};
  const decoder = new TextDecoder();
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const msg = JSON.parse(ev.data);
      if (msg.op === "serverInfo" && msg.metadata) S.robot.r0 = parseFloat(msg.metadata.r0) || S.robot.r0;
      if (msg.op === "advertise") {
        const subs = [];
        for (const ch of msg.channels) {
          if (WANTED.includes(ch.topic) || ch.topic.startsWith("/sonar/")) {
            const id = Object.keys(topics).length; topics[id] = ch.topic; subs.push({ id, channelId: ch.id });
          }
        }
        ws.send(JSON.stringify({ op: "subscribe", subscriptions: subs }));
      }
      return;
    }
    const view = new DataView(ev.data);
    if (view.getUint8(0) !== 1) return;
    const topic = topics[view.getUint32(1, true)];
    const t = stampSeconds(Number(view.getBigUint64(5, true)));
    ingest(topic, t, JSON.parse(decoder.decode(new Uint8Array(ev.data, 13))));
  };
  ws.onclose = () => { document.getElementById("source").textContent = "live: " + url + " (closed)"; };
  setInterval(() => { follow(); render(); }, 100);
}

async function loadReplay() {
  const rec = await (await fetch("recording.json")).json();
  document.getElementById("source").textContent = "replay: " + rec.source;
  S.robot.r0 = rec.robot.r0 || S.robot.r0;
  for (const m of rec.messages) ingest(m.topic, m.t, m.data);
  S.now = S.t0; S.following = false;
  let playing = true;
  const play = document.getElementById("play");
  play.onclick = () => { playing = !playing; play.textContent = playing ? "pause" : "play"; };
  let last = performance.now();
  const tick = (now) => {
    if (playing) { S.now = Math.min(S.t1, S.now + (now - last) / 1000); if (S.now >= S.t1) playing = false; }
    last = now;
    slider().value = String(Math.round(1000 * (S.now - S.t0) / Math.max(S.t1 - S.t0, 1e-9)));
    render(); requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}

slider().addEventListener("input", () => {
  if (S.t0 === null) return;
  S.now = S.t0 + (S.t1 - S.t0) * Number(slider().value) / 1000;
  S.following = S.live && Number(slider().value) >= 1000;
});

fetch("config.json").then((r) => r.json()).then((cfg) => {
  if (cfg.mode === "live") connectLive(cfg.url); else loadReplay();
});
