// The handeyed console: plain JavaScript over the console's HTTP/WebSocket API (docs/console.md).
"use strict";

const $ = (id) => document.getElementById(id);
const el = (tag, attrs = {}, ...children) => {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v; else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c instanceof Node ? c : String(c));
  return node;
};
const deg = (rad) => (rad * 180 / Math.PI);

// --- the API -------------------------------------------------------------------------------
const params = new URLSearchParams(location.search);
if (params.get("token")) sessionStorage.setItem("handeyed-token", params.get("token"));
let token = sessionStorage.getItem("handeyed-token") || "";

class ApiError extends Error {}

// A request the daemon has not answered after timeoutS seconds fails (a page never hangs on one).
async function api(path, body, timeoutS = 120) {
  const init = { headers: {} };
  if (token) init.headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) {
    init.method = "POST";
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const abort = new AbortController();
  init.signal = abort.signal;
  const timer = setTimeout(() => abort.abort(), timeoutS * 1000);
  let response;
  try {
    response = await fetch(path, init);
  } catch (err) {
    if (err.name === "AbortError") throw new ApiError(`${path}: the daemon did not answer in ${timeoutS} s`);
    throw new ApiError(`the daemon does not answer (${err.message}): is handeyed running?`);
  } finally {
    clearTimeout(timer);
  }
  if (response.status === 401) showLogin();
  const type = response.headers.get("Content-Type") || "";
  const data = type.includes("json") ? await response.json() : await response.blob();
  if (!response.ok) throw new ApiError(data.error || `${path}: HTTP ${response.status}`);
  return data;
}
const control = (verb, body = {}, timeoutS = 120) => api(`/api/control/${verb}`, body, timeoutS);
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

function showError(err) {
  const box = $("error");
  box.textContent = err ? (err.message || String(err)) : "";
  box.hidden = !err;
}
// Run an action from a click: its failure is shown in words, never lost.
const act = (fn) => async (event) => {
  if (event) event.preventDefault();
  try { showError(null); await fn(event); } catch (err) { showError(err); }
};

function showLogin() {
  $("login").hidden = false;
}
$("login").addEventListener("submit", act(async () => {
  token = $("token").value;
  sessionStorage.setItem("handeyed-token", token);
  $("login").hidden = true;
  await start();
}));

// --- pages ---------------------------------------------------------------------------------
const pages = ["live", "calibrate", "profiles", "trims", "status"];
function showPage() {
  const name = pages.includes(location.hash.slice(1)) ? location.hash.slice(1) : "live";
  for (const p of pages) $(`page-${p}`).hidden = p !== name;
  for (const a of document.querySelectorAll("nav a")) a.classList.toggle("active", a.dataset.page === name);
  if (name === "profiles") loadProfiles().catch(showError);
  if (name === "trims") buildTrims();
  return name;
}
window.addEventListener("hashchange", showPage);

// --- the stream ----------------------------------------------------------------------------
const state = {
  hello: null, sample: null, status: null, link: "connecting", still: 0,
  recent: [], latencies: [], messages: 0, drops: 0,
};
window.handeyedConsole = state;  // read by the tests and `handeyed bench console`
let socket = null;

function connect() {
  if (socket) { socket.onclose = null; socket.close(); }
  const rate = params.get("rate_hz") || 30;
  const url = new URL(`/api/stream?rate_hz=${rate}`, location.href);
  url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
  if (token) url.searchParams.set("token", token);
  socket = new WebSocket(url);
  socket.onmessage = (event) => onMessage(JSON.parse(event.data));
  socket.onclose = (event) => {
    socket = null;
    setLink(event.code === 1001 ? "closed" : "disconnected");
    setTimeout(start, 1000);
  };
}

// Open the stream once the API answers (with the token, if one is needed).
async function start() {
  if (socket) return;
  if (await refreshStatus()) connect(); else setTimeout(start, 1000);
}

function onMessage(msg) {
  if (msg.type === "hello") {
    state.hello = msg; setLink(msg.link); buildBars();
    if (!$("page-trims").hidden) buildTrims();
    return;
  }
  if (msg.type === "link") { setLink(msg.state); return; }
  if (msg.type === "glove" && state.hello) { Object.assign(state.hello, msg); buildBars(); return; }
  if (msg.type === "calibration") { onCalibration(msg); return; }
  if (msg.type === "error") { showError(new Error(msg.error)); return; }
  if (msg.type !== "sample") return;
  state.messages += 1;
  state.drops = msg.dropped;
  state.latencies.push(performance.timeOrigin + performance.now() - msg.t_ns / 1e6);
  if (state.latencies.length > 5000) state.latencies.shift();
  state.sample = msg;
  state.recent.push(msg.counts);
  if (state.recent.length > 15) state.recent.shift();
  state.still = stillness(state.recent);
}

function setLink(link) {
  state.link = link;
  const pill = $("link");
  pill.textContent = link;
  pill.className = `pill ${link}`;
}

// 1 when the glove is still (every sensor within a couple of counts over the last samples).
function stillness(rows) {
  if (rows.length < 5) return 0;
  let worst = 0;
  for (let j = 0; j < rows[0].length; j++) {
    let sum = 0, sq = 0;
    for (const r of rows) { sum += r[j]; sq += r[j] * r[j]; }
    const mean = sum / rows.length;
    worst = Math.max(worst, Math.sqrt(Math.max(0, sq / rows.length - mean * mean)));
  }
  const scale = (state.status && state.status.glove && state.status.glove.bits === 12) ? 16 : 1;
  return Math.max(0, Math.min(1, 1 - worst / (3 * scale)));
}

// --- live: the skeleton --------------------------------------------------------------------
const view = { yaw: 0.35, pitch: -0.45, dragging: null };
const canvas = $("skeleton");
canvas.addEventListener("pointerdown", (e) => { view.dragging = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener("pointerup", () => { view.dragging = null; });
canvas.addEventListener("pointermove", (e) => {
  if (!view.dragging) return;
  view.yaw += (e.clientX - view.dragging[0]) * 0.01;
  view.pitch += (e.clientY - view.dragging[1]) * 0.01;
  view.dragging = [e.clientX, e.clientY];
});

// Points are the daemon's forward kinematics (mm, hand frame: +y to the fingertips, +z dorsal).
function project([x, y, z]) {
  const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
  const x1 = cy * x + sy * z, z1 = -sy * x + cy * z;
  const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1;
  const s = canvas.height / 300;
  return [canvas.width / 2 + x1 * s, canvas.height * 0.78 - y2 * s, z2];
}

function drawSkeleton() {
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const { hello, sample } = state;
  if (!hello || !sample) {
    ctx.fillStyle = "#667085";
    ctx.fillText("waiting for the glove…", 20, 30);
    return;
  }
  const p = sample.points.map(project);
  const bones = hello.bones.slice().sort((a, b) => (p[a[0]][2] + p[a[1]][2]) - (p[b[0]][2] + p[b[1]][2]));
  ctx.lineCap = "round";
  for (const [a, b] of bones) {
    ctx.strokeStyle = "#7891b8";
    ctx.lineWidth = 9;
    ctx.beginPath(); ctx.moveTo(p[a][0], p[a][1]); ctx.lineTo(p[b][0], p[b][1]); ctx.stroke();
  }
  ctx.fillStyle = "#1d2430";
  for (const q of p) { ctx.beginPath(); ctx.arc(q[0], q[1], 3.5, 0, 2 * Math.PI); ctx.fill(); }
}

function buildBars() {
  const bars = $("bars");
  bars.replaceChildren(...state.hello.sensors.map((name, i) =>
    el("div", { class: "bar", title: name }, el("span", {}, name),
      el("span", { class: "track" }, el("i", { id: `bar-${i}` })), el("b", { id: `count-${i}` }, ""))));
}

function drawBars() {
  if (!state.sample || !state.hello) return;
  const full = (state.status && state.status.glove && state.status.glove.bits === 12) ? 4095 : 255;
  state.sample.counts.forEach((c, i) => {
    const bar = $(`bar-${i}`);
    if (bar) { bar.style.width = `${(100 * c / full).toFixed(1)}%`; $(`count-${i}`).textContent = c; }
  });
}

function frame() {
  drawSkeleton();
  drawBars();
  $("drops").textContent = state.drops;
  $("cal-still").value = state.still;
  drawAnimation();
  updateTrimAngles();
  requestAnimationFrame(frame);
}

// --- status --------------------------------------------------------------------------------
async function refreshStatus() {
  try {
    state.status = await api("/api/status");
  } catch (err) {
    showError(err);
    return false;
  }
  if (!$("error").hidden && $("error").textContent.includes("token")) showError(null);
  const s = state.status;
  setLink(s.link);
  $("waiting").hidden = !s.waiting_for_glove;
  $("waiting").textContent = s.waiting_for_glove ? `waiting for the glove on ${s.waiting_for_glove}` : "";
  if (!$("page-trims").hidden && !trims.built) buildTrims();
  $("rate").textContent = s.rate_hz.toFixed(1);
  if (!s.glove) return true;  // the glove has not answered: nothing else to show yet
  $("gaps").textContent = s.dropped;
  $("profile").textContent = s.calibration ? `${s.calibration.name} (${s.calibration.id})` : "none";
  $("status").replaceChildren(statusList(s));
  $("camera-card").hidden = !s.calibration_mode;
  showSession(s.calibration_mode);
  return true;
}

function statusList(value) {
  const dl = el("dl", { class: "status" });
  for (const [k, v] of Object.entries(value)) {
    const dd = el("dd");
    if (v && typeof v === "object" && !Array.isArray(v)) dd.append(statusList(v));
    else dd.textContent = Array.isArray(v) ? v.join(", ") : (v === null ? "–" : String(v));
    dl.append(el("dt", {}, k), dd);
  }
  return dl;
}

// --- the camera ----------------------------------------------------------------------------
let cameraBusy = false;
async function refreshCamera() {
  const page = location.hash.slice(1) || "live";
  if (cameraBusy || !state.status || !state.status.calibration_mode) return;
  if (page !== "live" && !(page === "calibrate" && calibration.active)) return;
  cameraBusy = true;
  try {
    const shot = await api("/api/camera");
    const src = `data:image/jpeg;base64,${shot.jpeg}`;
    $("camera").src = src;
    $("cal-camera").src = src;
    const text = `${shot.view.replace("_", " ")} view: ${shot.found.length}/${shot.expected.length} markers found` +
      (shot.missing.length ? `; missing: ${shot.missing.join(", ")}` : "") +
      `; ${Object.keys(shot.angles).length} joints measured` + (shot.error ? `; ${shot.error}` : "");
    $("camera-check").textContent = text;
    $("cal-markers").textContent = text;
  } catch (err) {
    $("camera-check").textContent = err.message;
    $("cal-markers").textContent = err.message;
  } finally {
    cameraBusy = false;
  }
}

// --- calibrate -----------------------------------------------------------------------------
const calibration = { active: false, running: false, skipped: new Set(), lastPose: null, mode: null };
// The video session: the animation shown (frames decoded), when it started playing (null: its
// first posture, held), the next segment's animation loading, the segments' results in order.
const video = { anim: null, t0: null, next: null, history: [], lastLabels: {} };
window.handeyedVideo = video;  // read by the tests
// Seconds to read the next segment's words before its animation starts.
const READY_S = 2;

// The open session's kind, else the one chosen for the next.
function calKind() {
  const mode = calibration.mode;
  if (mode && mode.state !== "idle" && mode.mode) return mode.mode;
  return $("cal-stills").checked ? "stills" : "video";
}
for (const id of ["cal-video", "cal-stills"]) $(id).addEventListener("change", () => showSession(calibration.mode));

function showSession(mode) {
  calibration.mode = mode || calibration.mode;
  $("page-calibrate").dataset.mode = calKind();
  if (!mode) return;
  const open = mode.state !== "idle";
  $("cal-cancel").hidden = !open;
  $("cal-step").hidden = !open;
  $("cal-progress").hidden = !open;
  $("cal-start-button").disabled = open;
  for (const id of ["cal-video", "cal-stills"]) $(id).disabled = open;
  $("cal-fit-card").hidden = !open && !mode.last_fit;
  if (open && mode.mode === "video") showVideoProgress(mode);
  else if (open) {
    $("cal-progress").max = mode.total;
    $("cal-progress").value = mode.captured.length;
    $("cal-state").textContent = `${mode.subject}: ${mode.captured.length} of ${mode.total} poses captured` +
      (calibration.skipped.size ? `, ${calibration.skipped.size} skipped` : "") + ` (${mode.state})`;
  }
  calibration.active = open;
}

// --- calibrate: the video session ------------------------------------------------------------
function segmentCount(mode) {
  const played = mode.played.length, total = played + mode.remaining.length;
  return { played, total, current: Math.min(total, played + 1) };
}

function showVideoProgress(mode) {
  const { played, total } = segmentCount(mode);
  $("cal-progress").max = Math.max(1, total);
  $("cal-progress").value = played;
  $("cal-state").textContent = `${mode.subject}: ${played} of ${total} segments recorded, ` +
    `${mode.used_s.toFixed(1)} of ${mode.budget_s.toFixed(0)} s used (${mode.state})`;
  $("cal-budget").textContent = mode.budget_s.toFixed(0);
  $("cal-budget-bar").max = mode.budget_s;
  if (video.t0 === null) showUsed(mode.used_s);
  showLabels(mode.labels);
  if (video.t0 === null) {
    showSegment(mode.next_segment, mode);
    preload(mode.next_segment);
  }
}

// The animation of the segment to play next, loading once (its first posture is shown as soon
// as it is in, while the person reads the words).
function preload(segment) {
  if (!segment) return null;
  const key = `${segment.name} ${segment.duration_s}`;
  if (video.next && video.next.key === key) return video.next.promise;
  const promise = loadAnimation(segment);
  const next = { key, promise };
  video.next = next;
  promise.then((anim) => { if (video.next === next && video.t0 === null) video.anim = anim; })
    .catch((err) => { if (video.next === next) video.next = null; showError(err); });
  return promise;
}

function showUsed(seconds) {
  $("cal-used").textContent = seconds.toFixed(1);
  $("cal-budget-bar").value = Math.min(seconds, $("cal-budget-bar").max);
}

// The segment to follow: its words, why it is played again, where it is in the session.
function showSegment(segment, mode) {
  $("cal-seg-name").textContent = segment ? `${segment.name} · ${segment.view.replace("_", " ")} view` : "";
  $("cal-seg-words").textContent = segment ? segment.prompt : "every segment is recorded";
  $("cal-why").hidden = !(segment && segment.why);
  $("cal-why").textContent = segment && segment.why ? `Again: ${segment.why}.` : "";
  const { current, total } = segmentCount(mode);
  $("cal-seg-count").textContent = segment ? `segment ${current} of ${total} (${segment.duration_s.toFixed(1)} s)` : "";
  $("cal-record").disabled = !segment;
}

// Per joint: the labels collected so far and the range they cover (the guidance's coverage),
// and how many the last segment added.
function showLabels(labels = {}) {
  labels = labels || {};
  const joints = Object.keys(labels || {});
  $("cal-labels-card").hidden = joints.length === 0 && video.history.length === 0;
  const order = state.hello ? state.hello.joints : joints;
  const rows = order.filter((j) => labels[j]).map((j) => {
    const c = labels[j], added = video.lastLabels[j] || 0;
    return el("tr", { "data-joint": j }, el("td", {}, j), el("td", {}, c.count),
      el("td", {}, c.count ? `${c.low_deg.toFixed(0)}° to ${c.high_deg.toFixed(0)}° (${c.range_deg.toFixed(0)}°)` : "–"),
      el("td", {}, added ? `+${added}` : ""));
  });
  $("cal-labels").replaceChildren(el("tr", {}, ...["joint", "labels", "range covered", "last segment"].map((h) => el("th", {}, h))), ...rows);
  const total = joints.reduce((n, j) => n + labels[j].count, 0);
  $("cal-labels-summary").textContent = `${joints.length} joints, ${total} labels`;
}

async function loadAnimation(segment) {
  const data = await api(`/api/animation/${encodeURIComponent(segment.name)}`);
  const frames = await Promise.all(data.frames.map(async (b64) => {
    const img = new Image();
    img.src = `data:image/jpeg;base64,${b64}`;
    await img.decode();
    return img;
  }));
  return { ...data, frames };
}

function drawAnimation() {
  const anim = video.anim, canvas = $("cal-anim");
  if ($("page-calibrate").hidden) return;
  if (!anim) {  // the next segment's is loading: not the last one's end
    const ctx = canvas.getContext("2d");
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    if (video.next) { ctx.fillStyle = "#667085"; ctx.fillText("loading the animation…", 12, 20); }
    return;
  }
  const t = video.t0 === null ? 0 : (performance.now() - video.t0) / 1000;
  const k = Math.min(anim.frames.length - 1, Math.floor(t * anim.fps));
  canvas.getContext("2d").drawImage(anim.frames[k], 0, 0, canvas.width, canvas.height);
  if (video.t0 !== null) {
    $("cal-seg-progress").value = Math.min(1, t / anim.duration_s);
    if (calibration.mode && calibration.mode.used_s !== undefined) showUsed(calibration.mode.used_s + t);
  }
}

function describeTake(result) {
  const parts = [`${result.segment}: ${result.labelled} of ${result.frames} frames labelled`];
  const skipped = Object.entries(result.skipped || {});
  if (skipped.length) parts.push(`skipped ${skipped.map(([why, n]) => `${n} ${why.replace("_", " ")}`).join(", ")}`);
  if (result.camera && result.camera.behind) parts.push(`${result.camera.behind} dropped (the vision was behind)`);
  if (result.camera && result.camera.camera_errors) parts.push(`${result.camera.camera_errors} camera errors`);
  return parts.join("; ");
}

// Play the next segment: its words, a moment to read them over its first posture, then the
// animation while the daemon records it (the capture request lasts the segment).
async function recordSegment() {
  const mode = calibration.mode;
  const segment = mode && mode.next_segment;
  if (!segment) throw new Error("every segment is recorded: fit now");
  showSegment(segment, mode);
  $("cal-seg-progress").value = 0;
  $("cal-last").textContent = `${segment.name}: loading its animation…`;
  video.t0 = null;
  video.anim = await preload(segment);
  for (let s = READY_S; s > 0; s--) {
    $("cal-last").textContent = `get ready: ${segment.name} starts in ${s} s`;
    await sleep(1000);
    if (!calibration.active) return null;
  }
  $("cal-last").textContent = `${segment.name}: follow the hand`;
  video.t0 = performance.now();
  let result;
  try {
    result = await control("calibrate/capture", {}, segment.duration_s + 60);
  } finally {
    video.t0 = null;
  }
  video.lastLabels = result.labels || {};
  const line = describeTake(result) + (result.again ? ` — again: ${result.why}` : "");
  video.history.push({ ...result, line });
  $("cal-history").append(el("li", { class: result.again ? "again" : "" }, line));
  $("cal-last").textContent = line;
  if (result.frames === 0) showError(new Error(`${result.segment}: the camera delivered no frame` +
    (result.camera && result.camera.camera_errors ? ` (${result.camera.camera_errors} camera errors)` : "")));
  Object.assign(video, { anim: null, next: null });
  showSession(result.progress);
  return result;
}

async function runVideo() {
  while ($("cal-auto").checked && calibration.active && calibration.mode.next_segment) {
    if (!(await recordSegment())) return;
  }
  if (calibration.active && !calibration.mode.next_segment) {
    $("cal-fit-card").hidden = false;
    $("cal-last").textContent = "every segment is recorded: fit now";
  }
}

// --- calibrate: still poses ----------------------------------------------------------------
function nextPose() {
  const mode = calibration.mode;
  if (!mode || mode.state === "idle") return null;
  if (mode.next && !calibration.skipped.has(mode.next)) return mode.next;
  return mode.remaining ? mode.remaining.find((p) => !calibration.skipped.has(p)) || null : null;
}

async function showPrompt(pose) {
  $("cal-pose").textContent = pose || "";
  if (!pose) { $("cal-prompt").removeAttribute("src"); return; }
  const png = await api(`/api/prompt/${encodeURIComponent(pose)}`);
  $("cal-prompt").src = URL.createObjectURL(png);
}

async function captureOnce(pose) {
  await showPrompt(pose);
  $("cal-last").textContent = `hold ${pose} still…`;
  const result = await control("calibrate/capture", { pose, timeout_s: 20 });
  calibration.lastPose = pose;
  const measured = Object.keys(result.measured || {}).length;
  $("cal-last").textContent = result.retake
    ? `${pose}: to retake: ${result.retake}`
    : `${pose}: captured, ${measured} joints measured by the camera`;
  showSession(result.progress);
  return result;
}

async function runStills() {
  while ($("cal-auto").checked && calibration.active) {
    const pose = nextPose();
    if (!pose) break;
    await captureOnce(pose);
  }
  if (calibration.active && !nextPose()) {
    $("cal-fit-card").hidden = false;
    $("cal-last").textContent = "every pose is done: fit now";
  }
}

async function runSession() {
  if (calibration.running) return;
  calibration.running = true;
  try {
    if (calibration.mode && calibration.mode.mode === "video") await runVideo(); else await runStills();
  } finally {
    calibration.running = false;
  }
}

$("cal-start").addEventListener("submit", act(async () => {
  const body = { subject: $("cal-subject").value };
  if (calKind() === "video") {
    body.video = true;
    if ($("cal-segments").value) body.segments = Number($("cal-segments").value);
    if ($("cal-budget-s").value) body.budget_s = Number($("cal-budget-s").value);
  } else if ($("cal-quick").checked) body.quick = true;
  calibration.skipped.clear();
  Object.assign(video, { anim: null, t0: null, next: null, history: [], lastLabels: {} });
  $("cal-history").replaceChildren();
  $("cal-report").textContent = "";
  $("cal-fit-note").textContent = "";
  $("cal-table").replaceChildren();
  $("cal-plot").hidden = true;
  $("cal-activate").hidden = true;
  const started = await control("calibrate/start", body);
  showSession(started);
  await refreshStatus();
  runSession().catch(showError);
}));
$("cal-cancel").addEventListener("click", act(async () => {
  $("cal-auto").checked = false;
  await control("calibrate/cancel");
  Object.assign(video, { anim: null, next: null });
  await refreshStatus();
  $("cal-auto").checked = true;
}));
$("cal-capture").addEventListener("click", act(async () => {
  const pose = nextPose();
  if (!pose) throw new Error("every pose is captured or skipped: fit now");
  await captureOnce(pose);
}));
$("cal-record").addEventListener("click", act(async () => {
  if (calibration.running) throw new Error("a segment is already playing");
  calibration.running = true;
  try { await recordSegment(); } finally { calibration.running = false; }
  if ($("cal-auto").checked) runSession().catch(showError);
}));
$("cal-retake").addEventListener("click", act(async () => {
  if (!calibration.lastPose) throw new Error("nothing captured yet in this session");
  await captureOnce(calibration.lastPose);
}));
$("cal-skip").addEventListener("click", act(async () => {
  const pose = nextPose();
  if (pose) calibration.skipped.add(pose);
  await showPrompt(nextPose());
}));
$("cal-auto").addEventListener("change", () => { if ($("cal-auto").checked) runSession().catch(showError); });
$("cal-fit").addEventListener("click", act(async () => {
  $("cal-report").textContent = "fitting…";
  const fit = await control("calibrate/fit", { plot: false });
  $("cal-report").textContent = fit.report;
  if ("latency" in fit) {
    $("cal-fit-note").textContent = fit.latency
      ? `camera latency ${fit.latency.latency_ms.toFixed(1)} ms, estimated from ${fit.latency.joints.join(", ")}`
      : "camera latency not estimated (too few labels): frames paired at their stamps";
  }
  showFitTable($("cal-table"), fit.joints);
  plotFit($("cal-plot"), fit.joints);
  $("cal-activate").hidden = false;
}));
$("cal-activate").addEventListener("click", act(async () => {
  const done = await control("calibrate/activate");
  // in the session card, which stays when the step below goes with the session
  $("cal-state").textContent = `active: ${done.active.name} (${done.active.id})`;
  await control("calibrate/cancel");
  await refreshStatus();
}));
$("cal-redo").addEventListener("click", act(async () => {
  $("cal-state").textContent = "re-don: follow the guided motion (about 8 s)…";
  const done = await control("calibrate/redo", { subject: $("cal-subject").value });
  $("cal-state").textContent = `re-done: ${done.id} active`;
  await refreshStatus();
}));

function showFitTable(table, joints) {
  const rows = Object.entries(joints).map(([j, f]) => el("tr", {}, el("td", {}, j), el("td", {}, f.model),
    el("td", {}, f.cv_rmse_deg == null ? "–" : `${f.cv_rmse_deg.toFixed(2)}°`)));
  table.replaceChildren(el("tr", {}, el("th", {}, "joint"), el("th", {}, "model"), el("th", {}, "cross-validated error")), ...rows);
}

function plotFit(plot, joints) {
  const entries = Object.entries(joints).filter(([, f]) => f.cv_rmse_deg != null);
  plot.hidden = entries.length === 0;
  const ctx = plot.getContext("2d");
  ctx.clearRect(0, 0, plot.width, plot.height);
  const top = Math.max(5, ...entries.map(([, f]) => f.cv_rmse_deg));
  const w = plot.width / Math.max(1, entries.length);
  entries.forEach(([j, f], i) => {
    const h = (plot.height - 60) * f.cv_rmse_deg / top;
    ctx.fillStyle = f.cv_rmse_deg <= 2.5 ? "#2f6fdb" : "#b42318";
    ctx.fillRect(i * w + 3, plot.height - 50 - h, w - 6, h);
    ctx.save(); ctx.translate(i * w + w / 2, plot.height - 46); ctx.rotate(Math.PI / 3);
    ctx.fillStyle = "#1d2430"; ctx.fillText(j, 0, 0); ctx.restore();
  });
  ctx.fillStyle = "#667085";
  ctx.fillText(`cross-validated error per joint (degrees, top ${top.toFixed(1)}°)`, 4, 12);
}

function onCalibration(msg) {
  if (!state.status) return;
  Object.assign(state.status, { calibration: msg.calibration, calibration_mode: msg.calibration_mode, gains: msg.gains });
  $("profile").textContent = msg.calibration ? `${msg.calibration.name} (${msg.calibration.id})` : "none";
  showSession(msg.calibration_mode);
  if (!$("page-profiles").hidden) loadProfiles().catch(showError);
}

// --- profiles ------------------------------------------------------------------------------
async function loadProfiles() {
  const data = await api("/api/profiles");
  const rows = data.profiles.map((p) => {
    const fitted = p.joints ? Object.values(p.joints).filter((j) => j.cv_rmse_deg != null) : [];
    const mean = fitted.length ? fitted.reduce((s, j) => s + j.cv_rmse_deg, 0) / fitted.length : null;
    const buttons = el("td", { class: "inline" });
    if (!p.error) {
      buttons.append(el("button", { type: "button", onclick: act(() => showReport(p)) }, "Report"));
      if (p.name !== data.active) {
        buttons.append(el("button", { type: "button", "data-activate": p.name, onclick: act(async () => {
          await control("profile", { name: p.name }); await refreshStatus(); await loadProfiles();
        }) }, "Use"));
      }
    }
    if (p.name !== data.active && !p.shipped) {
      buttons.append(el("button", { type: "button", "data-delete": p.name, onclick: act(async () => {
        if (!confirm(`Delete the profile ${p.name}? Its file is removed.`)) return;
        await control("profile/delete", { name: p.name }); await loadProfiles();
      }) }, "Delete"));
    }
    return el("tr", { class: p.name === data.active ? "active" : "", "data-profile": p.name },
      el("td", {}, p.name), el("td", {}, p.error || p.subject), el("td", {}, p.created || ""),
      el("td", {}, p.joints ? `${Object.keys(p.joints).length} joints` : ""),
      el("td", {}, mean == null ? "–" : `${mean.toFixed(2)}° mean error`), buttons);
  });
  $("profiles-table").replaceChildren(el("tr", {}, ...["name", "subject", "made", "maps", "fit", ""].map((h) => el("th", {}, h))), ...rows);
}

function showReport(profile) {
  const table = el("table");
  showFitTable(table, profile.joints);
  $("profile-report").replaceChildren(el("h2", {}, `${profile.name}: ${profile.id}`), table);
}

// --- trims ---------------------------------------------------------------------------------
const trims = { changed: new Map(), pending: new Map(), timer: null, built: false };

function buildTrims() {
  const gains = (state.status && state.status.gains) || {};
  const joints = state.hello ? state.hello.joints : Object.keys(gains);
  trims.built = joints.length > 0;
  $("trims").replaceChildren(...joints.map((joint) => {
    const value = gains[joint] ?? 1;
    const out = el("output", {}, value.toFixed(2));
    const slider = el("input", { type: "range", min: "0.5", max: "1.5", step: "0.01", value: String(value), "data-joint": joint });
    slider.addEventListener("input", () => {
      out.textContent = Number(slider.value).toFixed(2);
      slider.parentNode.classList.add("changed");
      trims.changed.set(joint, Number(slider.value));
      trims.pending.set(joint, Number(slider.value));
      if (!trims.timer) trims.timer = setTimeout(sendTrims, 50);
    });
    return el("label", { class: "trim" }, el("span", {}, joint), slider, out, el("span", { class: "angle", id: `angle-${joint}` }, ""));
  }));
}

async function sendTrims() {
  trims.timer = null;
  const batch = [...trims.pending]; trims.pending.clear();
  try {
    for (const [joint, gain] of batch) await control("gain", { joint, gain });
  } catch (err) { showError(err); }
}

function updateTrimAngles() {
  if ($("page-trims").hidden || !state.sample || !state.hello) return;
  state.hello.joints.forEach((joint, i) => {
    const cell = $(`angle-${joint}`);
    if (cell) cell.textContent = `${deg(state.sample.angles[i]).toFixed(1)}°`;
  });
}

$("trims-save").addEventListener("click", act(async () => {
  if (!trims.changed.size) { $("trims-note").textContent = "nothing changed"; return; }
  for (const [joint, gain] of trims.changed) await control("gain", { joint, gain, save: true });
  $("trims-note").textContent = `saved ${trims.changed.size} trim(s) into the active profile`;
  trims.changed.clear();
  for (const t of document.querySelectorAll(".trim.changed")) t.classList.remove("changed");
}));

// --- start ---------------------------------------------------------------------------------
showPage();
start();
setInterval(() => { if (socket) refreshStatus(); }, 1000);
setInterval(refreshCamera, 400);
requestAnimationFrame(frame);
