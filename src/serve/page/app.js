// phasedp serve: the page. Every number shown comes from the server (/api/solve, /api/sim).
"use strict";

const $ = (id) => document.getElementById(id);
const S = {
  ws: null, plan: null, states: [], last: null, done: null, running: false, paused: false,
  value: null, cone: null, reach: null, cursor: null, joystick: false,
  palmPath: [], defaults: null, solveSeq: 0, start: null,
};
// For tests and the curious: what the page received.
window.phasedp = S;

// ---------- the scenario ----------
function overrides() {
  const set = {};
  for (const input of document.querySelectorAll("#scenario input[data-key]")) {
    set[input.dataset.key] = Number(input.value);
  }
  if (S.start) set["start.state"] = S.start;
  return set;
}
function gridSize() { const n = Number($("grid").value); return [n, n]; }

// ---------- solving in the background ----------
async function post(body) {
  const r = await fetch("/api/solve", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  const j = await r.json();
  if (!r.ok) throw new Error(j.error || r.statusText);
  return j;
}
async function resolve() {
  const seq = ++S.solveSeq;
  const status = $("solve-status");
  status.className = "status busy";
  status.textContent = "solving " + gridSize().join("×") + "…";
  const t0 = performance.now();
  const set = overrides();
  try {
    const wantReach = $("show-reach").checked;
    const jobs = [post({ command: "solve", set, grid: gridSize() }), post({ command: "cone", set, grid: [161, 161] })];
    if (wantReach) jobs.push(post({ command: "reach", set, grid: gridSize() }));
    const [solve, cone, reach] = await Promise.all(jobs);
    if (seq !== S.solveSeq) return; // a newer request supersedes this one
    S.value = solve; S.cone = cone; S.reach = reach || null;
    const v = solve.start_cost_s;
    status.className = "status";
    status.textContent = (v == null ? "the goal cannot be reached from the start" : "fastest from the start: " + v.toFixed(3) + " s")
      + " · " + ((performance.now() - t0) / 1000).toFixed(2) + " s to solve";
    S.lastSolveMs = performance.now() - t0;
    S.solvedAt = performance.now();
    drawPhase();
  } catch (e) {
    if (seq !== S.solveSeq) return;
    status.className = "status";
    status.textContent = "not solved: " + e.message;
  }
}
let resolveTimer = null;
function resolveSoon() { clearTimeout(resolveTimer); resolveTimer = setTimeout(resolve, 250); }

// ---------- the simulation ----------
function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/api/sim");
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = () => { S.ws = null; S.running = false; setTimeout(connect, 1000); };
  S.ws = ws;
}
function send(m) { if (S.ws && S.ws.readyState === 1) S.ws.send(JSON.stringify(m)); }
function durationChoice() {
  const d = $("duration").value;
  return d === "opt" ? {} : { duration_factor: Number(d) };
}
function startRun() {
  S.states = []; S.palmPath = []; S.done = null; S.plan = null;
  setJoystick(false, true);
  send(Object.assign({ type: "start", set: overrides(), speed: Number($("speed").value) }, durationChoice()));
  $("run-status").textContent = "planning…";
  S.running = true; S.paused = false;
}
function onMessage(m) {
  if (m.type === "plan") {
    S.plan = m;
    $("run-status").textContent = "running: " + m.kind + ", " + m.duration.toFixed(3) + " s of motion";
    // The fraction on the slider applies from the start.
    if (!S.joystick) send({ type: "beta", fraction: Number($("beta").value) });
  } else if (m.type === "state") {
    S.last = m;
    S.states.push(m);
    S.palmPath.push(m.palm);
    if (S.states.length > 20000) { S.states.shift(); S.palmPath.shift(); }
  } else if (m.type === "done") {
    S.done = m; S.running = false;
    $("run-status").textContent = (m.reached_goal ? "✔ the block stands: reached the goal" : "✘ did not reach the goal") + " — " + m.reason
      + " (t = " + m.t.toFixed(3) + " s)";
  } else if (m.type === "error") {
    // A β sent as the run ended arrives after it: nothing to say.
    if (S.done && m.message.startsWith("no simulation is running")) return;
    $("message").textContent = "server: " + m.message;
    if (!S.plan) { S.running = false; $("run-status").textContent = "not started"; }
  }
}

// ---------- β and the joysticks ----------
function setBeta(f) {
  f = Math.min(1, Math.max(0, f));
  $("beta").value = f; $("beta-out").textContent = f.toFixed(2);
  if (S.joystick) setJoystick(false);
  if (S.running) send({ type: "beta", fraction: f });
}
function palmLimits() {
  const set = overrides();
  return [set["palm.max_accel.0"], set["palm.max_accel.1"]];
}
function sendPalm() {
  const [a1, a2] = palmLimits();
  const ax = Number($("ax").value) * a1, ay = Number($("ay").value) * a2;
  $("ax-out").textContent = ax.toFixed(1) + " m/s²"; $("ay-out").textContent = ay.toFixed(1) + " m/s²";
  if (S.running) send({ type: "palm", accel: [ax, ay] });
}
function setJoystick(on, quiet) {
  S.joystick = on;
  $("joystick").classList.toggle("on", on);
  $("joystick").textContent = on ? "↩ back to β (the guarantee)" : "take the two joysticks";
  $("joy-row").hidden = !on;
  if (on) {
    // Start from the palm's acceleration now, so that taking over is smooth.
    const [a1, a2] = palmLimits();
    const a = S.last ? S.last.palm_accel : [0, 0];
    $("ax").value = a[0] / a1; $("ay").value = a[1] / a2;
    sendPalm();
  } else if (!quiet && S.running) {
    send({ type: "beta", fraction: Number($("beta").value) });
  }
}

// ---------- drawing helpers ----------
function viridis(t) {
  const c = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  t = Math.min(1, Math.max(0, t)) * (c.length - 1);
  const i = Math.min(c.length - 2, Math.floor(t)), f = t - i;
  return c[i].map((a, k) => Math.round(a + f * (c[i + 1][k] - a)));
}
function niceStep(max, count) {
  const raw = max / count, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}
// The field's value at (θ, θ̇), bilinear between nodes; null off the grid or next to a gap.
function sample(field, name, theta, thetaDot) {
  const [nt, nd] = field.size, v = field[name];
  const x = (theta - field.theta[0]) / (field.theta[1] - field.theta[0]) * (nt - 1);
  const y = (thetaDot - field.theta_dot[0]) / (field.theta_dot[1] - field.theta_dot[0]) * (nd - 1);
  if (!(x >= 0 && y >= 0 && x <= nt - 1 && y <= nd - 1)) return null;
  const i = Math.min(nt - 2, Math.floor(x)), j = Math.min(nd - 2, Math.floor(y)), fx = x - i, fy = y - j;
  const a = v[j * nt + i], b = v[j * nt + i + 1], c = v[(j + 1) * nt + i], d = v[(j + 1) * nt + i + 1];
  if (a == null || b == null || c == null || d == null) return null;
  return (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d);
}

// ---------- the phase plane ----------
const P = { left: 62, right: 14, top: 12, bottom: 44 };
function phaseFrame() {
  const c = $("phase"), f = (S.value && S.value.field) || { theta: [0, Math.PI / 2], theta_dot: [-20, 20] };
  const w = c.width - P.left - P.right, h = c.height - P.top - P.bottom;
  return {
    f, w, h,
    x: (th) => P.left + (th - f.theta[0]) / (f.theta[1] - f.theta[0]) * w,
    y: (v) => P.top + h - (v - f.theta_dot[0]) / (f.theta_dot[1] - f.theta_dot[0]) * h,
    th: (px) => f.theta[0] + (px - P.left) / w * (f.theta[1] - f.theta[0]),
    v: (py) => f.theta_dot[0] + (P.top + h - py) / h * (f.theta_dot[1] - f.theta_dot[0]),
  };
}
let heatCache = null;
function heatImage() {
  if (heatCache && heatCache.value === S.value && heatCache.cone === S.cone && heatCache.reach === S.reach) return heatCache.canvas;
  const f = S.value.field, [nt, nd] = f.size, values = f.value;
  const finite = values.filter((v) => v != null);
  const vmax = finite.length ? Math.max(...finite.slice(0, 200000)) : 1;
  const img = document.createElement("canvas"); img.width = nt; img.height = nd;
  const ctx = img.getContext("2d"), data = ctx.createImageData(nt, nd);
  const cone = S.cone && S.cone.field;
  for (let j = 0; j < nd; j++) for (let i = 0; i < nt; i++) {
    const v = values[j * nt + i], k = ((nd - 1 - j) * nt + i) * 4;
    let rgb;
    if (v != null) rgb = viridis(Math.sqrt(v / vmax));
    else {
      const th = f.theta[0] + i / (nt - 1) * (f.theta[1] - f.theta[0]);
      const vd = f.theta_dot[0] + j / (nd - 1) * (f.theta_dot[1] - f.theta_dot[0]);
      const feasible = cone ? sample(cone, "lower", th, vd) != null : true;
      rgb = feasible ? [216, 216, 216] : [90, 90, 90];
    }
    data.data.set([rgb[0], rgb[1], rgb[2], 255], k);
  }
  ctx.putImageData(data, 0, 0);
  // Contours, once per field: the cost-to-go's levels, the reachable sets' edges, the funnel's.
  const step = niceStep(vmax, 6), levels = [];
  for (let level = step; level < vmax; level += step) levels.push({ level, segs: contour(f, "value", level) });
  const edges = [];
  if (S.reach) {
    const rf = S.reach.field, finite = (name) => Object.assign({}, rf, { [name]: rf[name].map((v) => (v == null ? 0 : 1)) });
    edges.push({ colour: "#ff5ec4", segs: contour(finite("time_to_come"), "time_to_come", 0.5) });
    edges.push({ colour: "#00e5ff", segs: contour(rf, "funnel", 0.5) });
  }
  heatCache = { value: S.value, cone: S.cone, reach: S.reach, canvas: img, vmax, levels, edges };
  return img;
}
// Marching squares: the segments where the field crosses `level`.
function contour(field, name, level) {
  const [nt, nd] = field.size, v = field[name], segs = [];
  const px = (i) => field.theta[0] + i / (nt - 1) * (field.theta[1] - field.theta[0]);
  const py = (j) => field.theta_dot[0] + j / (nd - 1) * (field.theta_dot[1] - field.theta_dot[0]);
  for (let j = 0; j < nd - 1; j++) for (let i = 0; i < nt - 1; i++) {
    const c = [v[j * nt + i], v[j * nt + i + 1], v[(j + 1) * nt + i + 1], v[(j + 1) * nt + i]];
    if (c.some((x) => x == null)) continue;
    const p = [[px(i), py(j)], [px(i + 1), py(j)], [px(i + 1), py(j + 1)], [px(i), py(j + 1)]];
    const pts = [];
    for (let e = 0; e < 4; e++) {
      const a = c[e], b = c[(e + 1) % 4];
      if ((a < level) !== (b < level)) {
        const t = (level - a) / (b - a), A = p[e], B = p[(e + 1) % 4];
        pts.push([A[0] + t * (B[0] - A[0]), A[1] + t * (B[1] - A[1])]);
      }
    }
    if (pts.length >= 2) segs.push([pts[0], pts[1]]);
    if (pts.length === 4) segs.push([pts[2], pts[3]]);
  }
  return segs;
}
function drawPhase() {
  const c = $("phase"), ctx = c.getContext("2d"), F = phaseFrame();
  ctx.clearRect(0, 0, c.width, c.height);
  ctx.save();
  ctx.beginPath(); ctx.rect(P.left, P.top, F.w, F.h); ctx.clip();
  if (S.value) {
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(heatImage(), P.left, P.top, F.w, F.h);
    // Labelled isocontours of the cost-to-go.
    ctx.font = "11px sans-serif";
    for (const { level, segs } of heatCache.levels) {
      ctx.strokeStyle = "rgba(255,255,255,0.75)"; ctx.lineWidth = 1;
      ctx.beginPath();
      for (const [a, b] of segs) { ctx.moveTo(F.x(a[0]), F.y(a[1])); ctx.lineTo(F.x(b[0]), F.y(b[1])); }
      ctx.stroke();
      if (segs.length) {
        const [a] = segs[Math.floor(segs.length * 0.6)];
        const text = +level.toFixed(3) + " s", x = F.x(a[0]), y = F.y(a[1]);
        const w = ctx.measureText(text).width + 6;
        ctx.fillStyle = "rgba(0,0,0,0.55)"; ctx.fillRect(x - w / 2, y - 8, w, 15);
        ctx.fillStyle = "#fff"; ctx.textAlign = "center"; ctx.fillText(text, x, y + 3);
      }
    }
    // The forward reachable set's edge and the funnel's.
    if ($("show-reach").checked) {
      for (const { colour, segs } of heatCache.edges) {
        ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.beginPath();
        for (const [a, b] of segs) { ctx.moveTo(F.x(a[0]), F.y(a[1])); ctx.lineTo(F.x(b[0]), F.y(b[1])); }
        ctx.stroke();
      }
    }
  }
  // The goal set, as the server's scenario has it.
  const goal = S.value ? S.value.scenario.goal : { theta_min: Math.PI / 2 - 0.02, theta_dot: [0, 1] };
  ctx.strokeStyle = "#e8a400"; ctx.lineWidth = 2;
  ctx.strokeRect(F.x(goal.theta_min), F.y(goal.theta_dot[1]), F.x(F.f.theta[1]) - F.x(goal.theta_min) + 4,
    Math.max(3, F.y(goal.theta_dot[0]) - F.y(goal.theta_dot[1])));
  // The plan, and the block's own path so far.
  if (S.plan) {
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 4; ctx.beginPath();
    S.plan.points.forEach(([, th, v], k) => (k ? ctx.lineTo(F.x(th), F.y(v)) : ctx.moveTo(F.x(th), F.y(v))));
    ctx.stroke();
    ctx.strokeStyle = "#111"; ctx.lineWidth = 2; ctx.stroke();
  }
  if (S.states.length) {
    ctx.strokeStyle = "#e0262b"; ctx.lineWidth = 1.5; ctx.beginPath();
    S.states.forEach((s, k) => (k ? ctx.lineTo(F.x(s.theta), F.y(s.theta_dot)) : ctx.moveTo(F.x(s.theta), F.y(s.theta_dot))));
    ctx.stroke();
    const s = S.last;
    ctx.fillStyle = "#e0262b"; ctx.beginPath(); ctx.arc(F.x(s.theta), F.y(s.theta_dot), 6, 0, 2 * Math.PI); ctx.fill();
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.stroke();
  }
  // The cone at the cursor: the directions (θ̇, θ̈) with L <= θ̈ <= U.
  if (S.cursor && S.cone) {
    const [th, v] = S.cursor, cf = S.cone.field;
    const L = sample(cf, "lower", th, v), U = sample(cf, "upper", th, v);
    const x = F.x(th), y = F.y(v);
    if (L != null && U != null) {
      const sx = F.w / (F.f.theta[1] - F.f.theta[0]), sy = F.h / (F.f.theta_dot[1] - F.f.theta_dot[0]);
      // A fan of the allowed directions (θ̇, θ̈), θ̈ from L to U, in the plot's pixels.
      ctx.fillStyle = "rgba(255,140,0,0.55)"; ctx.beginPath(); ctx.moveTo(x, y);
      for (let k = 0; k <= 24; k++) {
        const acc = L + (U - L) * k / 24, dx = v * sx, dy = -acc * sy, n = Math.hypot(dx, dy) || 1;
        ctx.lineTo(x + dx / n * 60, y + dy / n * 60);
      }
      ctx.closePath(); ctx.fill();
      ctx.strokeStyle = "#b35c00"; ctx.lineWidth = 1.5; ctx.stroke();
      ctx.fillStyle = "#000"; ctx.font = "12px sans-serif"; ctx.textAlign = "left";
      const text = "θ̈ ∈ [" + L.toFixed(1) + ", " + U.toFixed(1) + "] rad/s²";
      ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(x + 8, y - 24, ctx.measureText(text).width + 8, 16);
      ctx.fillStyle = "#000"; ctx.fillText(text, x + 12, y - 12);
    } else {
      ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(x + 8, y - 24, 150, 16);
      ctx.fillStyle = "#000"; ctx.font = "12px sans-serif"; ctx.textAlign = "left";
      ctx.fillText("no rolling contact here", x + 12, y - 12);
    }
  }
  ctx.restore();
  // Axes.
  ctx.strokeStyle = "#333"; ctx.lineWidth = 1; ctx.strokeRect(P.left, P.top, F.w, F.h);
  ctx.fillStyle = "#222"; ctx.font = "12px sans-serif"; ctx.textAlign = "center";
  for (let k = 0; k <= 4; k++) {
    const th = F.f.theta[0] + k / 4 * (F.f.theta[1] - F.f.theta[0]);
    ctx.fillText(th.toFixed(2), F.x(th), P.top + F.h + 16);
  }
  ctx.fillText("θ (rad): 0 lying, π/2 standing", P.left + F.w / 2, P.top + F.h + 34);
  ctx.textAlign = "right";
  const vs = niceStep(F.f.theta_dot[1] - F.f.theta_dot[0], 8);
  for (let v = Math.ceil(F.f.theta_dot[0] / vs) * vs; v <= F.f.theta_dot[1]; v += vs) ctx.fillText(+v.toFixed(2), P.left - 6, F.y(v) + 4);
  ctx.save(); ctx.translate(16, P.top + F.h / 2); ctx.rotate(-Math.PI / 2); ctx.textAlign = "center";
  ctx.fillText("θ̇ (rad/s)", 0, 0); ctx.restore();
}

// ---------- the scene ----------
const camera = { x: 0, y: 0 };
function drawScene() {
  const c = $("scene"), ctx = c.getContext("2d"), s = S.last;
  ctx.clearRect(0, 0, c.width, c.height);
  const scale = 1100; // px per metre
  if (s) { camera.x += 0.15 * (s.palm[0] - camera.x); camera.y += 0.15 * (s.palm[1] - camera.y); }
  const X = (x) => c.width / 2 + (x - camera.x) * scale, Y = (y) => c.height * 0.72 - (y - camera.y) * scale;
  // A 5 cm grid, fixed to the world, shows the palm's motion.
  ctx.strokeStyle = "#e8e8e8"; ctx.lineWidth = 1; ctx.beginPath();
  for (let k = Math.floor((camera.x - 0.4) / 0.05); k <= (camera.x + 0.4) / 0.05; k++) { ctx.moveTo(X(k * 0.05), 0); ctx.lineTo(X(k * 0.05), c.height); }
  for (let k = Math.floor((camera.y - 0.2) / 0.05); k <= (camera.y + 0.3) / 0.05; k++) { ctx.moveTo(0, Y(k * 0.05)); ctx.lineTo(c.width, Y(k * 0.05)); }
  ctx.stroke();
  ctx.fillStyle = "#999"; ctx.font = "11px sans-serif"; ctx.textAlign = "left";
  ctx.fillText("grid 5 cm", 8, c.height - 8);
  if (!s) { ctx.fillStyle = "#555"; ctx.font = "14px sans-serif"; ctx.fillText("press play", c.width / 2 - 30, c.height / 2); return; }
  // The palm's path so far.
  ctx.strokeStyle = "rgba(224,123,0,0.8)"; ctx.lineWidth = 1.5; ctx.beginPath();
  S.palmPath.forEach((p, k) => (k ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
  ctx.stroke();
  // The palm.
  ctx.fillStyle = "#6d6d6d"; ctx.fillRect(X(s.palm[0] - 0.18), Y(s.palm[1]), 0.36 * scale, 8);
  // Its acceleration, as an arrow (10 m/s² ≈ 50 px).
  const arrow = (x0, y0, dx, dy, colour) => {
    ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = 2; ctx.beginPath();
    ctx.moveTo(x0, y0); ctx.lineTo(x0 + dx, y0 + dy); ctx.stroke();
    const a = Math.atan2(dy, dx); ctx.beginPath(); ctx.moveTo(x0 + dx, y0 + dy);
    ctx.lineTo(x0 + dx - 8 * Math.cos(a - 0.4), y0 + dy - 8 * Math.sin(a - 0.4));
    ctx.lineTo(x0 + dx - 8 * Math.cos(a + 0.4), y0 + dy - 8 * Math.sin(a + 0.4)); ctx.fill();
  };
  arrow(X(s.palm[0]), Y(s.palm[1]) + 30, s.palm_accel[0] * 5, -s.palm_accel[1] * 5, "#e07b00");
  ctx.fillStyle = "#e07b00"; ctx.fillText("palm acceleration " + Math.hypot(...s.palm_accel).toFixed(1) + " m/s²", 8, 16);
  // The block.
  const colour = { rolling: "#2a9d3a", sliding: "#e07b00", separated: "#c62828" }[s.mode];
  ctx.fillStyle = colour + "cc"; ctx.strokeStyle = "#222"; ctx.lineWidth = 1.5; ctx.beginPath();
  s.block_corners.forEach((p, k) => (k ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
  ctx.closePath(); ctx.fill(); ctx.stroke();
  ctx.fillStyle = "#111"; ctx.beginPath(); ctx.arc(X(s.block_centre[0]), Y(s.block_centre[1]), 3, 0, 2 * Math.PI); ctx.fill();
  // The line through the centre of mass along which β pushes.
  const p0 = s.block_corners[0];
  ctx.setLineDash([4, 4]); ctx.strokeStyle = "rgba(60,120,220,0.9)"; ctx.beginPath();
  ctx.moveTo(X(p0[0]), Y(p0[1])); ctx.lineTo(X(p0[0] + 2.2 * (s.block_centre[0] - p0[0])), Y(p0[1] + 2.2 * (s.block_centre[1] - p0[1]))); ctx.stroke();
  ctx.setLineDash([]);
  ctx.fillStyle = "#222"; ctx.textAlign = "right";
  ctx.fillText("t = " + s.t.toFixed(3) + " s   θ = " + s.theta.toFixed(3) + " rad", c.width - 8, 16);
  ctx.fillText(s.control === "palm" ? "you drive the palm (no guarantee)" : "β = " + fmt(s.beta) + " m/s² in [" + fmt(s.beta_interval[0]) + ", " + fmt(s.beta_interval[1]) + "]", c.width - 8, 32);
}
const fmt = (x) => (x == null ? "–" : x.toFixed(2));

// ---------- θ(t) and β(t) ----------
function drawTimePlot() {
  const c = $("timeplot"), ctx = c.getContext("2d");
  ctx.clearRect(0, 0, c.width, c.height);
  const L = 62, R = 14, H = (c.height - 30) / 2;
  const T = S.plan ? S.plan.duration : 1;
  const X = (t) => L + t / T * (c.width - L - R);
  ctx.strokeStyle = "#bbb"; ctx.strokeRect(L, 4, c.width - L - R, H); ctx.strokeRect(L, 10 + H, c.width - L - R, H);
  ctx.fillStyle = "#333"; ctx.font = "11px sans-serif"; ctx.textAlign = "right";
  ctx.fillText("θ (rad)", L - 4, 4 + H / 2); ctx.fillText("β (m/s²)", L - 4, 10 + 1.5 * H);
  ctx.textAlign = "center"; ctx.fillText("t (s), 0 to " + T.toFixed(3), L + (c.width - L - R) / 2, c.height - 4);
  const Y1 = (th) => 4 + H - th / (Math.PI / 2) * H;
  if (S.plan) {
    ctx.strokeStyle = "#111"; ctx.lineWidth = 3; ctx.beginPath();
    S.plan.points.forEach(([t, th], k) => (k ? ctx.lineTo(X(t), Y1(th)) : ctx.moveTo(X(t), Y1(th)))); ctx.stroke();
  }
  const st = S.states.filter((s) => s.t <= T * 1.5);
  if (!st.length) return;
  ctx.strokeStyle = "#e0262b"; ctx.lineWidth = 1.5; ctx.beginPath();
  st.forEach((s, k) => (k ? ctx.lineTo(X(s.t), Y1(s.theta)) : ctx.moveTo(X(s.t), Y1(s.theta)))); ctx.stroke();
  const finite = st.filter((s) => s.beta_interval[0] != null);
  if (!finite.length) return;
  let lo = Math.min(...finite.map((s) => s.beta_interval[0])), hi = Math.max(...finite.map((s) => s.beta_interval[1]));
  if (hi - lo < 1e-6) { lo -= 1; hi += 1; }
  const Y2 = (b) => 10 + 2 * H - (b - lo) / (hi - lo) * H;
  ctx.fillStyle = "rgba(60,120,220,0.25)"; ctx.beginPath();
  finite.forEach((s, k) => (k ? ctx.lineTo(X(s.t), Y2(s.beta_interval[1])) : ctx.moveTo(X(s.t), Y2(s.beta_interval[1]))));
  for (let k = finite.length - 1; k >= 0; k--) ctx.lineTo(X(finite[k].t), Y2(finite[k].beta_interval[0]));
  ctx.closePath(); ctx.fill();
  ctx.strokeStyle = "#2457b3"; ctx.lineWidth = 1.5; ctx.beginPath();
  finite.forEach((s, k) => (k ? ctx.lineTo(X(s.t), Y2(s.beta)) : ctx.moveTo(X(s.t), Y2(s.beta)))); ctx.stroke();
}

// ---------- gauges ----------
function drawGauges() {
  const s = S.last; if (!s) return;
  // The bar is full at three times the block's weight.
  const sc = S.value && S.value.scenario, weight = sc ? sc.block.mass * sc.world.gravity : 2;
  const n = s.normal_force_n == null ? 0 : s.normal_force_n;
  $("normal-bar").style.width = Math.min(100, n / (3 * weight) * 100) + "%";
  $("normal-text").textContent = n.toFixed(2) + " N";
  const margins = S.plan && S.plan.margins;
  for (const [id, at] of [["normal-mark", margins && margins.normal_force / (3 * weight)], ["margin-mark", margins && margins.friction]]) {
    $(id).style.display = at > 0 ? "block" : "none";
    if (at > 0) $(id).style.left = Math.min(100, at * 100) + "%";
  }
  const m = s.friction_margin;
  $("margin-bar").style.width = (m == null ? 0 : Math.max(0, Math.min(1, m)) * 100) + "%";
  $("margin-bar").style.background = m == null || m <= 0.02 ? "#c62828" : "#2a9d3a";
  $("margin-text").textContent = m == null ? "no contact" : m <= 0 ? "on the cone's edge" : (m * 100).toFixed(0) + " %";
  const mode = $("mode");
  mode.className = "mode " + s.mode;
  mode.textContent = { rolling: "rolling", sliding: "sliding!", separated: "in the air!" }[s.mode];
}

// ---------- input ----------
function setupInputs() {
  for (const input of document.querySelectorAll("#scenario input[data-key]")) {
    const out = input.nextElementSibling;
    out.textContent = input.value;
    input.addEventListener("input", () => { out.textContent = input.value; resolveSoon(); });
  }
  $("grid").addEventListener("change", resolveSoon);
  $("show-reach").addEventListener("change", () => (S.reach || !$("show-reach").checked ? drawPhase() : resolveSoon()));
  $("play").addEventListener("click", () => {
    if (S.running && S.paused) { send({ type: "resume" }); S.paused = false; } else if (!S.running) startRun();
  });
  $("pause").addEventListener("click", () => { if (S.running) { send({ type: "pause" }); S.paused = true; } });
  $("restart").addEventListener("click", startRun);
  $("push").addEventListener("click", () => { if (S.running) send({ type: "push", theta_dot: 0.3 }); });
  $("speed").addEventListener("change", () => { if (S.running) send({ type: "speed", speed: Number($("speed").value) }); });
  $("beta").addEventListener("input", () => setBeta(Number($("beta").value)));
  $("joystick").addEventListener("click", () => setJoystick(!S.joystick));
  for (const id of ["ax", "ay"]) $(id).addEventListener("input", sendPalm);
  const scene = $("scene");
  let dragging = false;
  scene.addEventListener("mousedown", (e) => { dragging = true; setBeta(e.offsetX / scene.width); });
  window.addEventListener("mouseup", () => (dragging = false));
  scene.addEventListener("mousemove", (e) => { if (dragging) setBeta(e.offsetX / scene.width); });
  const phase = $("phase");
  phase.addEventListener("mousemove", (e) => { const F = phaseFrame(); S.cursor = [F.th(e.offsetX), F.v(e.offsetY)]; drawPhase(); });
  phase.addEventListener("mouseleave", () => { S.cursor = null; drawPhase(); });
  phase.addEventListener("click", (e) => {
    const F = phaseFrame(), th = F.th(e.offsetX), v = F.v(e.offsetY);
    if (S.cone && sample(S.cone.field, "lower", th, v) == null) { $("message").textContent = "no rolling contact at that state: pick another"; return; }
    S.start = [+th.toFixed(4), +v.toFixed(3)];
    $("message").textContent = "start set to θ = " + S.start[0] + " rad, θ̇ = " + S.start[1] + " rad/s: re-solving; press play";
    resolveSoon();
  });
  window.addEventListener("keydown", (e) => {
    if (e.target.tagName === "SELECT") return;
    const step = 0.05;
    if (!S.joystick && (e.key === "ArrowLeft" || e.key === "ArrowRight")) {
      setBeta(Number($("beta").value) + (e.key === "ArrowRight" ? step : -step)); e.preventDefault();
    } else if (S.joystick && "wasd".includes(e.key)) {
      const id = "ad".includes(e.key) ? "ax" : "ay", sign = "dw".includes(e.key) ? 1 : -1;
      $(id).value = Math.max(-1, Math.min(1, Number($(id).value) + sign * 0.1)); sendPalm();
    } else if (e.key === " ") { $(S.running && !S.paused ? "pause" : "play").click(); e.preventDefault(); }
  });
}
// The paper's joystick: a gamepad's left stick moves β; in two-joystick mode the left stick's x
// and the right stick's y are the palm's accelerations.
let padLast = "";
function pollGamepad() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  const pad = pads && Array.from(pads).find((p) => p);
  if (!pad) return;
  const key = pad.axes.map((a) => a.toFixed(2)).join(",");
  if (key === padLast) return;
  padLast = key;
  if (S.joystick) {
    $("ax").value = pad.axes[0] || 0; $("ay").value = -(pad.axes[3] || 0); sendPalm();
  } else {
    setBeta(0.5 + 0.5 * (pad.axes[0] || 0));
  }
}

function frame() {
  pollGamepad();
  drawScene(); drawTimePlot(); drawGauges();
  if (S.running || S.states.length) drawPhase();
  requestAnimationFrame(frame);
}

setupInputs();
connect();
drawPhase();
resolve();
requestAnimationFrame(frame);
