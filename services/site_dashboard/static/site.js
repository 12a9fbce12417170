// fgc site dashboard: the live fleet table (server-sent events), sorting and filtering, login, controls.
// Plain JS, no build. Everything from the bus or the database is shown with textContent, never as HTML.
"use strict";

const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));
const csrf = () => $('meta[name="csrf"]').content;

function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") el.className = v; else el.setAttribute(k, v);
  }
  for (const c of children) {
    if (c === null || c === undefined) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}
const dash = (v) => (v === null || v === undefined ? "–" : String(v));
const secs = (s) => (s === null || s === undefined ? "–" : s < 120 ? `${s.toFixed(0)} s` : s < 7200 ? `${(s / 60).toFixed(0)} min` : `${(s / 3600).toFixed(1)} h`);
const gib = (b) => (typeof b === "number" ? `${(b / 1073741824).toFixed(1)} GiB` : "–");

// ---- the fleet ------------------------------------------------------------------------------------------
const chosen = new Set();
let fleetRows = [];
const thumbs = new Map(); // src -> its <img>: redrawing the table keeps a loaded thumbnail, no reload flicker

function sortRows(rows) {
  const key = $("#sort").value || "rig", desc = $("#desc").value === "true";
  const q = $("#filter-q").value.toLowerCase(), state = $("#filter-state").value;
  let out = rows.filter((r) => r.rig.toLowerCase().includes(q));
  if (state) out = out.filter((r) => r.online === (state === "online"));
  const have = out.filter((r) => r[key] !== null && r[key] !== undefined);
  const none = out.filter((r) => r[key] === null || r[key] === undefined);
  have.sort((a, b) => {
    const x = a[key], y = b[key];
    const c = typeof x === "string" ? x.localeCompare(y) : (x > y) - (x < y);
    return (desc ? -c : c) || a.rig.localeCompare(b.rig);
  });
  return have.concat(none);
}

function thumbImg(src, alt) {
  let img = thumbs.get(src);
  if (!img) {
    img = h("img", { src, alt });
    thumbs.set(src, img);
    if (thumbs.size > 500) thumbs.delete(thumbs.keys().next().value);
  }
  return img;
}

function fleetRow(r) {
  const online = r.online ? h("span", { class: "ok" }, "online")
    : h("span", { class: "bad" }, "offline", r.offline_for_s === null ? "" : ` ${secs(r.offline_for_s)}`);
  const pick = r.may_steer ? h("input", { type: "checkbox", class: "choose", value: r.rig, "aria-label": `choose ${r.rig}` }) : null;
  if (pick) { pick.checked = chosen.has(r.rig); }
  const rig = encodeURIComponent(r.rig);
  // the thumbnail is the newest the S3 store holds; the age is of the newest capture (maybe still uploading)
  const thumb = r.thumb_capture_id
    ? h("a", { href: `/captures/${rig}/${encodeURIComponent(r.thumb_capture_id)}` }, thumbImg(
      `/api/captures/${rig}/${encodeURIComponent(r.thumb_capture_id)}/${encodeURIComponent(r.thumb_label)}/thumbnail`,
      `${r.rig} ${r.thumb_label}`))
    : null;
  const age = r.last_capture_id
    ? h("a", { href: `/captures/${rig}/${encodeURIComponent(r.last_capture_id)}` }, `${secs(r.last_capture_age_s)} ago`) : "–";
  const last = h("span", {}, thumb, age);
  return h("tr", { "data-rig": r.rig, class: r.online ? "on" : "off" },
    h("td", { class: "pick" }, pick),
    h("td", {}, h("a", { href: `/rigs/${encodeURIComponent(r.rig)}` }, r.rig)),
    h("td", { class: "online" }, online),
    h("td", {}, `${dash(r.mode)}${r.phase ? " / " + r.phase : ""}`),
    h("td", { class: "last" }, last),
    h("td", {}, dash(r.captures_per_hour)),
    h("td", {}, dash(r.lag_events)),
    h("td", {}, dash(r.lag_images)),
    h("td", {}, r.oldest_unsent_s === null || r.oldest_unsent_s === undefined ? "–" : secs(r.oldest_unsent_s)),
    h("td", {}, gib(r.disk_free_bytes)),
    h("td", {}, dash(r.open_errors)));
}

function drawFleet() {
  const body = $("#fleet tbody");
  if (!body) return;
  body.replaceChildren(...sortRows(fleetRows).map(fleetRow));
  const c = $("#chosen");
  if (c) c.textContent = chosen.size ? `(${[...chosen].sort().join(", ")})` : "(tick the rigs first)";
}

function startFleet() {
  const initial = $("#initial");
  if (initial) fleetRows = JSON.parse(initial.textContent).rigs;
  $("#fleet").addEventListener("change", (e) => {
    if (!e.target.classList.contains("choose")) return;
    if (e.target.checked) chosen.add(e.target.value); else chosen.delete(e.target.value);
    drawFleet();
  });
  $$("#fleet th a[data-sort]").forEach((a) => a.addEventListener("click", (e) => {
    e.preventDefault();
    const key = a.dataset.sort;
    $("#desc").value = $("#sort").value === key && $("#desc").value !== "true" ? "true" : "false";
    $("#sort").value = key;
    drawFleet();
  }));
  $("#filter-q").addEventListener("input", drawFleet);
  $("#filter-state").addEventListener("change", drawFleet);
  $("#fleet-filter").addEventListener("submit", (e) => { e.preventDefault(); drawFleet(); });
  drawFleet();
  const es = new EventSource("/api/fleet/stream");
  es.addEventListener("fleet", (e) => {
    fleetRows = JSON.parse(e.data).rigs;
    drawFleet();
    $("#live-dot").className = "dot on";
    $("#live-text").textContent = `live · ${new Date().toLocaleTimeString()}`;
  });
  es.onerror = () => { $("#live-dot").className = "dot off"; $("#live-text").textContent = "reconnecting…"; };
}

// ---- controls -------------------------------------------------------------------------------------------
function showAnswer(req) {
  const box = $("#control-answer");
  const rows = req.results.map((x) => h("tr", { class: `st-${x.status}`, "data-rig": x.rig },
    h("td", {}, x.rig), h("td", { class: "status" }, x.status), h("td", {}, x.reason || (x.applied ? JSON.stringify(x.applied) : ""))));
  box.replaceChildren(h("table", { class: "list", id: "answers" },
    h("thead", {}, h("tr", {}, h("th", {}, "rig"), h("th", {}, "answer"), h("th", {}, "reason / applied"))), h("tbody", {}, ...rows)));
}

async function sendControl(action) {
  const form = $("#controls");
  const rigs = form.dataset.rigs ? [form.dataset.rigs] : [...chosen].sort();
  const box = $("#control-answer");
  if (!rigs.length) { box.replaceChildren(h("p", { class: "error" }, "choose at least one rig")); return; }
  const body = { rigs, action };
  if (action === "point") body.heading = Number(form.heading.value);
  if (action === "interval") body.seconds = Number(form.seconds.value);
  box.replaceChildren(h("p", { class: "hint" }, `sending ${action} to ${rigs.join(", ")}…`));
  const res = await fetch("/api/control", { method: "POST", headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf() }, body: JSON.stringify(body) });
  const data = await res.json().catch(() => ({}));
  if (!res.ok) {
    const d = Array.isArray(data.detail) ? data.detail.map((x) => x.msg).join("; ") : data.detail;
    box.replaceChildren(h("p", { class: "error" }, `${res.status}: ${d || res.statusText}`));
    return;
  }
  showAnswer(data);
}

function startControls() {
  const form = $("#controls");
  if (!form) return;
  $$("button[data-action]", form).forEach((b) => b.addEventListener("click", () => sendControl(b.dataset.action)));
}

// ---- login ----------------------------------------------------------------------------------------------
function startLogin() {
  const form = $("#login-form");
  if (form) form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const res = await fetch("/api/login", { method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ account: form.account.value, password: form.password.value }) });
    if (res.ok) { location.href = form.dataset.next || "/"; return; }
    const data = await res.json().catch(() => ({}));
    $("#login-error").textContent = typeof data.detail === "string" ? data.detail : `login failed (${res.status})`;
  });
  const out = $("#logout");
  if (out) out.addEventListener("click", async (e) => { e.preventDefault(); await fetch("/api/logout", { method: "POST" }); location.href = "/"; });
}

document.addEventListener("DOMContentLoaded", () => {
  startLogin();
  startControls();
  if (document.body.dataset.page === "fleet") startFleet();
});
