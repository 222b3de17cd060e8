// armplan viewer: plans a bundled scenario or a request, then plays it back in a small 3D view
// (Canvas 2D, perspective projection, painter's algorithm: no libraries, no network beyond
// this server) with the paper's plots beside it. Lengths are millimetres throughout.
'use strict';

const probe = { errors: [], plots: {}, frames: 0, drawn: {} };
window.__armplan = probe;
window.addEventListener('error', (e) => probe.errors.push(String(e.message || e)));
window.addEventListener('unhandledrejection', (e) => probe.errors.push('unhandled rejection: ' + e.reason));
const consoleError = console.error.bind(console);
console.error = (...args) => { probe.errors.push(args.map(String).join(' ')); consoleError(...args); };

const $ = (id) => document.getElementById(id);
const view = {
  plan: null, robot: null, t: 0, playing: false, duration: 0,
  cam: { az: -0.75, el: 0.5, dist: 1800, target: [250, 0, 300] },
};
const robots = {};

// ---------- small vector and quaternion algebra ----------
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.sqrt(dot(a, a));
const unit = (a) => scale(a, 1 / (norm(a) || 1));
const lerp = (a, b, s) => a + (b - a) * s;
const lerp3 = (a, b, s) => [lerp(a[0], b[0], s), lerp(a[1], b[1], s), lerp(a[2], b[2], s)];
function qmul(a, b) { // [x, y, z, w]
  return [
    a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
    a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
    a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
    a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
  ];
}
function qrot(q, v) {
  const u = [q[0], q[1], q[2]];
  const t = scale(cross(u, v), 2);
  return add(add(v, scale(t, q[3])), cross(u, t));
}
function axisAngle(axis, angle) {
  const s = Math.sin(angle / 2);
  return [axis[0] * s, axis[1] * s, axis[2] * s, Math.cos(angle / 2)];
}
const compose = (f, g) => ({ q: qmul(f.q, g.q), p: add(f.p, qrot(f.q, g.p)) });
const apply = (f, v) => add(f.p, qrot(f.q, v));

/** Every frame of `robot` at joint positions `q` (the chain of GET /v1/robots/{id}). */
function forwardKinematics(robot, q) {
  const frames = [{ q: [0, 0, 0, 1], p: [0, 0, 0] }];
  for (const seg of robot.chain) {
    let f = compose(frames[frames.length - 1], { q: seg.origin_quaternion_xyzw, p: seg.origin_mm });
    if (seg.axis) f = compose(f, { q: axisAngle(seg.axis, q[seg.joint]), p: [0, 0, 0] });
    frames.push(f);
  }
  return frames;
}

// ---------- the plan over time ----------
function bracket(times, t) {
  if (!times.length) return [0, 0, 0];
  if (t <= times[0]) return [0, 0, 0];
  const last = times.length - 1;
  if (t >= times[last]) return [last, last, 0];
  let lo = 0, hi = last;
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (times[mid] <= t) lo = mid; else hi = mid; }
  const span = times[hi] - times[lo];
  return [lo, hi, span > 0 ? (t - times[lo]) / span : 0];
}
function jointsAt(plan, t) {
  const pts = plan.joint_trajectory.points;
  const [i, j, s] = bracket(pts.map((p) => p.t_s), t);
  return pts[i].positions_rad.map((a, k) => lerp(a, pts[j].positions_rad[k], s));
}
function obstacleAt(plan, o, t) {
  if (!o.moving || o.centers_mm.length === 1) return o.centers_mm[0];
  const [i, j, s] = bracket(plan.obstacle_times_s, t);
  return lerp3(o.centers_mm[i], o.centers_mm[j], s);
}
function tcpTrack(plan) {
  if (plan.joint_trajectory) {
    const pts = plan.joint_trajectory.points;
    return { times: pts.map((p) => p.t_s), points: pts.map((p) => p.tcp_mm) };
  }
  const times = plan.tcp_times_s || plan.tcp_path_mm.map((_, i) => i);
  return { times, points: plan.tcp_path_mm };
}
function duration(plan) {
  const track = tcpTrack(plan);
  return track.times.length ? track.times[track.times.length - 1] : 0;
}

// ---------- the 3D view ----------
const canvas = $('scene');
const ctx = canvas.getContext('2d');
const BACKGROUND = [251, 251, 253];

function camera() {
  const c = view.cam;
  const eye = add(c.target, scale([Math.cos(c.el) * Math.cos(c.az), Math.cos(c.el) * Math.sin(c.az), Math.sin(c.el)], c.dist));
  const forward = unit(sub(c.target, eye));
  const right = unit(cross(forward, [0, 0, 1]));
  const up = cross(right, forward);
  const focal = 0.9 * canvas.height;
  return (p) => {
    const d = sub(p, eye);
    const z = dot(d, forward);
    if (z < 1) return null;
    const f = focal / z;
    return { x: canvas.width / 2 + dot(d, right) * f, y: canvas.height / 2 - dot(d, up) * f, f, z };
  };
}

function shade(rgb, k) { return `rgb(${rgb.map((c) => Math.round(Math.min(255, c * k))).join(',')})`; }

function render() {
  probe.frames += 1;
  ctx.fillStyle = `rgb(${BACKGROUND.join(',')})`;
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const project = camera();
  const items = [];
  const drawn = { spheres: 0, capsules: 0, cylinders: 0, segments: 0, triangles: 0 };
  // The floor: a 100 mm grid around the base.
  ctx.strokeStyle = '#e1e4ea';
  ctx.lineWidth = 1;
  const extent = 700;
  for (let x = -extent; x <= extent; x += 100) {
    for (const [a, b] of [[[x, -extent, 0], [x, extent, 0]], [[-extent, x, 0], [extent, x, 0]]]) {
      const pa = project(a), pb = project(b);
      if (pa && pb) { ctx.beginPath(); ctx.moveTo(pa.x, pa.y); ctx.lineTo(pb.x, pb.y); ctx.stroke(); }
    }
  }
  const plan = view.plan;
  if (!plan) { probe.drawn = drawn; return; }
  const t = view.t;
  const sphere = (c, r, rgb, alpha) => {
    const p = project(c);
    if (!p) return;
    items.push({ z: p.z, draw: () => {
      const rad = Math.max(1, r * p.f);
      const g = ctx.createRadialGradient(p.x - rad / 3, p.y - rad / 3, rad / 8, p.x, p.y, rad);
      g.addColorStop(0, shade(rgb, 1.25));
      g.addColorStop(1, shade(rgb, 0.7));
      ctx.globalAlpha = alpha;
      ctx.fillStyle = g;
      ctx.beginPath(); ctx.arc(p.x, p.y, rad, 0, 2 * Math.PI); ctx.fill();
      ctx.globalAlpha = 1;
    } });
    drawn.spheres += 1;
  };
  // A capsule (round ends) or, `flat`, a cylinder (its caps cut square in the picture).
  const capsule = (a, b, r, rgb, flat) => {
    const pa = project(a), pb = project(b);
    if (!pa || !pb) return;
    items.push({ z: (pa.z + pb.z) / 2, draw: () => {
      ctx.lineCap = flat ? 'butt' : 'round';
      ctx.strokeStyle = shade(rgb, 0.8);
      ctx.lineWidth = Math.max(2, r * (pa.f + pb.f));
      ctx.beginPath(); ctx.moveTo(pa.x, pa.y); ctx.lineTo(pb.x, pb.y); ctx.stroke();
      ctx.strokeStyle = shade(rgb, 1.2);
      ctx.lineWidth = Math.max(1, r * (pa.f + pb.f) * 0.35);
      ctx.beginPath(); ctx.moveTo(pa.x, pa.y); ctx.lineTo(pb.x, pb.y); ctx.stroke();
    } });
    if (flat) drawn.cylinders += 1; else drawn.capsules += 1;
  };
  // A convex mesh piece: its triangles posed by frame `f`, flat-shaded by their normal.
  const convex = (f, s, rgb) => {
    const world = s.vertices_mm.map((v) => apply(f, v));
    const light = [0.3, -0.4, 0.87];
    for (const [i, j, k] of s.triangles) {
      const [a, b, c] = [world[i], world[j], world[k]];
      const pa = project(a), pb = project(b), pc = project(c);
      if (!pa || !pb || !pc) continue;
      const u = sub(b, a), w = sub(c, a);
      const n = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
      const len = norm(n) || 1;
      const lit = 0.55 + 0.45 * Math.abs((n[0] * light[0] + n[1] * light[1] + n[2] * light[2]) / len);
      items.push({ z: (pa.z + pb.z + pc.z) / 3, draw: () => {
        ctx.fillStyle = shade(rgb, lit);
        ctx.beginPath(); ctx.moveTo(pa.x, pa.y); ctx.lineTo(pb.x, pb.y); ctx.lineTo(pc.x, pc.y);
        ctx.closePath(); ctx.fill();
      } });
      drawn.triangles += 1;
    }
  };
  const polyline = (points, color, width) => {
    for (let i = 1; i < points.length; i++) {
      const pa = project(points[i - 1]), pb = project(points[i]);
      if (!pa || !pb) continue;
      items.push({ z: (pa.z + pb.z) / 2 - 1e-3, draw: () => {
        ctx.strokeStyle = color; ctx.lineWidth = width; ctx.lineCap = 'round';
        ctx.beginPath(); ctx.moveTo(pa.x, pa.y); ctx.lineTo(pb.x, pb.y); ctx.stroke();
      } });
      drawn.segments += 1;
    }
  };
  if (plan.workspace_mm) {
    // The workspace box, as thin edges.
    const [lo, hi] = [plan.workspace_mm.min_mm, plan.workspace_mm.max_mm];
    const corner = (i) => [i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]];
    for (let i = 0; i < 8; i++) {
      for (const bit of [1, 2, 4]) {
        if (!(i & bit)) polyline([corner(i), corner(i | bit)], 'rgba(120,130,150,0.35)', 1);
      }
    }
  }
  for (const o of plan.obstacles) {
    const c = obstacleAt(plan, o, t);
    const rgb = o.moving ? [200, 120, 120] : [150, 155, 165];
    if (o.shape === 'capsule') capsule(c, [c[0] + o.axis_mm[0], c[1] + o.axis_mm[1], c[2] + o.axis_mm[2]], o.radius_mm, rgb);
    else if (o.vertices_mm && o.triangles) convex({ q: [0, 0, 0, 1], p: c }, o, rgb);
    else sphere(c, o.radius_mm, rgb, 0.85);
  }
  polyline(plan.global_path_mm, '#ff7f0e', 2);
  polyline(plan.tcp_path_mm, '#1f77b4', 2.5);
  for (const k of plan.key_nodes_mm) sphere(k, 6, [44, 160, 44], 1);
  const robot = plan.robot && robots[plan.robot];
  if (robot && plan.joint_trajectory) {
    const frames = forwardKinematics(robot, jointsAt(plan, t));
    for (const link of robot.links) {
      const f = frames[link.frame];
      const rgb = link.name === robot.tcp_link ? [230, 150, 40] : [90, 110, 160];
      for (const s of link.shapes) {
        if (s.kind === 'capsule') capsule(apply(f, s.a_mm), apply(f, s.b_mm), s.radius_mm, rgb);
        else if (s.kind === 'cylinder') capsule(apply(f, s.a_mm), apply(f, s.b_mm), s.radius_mm, rgb, true);
        else if (s.kind === 'convex') convex(f, s, rgb);
        else sphere(apply(f, s.center_mm), s.radius_mm, rgb, 1);
      }
    }
  } else {
    // A point agent: its position now.
    const track = tcpTrack(plan);
    const [i, j, s] = bracket(track.times, t);
    if (track.points.length) sphere(lerp3(track.points[i], track.points[j], s), 12, [31, 119, 180], 1);
  }
  items.sort((a, b) => b.z - a.z);
  for (const it of items) it.draw();
  probe.drawn = drawn;
}

/** The camera looks at the middle of everything in the plan, from far enough to see it all. */
function frameView(plan) {
  const pts = [...plan.tcp_path_mm, ...plan.global_path_mm];
  for (const o of plan.obstacles) for (const c of o.centers_mm) pts.push(c);
  if (plan.joint_trajectory) pts.push([0, 0, 0], [0, 0, 700]);
  if (!pts.length) return;
  const lo = [0, 1, 2].map((k) => Math.min(...pts.map((p) => p[k])));
  const hi = [0, 1, 2].map((k) => Math.max(...pts.map((p) => p[k])));
  view.cam.target = lo.map((l, k) => (l + hi[k]) / 2);
  view.cam.dist = Math.max(400, 1.35 * norm(sub(hi, lo)));
}

// ---------- plots ----------
function plot(id, title, xLabel, series, cursor) {
  const c = $(id);
  const g = c.getContext('2d');
  g.fillStyle = '#fff'; g.fillRect(0, 0, c.width, c.height);
  const points = series.reduce((n, s) => n + s.points.length, 0);
  probe.plots[id] = points;
  const m = { l: 60, r: 10, t: 22, b: 26 };
  g.fillStyle = '#1d2330'; g.font = '12px sans-serif';
  g.fillText(points ? title : `${title} — no data`, m.l, 14);
  const all = series.flatMap((s) => s.points).filter((p) => Number.isFinite(p[1]));
  if (!all.length) return;
  let [x0, x1] = [Math.min(...all.map((p) => p[0])), Math.max(...all.map((p) => p[0]))];
  let [y0, y1] = [Math.min(...all.map((p) => p[1])), Math.max(...all.map((p) => p[1]))];
  if (x1 === x0) x1 = x0 + 1;
  if (y1 === y0) { y0 -= 0.5; y1 += 0.5; }
  const pad = (y1 - y0) * 0.05; y0 -= pad; y1 += pad;
  const X = (x) => m.l + (x - x0) / (x1 - x0) * (c.width - m.l - m.r);
  const Y = (y) => c.height - m.b - (y - y0) / (y1 - y0) * (c.height - m.t - m.b);
  g.strokeStyle = '#9aa0ab'; g.lineWidth = 1;
  g.strokeRect(m.l, m.t, c.width - m.l - m.r, c.height - m.t - m.b);
  g.fillStyle = '#555'; g.font = '10px sans-serif';
  // Enough digits to tell the ticks apart however small the range is against the values.
  const digits = (lo, hi) => Math.min(12, Math.max(3, Math.ceil(Math.log10(Math.max(Math.abs(lo), Math.abs(hi)) / (hi - lo))) + 2));
  const [dx, dy] = [digits(x0, x1), digits(y0, y1)];
  for (let k = 0; k <= 4; k++) {
    const y = y0 + (y1 - y0) * k / 4;
    g.fillText(Number(y.toPrecision(dy)).toString(), 2, Y(y) + 3);
    const x = x0 + (x1 - x0) * k / 4;
    g.fillText(Number(x.toPrecision(dx)).toString(), X(x) - 10, c.height - 8);
  }
  g.fillText(xLabel, c.width - m.r - 40, c.height - 8);
  series.forEach((s, i) => {
    g.strokeStyle = s.color; g.lineWidth = 1.6;
    g.beginPath();
    s.points.forEach((p, k) => (k ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1]))));
    g.stroke();
    g.fillStyle = s.color; g.font = '10px sans-serif';
    g.fillText(s.label, m.l + 6 + 110 * i, m.t + 12);
  });
  if (cursor !== undefined && cursor >= x0 && cursor <= x1) {
    g.strokeStyle = 'rgba(0,0,0,0.35)';
    g.beginPath(); g.moveTo(X(cursor), m.t); g.lineTo(X(cursor), c.height - m.b); g.stroke();
  }
}

function drawPlots() {
  const plan = view.plan;
  if (!plan) return;
  const steps = plan.steps;
  const at = (f) => steps.map((s) => [s.t_s, f(s)]);
  plot('plot-weights', 'DWA weights (Fig. 6)', 't (s)', [
    { label: 'α yaw', color: '#1f77b4', points: at((s) => s.alpha) },
    { label: 'β pitch', color: '#ff7f0e', points: at((s) => s.beta) },
    { label: 'γ obstacle', color: '#2ca02c', points: at((s) => s.gamma) },
    { label: 'μ speed', color: '#d62728', points: at((s) => s.mu) },
  ], view.t);
  let speed = at((s) => s.v_mm_s).filter((p) => p[1] !== null);
  if (!speed.length) {
    const track = tcpTrack(plan);
    speed = [];
    for (let i = 1; i < track.points.length; i++) {
      const dt = track.times[i] - track.times[i - 1];
      if (dt > 0) speed.push([(track.times[i] + track.times[i - 1]) / 2, norm(sub(track.points[i], track.points[i - 1])) / dt]);
    }
  }
  plot('plot-speed', 'speed, mm/s (Fig. 10)', 't (s)', [{ label: 'TCP speed', color: '#1f77b4', points: speed }], view.t);
  const clear = [{ label: 'TCP', color: '#1f77b4', points: steps.filter((s) => s.clearance_mm !== null).map((s) => [s.t_s, s.clearance_mm]) }];
  if (plan.joint_trajectory) {
    clear.push({ label: 'whole arm', color: '#d62728', points: plan.joint_trajectory.points.filter((p) => p.clearance_mm !== null).map((p) => [p.t_s, p.clearance_mm]) });
  }
  plot('plot-clearance', 'clearance, mm', 't (s)', clear, view.t);
  plot('plot-energy', 'SDS energy per iteration (Fig. 8)', 'iteration', [
    { label: 'E = Q + P', color: '#9467bd', points: plan.energy.map((e, i) => [i, e]) },
  ]);
}

// ---------- playback ----------
function setTime(t) {
  view.t = Math.max(0, Math.min(view.duration, t));
  $('time').value = view.duration > 0 ? Math.round(1000 * view.t / view.duration) : 0;
  $('clock').textContent = `t = ${view.t.toFixed(2)} s / ${view.duration.toFixed(2)} s`;
  render();
  drawPlots();
}
let last = null;
function tick() {
  const now = performance.now();
  if (view.playing && last !== null) {
    const next = view.t + (now - last) / 1000 * Number($('rate').value);
    if (next >= view.duration) { view.playing = false; $('play').textContent = 'Play'; }
    setTime(next);
  }
  last = now;
  setTimeout(tick, 30);
}
$('play').addEventListener('click', () => {
  if (!view.plan) return;
  if (view.t >= view.duration) setTime(0);
  view.playing = !view.playing;
  $('play').textContent = view.playing ? 'Pause' : 'Play';
});
$('time').addEventListener('input', (e) => setTime(view.duration * Number(e.target.value) / 1000));

// Orbit and zoom.
let drag = null;
canvas.addEventListener('mousedown', (e) => { drag = { x: e.clientX, y: e.clientY }; });
window.addEventListener('mouseup', () => { drag = null; });
window.addEventListener('mousemove', (e) => {
  if (!drag) return;
  view.cam.az -= (e.clientX - drag.x) * 0.008;
  view.cam.el = Math.max(-1.45, Math.min(1.45, view.cam.el + (e.clientY - drag.y) * 0.008));
  drag = { x: e.clientX, y: e.clientY };
  render();
});
canvas.addEventListener('wheel', (e) => {
  e.preventDefault();
  view.cam.dist = Math.max(100, view.cam.dist * Math.exp(e.deltaY * 0.001));
  render();
}, { passive: false });

// ---------- talking to the server ----------
function showMessage(text, kind) {
  const m = $('message');
  m.textContent = text;
  m.className = kind;
}
async function call(url, options) {
  const response = await fetch(url, options);
  const type = response.headers.get('content-type') || '';
  const body = type.includes('json') ? await response.json() : await response.text();
  if (!response.ok) {
    const p = typeof body === 'object' ? body : { code: String(response.status), detail: String(body) };
    const where = p.pointer ? ` (at ${p.pointer})` : '';
    const reason = p.reason ? ` [${p.reason}]` : '';
    throw new Error(`${p.code}${reason}: ${p.detail}${where}`);
  }
  return body;
}
async function show(plan) {
  if (plan.robot && !robots[plan.robot]) robots[plan.robot] = await call(`/v1/robots/${encodeURIComponent(plan.robot)}`);
  view.plan = plan;
  view.duration = duration(plan);
  frameView(plan);
  const m = plan.metrics;
  $('summary').textContent = [
    `${plan.scenario} · ${plan.planner} (seed ${plan.seed}) — ${plan.plan_id}`,
    `path ${m.path_length_mm.toFixed(1)} mm, ${m.iterations} iterations, planned in ${m.plan_time_ms.toFixed(1)} ms`,
    (m.min_clearance_mm !== null ? `TCP clearance ${m.min_clearance_mm.toFixed(1)} mm` : 'no obstacles') + (m.min_arm_clearance_mm !== null ? `, arm ${m.min_arm_clearance_mm.toFixed(1)} mm (${m.min_arm_clearance_link})` : ''),
    m.duration_s !== null ? `duration ${m.duration_s.toFixed(2)} s` + (plan.arm_replanned ? ', re-planned with the links' : '') : '',
  ].join('\n');
  const csv = $('csv');
  csv.hidden = !plan.joint_trajectory;
  csv.href = `/v1/plans/${plan.plan_id}/trajectory.csv`;
  showMessage('planned', 'ok');
  setTime(0);
}
async function planScenario() {
  const name = $('scenario').value;
  const planner = $('planner').value;
  showMessage(`planning ${name}…`, '');
  try {
    const plan = await call(`/v1/scenarios/${encodeURIComponent(name)}/plan`, {
      method: 'POST', headers: { 'content-type': 'application/json' },
      body: JSON.stringify(planner ? { planner } : {}),
    });
    await show(plan);
  } catch (e) { showMessage(String(e.message || e), 'error'); }
}
// A request in the form is armplan's (POST /v1/plans) or MoveIt's: `planning_scene` and
// `motion_plan_request` (POST /v1/moveit/plan; a top-level `robot` names the robot served).
async function planRequest() {
  showMessage('planning the request…', '');
  try {
    let parsed = null;
    try { parsed = JSON.parse($('request').value); } catch (_) { /* the server names the error */ }
    if (parsed && typeof parsed === 'object' && ('planning_scene' in parsed || 'motion_plan_request' in parsed)) {
      const { robot, ...moveit } = parsed;
      const query = robot ? `?robot=${encodeURIComponent(robot)}` : '';
      const answer = await call(`/v1/moveit/plan${query}`, {
        method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(moveit),
      });
      await show(answer.plan);
      const code = answer.motion_plan_response.error_code.val;
      const warnings = answer.warnings || [];
      showMessage([`MoveIt error_code ${code}`, ...warnings].join('\n'), 'ok');
      return;
    }
    const plan = await call('/v1/plans', {
      method: 'POST', headers: { 'content-type': 'application/json' }, body: $('request').value,
    });
    await show(plan);
  } catch (e) { showMessage(String(e.message || e), 'error'); }
}
// ---------- a live online session ----------
// Where a request's moving obstacle is at `t` (the service's motion kinds), for the hidden
// obstacles of a live session.
function motionAt(o, t) {
  const c = o.center_mm, m = o.motion;
  if (!m) return c;
  if (m.kind === 'velocity') return add(c, scale(m.velocity_mm_s, t));
  if (m.kind === 'waypoints') {
    const times = [0, ...m.times_s], points = [c, ...m.points_mm];
    const [i, j, s] = bracket(times, t);
    return lerp3(points[i], points[j], s);
  }
  // Shuttle: from `from` to `to` and back at `speed_mm_s`.
  let from = c, to = m.to_mm, phase = 0;
  if (!to) { from = sub(c, scale(unit(m.axis), m.amplitude_mm)); to = add(c, scale(unit(m.axis), m.amplitude_mm)); phase = m.amplitude_mm; }
  const len = norm(sub(to, from));
  if (!(len > 0)) return from;
  const d = ((phase + m.speed_mm_s * t) % (2 * len) + 2 * len) % (2 * len);
  return lerp3(from, to, (d <= len ? d : 2 * len - d) / len);
}
const live = { socket: null };
async function runSession() {
  if (live.socket) { live.socket.close(); live.socket = null; }
  let request;
  try { request = JSON.parse($('request').value); } catch (e) { showMessage(`the request is not JSON: ${e.message}`, 'error'); return; }
  const hidden = (request.obstacles || []).filter((o) => o.motion);
  const known = (request.obstacles || []).filter((o) => !o.motion);
  const body = { ...request, obstacles: known };
  delete body.seed; delete body.time_budget_ms; delete body.sample_period_s;
  showMessage('starting a session…', '');
  let created;
  try {
    created = await call('/v1/sessions', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) });
  } catch (e) { showMessage(String(e.message || e), 'error'); return; }
  const robotId = created.robot;
  if (!robots[robotId]) robots[robotId] = await call(`/v1/robots/${encodeURIComponent(robotId)}`);
  const plan = {
    scenario: 'live session', planner: created.planner, robot: robotId, live: true,
    tcp_path_mm: [created.tcp_mm], global_path_mm: created.global_path_mm, key_nodes_mm: created.key_nodes_mm,
    obstacles: [
      ...known.map((o) => ({ radius_mm: o.radius_mm, moving: false, centers_mm: [o.center_mm] })),
      ...hidden.map((o) => ({ radius_mm: o.radius_mm, moving: true, centers_mm: [o.center_mm] })),
    ],
    obstacle_times_s: [0],
    joint_trajectory: { joint_names: created.joint_names, points: [{ t_s: 0, positions_rad: created.joints_rad, tcp_mm: created.tcp_mm, clearance_mm: null }] },
    steps: [], energy: [], holds: 0, status: 'moving',
  };
  view.plan = plan;
  view.duration = 0;
  frameView(plan);
  // Steps over the session's WebSocket (`?live_transport=http`: one POST per step instead —
  // the browser test's headless Chromium keeps virtual time for fetches only).
  const overHttp = new URLSearchParams(location.search).get('live_transport') === 'http';
  let step;
  if (overHttp) {
    step = async (body) => {
      const r = await fetch(`/v1/sessions/${created.session_id}/step`, { method: 'POST', headers: { 'content-type': 'application/json' }, body });
      return r.json();
    };
  } else {
    const socket = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/v1/sessions/${created.session_id}/ws`);
    live.socket = socket;
    await new Promise((resolve, reject) => { socket.onopen = resolve; socket.onerror = () => reject(new Error('the session socket failed')); });
    let pending = null;
    socket.onmessage = (e) => { if (pending) { const p = pending; pending = null; p(JSON.parse(e.data)); } };
    step = (body) => new Promise((resolve) => { pending = resolve; socket.send(body); });
  }
  const session = live.socket;
  showMessage(`session ${created.session_id}: running`, 'ok');
  let t = 0;
  try {
    for (;;) {
      if (live.socket !== session) return plan; // another run started
      const obstacles = hidden.map((o, k) => ({ id: `hidden-${k}`, center_mm: motionAt(o, t), radius_mm: o.radius_mm }));
      const reply = await step(JSON.stringify({ t_s: t, obstacles }));
      if (reply.code) { showMessage(`${reply.code}: ${reply.detail}`, 'error'); break; }
      const pts = plan.joint_trajectory.points;
      pts.push({ t_s: reply.t_s, positions_rad: reply.joints_rad, tcp_mm: reply.tcp_mm, clearance_mm: reply.clearance_mm });
      plan.tcp_path_mm.push(reply.tcp_mm);
      plan.obstacle_times_s.push(reply.t_s);
      hidden.forEach((o, k) => plan.obstacles[known.length + k].centers_mm.push(motionAt(o, reply.t_s)));
      if (reply.weights) plan.steps.push({ t_s: t, ...reply.weights, v_mm_s: null, clearance_mm: reply.clearance_mm });
      if (reply.status === 'holding' && plan.status !== 'holding') plan.holds += 1;
      plan.status = reply.status;
      view.duration = reply.t_s;
      setTime(reply.t_s);
      $('summary').textContent = [
        `live session ${created.session_id} · ${created.planner} · ${hidden.length} hidden obstacles`,
        `t = ${reply.t_s.toFixed(2)} s: ${reply.status}${reply.reason ? ` — ${reply.reason}` : ''}`,
        `holds ${plan.holds}, whole-arm clearance ${reply.clearance_mm === null ? '∞' : reply.clearance_mm.toFixed(1) + ' mm'}, step ${reply.compute_us.toFixed(0)} µs`,
      ].join('\n');
      showMessage(reply.status === 'holding' ? `holding: ${reply.reason || ''}` : `session: ${reply.status}`, reply.status === 'holding' ? 'error' : 'ok');
      const done = (reply.status === 'arrived' && reply.velocities_rad_s.every((v) => v === 0)) || reply.status === 'stopped' || t > 60;
      if (done) break;
      t = reply.t_s;
      await sleep(20);
    }
  } catch (e) {
    showMessage(String(e.message || e), 'error');
  }
  if (session) session.close();
  if (live.socket === session) live.socket = null;
  return plan;
}
$('run-session').addEventListener('click', runSession);

$('plan-scenario').addEventListener('click', planScenario);
$('plan-request').addEventListener('click', planRequest);

const EXAMPLE = {
  start: { tcp_mm: [110, -155, 230] },
  goal_mm: [405, 185, 325],
  obstacles: [
    { center_mm: [435, 42, 375], radius_mm: 30 },
    { center_mm: [475, 175, 350], radius_mm: 30 },
    { center_mm: [530, -135, 295], radius_mm: 30, motion: { kind: 'shuttle', to_mm: [180, -135, 295], speed_mm_s: 160 } },
  ],
  planner: 'sds-fcdwa',
};

async function init() {
  $('request').value = JSON.stringify(EXAMPLE, null, 2);
  const list = await call('/v1/scenarios');
  for (const s of list) {
    const o = document.createElement('option');
    o.value = s.name;
    o.textContent = `${s.name}${s.arm ? ' (arm)' : ''}`;
    $('scenario').appendChild(o);
  }
  $('scenario').value = 'arm-paper';
  render();
  tick();
}

// ---------- self-test (?selftest=1), for the browser test ----------
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
function nonBackgroundPixels() {
  const data = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
  let n = 0;
  for (let i = 0; i < data.length; i += 4) {
    if (Math.abs(data[i] - BACKGROUND[0]) + Math.abs(data[i + 1] - BACKGROUND[1]) + Math.abs(data[i + 2] - BACKGROUND[2]) > 30) n++;
  }
  return n;
}
async function selftest() {
  const out = { ok: false };
  try {
    // Through the form, as a user would.
    $('scenario').value = 'arm-paper';
    $('plan-scenario').click();
    for (let i = 0; i < 600 && !(view.plan && view.plan.scenario === 'arm-paper'); i++) await sleep(50);
    out.planned = view.plan !== null && view.plan.scenario === 'arm-paper';
    out.message_after_plan = $('message').textContent;
    $('rate').value = '16';
    $('play').click();
    for (let i = 0; i < 400 && view.t < Math.min(view.duration, 8); i++) await sleep(50);
    out.played_to_s = view.t;
    if (view.playing) $('play').click();
    out.canvas_pixels = nonBackgroundPixels();
    out.drawn = probe.drawn;
    out.plots = { ...probe.plots };
    // A cell of boxes and a cylinder (the bundled `arm-cell`): its shapes drawn as triangles.
    $('scenario').value = 'arm-cell';
    $('plan-scenario').click();
    for (let i = 0; i < 600 && !(view.plan && view.plan.scenario === 'arm-cell'); i++) await sleep(50);
    const cell = view.plan !== null && view.plan.scenario === 'arm-cell';
    if (cell) render();
    out.cell = { planned: cell, shapes: cell ? view.plan.obstacles.map((o) => o.shape) : [], drawn: { ...probe.drawn } };
    // A MoveIt request through the same form: a box and a cylinder primitive and a mesh, a
    // joint goal; the cell drawn as armplan checks it.
    $('request').value = JSON.stringify({
      planning_scene: { world: { collision_objects: [
        { id: 'crate', primitives: [{ type: 1, dimensions: [0.12, 0.12, 0.12] }], primitive_poses: [{ position: { x: 0.3, y: 0.0, z: 0.3 } }] },
        { id: 'post', primitives: [{ type: 3, dimensions: [0.4, 0.03] }], primitive_poses: [{ position: { x: -0.3, y: 0.3, z: 0.2 } }] },
        { id: 'wedge', pose: { position: { x: -0.2, y: -0.3, z: 0.5 } },
          meshes: [{ vertices: [{ x: 0, y: 0, z: 0 }, { x: 0.1, y: 0, z: 0 }, { x: 0, y: 0.1, z: 0 }, { x: 0, y: 0, z: 0.1 }],
            triangles: [{ vertex_indices: [0, 2, 1] }, { vertex_indices: [0, 1, 3] }, { vertex_indices: [0, 3, 2] }, { vertex_indices: [1, 2, 3] }] }],
          mesh_poses: [{ position: { x: 0, y: 0, z: 0 } }] },
      ] } },
      motion_plan_request: {
        start_state: { joint_state: { name: ['J1', 'J2', 'J3', 'J4', 'J5', 'J6'], position: [0, 0, 0, 0, 0, 0] } },
        goal_constraints: [{ joint_constraints: [1.0, 0.3, 0.2, 0.5, -0.4, 0.8].map((q, j) => ({ joint_name: `J${j + 1}`, position: q })) }],
      },
    });
    view.plan = null;
    showMessage('', 'ok');
    $('plan-request').click();
    for (let i = 0; i < 600 && !(view.plan && view.plan.joint_trajectory) && $('message').className !== 'error'; i++) await sleep(50);
    const moveit = view.plan !== null && Boolean(view.plan.joint_trajectory);
    if (moveit) render();
    out.moveit = {
      planned: moveit,
      message: $('message').textContent,
      shapes: moveit ? view.plan.obstacles.map((o) => o.shape) : [],
      drawn: { ...probe.drawn },
    };
    // A failing request: the goal inside a sphere.
    const failing = { ...EXAMPLE, planner: 'sds', obstacles: [{ center_mm: [405, 185, 325], radius_mm: 30 }] };
    $('request').value = JSON.stringify(failing);
    $('plan-request').click();
    for (let i = 0; i < 600 && $('message').className !== 'error'; i++) await sleep(50);
    out.failure_message = $('message').textContent;
    out.failure_shown = $('message').className === 'error';
    // A live session: a hand crossing the sweep, hidden from the session.
    $('request').value = JSON.stringify({
      start: { tcp_mm: [380, -250, 260] }, goal_mm: [380, 250, 260],
      obstacles: [{ center_mm: [720, 0, 280], radius_mm: 50, motion: { kind: 'waypoints', times_s: [0.6, 1.2, 1.5, 2.1], points_mm: [[720, 0, 280], [360, 0, 280], [360, 0, 280], [720, 0, 280]] } }],
    });
    const session = await runSession();
    out.live = {
      status: session ? session.status : null,
      commands: session ? session.joint_trajectory.points.length : 0,
      holds: session ? session.holds : 0,
      drawn: { ...probe.drawn },
    };
    // Mesh robots (`?selftest=1&mesh_robot=ID[,ID...]`): each plans a sideways move from its
    // home joints and is drawn from its convex pieces, whatever its joint count.
    const meshRobots = (new URLSearchParams(location.search).get('mesh_robot') || '').split(',').filter(Boolean);
    out.mesh_robots = {};
    for (const meshRobot of meshRobots) {
      const robot = await call(`/v1/robots/${encodeURIComponent(meshRobot)}`);
      const tcpFrame = robot.links.find((l) => l.name === robot.tcp_link).frame;
      const home = forwardKinematics(robot, robot.home_rad)[tcpFrame].p;
      const request = {
        robot: meshRobot, planner: 'sds', start: { joints_rad: robot.home_rad },
        goal_mm: [home[0], home[1] + 200, home[2] - 100],
        obstacles: [{ center_mm: [home[0] + 150, home[1] + 100, home[2] - 50], radius_mm: 30 }],
      };
      $('request').value = JSON.stringify(request);
      view.plan = null;
      showMessage('', 'ok');
      $('plan-request').click();
      for (let i = 0; i < 600 && !(view.plan && view.plan.robot === meshRobot) && $('message').className !== 'error'; i++) await sleep(50);
      const planned = view.plan !== null && view.plan.robot === meshRobot;
      if (planned) {
        view.t = view.duration / 2;
        render();
      }
      out.mesh_robots[meshRobot] = {
        planned,
        message: planned ? null : $('message').textContent,
        joints: planned ? view.plan.joint_trajectory.points[0].positions_rad.length : 0,
        drawn: { ...probe.drawn },
      };
    }
    out.mesh_robot = out.mesh_robots[meshRobots[0]] || null;
    out.ok = true;
  } catch (e) {
    out.exception = String(e && e.stack || e);
  }
  out.errors = probe.errors;
  const pre = $('selftest-result');
  pre.textContent = JSON.stringify(out);
  document.title = 'selftest done';
}

init().then(() => {
  if (new URLSearchParams(location.search).has('selftest')) return selftest();
  return undefined;
}).catch((e) => { probe.errors.push(String(e)); showMessage(String(e), 'error'); });
