// tonus station: the page. Plain JavaScript, no build step; served by
// `tonus serve` from the binary. Live state arrives over a WebSocket at 30
// frames a second; control actions are POSTs with the token in a header.
"use strict";

const $ = (sel, root = document) => root.querySelector(sel);
const TRACE_S = 5; // seconds of trace drawn
const state = {
  token: sessionStorage.getItem("tonus-token") || "",
  control: false,
  trainers: new Map(), // id -> { card, samples: [[t, angle, desired, measured]] }
  plugins: [],
  frames: 0,
  last: null,
};
window.tonus = state; // for people (and tests) who look at the page from its console

function log(text, ok = true) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  li.className = ok ? "ok" : "refused";
  $("#log").prepend(li);
}

async function call(path, body, needsToken = true) {
  const headers = { "content-type": "application/json" };
  if (needsToken && state.token) headers["x-tonus-token"] = state.token;
  const r = await fetch(path, { method: "POST", headers, body: JSON.stringify(body || {}) });
  let answer;
  try { answer = await r.json(); } catch { answer = { ok: false, message: `${r.status} ${r.statusText}` }; }
  answer.ok = r.ok && answer.ok !== false;
  return answer;
}

// --- the token ---------------------------------------------------------
async function useToken(token) {
  state.token = token.trim();
  const r = await fetch("/api/auth", { headers: { "x-tonus-token": state.token } });
  state.control = r.ok;
  if (state.control) sessionStorage.setItem("tonus-token", state.token);
  $("#mode").textContent = state.control ? "control on" : "read-only";
  $("#mode").className = state.control ? "control-on" : "readonly";
  document.querySelectorAll("button.control").forEach(b => { b.disabled = !state.control; });
  if (token && !state.control) log("that token is not the station's: the page stays read-only", false);
}
$("#token-use").onclick = () => useToken($("#token").value);
$("#token").onkeydown = e => { if (e.key === "Enter") useToken($("#token").value); };

// --- the trainers ------------------------------------------------------
// The actions' path of a trainer: this host's, or another host's through its bridge.
function api(id) {
  const slash = id.indexOf("/");
  return slash < 0
    ? `/api/trainers/${encodeURIComponent(id)}`
    : `/api/remote/${encodeURIComponent(id.slice(0, slash))}/${encodeURIComponent(id.slice(slash + 1))}`;
}

function card(id) {
  let t = state.trainers.get(id);
  if (t) return t;
  const node = $("#trainer-card").content.firstElementChild.cloneNode(true);
  node.dataset.id = id;
  $(".id", node).textContent = id.includes("/") ? id.replace("/", " · ") : id;
  $(".estop", node).onclick = async () => {
    const r = await call(`${api(id)}/estop`, {}, false);
    log(r.message, r.ok);
  };
  $(".release", node).onclick = async () => {
    const r = await call(`${api(id)}/release`);
    log(r.message, r.ok);
  };
  $(".restart", node).onclick = async () => {
    const role = $(".role", node).value;
    const r = await call(`${api(id)}/restart`, { role });
    log(r.message, r.ok);
  };
  node.querySelectorAll("button.control").forEach(b => { b.disabled = !state.control; });
  $("#trainers").append(node);
  t = { card: node, samples: [] };
  state.trainers.set(id, t);
  return t;
}

function fmt(x, digits = 3) {
  return typeof x === "number" && isFinite(x) ? x.toFixed(digits) : "—";
}

// How each loop runs: "driver fifo 49 cpu 1 locked · controller ...".
function realtimeText(rt) {
  const one = (name, r) => {
    if (!r || r.policy === "unknown") return `${name} —`;
    let s = `${name} ${r.policy === "fifo" ? `fifo ${r.priority}` : "normal"}`;
    if (r.cpu !== null && r.cpu !== undefined) s += ` cpu ${r.cpu}`;
    s += r.memory_locked ? " locked" : " not locked";
    if (r.why_not) s += ` (${r.why_not})`;
    return s;
  };
  return [one("driver", rt.driver), one("controller", rt.controller), one("host", rt.behaviour_host)].join(" · ");
}

function showStatus(s) {
  $("#session").textContent = s.running ? `— ${s.session} (namespace ${s.namespace})` : `— no session in namespace ${s.namespace}`;
  const seen = new Set();
  // This host's trainers, then every other host's, labelled by host.
  const all = [...s.trainers];
  for (const h of s.remote || []) {
    for (const t of h.trainers) {
      all.push({ ...t, id: `${h.host}/${t.id}`, state: h.gone ? "gone" : t.state, remote: true });
    }
  }
  const now = performance.now() / 1000;
  for (const t of all) {
    seen.add(t.id);
    const c = card(t.id).card;
    if (t.remote && t.sample) addSamples({ [t.id]: [[now, t.sample.angle, t.sample.desired, t.sample.measured]] });
    const st = $(".state", c);
    st.textContent = t.state + (t.driver_state === "latched" ? " (output off)" : "");
    st.className = `state ${t.state}`;
    $(".behaviour", c).textContent = t.behaviour;
    $(".params", c).textContent = t.params.map(([k, v]) => `${k}=${v}`).join("  ");
    $(".stats", c).textContent =
      `${fmt(t.rate_hz, 1)} Hz · ${t.cycles} cycles · missed ${t.missed_deadlines} · ` +
      `latency p50 ${fmt(t.latency_us.p50, 0)} µs, max ${fmt(t.latency_us.max, 0)} µs · faults ${t.faults} · restarts ${t.restarts}` +
      (t.passivity
        ? ` · energy to the person ${fmt(t.passivity.behaviour_energy_j, 2)} J` +
          (t.passivity.damping_cycles > 0 ? ` (damping added in ${t.passivity.damping_cycles} cycles)` : "")
        : "");
    $(".realtime", c).textContent = t.realtime ? "real time: " + realtimeText(t.realtime) : "";
    $(".last-fault", c).textContent = t.last_fault ? `last fault: ${t.last_fault}` : "";
    // The shown joint's units (rad and N·m, or m and N on a linear joint).
    $(".position-unit", c).textContent = t.units ? t.units.position : "";
    for (const u of c.querySelectorAll(".effort-unit")) u.textContent = t.units ? t.units.effort : "";
  }
  for (const [id, t] of state.trainers) {
    if (!seen.has(id)) { t.card.remove(); state.trainers.delete(id); }
  }
  fillTrainerSelects(all.map(t => t.id));
}

function fillTrainerSelects(ids) {
  for (const sel of [$("#swap-trainer"), $("#proto-trainer")]) {
    const have = [...sel.options].map(o => o.value);
    if (have.join() === ids.join()) continue;
    const keep = sel.value;
    sel.replaceChildren(...ids.map(id => new Option(id, id)));
    if (ids.includes(keep)) sel.value = keep;
  }
}

function addSamples(traces) {
  for (const [id, samples] of Object.entries(traces || {})) {
    const t = state.trainers.get(id);
    if (!t || samples.length === 0) continue;
    t.samples.push(...samples);
    const end = samples[samples.length - 1][0];
    while (t.samples.length && t.samples[0][0] < end - TRACE_S) t.samples.shift();
    const [, angle, desired, measured] = samples[samples.length - 1];
    $(".angle-value", t.card).textContent = fmt(angle, 4);
    $(".desired-value", t.card).textContent = fmt(desired, 3);
    $(".measured-value", t.card).textContent = fmt(measured, 3);
  }
}

function draw() {
  // Redraw when a frame brought new samples (30 a second): no work in between.
  if (state.frames === state.drawnFrame) { requestAnimationFrame(draw); return; }
  state.drawnFrame = state.frames;
  for (const t of state.trainers.values()) {
    const cv = $("canvas", t.card);
    const g = cv.getContext("2d");
    const w = cv.width, h = cv.height, half = h / 2;
    g.clearRect(0, 0, w, h);
    g.strokeStyle = "#e2e4e8";
    g.beginPath(); g.moveTo(0, half); g.lineTo(w, half); g.stroke();
    const s = t.samples;
    if (s.length < 2) continue;
    const t1 = s[s.length - 1][0], t0 = t1 - TRACE_S;
    const x = tt => ((tt - t0) / TRACE_S) * w;
    const line = (k, lo, hi, top, color) => {
      const span = hi - lo || 1;
      g.strokeStyle = color; g.lineWidth = 1.5; g.beginPath();
      s.forEach((p, i) => {
        const y = top + half - 6 - ((p[k] - lo) / span) * (half - 12);
        if (i === 0) g.moveTo(x(p[0]), y); else g.lineTo(x(p[0]), y);
      });
      g.stroke();
    };
    const range = ks => {
      let lo = Infinity, hi = -Infinity;
      for (const p of s) for (const k of ks) { lo = Math.min(lo, p[k]); hi = Math.max(hi, p[k]); }
      const pad = Math.max((hi - lo) * 0.1, 1e-3);
      return [lo - pad, hi + pad];
    };
    const [a0, a1] = range([1]);
    line(1, a0, a1, 0, "#555");
    const [f0, f1] = range([2, 3]);
    line(2, f0, f1, half, "#1f77b4");
    line(3, f0, f1, half, "#d62728");
  }
  state.drawn = (state.drawn || 0) + 1;
  requestAnimationFrame(draw);
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/live`);
  ws.onmessage = e => {
    const s = JSON.parse(e.data);
    state.frames += 1;
    state.last = s;
    showStatus(s);
    addSamples(s.traces);
  };
  ws.onclose = () => setTimeout(connect, 1000);
}

// --- room e-stop -------------------------------------------------------
$("#room-estop").onclick = async () => {
  const r = await call("/api/estop", {}, false);
  log(r.message, r.ok);
};

// --- the swap form, built from what the plugin declares ----------------
async function loadPlugins() {
  const r = await fetch("/api/plugins");
  state.plugins = (await r.json()).plugins || [];
  const sel = $("#swap-plugin");
  sel.replaceChildren(...state.plugins.map(p => new Option(`${p.name} ${p.version}`, p.name)));
  buildFields();
}

function buildFields() {
  const p = state.plugins.find(p => p.name === $("#swap-plugin").value);
  const box = $("#swap-fields");
  box.replaceChildren();
  $("#swap-about").textContent = p ? p.description : "";
  if (!p) return;
  for (const c of p.choices) {
    const l = document.createElement("label");
    l.innerHTML = `<span>${c.key}</span>`;
    const s = document.createElement("select");
    s.name = c.key;
    s.append(new Option(`(default: ${c.default ?? "none"})`, ""), ...c.options.map(o => new Option(o, o)));
    const hint = document.createElement("span");
    hint.className = "hint"; hint.textContent = c.help;
    l.append(s, hint);
    box.append(l);
  }
  for (const q of p.params) {
    const l = document.createElement("label");
    l.innerHTML = `<span>${q.name} (${q.unit})</span>`;
    const i = document.createElement("input");
    i.name = q.name; i.type = "text"; i.inputMode = "decimal";
    i.placeholder = `${q.default}  [${q.min} .. ${q.max}]`;
    const hint = document.createElement("span");
    hint.className = "hint"; hint.textContent = `${q.help} — from ${q.min} to ${q.max} ${q.unit}`;
    l.append(i, hint);
    box.append(l);
  }
}
$("#swap-plugin").onchange = buildFields;

$("#swap-form").onsubmit = async e => {
  e.preventDefault();
  const set = [...$("#swap-fields").querySelectorAll("input, select")]
    .filter(f => f.value.trim() !== "")
    .map(f => `${f.name}=${f.value.trim()}`);
  const trainer = $("#swap-trainer").value;
  const behaviour = $("#swap-plugin").value;
  const msg = $("#swap-message");
  msg.textContent = "asking…"; msg.className = "message";
  const r = await call(`${api(trainer)}/swap`, { behaviour, set });
  msg.textContent = r.ok ? `${trainer} now runs ${behaviour}: ${r.message}` : r.message;
  msg.className = `message ${r.ok ? "ok" : "refused"}`;
  log(`swap ${trainer} → ${behaviour}: ${r.message}`, r.ok);
};

// --- the classification test -------------------------------------------
$("#proto-start").onclick = async () => {
  const seed = $("#proto-seed").value;
  const r = await call("/api/protocol/start", { trainer: $("#proto-trainer").value, seed: seed === "" ? null : Number(seed) });
  log(r.message, r.ok);
};
$("#proto-cancel").onclick = async () => log((await call("/api/protocol/cancel")).message);
$("#proto-confirm").onclick = async () => {
  const r = await call("/api/protocol/confirm");
  $("#proto-message").textContent = r.message;
};
$("#proto-answer-form").onsubmit = async e => {
  e.preventDefault();
  const r = await call("/api/protocol/answer", { answer: $("#proto-answer").value });
  $("#proto-message").textContent = r.message;
  $("#proto-message").className = `message ${r.ok ? "ok" : "refused"}`;
  if (r.ok) $("#proto-answer").value = "";
};

function table(head, rows) {
  const t = document.createElement("table");
  t.innerHTML = `<tr><th></th>${head.map(h => `<th>${h}</th>`).join("")}</tr>` +
    rows.map(([name, cells]) => `<tr><th>${name}</th>${cells.map(c => `<td>${c}</td>`).join("")}</tr>`).join("");
  return t;
}

function showResult(r, saved) {
  const box = $("#proto-result");
  box.hidden = false;
  box.replaceChildren();
  const h = document.createElement("h3");
  h.textContent = `Result: ${r.accuracy_pct.toFixed(1)} % right (behaviour and severity), ` +
    `${r.behaviour_accuracy_pct.toFixed(1)} % behaviour right (paper: ${r.paper_accuracy_pct} %)`;
  box.append(h);
  const cap = document.createElement("p");
  cap.textContent = "Rows: what the trainer rendered; columns: what the trainee named.";
  box.append(cap, table(r.behaviours, r.behaviours.map((b, i) => [b, r.confusion[i]])));
  for (const [name, m] of Object.entries(r.severity_confusion)) {
    const p = document.createElement("p");
    p.textContent = `${name}: severity, given the behaviour was named right`;
    box.append(p, table(m.levels, m.levels.map((l, i) => [l, m.matrix[i]])));
  }
  box.append(table(["trials", "behaviour %", "severity within behaviour %"],
    Object.entries(r.accuracy).map(([k, a]) => [k, [a.trials, a.behaviour_pct.toFixed(0), a.severity_within_behaviour_pct.toFixed(0)]])));
  const s = document.createElement("p");
  s.textContent = `saved to ${saved}`;
  s.className = "saved";
  box.append(s);
}

async function pollProtocol() {
  try {
    const v = await (await fetch("/api/protocol")).json();
    const phases = {
      "": "No test running.", idle: "No test running.",
      swapping: `Trainer ${v.trainer}: swapping in the next condition…`,
      confirm: `Trainer ${v.trainer}: the condition is on; start the trial when the trainee is ready.`,
      answer: `Trainer ${v.trainer}: enter the trainee's answer.`,
      done: `Test on ${v.trainer} done (seed ${v.seed}).`,
      failed: `The test stopped: ${v.error}`,
    };
    $("#proto-phase").textContent = phases[v.phase] ?? v.phase;
    $("#proto-phase").dataset.phase = v.phase;
    const on = v.phase === "confirm" || v.phase === "answer" || v.phase === "swapping";
    $("#proto-trial").hidden = !on;
    $("#proto-n").textContent = v.trial;
    $("#proto-total").textContent = v.total;
    $("#proto-condition").textContent = v.condition;
    $("#proto-confirm").disabled = v.phase !== "confirm" || !state.control;
    $("#proto-submit").disabled = v.phase !== "answer" || !state.control;
    if (v.phase === "done" && v.result && state.shownResult !== v.saved_to) {
      showResult(v.result, v.saved_to);
      state.shownResult = v.saved_to;
      loadRecordings();
    }
  } catch { /* the station went away; the live socket reconnects */ }
  setTimeout(pollProtocol, 300);
}

// --- recordings --------------------------------------------------------
async function loadRecordings() {
  try {
    const list = (await (await fetch("/api/recordings")).json()).recordings;
    const ul = $("#recordings");
    if (!list.length) { ul.replaceChildren(Object.assign(document.createElement("li"), { textContent: "none (the session records nothing)" })); return; }
    ul.replaceChildren(...list.map(f => {
      const li = document.createElement("li");
      li.innerHTML = `<a href="${f.file}" download>${f.name}</a> (${f.bytes ?? "?"} bytes)` +
        (f.plot ? ` · <a href="${f.plot}" target="_blank">plot</a>` : "");
      return li;
    }));
  } catch { /* retried below */ }
}

useToken(state.token);
connect();
loadPlugins();
pollProtocol();
loadRecordings();
setInterval(loadRecordings, 5000);
requestAnimationFrame(draw);
