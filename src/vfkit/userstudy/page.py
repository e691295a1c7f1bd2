# ruff: noqa: E501 - the page's HTML and JavaScript
"""The study page (HTML and JavaScript, served by ``vfkit.userstudy.live``).

Left: the demo's 3D view (viser) twice, side by side: the endoscope view (the camera at the
endoscope pose, the one the masters' motion is mapped in: the instruments, the fixtures'
overlays) and an overview from the front right, about 60 degrees away from the endoscope's
line of sight, so that a depth along it shows across the overview. Both show the depth
cues of ``vfkit.viz.demo`` (each tooltip's drop line to the tissue below and a disc at its
foot, coloured by the height; the height in mm under the views). Each view is its own viser
client (its camera set by URL parameters; drag to turn it), loaded from the other loopback
name than the page's (127.0.0.1 / localhost), so that the browser renders it in another
process: software WebGL (a machine without a GPU) otherwise starved this page's input
sampling timer to 1-4 Hz. Right: the protocol step, the device chooser
and the force display (an arrow in the image plane and a colour from green to red by the
force's size, for devices that cannot push the hand; a gamepad that can vibrates with it).

Devices (``vfkit.userstudy.devices`` for the mapping): the gamepad through
``navigator.getGamepads()`` (one pad: it drives the hand chosen with its Y button or the
"hand" buttons; left stick x/y, triggers z, right stick and bumpers the rotation, A the
clutch; two pads: one per hand), a SpaceMouse through WebHID (3Dconnexion and Logitech
vendor ids; reports 1/2 translation and rotation, 3 buttons: the left one the clutch), the
keyboard (W/S, A/D, R/F translation; I/K, J/L, U/O rotation; space the clutch; 1/2 the hand).
The page samples its device every 8 ms and sends each sample at once, by the input
WebSocket (served by the study server's input process, ``vfkit.userstudy.input_process``;
by ``POST /api/input`` until it is open). ``?view=0``
leaves the 3D view out of the page (open the viser address on a second screen instead).
"""

PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>vfkit user study</title>
<style>
body{margin:0;font-family:sans-serif;background:#15171c;color:#e8e8e8;display:flex;height:100vh}
#views{flex:3;display:flex;height:100vh;min-width:0}
.vw{display:flex;flex-direction:column;min-width:0}#vendo{flex:3}#vover{flex:2;border-left:2px solid #333}
.vw iframe{flex:1;border:0;width:100%}.cap{font-size:13px;padding:3px 8px;background:#1e2128}
#heights{font-size:13px;padding:3px 8px;background:#1e2128}
#panel{flex:2;padding:14px;overflow:auto;max-width:520px}
button{font-size:15px;padding:6px 14px;margin:6px 4px 6px 0}
.txt{white-space:pre-wrap;line-height:1.4}
.sub{margin:8px 0}.sub input{width:100%}
.pair{margin:4px 0}.pair label{margin-right:14px}
#force{width:120px;height:120px;background:#222;border-radius:8px;display:block}
#bar{height:10px;background:#333;margin:6px 0}#barfill{height:10px;width:0;background:#4a8}
.err{color:#f66}
</style></head><body>
<div id="views">
<div class="vw" id="vendo"><div class="cap">Endoscope view</div><iframe id="view_endo" title="endoscope view"></iframe>
<div id="heights"></div></div>
<div class="vw" id="vover"><div class="cap">Overview (front right)</div><iframe id="view_over" title="overview"></iframe></div>
</div>
<div id="panel">
<h3 id="title">vfkit user study</h3>
<div id="role" class="err" style="display:none"></div>
<div id="step"></div>
<hr>
<div>Device: <select id="device"><option value="gamepad">gamepad</option>
<option value="spacemouse">SpaceMouse</option><option value="keyboard">keyboard</option></select>
<button id="hid">Connect SpaceMouse</button></div>
<div>Hand: <button id="hand1">R1 (left)</button><button id="hand2">R2 (right)</button>
<span id="handnow">R2</span></div>
<div id="devinfo"></div>
<canvas id="force" width="120" height="120"></canvas><div id="fval"></div>
<div id="error" class="err"></div>
</div>
<script>
"use strict";
const S = {state: null, hand: 1, keys: new Set(), hid: [0,0,0,0,0,0], hidClutch: false, queue: [],
           sending: false, rendered: "", padY: false, ws: null, wsOpen: false, role: "", lease: "", retry: 0};
const $ = (id) => document.getElementById(id);
// ?view=0: no 3D view in this page (a second screen shows it, or a test on a machine without a GPU)
const NOVIEW = new URLSearchParams(location.search).get("view") === "0";
// ?dpr=X: the views rendered at X device pixels per CSS pixel (viser's fixedDpr; e.g. 0.5 on a
// machine without a GPU, where software WebGL otherwise takes the CPUs the loop needs)
// Without one, on a renderer in software (SwiftShader, llvmpipe: no GPU), the views render at
// SOFTWARE_DPR: at full resolution two views took the CPU this page needs to sample its device
// (input-to-command latency p95 about 300 ms on a 2-core machine; docs/user-study.md).
const SOFTWARE_DPR = 0.5;
const GL = glInfo();
const DPR_ASKED = parseFloat(new URLSearchParams(location.search).get("dpr") || "");
const DPR = DPR_ASKED > 0 ? DPR_ASKED : (GL.software ? SOFTWARE_DPR : NaN);
function glInfo() {
  // the renderer WebGL reports (the unmasked name where the browser gives it): what the
  // participant's views were drawn with, kept in each trial's meta
  let renderer = "none";
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (gl) {
      const ext = gl.getExtension("WEBGL_debug_renderer_info");
      renderer = String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
      const lose = gl.getExtension("WEBGL_lose_context"); if (lose) lose.loseContext();
    }
  } catch (e) {}
  return {renderer: renderer, software: renderer === "none" || /swiftshader|llvmpipe|softpipe|software|basic render/i.test(renderer)};
}
// the run's token (from the address vfkit printed) goes with every request; the writer's
// lease (POST /api/hello) with each of this tab's; a tab keeps its id over a reload
const TOKEN = new URLSearchParams(location.search).get("token") || "";
const TAB = sessionStorage.getItem("vfkitTab") || (crypto.randomUUID ? crypto.randomUUID() : String(Math.random()).slice(2));
sessionStorage.setItem("vfkitTab", TAB);
async function api(path, body) {
  const headers = {"X-Vfkit-Token": TOKEN, "X-Vfkit-Lease": S.lease || ""};
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(path, body === undefined ? {headers} : {method: "POST", body: JSON.stringify(body), headers});
  const j = await r.json();
  if (r.status === 409) viewer(j.error);
  if (!r.ok) { $("error").textContent = j.error || ("error " + r.status); throw new Error(j.error); }
  return j;
}
function viewer(why) {
  if (!S.retry) S.retry = setTimeout(() => { S.retry = 0; hello().catch(() => viewer()); }, 2000);
  S.role = "viewer"; S.lease = ""; S.rendered = "";
  if (S.ws) S.ws.close();
  $("role").textContent = why || "another tab controls this study: this one is a viewer";
  $("role").style.display = "block";
}
async function hello() {
  const j = await api("/api/hello", {tab: TAB, display: {renderer: GL.renderer, software: GL.software, views: !NOVIEW, view_dpr: DPR > 0 ? DPR : null}});
  if (j.role === "writer") { S.role = "writer"; S.lease = j.lease; S.rendered = ""; $("role").style.display = "none"; }
  else viewer(j.error);
}
function esc(s) { const d = document.createElement("div"); d.textContent = s; return d.innerHTML; }
function dz(x) { return Math.abs(x) < 0.08 ? 0 : x; }
// ---- devices: one sample = per hand six rates in [-1, 1] (camera frame) and the clutch ----
function gamepadHands() {
  const pads = (navigator.getGamepads ? Array.from(navigator.getGamepads()) : []).filter((p) => p);
  const hands = [{v: [0,0,0,0,0,0], clutch: false}, {v: [0,0,0,0,0,0], clutch: false}];
  const one = (p) => {
    const b = (i) => (p.buttons[i] ? (p.buttons[i].value || (p.buttons[i].pressed ? 1 : 0)) : 0);
    const a = (i) => dz(p.axes[i] || 0);
    return {v: [a(0), -a(1), b(7) - b(6), -a(3), a(2), b(5) - b(4)], clutch: b(0) > 0.5, y: b(3) > 0.5};
  };
  if (pads.length >= 2) { const h0 = one(pads[0]), h1 = one(pads[1]); hands[0] = h0; hands[1] = h1; }
  else if (pads.length === 1) {
    const h = one(pads[0]);
    if (h.y && !S.padY) setHand(1 - S.hand);
    S.padY = h.y;
    hands[S.hand] = h;
  }
  return [hands, pads.length];
}
function keyboardHands() {
  const k = (c) => (S.keys.has(c) ? 1 : 0);
  const v = [k("KeyD") - k("KeyA"), k("KeyW") - k("KeyS"), k("KeyR") - k("KeyF"),
             k("KeyK") - k("KeyI"), k("KeyL") - k("KeyJ"), k("KeyO") - k("KeyU")];
  const hands = [{v: [0,0,0,0,0,0], clutch: false}, {v: [0,0,0,0,0,0], clutch: false}];
  hands[S.hand] = {v: v, clutch: S.keys.has("Space")};
  return hands;
}
function spacemouseHands() {
  const hands = [{v: [0,0,0,0,0,0], clutch: false}, {v: [0,0,0,0,0,0], clutch: false}];
  hands[S.hand] = {v: S.hid.slice(), clutch: S.hidClutch};
  return hands;
}
function sample() {
  const dev = $("device").value;
  let hands, info = "";
  if (dev === "gamepad") { let n; [hands, n] = gamepadHands(); info = n + " gamepad(s)"; }
  else if (dev === "spacemouse") hands = spacemouseHands();
  else hands = keyboardHands();
  for (const h of hands) delete h.y;
  $("devinfo").textContent = info;
  if (!S.state || !S.state.running || S.role !== "writer") return;
  S.queue.push({t_ms: Date.now(), hands: hands});
  flush();
}
// each sample is sent as it is taken, by the input WebSocket (in order, no answer awaited);
// until it is open, by POST /api/input, one request at a time (the samples taken while one
// is in flight go together in the next)
function openSocket() {
  if (!S.state || !S.state.input_port || S.ws || S.role !== "writer") return;
  const ws = new WebSocket("ws://" + location.host.replace(/:\d+$/, "") + ":" + S.state.input_port + "/?token=" +
                           encodeURIComponent(TOKEN) + "&lease=" + encodeURIComponent(S.lease));
  S.ws = ws;
  ws.onclose = () => { S.ws = null; S.wsOpen = false; };
  ws.onerror = () => ws.close();
  ws.onopen = () => { S.wsOpen = true; flush(); };
}
async function flush() {
  if (S.sending || !S.queue.length) return;
  const batch = S.queue.splice(0, S.queue.length);
  const body = {device: $("device").value, samples: batch};
  if (S.wsOpen && S.ws.readyState === 1) { S.ws.send(JSON.stringify(body)); return; }
  S.sending = true;
  try { await api("/api/input", body); } catch (e) {}
  S.sending = false;
  if (S.queue.length) flush();
}
function setHand(h) { S.hand = h; $("handnow").textContent = "R" + (h + 1); }
$("hand1").onclick = () => setHand(0); $("hand2").onclick = () => setHand(1);
document.addEventListener("keydown", (e) => {
  if (e.target.tagName === "TEXTAREA" || e.target.tagName === "INPUT") return;
  if (e.code === "Digit1") setHand(0); if (e.code === "Digit2") setHand(1);
  S.keys.add(e.code); if (e.code === "Space") e.preventDefault();
});
document.addEventListener("keyup", (e) => S.keys.delete(e.code));
window.addEventListener("blur", () => S.keys.clear());
$("hid").onclick = async () => {
  if (!navigator.hid) { $("error").textContent = "WebHID is not available in this browser (use Chromium)"; return; }
  const devs = await navigator.hid.requestDevice({filters: [{vendorId: 0x256f}, {vendorId: 0x046d}]});
  for (const d of devs) {
    await d.open();
    d.addEventListener("inputreport", (e) => spaceMouseReport(e.reportId, e.data));
  }
  $("device").value = "spacemouse";
};
function spaceMouseReport(id, data) {
  const n = (i) => Math.max(-1, Math.min(1, data.getInt16(2 * i, true) / 350));
  // the device's axes: x right, y toward the user, z down; the camera's: x right, y up, z to the viewer
  if (id === 1) { S.hid[0] = n(0); S.hid[1] = -n(2); S.hid[2] = n(1);
    if (data.byteLength >= 12) { S.hid[3] = n(3); S.hid[4] = -n(5); S.hid[5] = n(4); } }
  else if (id === 2) { S.hid[3] = n(0); S.hid[4] = -n(2); S.hid[5] = n(1); }
  else if (id === 3) S.hidClutch = (data.getUint8(0) & 1) === 1;
}
window.vfkitSpaceMouseReport = spaceMouseReport;  // for tests: recorded reports replayed
// ---- force display -------------------------------------------------------------------
function drawForce(fs) {
  const c = $("force").getContext("2d"); c.clearRect(0, 0, 120, 120);
  const f = fs[S.hand], mag = Math.hypot(f[0], f[1], f[2]);
  const u = Math.min(1, mag / 1.0);
  c.fillStyle = `rgb(${Math.round(60 + 195 * u)},${Math.round(180 - 140 * u)},60)`;
  c.beginPath(); c.arc(60, 60, 10 + 20 * u, 0, 2 * Math.PI); c.fill();
  c.strokeStyle = "#fff"; c.lineWidth = 3; c.beginPath(); c.moveTo(60, 60);
  c.lineTo(60 + 50 * Math.max(-1, Math.min(1, f[0])), 60 - 50 * Math.max(-1, Math.min(1, f[1]))); c.stroke();
  $("fval").textContent = "force on R" + (S.hand + 1) + ": " + mag.toFixed(2) + " N";
  if (S.state && S.state.running && $("device").value === "gamepad" && navigator.getGamepads) {
    for (const p of navigator.getGamepads()) {
      if (p && p.vibrationActuator && p.vibrationActuator.playEffect && u > 0.05)
        p.vibrationActuator.playEffect("dual-rumble", {duration: 120, strongMagnitude: u, weakMagnitude: u}).catch(() => {});
    }
  }
}
// ---- the protocol steps ----------------------------------------------------------------
function renderStep(st) {
  const s = st.step, key = s.index + ":" + (st.running ? "run" : "idle") + ":" + S.role;
  if (key === S.rendered) return;
  S.rendered = key;
  const el = $("step");
  const head = `<div>Step ${st.position + 1} of ${st.steps}</div>`;
  if (S.role !== "writer") {  // a viewer: the step's name, no control
    el.innerHTML = head + `<h4>${esc(s.kind)}</h4><div>This tab is a viewer.</div>`;
  } else if (s.kind === "consent") {
    el.innerHTML = head + `<h4>Consent</h4><div class="txt">${esc(st.consent)}</div>
      <label><input type="checkbox" id="agree"> I have read this and agree to take part</label><br>
      <button id="next">Continue</button>`;
    $("next").onclick = () => { if ($("agree").checked) post(s.index, {consent: true}); };
  } else if (s.kind === "instructions") {
    el.innerHTML = head + `<h4>Instructions</h4><div class="txt">${esc(st.instructions)}</div>
      <button id="next">Continue</button>`;
    $("next").onclick = () => post(s.index, {});
  } else if (s.kind === "practice" || s.kind === "trial") {
    const what = s.kind === "practice" ? `Practice trial ${s.trial}` :
      `Condition ${s.condition_number} of ${st.conditions}, trial ${s.trial} of ${st.trials_per_condition}`;
    el.innerHTML = head + `<h4 id="trialname">${what}</h4>` + (st.running ?
      `<div>Trial running: make two loops.</div><div id="bar"><div id="barfill"></div></div><div id="prog"></div>` :
      `<div>Press Start, then make two loops around R1's shaft (or wait ${st.timeout_s} s).</div>
       <button id="start">Start trial</button>`);
    if (!st.running) $("start").onclick = () => api("/api/trial", {index: s.index}).then(poll);
  } else if (s.kind === "tlx") {
    let h = head + `<h4>Workload: condition ${s.condition_number} of ${st.conditions}</h4>
      <div>Rate each scale for the condition you have just done.</div>`;
    for (const [k, title, q, lo, hi] of st.tlx.subscales)
      h += `<div class="sub"><b>${esc(title)}</b>: ${esc(q)}<br><input type="range" min="0" max="100" step="5"
            value="50" id="r_${k}" data-touched="0"><small>${esc(lo)} ... ${esc(hi)}</small> <span id="v_${k}">50</span></div>`;
    h += `<h4>Which contributed more to the workload?</h4>`;
    st.tlx.pairs.forEach(([a, b], i) => {
      const name = (k) => st.tlx.subscales.find((x) => x[0] === k)[1];
      h += `<div class="pair" id="pair${i}"><label><input type="radio" name="p${i}" value="${a}">${esc(name(a))}</label>
            <label><input type="radio" name="p${i}" value="${b}">${esc(name(b))}</label></div>`;
    });
    h += `<button id="next">Submit</button>`;
    el.innerHTML = h;
    for (const [k] of st.tlx.subscales) $("r_" + k).oninput = (e) => { $("v_" + k).textContent = e.target.value; };
    $("next").onclick = () => {
      const ratings = {}, choices = {};
      for (const [k] of st.tlx.subscales) ratings[k] = Number($("r_" + k).value);
      let missing = 0;
      st.tlx.pairs.forEach(([a, b], i) => {
        const c = document.querySelector(`input[name=p${i}]:checked`);
        if (c) choices[a + "/" + b] = c.value; else missing++;
      });
      if (missing) { $("error").textContent = `please answer all 15 comparisons (${missing} left)`; return; }
      post(s.index, {ratings: ratings, choices: choices});
    };
  } else if (s.kind === "open_question") {
    el.innerHTML = head + `<h4>${esc(st.open_question)}</h4><textarea id="answer" rows="6" cols="50"></textarea><br>
      <button id="next">Submit</button>`;
    $("next").onclick = () => post(s.index, {answer: $("answer").value});
  } else {
    el.innerHTML = `<h4 id="done">Thank you: the study is complete.</h4>`;
  }
}
async function post(index, result) { $("error").textContent = ""; await api("/api/step", {index, result}); poll(); }
async function poll() {
  try {
    const st = await api("/api/state");
    S.state = st;
    if (S.role === "writer" && st.role !== "writer") viewer();  // the lease lapsed (a sleeping tab)
    openSocket();
    $("title").textContent = st.title;
    if (st.error) $("error").textContent = st.error;
    if (NOVIEW) $("views").style.display = "none";
    else if (!$("view_endo").src) {
      // the other loopback name: another site, so the browser renders the views in another process
      const h = location.hostname, other = h === "127.0.0.1" ? "localhost" : h === "localhost" ? "127.0.0.1" : h;
      const base = location.protocol + "//" + other + ":" + st.viser_port + st.viser_path + "?hideViserLogo&" +
        (DPR > 0 ? "fixedDpr=" + DPR + "&" : "");
      $("view_endo").src = base + st.views.endoscope;
      $("view_over").src = base + st.views.overview;
    }
    if (st.heights_mm) $("heights").textContent = "tooltip height above the tissue: R1 " +
      st.heights_mm.map((h) => (h === null ? "-" : h.toFixed(1) + " mm")).join(", R2 ");
    renderStep(st);
    if (st.running && $("barfill")) {
      $("barfill").style.width = Math.min(100, 50 * Math.abs(st.running.loops)) + "%";
      $("prog").textContent = `${Math.abs(st.running.loops).toFixed(2)} of 2 loops, ${st.running.elapsed_s.toFixed(0)} s`;
    }
    drawForce(st.forces_n);
  } catch (e) {}
}
hello().then(poll);
setInterval(sample, 8);
setInterval(poll, 100);
</script></body></html>
"""
