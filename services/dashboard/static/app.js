// fgc dashboard: live overview (server-sent events), live tail, coverage refresh, login and controls.
// Plain JS, no build. Everything from the bus is shown with textContent, never as HTML.
"use strict";

const $ = (sel, root = document) => root.querySelector(sel);

function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") el.className = v;
    else el.setAttribute(k, v);
  }
  for (const c of children) {
    if (c === null || c === undefined) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

const fmt = (v, digits = 2) => (typeof v === "number" ? v.toFixed(digits) : "–");
const age = (s) => (s === null || s === undefined ? "–" : s < 120 ? `${s.toFixed(0)} s ago` : `${(s / 60).toFixed(0)} min ago`);
const bytes = (n) => {
  if (typeof n !== "number") return "–";
  const u = ["B", "KiB", "MiB", "GiB", "TiB"];
  let i = 0;
  while (n >= 1024 && i < u.length - 1) { n /= 1024; i++; }
  return `${n.toFixed(i ? 1 : 0)} ${u[i]}`;
};
const text = (id, v) => { const el = document.getElementById(id); if (el) el.textContent = v; };
const csrf = () => $('meta[name="csrf"]').content;

// ---- overview ---------------------------------------------------------------------------------------
function setNeedle(id, deg, pitch) {
  const el = document.getElementById(id);
  if (!el) return;
  if (typeof deg !== "number") { el.style.display = "none"; return; }
  el.style.display = "";
  // yaw: 0° up, clockwise; pitch: 0° to the right, up positive
  el.setAttribute("transform", pitch ? `rotate(${-deg})` : `rotate(${deg})`);
}

function drawTicks() {
  const g = $("#dial-yaw .ticks");
  if (!g || g.childElementCount) return;
  for (let d = 0; d < 360; d += 30) {
    const t = document.createElementNS("http://www.w3.org/2000/svg", "line");
    t.setAttribute("x1", 0); t.setAttribute("y1", -52); t.setAttribute("x2", 0); t.setAttribute("y2", d % 90 ? -47 : -43);
    t.setAttribute("transform", `rotate(${d})`);
    g.append(t);
  }
}

function plot(hist) {
  const W = 600, H = 160;
  // the axis spans the data held (at least a minute), so a fresh start is not a sliver at the right
  const first = hist.t.length ? hist.t[0] : hist.span_s, offset = Math.max(0, Math.min(first, hist.span_s - 60));
  const span = hist.span_s - offset;
  const ys = hist.yaw.concat(hist.pitch.filter((p) => p !== null));
  const lo = Math.min(-10, ...ys), hi = Math.max(10, ...ys);
  const x = (t) => (((t - offset) / span) * W).toFixed(1);
  const y = (v) => (H - 4 - ((v - lo) / (hi - lo)) * (H - 8)).toFixed(1);
  $("#plot-yaw").setAttribute("points", hist.t.map((t, i) => `${x(t)},${y(hist.yaw[i])}`).join(" "));
  $("#plot-pitch").setAttribute("points", hist.t.map((t, i) => (hist.pitch[i] === null ? "" : `${x(t)},${y(hist.pitch[i])}`)).join(" "));
  const g = $("#plot-rate");
  g.replaceChildren();
  const maxRate = Math.max(1, ...hist.rate), bw = (W * hist.rate_bucket_s) / span;
  hist.rate.forEach((n, i) => {
    const x0 = ((i * hist.rate_bucket_s - offset) / span) * W;
    if (!n || x0 < 0) return;
    const r = document.createElementNS("http://www.w3.org/2000/svg", "rect");
    const bh = (n / maxRate) * (H * 0.4);
    r.setAttribute("x", x0.toFixed(1)); r.setAttribute("width", Math.max(1, bw - 1).toFixed(1));
    r.setAttribute("y", (H - bh).toFixed(1)); r.setAttribute("height", bh.toFixed(1)); r.setAttribute("class", "rate");
    g.append(r);
  });
  text("plot-range", `last ${span < 120 ? `${Math.round(span)} s` : `${Math.round(span / 60)} min`}, ${lo.toFixed(0)}…${hi.toFixed(0)}°`);
}

function thumb(cam) {
  const l = cam.latest;
  if (!l || !l.thumbnail) return h("div", { class: "nothumb" }, "no image yet");
  return h("a", { href: `/captures/${l.capture_id}` },
    h("img", { src: `/api/captures/${l.capture_id}/${cam.label}/thumbnail`, alt: `${cam.label} latest`, class: "thumb" }));
}

const pick = (s, ...keys) => { for (const k of keys) if (s[k] !== undefined) return s[k]; return undefined; };

function settingsView(s) {
  const fmtName = pick(s, "PixelFormat", "pixel_format"), w = pick(s, "Width", "width"), hh = pick(s, "Height", "height");
  const exp = pick(s, "ExposureTime", "ExposureTimeAbs", "exposure_us"), gain = pick(s, "Gain", "gain_db", "gain_raw");
  const summary = [fmtName, w && hh ? `${w}×${hh}` : null, exp !== undefined ? `exposure ${exp} µs` : null,
    gain !== undefined ? `gain ${gain}` : null].filter(Boolean).join(" · ") || "–";
  const all = Object.entries(s);
  if (!all.length) return summary;
  return h("details", {}, h("summary", {}, summary),
    h("ul", { class: "settings" }, ...all.map(([k, v]) => h("li", {}, `${k}: ${typeof v === "object" ? JSON.stringify(v) : v}`))));
}

function renderCameras(cams) {
  const root = $("#cameras");
  root.replaceChildren(...cams.map((c) => {
    const s = c.settings || {}, st = c.stats || {};
    return h("div", { class: `card camera ${c.online ? "ok" : "bad"}`, "data-label": c.label, "data-online": c.online ? "1" : "0" },
      h("h3", {}, c.label, " ", h("span", { class: "badge camera-state" }, c.online ? "online" : "offline")),
      thumb(c),
      h("dl", { class: "kv" },
        h("dt", {}, "since"), h("dd", {}, age(c.since_s)),
        c.reason ? h("dt", {}, "reason") : null, c.reason ? h("dd", {}, c.reason) : null,
        h("dt", {}, "device"), h("dd", {}, [c.model, c.serial, c.address].filter(Boolean).join(" · ") || "–"),
        h("dt", {}, "settings"), h("dd", {}, settingsView(s)),
        h("dt", {}, "frames"), h("dd", {}, `${st.frames ?? "–"} (incomplete ${st.incomplete ?? 0}, timeouts ${st.timeouts ?? 0}, reconnects ${st.reconnects ?? 0})`),
        h("dt", {}, "latest"), h("dd", {}, c.latest ? age(c.latest.age_s) : "–")));
  }));
}

function rows(tbody, items, cells) {
  tbody.replaceChildren(...items.map((it) => h("tr", {}, ...cells(it).map((c) => h("td", {}, c)))));
}

function renderOverview(s) {
  const m = s.motor, yaw = m.yaw && m.yaw.degrees, pitch = m.pitch && m.pitch.degrees, tgt = m.target;
  setNeedle("yaw-needle", yaw, false);
  setNeedle("pitch-needle", pitch, true);
  setNeedle("yaw-target", tgt && tgt.yaw_deg, false);
  setNeedle("pitch-target", tgt && tgt.pitch_deg, true);
  text("yaw-value", typeof yaw === "number" ? `${fmt(yaw)}°` : "–");
  text("pitch-value", typeof pitch === "number" ? `${fmt(pitch)}°` : "–");
  text("target-value", tgt ? `${fmt(tgt.yaw_deg)}° / ${fmt(tgt.pitch_deg)}°` : "none");
  text("motor-age", age(m.age_s) + (m.link && m.link.kind === "link_down" ? " · link down" : ""));
  const sc = s.scheduler;
  text("sched-mode", sc ? `${sc.mode} (code ${sc.control_code})` : "–");
  text("sched-condition", sc ? sc.condition : "no state");
  $("#sched-condition").className = sc ? `cond-${sc.condition}` : "";
  text("sched-phase", sc ? sc.phase : "–");
  text("sched-index", sc ? `${sc.grid_index} of ${sc.grid_size}` : "–");
  const nx = sc && sc.next_waypoint;
  text("sched-next", !nx ? "–" : nx.heading !== undefined ? `heading ${fmt(nx.heading, 1)}°` : `yaw ${nx.yaw_deg}°, pitch ${nx.pitch_deg}°`);
  text("sched-interval", sc ? `${sc.interval_s} s` : "–");
  text("sched-error", (sc && sc.last_error) || "none");
  text("cap-rate", String(s.captures.per_minute));
  text("img-rate", String(s.captures.stored_per_minute));
  text("cap-total", s.captures.total ?? "–");
  const d = s.disk || {};
  text("disk-free", d.free_bytes !== undefined ? `${bytes(d.free_bytes)} of ${bytes(d.total_bytes)}` : d.error || "–");
  text("spool-use", d.spool_files !== undefined ? `${d.spool_files} frames, ${bytes(d.spool_bytes)}` : "–");
  const rj = s.rejected || { count: 0 };
  text("rejected", rj.count ? `${rj.count} (last: ${rj.last.code} on ${rj.last.topic})` : "none");
  plot(s.history);
  renderCameras(s.cameras);
  rows($("#services tbody"), s.services, (v) => [v.name, h("span", { class: `badge ${v.online ? "ok" : "bad"}`, "data-service": v.name }, v.state), age(v.heard_s), v.version || "–", v.reason || ""]);
  rows($("#recent tbody"), s.captures.recent.slice(0, 10), (c) => [h("a", { href: `/trace/${c.capture_id}` }, c.capture_id.slice(-12)), age(c.age_s), `${fmt(c.yaw_deg)} / ${fmt(c.pitch_deg)}`, c.status, c.missing.join(", ")]);
  rows($("#errors tbody"), s.errors.slice(0, 10), (e) => [age(e.age_s), e.code, e.service, e.message]);
  rows($("#gaps tbody"), s.gaps.slice(0, 5), (g) => [age(g.age_s), g.source, String(g.missing)]);
}

function overview() {
  drawTicks();
  renderOverview(JSON.parse($("#initial").textContent));
  const es = new EventSource("/api/stream");
  es.addEventListener("snapshot", (ev) => {
    renderOverview(JSON.parse(ev.data));
    $("#live-dot").className = "dot on";
    text("live-text", `live · ${new Date().toLocaleTimeString()}`);
  });
  es.onerror = () => { $("#live-dot").className = "dot off"; text("live-text", "reconnecting…"); };
}

// ---- live tail --------------------------------------------------------------------------------------
function tail() {
  const form = $("#tail-filters"), body = $("#tail tbody");
  let paused = false;
  const params = new URLSearchParams(new FormData(form));
  for (const [k, v] of [...params]) if (!v) params.delete(k);
  const es = new EventSource(`/api/tail/stream?${params}`);
  es.addEventListener("event", (ev) => {
    if (paused) return;
    const e = JSON.parse(ev.data);
    body.prepend(h("tr", { "data-type": e.type }, h("td", {}, e.time.slice(11, 23)), h("td", {}, e.type), h("td", {}, e.topic), h("td", { class: "data" }, e.summary)));
    while (body.childElementCount > 300) body.lastElementChild.remove();
  });
  $("#tail-pause").addEventListener("click", (ev) => { paused = !paused; ev.target.textContent = paused ? "Resume" : "Pause"; });
}

// ---- coverage ---------------------------------------------------------------------------------------
function coverage() {
  const root = $("#coverage");
  setInterval(async () => {
    const r = await fetch(root.dataset.refresh, { headers: { Accept: "text/html" } });
    if (r.ok) root.innerHTML = await r.text(); // server-rendered, autoescaped fragment
  }, 5000);
}

// ---- login and controls -----------------------------------------------------------------------------
async function post(url, body) {
  const r = await fetch(url, {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf() },
    body: body === undefined ? "{}" : JSON.stringify(body),
    credentials: "same-origin",
  });
  let data = {};
  try { data = await r.json(); } catch (e) { /* empty body */ }
  return { status: r.status, data };
}

function login() {
  const form = $("#login-form");
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const { status, data } = await post("/api/login", { password: $("#password").value });
    if (status === 200) location.href = form.dataset.next || "/";
    else text("login-error", data.detail ? String(typeof data.detail === "string" ? data.detail : "invalid input") : `refused (${status})`);
  });
}

function describe(status, data) {
  if (status === 200) return data.accepted ? `accepted: ${JSON.stringify(data.applied || {})}` : `rejected by the scheduler: ${data.reason}`;
  const detail = Array.isArray(data.detail) ? data.detail.map((d) => `${d.loc.slice(-1)[0]}: ${d.msg}`).join("; ") : data.detail;
  return `refused (${status}): ${detail || "no answer"}`;
}

function controls() {
  const out = $("#control-result");
  const show = (status, data) => {
    out.textContent = describe(status, data);
    out.className = `result ${status === 200 && data.accepted ? "ok" : "bad"}`;
    out.dataset.status = String(status);
  };
  document.querySelectorAll("button[data-control]").forEach((b) => b.addEventListener("click", async () => {
    const { status, data } = await post(`/api/control/${b.dataset.control}`);
    show(status, data);
  }));
  document.querySelectorAll("form[data-control]").forEach((f) => f.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const kind = f.dataset.control;
    const value = parseFloat(new FormData(f).get(kind === "point" ? "heading" : "seconds"));
    const body = kind === "point" ? { heading: value } : { seconds: value };
    const { status, data } = await post(`/api/control/${kind}`, body);
    show(status, data);
  }));
}

document.addEventListener("DOMContentLoaded", () => {
  const page = document.body.dataset.page;
  const lo = $("#logout");
  if (lo) lo.addEventListener("click", async (ev) => { ev.preventDefault(); await post("/api/logout"); location.reload(); });
  ({ overview, tail, coverage, login, controls })[page]?.();
});
