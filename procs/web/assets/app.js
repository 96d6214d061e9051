// The hexapod web view: a 3D view of the robot (drawn on a 2D canvas with our own small
// perspective projection), live plots, the process table, and the controls that drive the
// robot through the web process's teleop connection.
//
// Messages from the server (see procs/web/src/view.rs and server.rs):
//   hello   limits, gaits, body size, the path walked so far (odometry, and the true one)
//   state   legs (commanded, measured), foot targets, support polygon, pose, plot samples,
//           and in simulation the truth: the robot is then drawn at its true pose, with the
//           contact forces (arrows, 1 cm per N) and the true path beside the odometry's
//   procs   the supervisor's process table
//   teleop  connection changes and every line teleop sent back
//   log     process events
// Messages to the server (procs/web/src/drive.rs):
//   {"type":"drive", vx, vy, yaw_rate, height, yaw, pitch, roll, gait}  every 50 ms while driving
//   {"type":"release"}
"use strict";

const $ = (id) => document.getElementById(id);

// What the tests read (window.hexapod): the latest state and counters.
const app = {
  hello: null,
  state: null,
  frames: 0,
  connected: false,
  driving: false,
  path: [],
  truthPath: [],
  errors: [],
};
window.hexapod = app;

// ---------------------------------------------------------------------------------------
// Small vector helpers (world: x forward, y left, z up; metres).

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
const clamp = (x, lo, hi) => Math.min(hi, Math.max(lo, x));

// ---------------------------------------------------------------------------------------
// Camera: orbits a target point; drag to orbit, wheel or pinch to zoom.

const camera = {
  azimuth: -2.3,      // rad, around z
  elevation: 0.55,    // rad above the ground
  distance: 0.75,     // m from the target
  target: [0, 0, 0.05],
};

function cameraBasis() {
  const ce = Math.cos(camera.elevation);
  const eye = [
    camera.target[0] + camera.distance * ce * Math.cos(camera.azimuth),
    camera.target[1] + camera.distance * ce * Math.sin(camera.azimuth),
    camera.target[2] + camera.distance * Math.sin(camera.elevation),
  ];
  const f = norm(sub(camera.target, eye));
  const r = norm(cross(f, [0, 0, 1]));
  const u = cross(r, f);
  return { eye, f, r, u };
}

// Projects world points to canvas pixels; null when behind the camera.
function projector(canvas) {
  const { eye, f, r, u } = cameraBasis();
  const w = canvas.width, h = canvas.height;
  const focal = 0.9 * Math.min(w, h);
  return (p) => {
    const d = sub(p, eye);
    const z = dot(d, f);
    if (z < 0.01) return null;
    return [w / 2 + (focal * dot(d, r)) / z, h / 2 - (focal * dot(d, u)) / z];
  };
}

function installOrbit(canvas) {
  const pointers = new Map();
  let pinch = 0;
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, [e.clientX, e.clientY]);
  });
  canvas.addEventListener("pointermove", (e) => {
    const last = pointers.get(e.pointerId);
    if (!last) return;
    if (pointers.size === 1) {
      camera.azimuth -= (e.clientX - last[0]) * 0.008;
      camera.elevation = clamp(camera.elevation + (e.clientY - last[1]) * 0.008, 0.05, 1.5);
    }
    pointers.set(e.pointerId, [e.clientX, e.clientY]);
    if (pointers.size === 2) {
      const [a, b] = [...pointers.values()];
      const d = Math.hypot(a[0] - b[0], a[1] - b[1]);
      if (pinch > 0) camera.distance = clamp(camera.distance * (pinch / d), 0.2, 5);
      pinch = d;
    }
  });
  const up = (e) => { pointers.delete(e.pointerId); pinch = 0; };
  canvas.addEventListener("pointerup", up);
  canvas.addEventListener("pointercancel", up);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    camera.distance = clamp(camera.distance * Math.exp(e.deltaY * 0.001), 0.2, 5);
  }, { passive: false });
}

// ---------------------------------------------------------------------------------------
// The 3D view.

function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
  const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  return dpr;
}

function polyline(ctx, project, points, close) {
  let started = false;
  ctx.beginPath();
  for (const p of points) {
    const s = project(p);
    if (!s) { started = false; continue; }
    if (started) ctx.lineTo(s[0], s[1]); else { ctx.moveTo(s[0], s[1]); started = true; }
  }
  if (close && started) ctx.closePath();
}

function drawGround(ctx, project, centre) {
  const step = 0.1, n = 12;
  const cx = Math.round(centre[0] / step) * step, cy = Math.round(centre[1] / step) * step;
  // The ground plane (z = 0), then its grid.
  const e = n * step;
  polyline(ctx, project, [[cx - e, cy - e, 0], [cx + e, cy - e, 0], [cx + e, cy + e, 0], [cx - e, cy + e, 0]], true);
  ctx.fillStyle = "#1d2229";
  ctx.fill();
  ctx.strokeStyle = "#2b323c";
  ctx.lineWidth = 1;
  for (let i = -n; i <= n; i++) {
    polyline(ctx, project, [[cx + i * step, cy - n * step, 0], [cx + i * step, cy + n * step, 0]]);
    ctx.stroke();
    polyline(ctx, project, [[cx - n * step, cy + i * step, 0], [cx + n * step, cy + i * step, 0]]);
    ctx.stroke();
  }
  // The odometry origin's axes: x red, y green.
  ctx.lineWidth = 2;
  ctx.strokeStyle = "#a33"; polyline(ctx, project, [[0, 0, 0], [0.1, 0, 0]]); ctx.stroke();
  ctx.strokeStyle = "#3a3"; polyline(ctx, project, [[0, 0, 0], [0, 0.1, 0]]); ctx.stroke();
}

function drawLegs(ctx, project, legs, colour, width, dpr) {
  ctx.strokeStyle = colour;
  ctx.lineWidth = width * dpr;
  ctx.lineJoin = "round";
  for (const leg of legs) {
    polyline(ctx, project, leg);
    ctx.stroke();
  }
  ctx.fillStyle = colour;
  for (const leg of legs) {
    for (const p of leg) {
      const s = project(p);
      if (s) { ctx.beginPath(); ctx.arc(s[0], s[1], 1.6 * width * dpr / 2 + 1, 0, 2 * Math.PI); ctx.fill(); }
    }
  }
}

function drawView() {
  const canvas = $("view");
  const dpr = fitCanvas(canvas);
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = "#14171c";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const s = app.state;
  if (s && $("follow").checked) {
    const at = s.truth ? s.truth.position : [s.pose.x, s.pose.y];
    camera.target = [at[0], at[1], 0.05];
  }
  const project = projector(canvas);
  drawGround(ctx, project, camera.target);
  // Walked path.
  if (app.path.length > 1) {
    ctx.strokeStyle = "#8a93a0";
    ctx.lineWidth = 1.5 * dpr;
    polyline(ctx, project, app.path.map(([x, y]) => [x, y, 0]));
    ctx.stroke();
  }
  // True path (simulation only).
  if (app.truthPath.length > 1) {
    ctx.strokeStyle = "#38d9a9";
    ctx.lineWidth = 1.5 * dpr;
    polyline(ctx, project, app.truthPath.map(([x, y]) => [x, y, 0]));
    ctx.stroke();
  }
  if (!s) return;
  // Support polygon on the ground.
  if (s.support.length >= 3) {
    polyline(ctx, project, s.support.map(([x, y]) => [x, y, 0]), true);
    ctx.fillStyle = "#3d8fff33";
    ctx.fill();
    ctx.strokeStyle = "#3d8fff";
    ctx.lineWidth = 1.5 * dpr;
    ctx.stroke();
  }
  // Shadows of the feet, then the body and the legs.
  ctx.fillStyle = "#0008";
  for (const leg of s.cmd) {
    const f = leg[leg.length - 1];
    const g = project([f[0], f[1], 0]);
    if (g) { ctx.beginPath(); ctx.arc(g[0], g[1], 3 * dpr, 0, 2 * Math.PI); ctx.fill(); }
  }
  polyline(ctx, project, s.body, true);
  ctx.fillStyle = "#5a6474dd";
  ctx.fill();
  ctx.strokeStyle = "#a0abbb";
  ctx.lineWidth = 2 * dpr;
  ctx.stroke();
  // The front of the body: an arrow from the centre.
  const c = s.body.reduce((a, p) => [a[0] + p[0] / 4, a[1] + p[1] / 4, a[2] + p[2] / 4], [0, 0, 0]);
  const front = [(s.body[0][0] + s.body[3][0]) / 2, (s.body[0][1] + s.body[3][1]) / 2, (s.body[0][2] + s.body[3][2]) / 2];
  ctx.strokeStyle = "#e8edf2";
  polyline(ctx, project, [c, front]);
  ctx.stroke();
  drawLegs(ctx, project, s.meas, "#ff9b3dcc", 2, dpr);
  drawLegs(ctx, project, s.cmd, "#e8edf2", 3.5, dpr);
  if (s.truth) drawForces(ctx, project, s.truth, dpr);
  // Foot targets: green in stance, amber in swing.
  s.targets.forEach((t, leg) => {
    const p = project(t);
    if (!p) return;
    ctx.beginPath();
    ctx.arc(p[0], p[1], 4 * dpr, 0, 2 * Math.PI);
    ctx.strokeStyle = (s.stance >> leg) & 1 ? "#4cd07a" : "#ffb13d";
    ctx.lineWidth = 2 * dpr;
    ctx.stroke();
  });
}

// Contact forces: an arrow from each touching foot along the ground's force on it (red
// while the body itself touches the ground).
function drawForces(ctx, project, truth, dpr) {
  const colour = truth.body_contact ? "#ff5555" : "#e05cff";
  ctx.strokeStyle = colour;
  ctx.fillStyle = colour;
  ctx.lineWidth = 2.5 * dpr;
  for (const [tail, head] of truth.forces) {
    const a = project(tail), b = project(head);
    if (!a || !b) continue;
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    const dx = b[0] - a[0], dy = b[1] - a[1], l = Math.hypot(dx, dy);
    if (l < 1) continue;
    const ux = dx / l, uy = dy / l, h = Math.min(9 * dpr, 0.5 * l), w = 0.5 * h;
    ctx.beginPath();
    ctx.moveTo(b[0], b[1]);
    ctx.lineTo(b[0] - h * ux - w * uy, b[1] - h * uy + w * ux);
    ctx.lineTo(b[0] - h * ux + w * uy, b[1] - h * uy - w * ux);
    ctx.closePath();
    ctx.fill();
  }
}

// ---------------------------------------------------------------------------------------
// Plots: the last 10 s of each series.

const PLOT_SECONDS = 10;
const LEG_COLOURS = ["#ff7b72", "#ffa657", "#e3b341", "#7ee787", "#79c0ff", "#d2a8ff"];

class Series {
  constructor(colour) { this.colour = colour; this.points = []; }
  push(t, v) { this.points.push([t, v]); }
  trim(now) { while (this.points.length && this.points[0][0] < now - PLOT_SECONDS) this.points.shift(); }
}

const plots = {
  cycle: { canvas: "plot-cycle", series: [new Series("#79c0ff")] },
  latency: { canvas: "plot-latency", series: [new Series("#d2a8ff")] },
  current: { canvas: "plot-current", series: LEG_COLOURS.map((c) => new Series(c)) },
  load: { canvas: "plot-load", series: LEG_COLOURS.map((c) => new Series(c)) },
};

function drawPlot(plot, now) {
  const canvas = $(plot.canvas);
  const dpr = fitCanvas(canvas);
  const ctx = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  ctx.fillStyle = "#171a20";
  ctx.fillRect(0, 0, w, h);
  let lo = Infinity, hi = -Infinity;
  for (const s of plot.series) {
    s.trim(now);
    for (const [, v] of s.points) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  if (!isFinite(lo)) {
    ctx.fillStyle = "#6c7684";
    ctx.font = `${11 * dpr}px sans-serif`;
    ctx.fillText("no samples yet", 8 * dpr, h / 2);
    return;
  }
  if (hi - lo < 1e-6) { hi += 0.5; lo -= 0.5; }
  const pad = (hi - lo) * 0.1;
  lo = lo >= 0 ? Math.max(0, lo - pad) : lo - pad; // times and currents are never negative
  hi += pad;
  const left = 34 * dpr;
  const x = (t) => left + ((t - (now - PLOT_SECONDS)) / PLOT_SECONDS) * (w - left);
  const y = (v) => h - ((v - lo) / (hi - lo)) * h;
  ctx.fillStyle = "#6c7684";
  ctx.font = `${10 * dpr}px sans-serif`;
  ctx.fillText(hi.toFixed(hi < 10 ? 2 : 1), 2, 11 * dpr);
  ctx.fillText(lo.toFixed(lo < 10 ? 2 : 1), 2, h - 3);
  ctx.lineWidth = 1.2 * dpr;
  for (const s of plot.series) {
    ctx.strokeStyle = s.colour;
    ctx.beginPath();
    s.points.forEach(([t, v], i) => (i ? ctx.lineTo(x(t), y(v)) : ctx.moveTo(x(t), y(v))));
    ctx.stroke();
  }
}

function addSamples(s) {
  for (const [t, v] of s.cycle_ms) plots.cycle.series[0].push(t, v);
  for (const [t, v] of s.latency_ms) plots.latency.series[0].push(t, v);
  for (let leg = 0; leg < 6; leg++) {
    let sum = 0;
    for (let j = 0; j < 5; j++) sum += Math.abs(s.current_a[leg * 5 + j] || 0);
    plots.current.series[leg].push(s.t, sum);
    if (s.truth) plots.load.series[leg].push(s.t, s.truth.load_n[leg]);
  }
}

// ---------------------------------------------------------------------------------------
// Header, process table, log.

function showState(s) {
  const speed = Math.hypot(s.velocity[0], s.velocity[1]);
  $("motion").textContent =
    `${s.gait} · ${speed.toFixed(3)} m/s (vx ${s.velocity[0].toFixed(3)} vy ${s.velocity[1].toFixed(3)}) · ` +
    `turn ${s.velocity[2].toFixed(2)} rad/s · x ${s.pose.x.toFixed(2)} y ${s.pose.y.toFixed(2)} m` +
    (s.truth ? ` · true x ${s.truth.position[0].toFixed(2)} y ${s.truth.position[1].toFixed(2)} z ${s.truth.position[2].toFixed(3)} m` : "");
  const sim = $("sim");
  if (s.truth) {
    const t = s.truth;
    const weight = t.load_n.reduce((a, b) => a + b, 0);
    sim.textContent = `sim ${t.sim_time.toFixed(1)} s · ${weight.toFixed(1)} N on the feet` +
      (t.body_contact ? " · body on the ground" : "") + (t.divergence ? ` · diverged (${t.divergence})` : "");
    sim.className = "badge " + (t.divergence ? "bad" : t.body_contact ? "warn" : "ok");
  } else {
    sim.textContent = ""; sim.className = "";
  }
  $("load-card").hidden = !s.truth;
  $("legend-truth").hidden = !s.truth;
  const faults = s.faults.reduce((a, b) => a + b, 0);
  const bus = $("bus");
  const last = plots.cycle.series[0].points.at(-1);
  bus.textContent = `bus ${s.bus_state}${last ? " " + last[1].toFixed(2) + " ms" : ""} · faults ${faults}`;
  bus.className = "badge " + (s.bus_state === "running" ? (faults ? "warn" : "ok") : "bad");
}

function showProcs(msg) {
  const body = $("procs").querySelector("tbody");
  body.textContent = "";
  $("procs-detail").textContent = msg.status ? `supervisor pid ${msg.status.supervisor_pid} · ${msg.status.phase}` : (msg.detail || "");
  if (!msg.status) return;
  for (const p of msg.status.processes) {
    const row = document.createElement("tr");
    const rates = Object.entries(p.rates || {}).map(([k, v]) => `${k} ${v.toFixed(0)} Hz`).join(", ");
    // Three missed heartbeats: the supervisor's state is old news (issue 25).
    const state = p.stale ? "stale" : p.state;
    const cells = [p.name, p.pid ?? "-", state, p.restarts, p.uptime_s != null ? p.uptime_s.toFixed(0) + " s" : "-", p.errors ?? "-", rates];
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = String(c);
      if (i === 2) td.className = "state-" + state;
      row.appendChild(td);
    });
    body.appendChild(row);
  }
}

function log(text, level) {
  const div = document.createElement("div");
  div.className = level || "";
  div.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  const box = $("log");
  box.prepend(div);
  while (box.childNodes.length > 50) box.lastChild.remove();
}

// ---------------------------------------------------------------------------------------
// Controls: joystick (vx, vy), sliders (turn, height, yaw, pitch, roll), gait, stop.

const command = { vx: 0, vy: 0, yaw_rate: 0, height: 0.07, yaw: 0, pitch: 0, roll: 0, gait: null };
const knob = { x: 0, y: 0, held: false };

function drawJoystick() {
  const c = $("joystick");
  const ctx = c.getContext("2d");
  const r = c.width / 2;
  ctx.clearRect(0, 0, c.width, c.height);
  ctx.fillStyle = "#171a20";
  ctx.beginPath(); ctx.arc(r, r, r - 2, 0, 2 * Math.PI); ctx.fill();
  ctx.strokeStyle = "#3c4450"; ctx.lineWidth = 2; ctx.stroke();
  ctx.beginPath(); ctx.moveTo(r, 8); ctx.lineTo(r, c.height - 8); ctx.moveTo(8, r); ctx.lineTo(c.width - 8, r); ctx.stroke();
  ctx.fillStyle = "#6c7684"; ctx.font = "10px sans-serif"; ctx.fillText("forward", r - 18, 18);
  ctx.fillStyle = knob.held ? "#79c0ff" : "#4a5361";
  ctx.beginPath(); ctx.arc(r + knob.x * (r - 22), r + knob.y * (r - 22), 20, 0, 2 * Math.PI); ctx.fill();
}

function installJoystick() {
  const c = $("joystick");
  const move = (e) => {
    const rect = c.getBoundingClientRect();
    const r = rect.width / 2;
    let x = (e.clientX - rect.left - r) / (r - 22);
    let y = (e.clientY - rect.top - r) / (r - 22);
    const l = Math.hypot(x, y);
    if (l > 1) { x /= l; y /= l; }
    knob.x = x; knob.y = y;
    const max = app.hello ? app.hello.limits.max_speed : 0.05;
    command.vx = -y * max;     // up on the screen is forward (+x)
    command.vy = -x * max;     // left on the screen is left (+y)
  };
  c.addEventListener("pointerdown", (e) => { c.setPointerCapture(e.pointerId); knob.held = true; startDriving(); move(e); });
  c.addEventListener("pointermove", (e) => { if (knob.held) move(e); });
  const release = () => { knob.held = false; knob.x = 0; knob.y = 0; command.vx = 0; command.vy = 0; };
  c.addEventListener("pointerup", release);
  c.addEventListener("pointercancel", release);
}

// Slider positions are fractions of the configured ranges.
const SLIDERS = {
  yaw_rate: (v, L) => v * L.max_yaw_rate,
  height: (v, L) => L.min_height + v * (L.max_height - L.min_height),
  yaw: (v, L) => v * L.max_yaw,
  pitch: (v, L) => v * L.max_pitch,
  roll: (v, L) => v * L.max_roll,
};

function readSlider(name) {
  const L = app.hello.limits;
  command[name] = SLIDERS[name](parseFloat($(name).value), L);
  const v = command[name];
  $(name + "_out").textContent = name === "height" ? (v * 1000).toFixed(0) + " mm" :
    name === "yaw_rate" ? v.toFixed(2) + " r/s" : (v * 180 / Math.PI).toFixed(1) + "°";
}

function installControls() {
  for (const name of Object.keys(SLIDERS)) {
    $(name).addEventListener("input", () => { if (app.hello) { readSlider(name); startDriving(); } });
  }
  $("gait").addEventListener("change", () => { command.gait = $("gait").value; startDriving(); });
  $("stop").addEventListener("click", () => {
    // Stop walking and turning, keep the pose, stay in control.
    command.vx = 0; command.vy = 0; command.yaw_rate = 0;
    knob.x = 0; knob.y = 0;
    $("yaw_rate").value = 0; if (app.hello) readSlider("yaw_rate");
    startDriving();
    sendDrive();
  });
  $("release").addEventListener("click", stopDriving);
}

function startDriving() {
  if (!app.driving) { app.driving = true; $("teleop").textContent = "driving"; $("teleop").className = "badge ok"; }
}

function stopDriving() {
  app.driving = false;
  send({ type: "release" });
  $("teleop").textContent = "not driving"; $("teleop").className = "badge";
}

function sendDrive() {
  const msg = { type: "drive", vx: command.vx, vy: command.vy, yaw_rate: command.yaw_rate,
    height: command.height, yaw: command.yaw, pitch: command.pitch, roll: command.roll };
  if (command.gait) msg.gait = command.gait;
  send(msg);
}

function showTeleop(msg) {
  if ("connected" in msg) {
    $("teleop-line").textContent = `teleop: ${msg.detail}`;
    if (!msg.connected && app.driving && msg.detail.startsWith("released")) stopDriving();
    return;
  }
  const l = msg.line;
  if (l.error) { $("teleop-line").textContent = `teleop refused: ${l.error} ${l.detail}`; log(`teleop: ${l.error}: ${l.detail}`, "warning"); }
  else if (l.notice) { $("teleop-line").textContent = `teleop: ${l.notice}: ${l.detail}`; log(`teleop: ${l.notice}: ${l.detail}`, "warning"); }
  else if (l.ack !== undefined) {
    $("teleop-line").textContent = `teleop ack ${l.ack} · ${l.gait}` + (l.watchdog ? " · watchdog" : "") +
      (l.faults.length ? " · " + l.faults.join(", ") : "");
  }
}

// ---------------------------------------------------------------------------------------
// The connection.

let socket = null;

function send(msg) {
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(msg));
}

function onHello(h) {
  app.hello = h;
  app.path = h.path.slice();
  app.truthPath = (h.truth_path || []).slice();
  const L = h.limits;
  command.height = L.standing_height;
  $("height").value = (L.standing_height - L.min_height) / (L.max_height - L.min_height);
  for (const name of Object.keys(SLIDERS)) readSlider(name);
  const gait = $("gait");
  gait.textContent = "";
  for (const g of h.gaits) {
    const o = document.createElement("option");
    o.value = g; o.textContent = g; o.selected = g === h.default_gait;
    gait.appendChild(o);
  }
  const extras = [];
  if (h.foxglove_port) extras.push(`Foxglove: ws://${location.hostname}:${h.foxglove_port}`);
  if (h.recording) extras.push(`recording ${h.recording}`);
  $("extras").textContent = extras.join(" · ");
  $("extras").className = "small";
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  socket = new WebSocket(`${scheme}://${location.host}/ws${location.search}`);
  socket.onopen = () => {
    app.connected = true;
    $("link").textContent = "live"; $("link").className = "badge ok";
  };
  socket.onclose = () => {
    app.connected = false;
    $("link").textContent = "reconnecting"; $("link").className = "badge bad";
    setTimeout(connect, 1000);
  };
  socket.onmessage = (e) => {
    const msg = JSON.parse(e.data);
    switch (msg.type) {
      case "hello": onHello(msg); break;
      case "state":
        app.state = msg; app.frames++;
        for (const p of msg.path_add) app.path.push(p);
        if (app.path.length > 20000) app.path.splice(0, app.path.length - 20000);
        for (const p of msg.truth_path_add) app.truthPath.push(p);
        if (app.truthPath.length > 20000) app.truthPath.splice(0, app.truthPath.length - 20000);
        addSamples(msg);
        showState(msg);
        break;
      case "procs": showProcs(msg); break;
      case "teleop": showTeleop(msg); break;
      case "log": log(msg.text, msg.level); break;
      case "error": log(`page: ${msg.detail}`, "warning"); break;
    }
  };
}

function frame() {
  drawView();
  const now = app.state ? app.state.t : 0;
  for (const p of Object.values(plots)) drawPlot(p, now);
  drawJoystick();
  requestAnimationFrame(frame);
}

installOrbit($("view"));
installJoystick();
installControls();
setInterval(() => { if (app.driving) sendDrive(); }, 50);
connect();
requestAnimationFrame(frame);
