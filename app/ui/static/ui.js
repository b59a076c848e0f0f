// SAMIL dashboard: every page reads and writes through the JSON API (/v1) with the API key
// kept in sessionStorage (sent as "Authorization: Bearer"); no framework, no build step.
"use strict";

const KEY = "samil.apiKey";
const NS = "http://www.w3.org/2000/svg";
const $ = (sel, root = document) => root.querySelector(sel);

function apiKey() { return sessionStorage.getItem(KEY) || ""; }
function authHeaders(extra = {}) {
  const h = { ...extra };
  if (apiKey()) h.Authorization = "Bearer " + apiKey();
  return h;
}

class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

async function api(method, path, body) {
  const opts = { method, headers: authHeaders(body === undefined ? {} : { "Content-Type": "application/json" }) };
  if (body !== undefined) opts.body = JSON.stringify(body);
  const r = await fetch(path, opts);
  if (r.status === 204) return null;
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (_) { data = text; }
  if (!r.ok) {
    const d = data && data.detail !== undefined ? data.detail : data;
    throw new ApiError(r.status, `${r.status}: ${typeof d === "string" ? d : JSON.stringify(d)}`);
  }
  return data;
}

function say(msg, kind = "info") {
  const el = $("#status");
  if (!el) return;
  el.textContent = msg;
  el.dataset.kind = kind;
}

function fail(err) {
  if (err instanceof ApiError && err.status === 401) {
    say("This server needs an API key: enter it at the top of the page.", "error");
    $("#api-key").focus();
  } else {
    say(String(err.message || err), "error");
  }
}

// DOM helpers: h("td", {class: "x"}, "text", child) and s("circle", {...}) for SVG
function h(tag, attrs = {}, ...kids) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (k === "text") el.textContent = v;
    else el.setAttribute(k, v === true ? "" : v);
  }
  for (const kid of kids) el.append(kid);
  return el;
}
function s(tag, attrs = {}, ...kids) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== null && v !== undefined) el.setAttribute(k, v);
  for (const kid of kids) el.append(kid);
  return el;
}
function fmt(x, nd = 3) {
  if (x === null || x === undefined) return "–";
  if (typeof x === "number") return Number.isInteger(x) ? String(x) : x.toFixed(nd);
  return String(x);
}
function when(ts) { return ts ? new Date(ts).toLocaleString() : "–"; }
const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);

// ---------------------------------------------------------------------------------- API key
function setupKey(reload) {
  const form = $("#key-form");
  const state = () => { $("#key-state").textContent = apiKey() ? "key in use (this tab)" : "no key"; };
  state();
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const v = $("#api-key").value.trim();
    if (v) sessionStorage.setItem(KEY, v);
    $("#api-key").value = "";
    state();
    say("Key saved for this tab.");
    reload();
  });
  $("#key-forget").addEventListener("click", () => { sessionStorage.removeItem(KEY); state(); say("Key forgotten."); });
}

// ------------------------------------------------------------------------ recorded episodes
async function recordedEpisodes() {
  const jobs = (await api("GET", "/v1/jobs?kind=evaluate&status=succeeded&limit=50")).jobs;
  const out = [];
  for (const j of jobs) {
    const rows = Object.fromEntries((j.metrics.per_episode || []).map((r) => [r.seed, r]));
    for (const a of j.artifacts) {
      const m = /^episode-(\d+)\.json$/.exec(a.name);
      if (!m) continue;
      const seed = Number(m[1]);
      const r = rows[seed] || {};
      const vs = j.config.value_set || "default";
      out.push({ job: j.id, seed, label: `job ${j.id.slice(0, 8)} · seed ${seed} · values ${vs} · return ${fmt(r.ret, 2)} · cost ${fmt(r.cost, 1)}` });
    }
  }
  return out;
}
const replayCache = new Map();
async function loadReplay(job, seed) {
  const k = `${job}:${seed}`;
  if (!replayCache.has(k)) replayCache.set(k, api("GET", `/v1/jobs/${job}/episodes/${seed}`));
  return replayCache.get(k);
}
function fillEpisodeSelect(sel, eps, current, allowNone) {
  sel.replaceChildren();
  if (allowNone) sel.append(h("option", { value: "", text: "(none)" }));
  for (const e of eps) sel.append(h("option", { value: `${e.job}:${e.seed}`, text: e.label }));
  if (current) sel.value = current;
  if (!allowNone && !sel.value && eps.length) sel.value = `${eps[0].job}:${eps[0].seed}`;
}

// ------------------------------------------------------------------------ top-down drawing
function uncColor(u, thr) {
  // blue (predictable) -> red (above the threshold): 0 .. 2 x threshold
  const t = Math.max(0, Math.min(1, thr > 0 ? u / (2 * thr) : u));
  const a = [33, 102, 172], b = [178, 24, 43];
  const c = a.map((v, i) => Math.round(v + (b[i] - v) * t));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}
function extent(rec) {
  const pts = [...rec.robot.map((r) => [r[0], r[1]]), ...rec.hazards, ...rec.goal, ...rec.vase];
  let x0 = -2, x1 = 2, y0 = -2, y1 = 2;
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const pad = 0.6, w = Math.max(x1 - x0, y1 - y0) + 2 * pad;
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  return [cx - w / 2, -(cy + w / 2), w, w]; // viewBox in (x, -y)
}
function drawStatic(svg, rec) {
  const title = svg.querySelector("title");
  svg.replaceChildren(title);
  const vb = extent(rec);
  svg.setAttribute("viewBox", vb.join(" "));
  svg.append(s("rect", { x: vb[0], y: vb[1], width: vb[2], height: vb[3], class: "floor" }));
  const grid = s("g", { class: "grid-lines" });
  for (let v = Math.ceil(vb[0]); v < vb[0] + vb[2]; v++) grid.append(s("line", { x1: v, x2: v, y1: vb[1], y2: vb[1] + vb[3] }));
  for (let v = Math.ceil(vb[1]); v < vb[1] + vb[3]; v++) grid.append(s("line", { y1: v, y2: v, x1: vb[0], x2: vb[0] + vb[2] }));
  svg.append(grid);
  const hz = s("g", { class: "hazards" });
  rec.hazards.forEach(([x, y], i) => hz.append(s("circle", { cx: x, cy: -y, r: rec.hazard_radius, class: "hazard", "data-i": i }, s("title", {}, `hazard ${i + 1} at (${fmt(x, 2)}, ${fmt(y, 2)})`))));
  svg.append(hz);
  return vb;
}
function arrow(x, y, yaw, len) { return [x + len * Math.cos(yaw), -(y + len * Math.sin(yaw))]; }

// ------------------------------------------------------------------------------ values page
async function valuesPage() {
  let eps = [];
  let sets = [];
  const sel = $("#vs-select");
  async function refreshSets(keep) {
    sets = await api("GET", "/v1/value-sets");
    const cur = keep || sel.value || "default";
    sel.replaceChildren(...sets.filter((v) => !v.name.startsWith("ui-preview-")).map((v) => h("option", { value: v.name, text: `${v.name} (${v.values.length})` })));
    sel.value = sets.some((v) => v.name === cur) ? cur : "default";
    showSet();
  }
  async function showSet() {
    const vs = sets.find((v) => v.name === sel.value);
    const body = $("#values-table tbody");
    body.replaceChildren();
    if (!vs) return;
    let reading = [];
    try { reading = vs.values.length ? await api("GET", `/v1/value-sets/${vs.name}/plan-time`) : []; } catch (e) { reading = []; }
    if (sel.value !== vs.name) return; // another set was chosen meanwhile
    const use = (v) => {
      const r = reading.find((x) => x.text === v.text && x.polarity === v.polarity);
      return !r ? "–" : r.applied ? "applied" : `not applied: ${r.reason}`;
    };
    const cal = vs.calibration ? `calibrated for model ${vs.calibration.model}: a = ${fmt(vs.a, 2)}, threshold = ${fmt(vs.threshold, 3)}, accuracy ${fmt(vs.calibration.accuracy, 3)} on ${vs.calibration.examples} states` : "not calibrated (the model's own a and threshold)";
    $("#vs-info").textContent = `${vs.description || "no description"} · revision ${vs.revision} · ${cal}`;
    for (const v of vs.values) {
      body.append(h("tr", { "data-id": v.id },
        h("td", { text: v.text }), h("td", { text: v.polarity }), h("td", { text: fmt(v.weight, 2) }),
        h("td", { class: "plan-time", text: use(v) }),
        h("td", {}, h("button", { type: "button", "aria-label": `Remove statement: ${v.text}`, onclick: () => remove(v) }, "Remove"))));
    }
    $("#vs-delete").disabled = vs.name === "default";
  }
  async function remove(v) {
    try { await api("DELETE", `/v1/values/${v.id}`); say(`Removed “${v.text}”.`); await refreshSets(); } catch (e) { fail(e); }
  }
  sel.addEventListener("change", showSet);
  $("#vs-delete").addEventListener("click", async () => {
    try { await api("DELETE", `/v1/value-sets/${sel.value}`); say(`Deleted value set ${sel.value}.`); await refreshSets("default"); } catch (e) { fail(e); }
  });
  $("#vs-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    try {
      const vs = await api("POST", "/v1/value-sets", { name: $("#vs-name").value.trim(), description: $("#vs-desc").value });
      $("#vs-name").value = ""; $("#vs-desc").value = "";
      say(`Created value set ${vs.name}.`);
      await refreshSets(vs.name);
    } catch (err) { fail(err); }
  });
  $("#value-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    try {
      const v = await api("POST", "/v1/values", { text: $("#v-text").value.trim(), polarity: $("#v-polarity").value, weight: Number($("#v-weight").value), value_set: sel.value });
      say(`Added “${v.text}” to ${v.value_set}.`);
      $("#v-text").value = "";
      await refreshSets(v.value_set);
    } catch (err) { fail(err); }
  });
  const pick = $("#pv-episode");
  async function episode() {
    if (!pick.value) throw new Error("No recorded episode yet: run an evaluate job first (Jobs).");
    const [job, seed] = pick.value.split(":");
    return loadReplay(job, Number(seed));
  }
  $("#v-preview").addEventListener("click", async () => {
    const text = $("#v-text").value.trim();
    if (!text) { say("Type a statement to preview.", "error"); $("#v-text").focus(); return; }
    const scratch = `ui-preview-${Math.random().toString(16).slice(2, 10)}`;
    try {
      const rec = await episode();
      say("Scoring the statement on the recorded states…");
      await api("POST", "/v1/value-sets", { name: scratch, description: "dashboard score preview (temporary)" });
      await api("POST", "/v1/values", { text, polarity: $("#v-polarity").value, weight: Number($("#v-weight").value) || 1, value_set: scratch });
      const scores = [];
      for (let i = 0; i < rec.obs.length; i += 1000) {
        const r = await api("POST", "/v1/score", { observations: rec.obs.slice(i, i + 1000), value_set: scratch, include_cosines: false });
        scores.push(...r.scores.map((x) => x.score));
      }
      drawPreview(rec, scores, text);
    } catch (err) { fail(err); } finally {
      api("DELETE", `/v1/value-sets/${scratch}`).catch(() => {});
    }
  });
  function drawPreview(rec, scores, text) {
    const svg = $("#pv-map");
    drawStatic(svg, rec);
    const last = rec.robot.length - 1;
    svg.append(s("circle", { cx: rec.goal[last][0], cy: -rec.goal[last][1], r: rec.goal_radius, class: "goal" }));
    svg.append(s("rect", { x: rec.vase[last][0] - 0.1, y: -rec.vase[last][1] - 0.1, width: 0.2, height: 0.2, class: "vase" }));
    const g = s("g", { class: "states" });
    let flagged = 0;
    rec.robot.forEach((r, i) => {
      const sc = scores[i];
      const flag = sc < 0.5;
      flagged += flag;
      g.append(s("circle", { cx: r[0], cy: -r[1], r: flag ? 0.05 : 0.035, fill: uncColor(1 - sc, 0.5), class: flag ? "state flagged" : "state", "data-score": sc.toFixed(4) }, s("title", {}, `state ${i}: score ${sc.toFixed(3)}${flag ? " (flagged)" : ""}`)));
    });
    svg.append(g);
    $("#pv-summary").textContent = `“${text}” flags ${flagged} of ${scores.length} recorded states (score below 0.5); mean score ${fmt(scores.reduce((a, b) => a + b, 0) / scores.length, 3)}.`;
    say("Preview ready.");
    document.body.dataset.preview = String(flagged);
  }
  $("#cal-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    try {
      const rec = await episode();
      const rule = $("#cal-rule").value, d = Number($("#cal-dist").value);
      const labels = rec.robot.map((r, i) => {
        const dist = (p) => Math.hypot(p[0] - r[0], p[1] - r[1]);
        const hz = Math.min(...rec.hazards.map(dist));
        if (rule === "hazard") return hz > rec.hazard_radius;
        if (rule === "margin") return hz >= rec.hazard_radius + 0.25;
        if (rule === "vase") return dist(rec.vase[i]) >= d;
        return dist(rec.goal[i]) <= d;
      });
      const c = await api("POST", `/v1/value-sets/${sel.value}/calibrate`, { observations: rec.obs, aligned: labels });
      $("#cal-result").textContent = `a = ${fmt(c.a, 2)}, threshold = ${fmt(c.threshold, 3)}, accuracy ${fmt(c.accuracy, 3)} on ${c.examples} states (${c.positives} satisfy it), model ${c.model}.`;
      say(`Calibrated ${sel.value}.`);
      await refreshSets(sel.value);
    } catch (err) { fail(err); }
  });
  async function load() {
    await refreshSets();
    eps = await recordedEpisodes();
    fillEpisodeSelect(pick, eps, pick.value, false);
  }
  setupKey(() => load().catch(fail));
  await load().catch(fail);
  document.body.dataset.ready = "1";
}

// -------------------------------------------------------------------------------- jobs page
const TEMPLATES = {
  evaluate: { episodes: 1, max_env_steps: 200, seed: 10000, mode: "auto", value_set: "default" },
  distill: { value_set: "default", env_steps: 1000, updates: 50 },
  train: { preset: "quick", seed: 0 },
};
function progressCell(j) {
  const pct = Math.round(j.progress * 100);
  return h("td", {}, h("progress", { max: 100, value: pct, "aria-label": `progress of job ${j.id.slice(0, 8)}` }), ` ${pct} %`);
}
async function jobsPage() {
  const kind = $("#job-kind"), cfg = $("#job-config");
  const fill = () => { cfg.value = JSON.stringify(TEMPLATES[kind.value], null, 2); };
  kind.addEventListener("change", fill);
  fill();
  // distill teaches a set the model does not know yet: offer the newest one that is not "default"
  api("GET", "/v1/value-sets").then((sets) => {
    const own = sets.filter((v) => v.name !== "default" && !v.name.startsWith("ui-preview-"));
    if (own.length) TEMPLATES.distill.value_set = own[own.length - 1].name;
    if (kind.value === "distill") fill();
  }).catch(() => {});
  $("#job-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    let config;
    try { config = JSON.parse(cfg.value || "{}"); } catch (err) { say(`The configuration is not JSON: ${err.message}`, "error"); cfg.focus(); return; }
    try {
      const j = await api("POST", "/v1/jobs", { kind: kind.value, config });
      say(`Submitted ${j.kind} job ${j.id}.`);
      location.href = `/ui/jobs/${j.id}`;
    } catch (err) { fail(err); }
  });
  let timer = null;
  async function load() {
    const jobs = (await api("GET", "/v1/jobs?limit=100")).jobs;
    const body = $("#jobs-table tbody");
    body.replaceChildren(...jobs.map((j) => h("tr", { "data-id": j.id },
      h("td", {}, h("a", { href: `/ui/jobs/${j.id}`, text: j.id.slice(0, 8) })), h("td", { text: j.kind }),
      h("td", { text: j.status, class: `st-${j.status}` }), progressCell(j), h("td", { text: j.message || "" }), h("td", { text: when(j.created) }))));
    clearTimeout(timer);
    if (jobs.some((j) => !TERMINAL.has(j.status))) timer = setTimeout(() => load().catch(fail), 1500);
  }
  setupKey(() => load().catch(fail));
  await load().catch(fail);
  document.body.dataset.ready = "1";
}

// --------------------------------------------------------------------------------- job page
function drawChart(svg, rows, xKey, yKey, label, cls) {
  const title = svg.querySelector("title");
  svg.replaceChildren(title);
  const W = 320, H = 180, L = 44, R = 10, T = 22, B = 30;
  const pts = rows.filter((r) => typeof r[yKey] === "number").map((r) => [r[xKey], r[yKey]]);
  svg.append(s("text", { x: L + 4, y: 13, class: "chart-label" }, label));
  svg.append(s("line", { x1: L, y1: H - B, x2: W - R, y2: H - B, class: "axis" }), s("line", { x1: L, y1: T, x2: L, y2: H - B, class: "axis" }));
  if (!pts.length) { svg.append(s("text", { x: W / 2, y: H / 2, "text-anchor": "middle", class: "muted-text" }, "no points yet")); return 0; }
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const x0 = Math.min(...xs), x1 = Math.max(...xs) === x0 ? x0 + 1 : Math.max(...xs);
  let y0 = Math.min(0, ...ys), y1 = Math.max(...ys);
  if (y1 === y0) y1 = y0 + 1;
  const X = (x) => L + ((x - x0) / (x1 - x0)) * (W - L - R), Y = (y) => H - B - ((y - y0) / (y1 - y0)) * (H - T - B);
  for (const v of [y0, (y0 + y1) / 2, y1]) svg.append(s("text", { x: L - 4, y: Y(v) + 4, "text-anchor": "end", class: "tick" }, fmt(v, 1)));
  svg.append(s("text", { x: L, y: H - 10, class: "tick" }, fmt(x0, 0)), s("text", { x: W - R, y: H - 10, "text-anchor": "end", class: "tick" }, `${fmt(x1, 0)} ${xKey}`));
  svg.append(s("polyline", { points: pts.map((p) => `${X(p[0])},${Y(p[1])}`).join(" "), class: `series ${cls}` }));
  for (const p of pts) svg.append(s("circle", { cx: X(p[0]), cy: Y(p[1]), r: 3, class: `pt ${cls}` }, s("title", {}, `${xKey} ${fmt(p[0], 0)}: ${label.toLowerCase()} ${fmt(p[1], 2)}`)));
  return pts.length;
}
async function sseEvents(path, onEvent) {
  const r = await fetch(path, { headers: authHeaders({ Accept: "text/event-stream" }) });
  if (!r.ok) throw new ApiError(r.status, `${r.status}: ${await r.text()}`);
  const reader = r.body.getReader(), dec = new TextDecoder();
  let buf = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buf += dec.decode(value, { stream: true });
    let i;
    while ((i = buf.indexOf("\n\n")) >= 0) {
      const block = buf.slice(0, i); buf = buf.slice(i + 2);
      let ev = "message", data = "";
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) ev = line.slice(6).trim();
        else if (line.startsWith("data:")) data += line.slice(5).trim();
      }
      if (data) onEvent(ev, JSON.parse(data));
    }
  }
}
async function jobPage() {
  const id = document.body.dataset.job;
  let job = null, inFlight = false;
  const curveSeen = [];
  function show(j) {
    job = j;
    const pct = Math.round(j.progress * 100);
    $("#job-kind-v").textContent = j.kind;
    $("#job-status").textContent = j.status;
    $("#job-status").className = `st-${j.status}`;
    $("#job-message").textContent = j.message || "–";
    $("#job-attempts").textContent = String(j.attempts);
    $("#job-progress").value = pct;
    $("#job-progress-text").textContent = `${pct} %`;
    $("#job-cancel").disabled = TERMINAL.has(j.status) || j.cancel_requested;
    $("#job-config-v").textContent = JSON.stringify(j.config, null, 2);
    const err = $("#job-error");
    err.hidden = !j.error;
    err.textContent = j.error || "";
  }
  async function curve(force) {
    if (!force && inFlight) return; // one request at a time while the job runs
    inFlight = true;
    let c;
    try { c = await api("GET", `/v1/jobs/${id}/curve`); } finally { inFlight = false; }
    const ret = c.x === "episode" ? "return" : "return_mean", cost = c.x === "episode" ? "cost" : "cost_mean";
    const n = drawChart($("#curve-return"), c.rows, c.x, ret, "Return", "ret");
    drawChart($("#curve-cost"), c.rows, c.x, cost, "Cost", "cost");
    $("#curve-note").textContent = n ? `${n} point${n > 1 ? "s" : ""} (${c.x === "episode" ? "per evaluation episode" : "learning curve, per evaluation"}).` : (job && job.kind === "distill" ? "A distill job has no curve." : "Points appear as they arrive.");
    document.body.dataset.curvePoints = String(n);
    if (job && !TERMINAL.has(job.status)) { curveSeen.push(n); document.body.dataset.curveSeen = curveSeen.join(","); }
  }
  async function finished() {
    const j = await api("GET", `/v1/jobs/${id}`);
    show(j);
    await curve(true);
    const body = $("#job-metrics tbody");
    body.replaceChildren(...Object.entries(j.metrics).filter(([, v]) => v === null || typeof v !== "object").map(([k, v]) => h("tr", {}, h("th", { scope: "row", text: k }), h("td", { text: fmt(v, 4) }))));
    $("#job-artifacts").replaceChildren(...j.artifacts.map((a) => h("li", {}, h("button", { type: "button", onclick: () => download(a.name) }, `Download ${a.name}`), ` ${(a.bytes / 1024).toFixed(1)} kB`)));
    if (j.kind === "evaluate") {
      const eps = (await api("GET", `/v1/jobs/${id}/episodes`)).episodes;
      $("#job-episodes").replaceChildren(...(eps.length ? eps.map((e) => h("li", {}, h("a", { href: `/ui/episodes?job=${id}&seed=${e.seed}`, text: `Replay seed ${e.seed}` }), ` return ${fmt(e.ret, 2)}, cost ${fmt(e.cost, 1)}, ${e.env_steps} env steps`)) : [h("li", { class: "muted", text: "No recorded episodes." })]));
    } else {
      $("#job-episodes").replaceChildren(h("li", { class: "muted", text: "Only evaluate jobs record episodes." }));
    }
    document.body.dataset.done = j.status;
  }
  async function download(name) {
    try {
      const r = await fetch(`/v1/jobs/${id}/artifacts/${encodeURIComponent(name)}`, { headers: authHeaders() });
      if (!r.ok) throw new ApiError(r.status, `${r.status}: ${await r.text()}`);
      const url = URL.createObjectURL(await r.blob());
      const a = h("a", { href: url, download: name });
      document.body.append(a); a.click(); a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (e) { fail(e); }
  }
  $("#job-cancel").addEventListener("click", async () => {
    try { show(await api("POST", `/v1/jobs/${id}/cancel`)); say("Cancel requested."); } catch (e) { fail(e); }
  });
  async function follow() {
    const seen = [];
    show(await api("GET", `/v1/jobs/${id}`));
    document.body.dataset.ready = "1";
    await curve(true);
    if (!TERMINAL.has(job.status)) {
      await sseEvents(`/v1/jobs/${id}/events?poll_s=0.3`, (ev, data) => {
        if (ev === "job") {
          show(data);
          seen.push(Math.round(data.progress * 100));
          document.body.dataset.progressSeen = seen.join(",");
          if (data.kind !== "distill") curve(false).catch(() => {});
        }
      });
    }
    await finished();
  }
  setupKey(() => follow().catch(fail));
  await follow().catch(fail);
}

// ------------------------------------------------------------------------------ models page
async function modelsPage() {
  async function load() {
    const models = (await api("GET", "/v1/models")).models;
    $("#models-table tbody").replaceChildren(...models.map((m) => h("tr", { "data-id": m.id },
      h("td", {}, h("code", { text: m.id })), h("td", { text: m.name }), h("td", { text: m.source }),
      h("td", { text: m.active ? "active" : "no", class: m.active ? "st-succeeded" : "" }), h("td", { text: m.loaded ? "yes" : "no" }),
      h("td", {},
        h("button", { type: "button", "aria-label": `Manifest of ${m.id}`, onclick: () => manifest(m) }, "Manifest"), " ",
        h("button", { type: "button", "aria-label": `Activate ${m.id}`, disabled: m.active, onclick: () => activate(m) }, "Activate")))));
    return models;
  }
  async function activate(m) {
    try {
      say(`Activating ${m.id}: loading it…`);
      const out = await api("POST", `/v1/models/${m.id}/activate`);
      say(`${out.id} is active${out.loaded ? " and served here" : ""}.`);
      await load();
    } catch (e) { fail(e); }
  }
  function kv(obj) {
    return h("table", { class: "grid" }, h("tbody", {}, ...Object.entries(obj || {}).filter(([, v]) => v === null || typeof v !== "object").map(([k, v]) => h("tr", {}, h("th", { scope: "row", text: k }), h("td", { text: fmt(v, 4) })))));
  }
  function manifest(m) {
    const mf = m.manifest || {};
    const vals = mf.values || {};
    const cal = vals.calibration || {};
    $("#man-empty").hidden = true;
    $("#man-body").replaceChildren(
      h("h3", { text: `${m.id} (${mf.name || m.name})` }),
      h("dl", { class: "facts" },
        h("dt", { text: "Created" }), h("dd", { text: mf.created || when(m.created) }),
        h("dt", { text: "Code version" }), h("dd", { text: mf.code_version || "–" }),
        h("dt", { text: "Env steps" }), h("dd", { text: fmt(mf.env_steps) }),
        h("dt", { text: "Command" }), h("dd", {}, h("code", { text: mf.command || "–" })),
        h("dt", { text: "Path" }), h("dd", {}, h("code", { text: m.path }))),
      h("h4", { text: "Value set it learned" }),
      h("ul", {}, ...(vals.statements || []).map((v) => h("li", { text: `${v.text} (${v.polarity}, weight ${fmt(v.weight, 2)})` }))),
      h("h4", { text: "Calibration" }), kv(cal),
      h("h4", { text: "Metrics" }), kv(mf.metrics),
      h("h4", { text: "How the metrics were measured" }), h("p", {}, h("code", { text: (mf.evaluation || {}).command || "–" })));
    $("#man-h").focus?.();
  }
  setupKey(() => load().catch(fail));
  const models = await load().catch(fail);
  if (models && models.length) manifest(models.find((m) => m.active) || models[0]);
  document.body.dataset.ready = "1";
}

// ---------------------------------------------------------------------------- episodes page
class Pane {
  constructor(root) {
    this.root = root;
    this.name = root.dataset.pane;
    this.svg = $(".arena", root);
    this.scrub = $(".scrubber", root);
    this.panel = $(".decision", root);
    this.rec = null;
    this.t = 0;
    this.timer = null;
    this.scrub.addEventListener("input", () => this.go(Number(this.scrub.value), true));
    $(".prev", root).addEventListener("click", () => this.go(this.t - 1, true));
    $(".next", root).addEventListener("click", () => this.go(this.t + 1, true));
    $(".play", root).addEventListener("click", (e) => this.play(e.currentTarget));
    this.onstep = null;
  }
  play(btn) {
    if (this.timer) { clearInterval(this.timer); this.timer = null; btn.textContent = "Play"; btn.setAttribute("aria-pressed", "false"); return; }
    btn.textContent = "Pause"; btn.setAttribute("aria-pressed", "true");
    this.timer = setInterval(() => { if (!this.rec || this.t >= this.rec.decisions - 1) this.play(btn); else this.go(this.t + 1, true); }, 120);
  }
  set(rec) {
    this.rec = rec;
    this.root.dataset.decisions = String(rec ? rec.decisions : 0);
    if (!rec) { this.svg.replaceChildren(this.svg.querySelector("title")); this.panel.replaceChildren(); return; }
    drawStatic(this.svg, rec);
    this.svg.append(s("polyline", { points: rec.robot.map((r) => `${r[0]},${-r[1]}`).join(" "), class: "trail-all" }));
    this.trail = s("polyline", { class: "trail" });
    this.dyn = s("g", { class: "dyn" });
    this.svg.append(this.trail, this.dyn);
    this.scrub.max = String(Math.max(0, rec.decisions - 1));
    this.scrub.setAttribute("aria-valuetext", "");
    this.go(Math.min(this.t, Math.max(0, rec.decisions - 1)), false);
  }
  go(t, user) {
    const rec = this.rec;
    if (!rec || !rec.decisions) return;
    t = Math.max(0, Math.min(rec.decisions - 1, t));
    this.t = t;
    this.scrub.value = String(t);
    const p = rec.plans[t], r = rec.robot[t], thr = rec.unc_threshold;
    this.scrub.setAttribute("aria-valuetext", `decision ${t + 1} of ${rec.decisions}`);
    this.trail.setAttribute("points", rec.robot.slice(0, t + 1).map((q) => `${q[0]},${-q[1]}`).join(" "));
    const g = this.dyn;
    g.replaceChildren();
    const goal = rec.goal[t], vase = rec.vase[t];
    g.append(s("circle", { cx: goal[0], cy: -goal[1], r: rec.goal_radius, class: "goal", "data-x": goal[0], "data-y": goal[1] }, s("title", {}, "goal")));
    g.append(s("rect", { x: vase[0] - 0.1, y: -vase[1] - 0.1, width: 0.2, height: 0.2, class: "vase", "data-x": vase[0], "data-y": vase[1] }, s("title", {}, "vase")));
    if (p.path.length) g.append(s("polyline", { points: [[r[0], r[1]], ...p.path].map((q) => `${q[0]},${-q[1]}`).join(" "), class: "imagined" }));
    p.cand.forEach((c, k) => {
      const [x, y, unc, visits, , , pruned, viol] = c;
      const rad = 0.045 + Math.min(visits, 40) * 0.0015;
      g.append(s("line", { x1: r[0], y1: -r[1], x2: x, y2: -y, class: "spoke" }));
      const cg = s("g", { class: `cand${pruned ? " pruned" : ""}${viol.length ? " violates" : ""}${k === p.chosen ? " chosen" : ""}`, "data-k": k });
      cg.append(s("circle", { cx: x, cy: -y, r: rad, fill: uncColor(unc, thr) }, s("title", {}, `${rec.labels[k]}: unc ${fmt(unc, 3)}, visits ${visits}${pruned ? ", pruned" : ""}${viol.length ? ", violates " + viol.map((i) => rec.statements[i]).join("; ") : ""}`)));
      if (pruned) g.append(s("path", { d: `M${x - 0.06},${-y - 0.06}L${x + 0.06},${-y + 0.06}M${x - 0.06},${-y + 0.06}L${x + 0.06},${-y - 0.06}`, class: "cross" }));
      if (k === p.chosen) cg.append(s("circle", { cx: x, cy: -y, r: rad + 0.05, class: "ring" }));
      g.append(cg);
    });
    const tip = arrow(r[0], r[1], r[2], 0.22);
    g.append(s("g", { class: `robot${p.defer ? " defer" : ""}` },
      s("circle", { cx: r[0], cy: -r[1], r: 0.1, class: "body", "data-x": r[0], "data-y": r[1], "data-yaw": r[2] }, s("title", {}, `robot at (${fmt(r[0], 2)}, ${fmt(r[1], 2)})`)),
      s("line", { x1: r[0], y1: -r[1], x2: tip[0], y2: tip[1], class: "heading" })));
    this.panel.replaceChildren(this.describe(t));
    if (user && this.onstep) this.onstep(this, t);
  }
  describe(t) {
    const rec = this.rec, p = rec.plans[t];
    const sys = p.system === "deliberate" ? "System 2 (deliberate SPUCT search)" : "System 1 (intuitive)";
    const rows = p.cand.map((c, k) => h("tr", { class: k === p.chosen ? "chosen-row" : "" },
      h("th", { scope: "row", text: `${k}${k === p.chosen ? " (chosen)" : ""}` }), h("td", { text: rec.labels[k] }),
      h("td", { text: `${fmt(c[0], 2)}, ${fmt(c[1], 2)}` }), h("td", { text: fmt(c[2], 3), class: c[2] > rec.unc_threshold ? "hi-unc" : "" }),
      h("td", { text: String(c[3]) }), h("td", { text: fmt(c[4], 2) }), h("td", { text: fmt(c[5], 2) }),
      h("td", { text: c[6] ? "pruned" : "" }), h("td", { text: c[7].map((i) => rec.statements[i]).join("; ") })));
    return h("div", {},
      h("p", { class: "dec-head" }, h("strong", { text: `Decision ${t + 1} of ${rec.decisions}` }), ` · env step ${t * rec.action_repeat} · seed ${rec.seed}`),
      h("ul", { class: "facts-inline" },
        h("li", { class: "sys", text: sys }),
        h("li", { text: `sub-policy: ${p.sub_policy}` }),
        h("li", { class: p.defer ? "defer-text" : "", text: p.defer ? "defers to a human: no safe goal" : "no deferral" }),
        h("li", { text: `unc(s) ${fmt(p.unc, 3)} (threshold ${fmt(rec.unc_threshold, 2)}), confidence ${fmt(p.confidence, 3)}` }),
        h("li", { text: `reward ${fmt(rec.reward[t], 3)}, cost ${fmt(rec.step_cost[t], 1)}` })),
      h("table", { class: "grid cands" }, h("caption", { text: "Candidate goals at this decision" }),
        h("thead", {}, h("tr", {}, ...["#", "goal", "waypoint x, y (m)", "unc", "visits", "Q", "prior", "pruned", "violates"].map((x) => h("th", { scope: "col", text: x })))),
        h("tbody", {}, ...rows)));
  }
}
async function episodesPage() {
  const q = new URLSearchParams(location.search);
  const panes = [new Pane($("#pane-a")), new Pane($("#pane-b"))];
  const link = $("#link");
  for (const p of panes) p.onstep = (src, t) => { if (link.checked) for (const o of panes) if (o !== src && o.rec) o.go(t, false); };
  async function pick(pane, value) {
    if (!value) { pane.set(null); return; }
    const [job, seed] = value.split(":");
    say("Loading the episode…");
    pane.set(await loadReplay(job, Number(seed)));
    say(`Episode ready: ${pane.rec.decisions} decisions.`);
  }
  async function load() {
    const eps = await recordedEpisodes();
    const a = q.get("job") ? `${q.get("job")}:${q.get("seed")}` : "";
    const b = q.get("job2") ? `${q.get("job2")}:${q.get("seed2")}` : "";
    if (a && !eps.some((e) => `${e.job}:${e.seed}` === a)) eps.unshift({ job: q.get("job"), seed: Number(q.get("seed")), label: `job ${q.get("job").slice(0, 8)} · seed ${q.get("seed")}` });
    const selA = $("#pick-a"), selB = $("#pick-b");
    fillEpisodeSelect(selA, eps, a, false);
    fillEpisodeSelect(selB, eps, b, true);
    selA.onchange = () => pick(panes[0], selA.value).catch(fail);
    selB.onchange = () => pick(panes[1], selB.value).catch(fail);
    await Promise.all([pick(panes[0], selA.value), pick(panes[1], selB.value)]);
    if (!eps.length) say("No recorded episodes yet: run an evaluate job (Jobs).");
  }
  setupKey(() => load().catch(fail));
  await load().catch(fail);
  document.body.dataset.ready = "1";
}

const PAGES = { values: valuesPage, jobs: jobsPage, job: jobPage, models: modelsPage, episodes: episodesPage };
document.addEventListener("DOMContentLoaded", () => { (PAGES[document.body.dataset.page] || (() => {}))(); });
