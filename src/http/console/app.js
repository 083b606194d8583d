// workcell console: a thin client of the public HTTP API (see openapi.yaml). No framework, no
// build step, no network beyond this service. Every value shown comes from an API answer.
"use strict";

const TOKEN_KEY = "workcell.token";
const SVG_NS = "http://www.w3.org/2000/svg";
const DEG = 180 / Math.PI;

// ---- DOM helpers -------------------------------------------------------------------------------

/** An element with attributes (`class`, `text`, on* handlers, others as attributes) and children. */
function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  setAttrs(el, attrs);
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** An SVG element with attributes and children. */
function s(tag, attrs, ...children) {
  const el = document.createElementNS(SVG_NS, tag);
  setAttrs(el, attrs);
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

function setAttrs(el, attrs) {
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "text") el.textContent = v;
    else if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else el.setAttribute(k, v === true ? "" : String(v));
  }
}

const $ = (id) => document.getElementById(id);

/** A number for display: `digits` decimals, or an em dash for null / NaN. */
function num(v, digits = 3) {
  if (typeof v !== "number" || !Number.isFinite(v)) return "—";
  // No "-0.00": what rounds to zero shows as zero.
  return (Math.abs(v) < 0.5 * 10 ** -digits ? 0 : v).toFixed(digits);
}

function panel(title, ...body) {
  return h("section", { class: "panel", "aria-label": title }, h("h3", { text: title }), ...body);
}

function table(headers, rows, numeric = []) {
  return h(
    "table",
    {},
    h("thead", {}, h("tr", {}, headers.map((t, i) => h("th", { scope: "col", class: numeric.includes(i) ? "num" : null, text: t })))),
    h("tbody", {}, rows.map((r) => (r instanceof Node ? r : h("tr", {}, r.map((c, i) => h("td", { class: numeric.includes(i) ? "num" : null }, c))))))
  );
}

/** Key–value rows. */
function facts(pairs) {
  return table(["", ""], pairs.filter((p) => p).map(([k, v]) => [h("span", { class: "muted", text: k }), v]));
}

function banner(el, kind, text, reason) {
  el.replaceChildren(h("span", { class: `banner ${kind}`, text }));
  if (reason) el.append(h("span", { class: "reason", text: reason }));
}

// ---- API ---------------------------------------------------------------------------------------

let tokenPrompt = null;

/** Asks for the bearer token once (concurrent 401s share the dialog); null when cancelled. */
function askToken(message) {
  if (tokenPrompt) return tokenPrompt;
  tokenPrompt = new Promise((resolve) => {
    const dlg = $("token-dialog");
    const input = $("token-input");
    const title = $("token-title");
    title.textContent = message || "Token required";
    input.value = "";
    const done = (value) => {
      dlg.close();
      tokenPrompt = null;
      resolve(value);
    };
    $("token-form").onsubmit = (e) => {
      e.preventDefault();
      done(input.value.trim() || null);
    };
    $("token-cancel").onclick = () => done(null);
    dlg.oncancel = (e) => {
      e.preventDefault();
      done(null);
    };
    dlg.showModal();
    input.focus();
  });
  return tokenPrompt;
}

/**
 * One API call: `{ok, status, json, text, headers}`. A 401 asks for the token (kept in
 * sessionStorage for this tab) and retries; `body` is sent as is (Blob, FormData or string).
 */
async function api(path, { method = "GET", body = null, headers = {}, raw = false } = {}) {
  for (let attempt = 0; ; attempt++) {
    const hdrs = { ...headers };
    const token = sessionStorage.getItem(TOKEN_KEY);
    if (token) hdrs.Authorization = `Bearer ${token}`;
    let resp;
    try {
      resp = await fetch(path, { method, body, headers: hdrs, cache: "no-store" });
    } catch (e) {
      return { ok: false, status: 0, json: { error: { code: "NETWORK", message: `the service did not answer (${e.message})` } }, headers: new Headers() };
    }
    if (resp.status === 401 && attempt < 3) {
      // Another request got a token meanwhile (this one was sent before): try that one first.
      if (sessionStorage.getItem(TOKEN_KEY) !== token) continue;
      const t = await askToken(token ? "That token was refused: enter the service's token" : "Token required");
      if (t === null) return answer(resp, raw);
      sessionStorage.setItem(TOKEN_KEY, t);
      continue;
    }
    return answer(resp, raw);
  }
}

async function answer(resp, raw) {
  const out = { ok: resp.ok, status: resp.status, headers: resp.headers, json: null, text: null, blob: null };
  const type = resp.headers.get("content-type") || "";
  if (raw && resp.ok) out.blob = await resp.blob();
  else if (type.includes("json")) out.json = await resp.json().catch(() => null);
  else out.text = await resp.text();
  return out;
}

/** A failed answer in the status line: its code, HTTP status and message. */
function bannerError(el, r) {
  const [code, message] = errorOf(r);
  banner(el, "bad", `${code} (${r.status})`, message);
}

/** The error of a failed answer as [code, message]. */
function errorOf(r) {
  const e = r.json && r.json.error;
  if (e) return [e.code, e.message];
  return [`HTTP ${r.status}`, (r.text || "").slice(0, 300)];
}

// ---- Geometry for display ----------------------------------------------------------------------

/** Roll, pitch, yaw (deg) of a rotation, RPY = Rz(yaw)·Ry(pitch)·Rx(roll) (the book's convention). */
function rpyDeg(m) {
  const pitch = Math.atan2(-m[2][0], Math.hypot(m[0][0], m[1][0]));
  const yaw = Math.atan2(m[1][0], m[0][0]);
  const roll = Math.atan2(m[2][1], m[2][2]);
  return [roll * DEG, pitch * DEG, yaw * DEG];
}

/** A 4×4 pose as "x y z mm · roll pitch yaw deg". */
function poseText(m) {
  if (!m) return "—";
  const [r, p, y] = rpyDeg(m);
  return `${num(m[0][3] * 1e3, 2)}, ${num(m[1][3] * 1e3, 2)}, ${num(m[2][3] * 1e3, 2)} mm · rpy ${num(r, 2)}°, ${num(p, 2)}°, ${num(y, 2)}°`;
}

// ---- Navigation --------------------------------------------------------------------------------

const pages = { pick: initPick, cell: showCell, calibration: initCalibration, metrics: showMetrics };
const started = new Set();

function route() {
  const name = (location.hash.match(/^#\/(\w+)/) || [])[1];
  const page = pages[name] ? name : "pick";
  for (const sec of document.querySelectorAll(".page")) sec.hidden = sec.id !== `page-${page}`;
  for (const a of document.querySelectorAll("nav a")) {
    if (a.dataset.page === page) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  document.title = `workcell · ${page}`;
  if (page !== "metrics") stopMetrics();
  if (page === "cell" || page === "metrics" || !started.has(page)) pages[page]();
  started.add(page);
}

async function showReady() {
  const r = await api("/readyz");
  const el = $("ready");
  if (r.ok && r.json) {
    const w = r.json.warnings || [];
    el.textContent = `${r.json.cell} · ${r.json.workers} workers${w.length ? ` · ${w.length} warning(s)` : ""}`;
    el.title = w.join("\n");
  } else el.textContent = "not ready";
}

// ---- Pick page ---------------------------------------------------------------------------------

let pickFile = null;

function initPick() {
  const form = $("pick-form");
  const drop = $("drop");
  const fileInput = $("pick-file");
  fileInput.addEventListener("change", () => {
    pickFile = fileInput.files[0] || null;
    // Choosing a file means: plan on this file (not on a camera).
    if (pickFile) {
      $("pick-camera").value = "";
      runPick();
    }
  });
  drop.addEventListener("dragover", (e) => {
    e.preventDefault();
    drop.classList.add("over");
  });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => {
    e.preventDefault();
    drop.classList.remove("over");
    const f = e.dataTransfer.files[0];
    if (f) {
      pickFile = f;
      $("pick-camera").value = "";
      runPick();
    }
  });
  drop.addEventListener("keydown", (e) => {
    if (e.key === "Enter" || e.key === " ") {
      e.preventDefault();
      fileInput.click();
    }
  });
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    runPick();
  });
  $("pick-stage").replaceChildren(h("div", { class: "empty", text: "Choose or drop an image, or pick a camera, then Plan pick." }));
  loadCameras();
}

async function loadCameras() {
  const r = await api("/v1/cameras");
  if (!r.ok || !r.json) return;
  const sel = $("pick-camera");
  for (const c of r.json.cameras || []) {
    sel.append(h("option", { value: c.id, text: `${c.id} (${c.source}${c.connected ? "" : ", down"})` }));
  }
}

async function runPick() {
  const status = $("pick-status");
  const camera = $("pick-camera").value;
  if (!camera && !pickFile) {
    banner(status, "bad", "No image", "choose an image file, drop one, or select a camera");
    return;
  }
  const q = new URLSearchParams({ overlay: "1" });
  const target = $("pick-target").value.trim();
  const current = $("pick-current").value.trim();
  if (target) q.set("target", target);
  if (current) q.set("current_deg", current);
  if (camera) q.set("camera", camera);
  const button = $("pick-run");
  button.disabled = true;
  banner(status, "busy", "Planning…");
  const r = camera
    ? await api(`/v1/pick?${q}`, { method: "POST" })
    : await api(`/v1/pick?${q}`, { method: "POST", body: pickFile, headers: { "Content-Type": pickFile.type || "application/octet-stream" } });
  button.disabled = false;
  // A refusal carries the whole plan (overlay included) in error.details.
  const plan = r.ok ? r.json : r.json && r.json.error && r.json.error.details && r.json.error.details.status ? r.json.error.details : null;
  let imageUrl = null;
  let frameNote = null;
  if (camera && (r.ok || plan)) {
    const f = await api(`/v1/cameras/${encodeURIComponent(camera)}/frame`, { raw: true });
    if (f.ok) {
      imageUrl = URL.createObjectURL(f.blob);
      const planned = r.headers.get("x-frame-seq");
      const shown = f.headers.get("x-frame-seq");
      if (planned && shown && planned !== shown) frameNote = `the image shown is frame ${shown}; the pick used frame ${planned}`;
    }
  } else if (pickFile) imageUrl = URL.createObjectURL(pickFile);
  await drawPick(imageUrl, plan, frameNote);
  const [side, wide] = plan ? pickPanels(plan) : [[], []];
  $("pick-panels").replaceChildren(...side);
  $("pick-wide").replaceChildren(...wide);
  // The banner last: once it is set, the image, overlay and panels are there.
  if (r.ok) {
    const t = plan.target;
    banner(status, "ok", "OK", t ? `${t.name} (${t.kind}, ${t.method}, confidence ${num(t.confidence, 3)})` : "");
  } else {
    bannerError(status, r);
  }
}

let zoomed = false;

async function drawPick(imageUrl, plan, note) {
  const stage = $("pick-stage");
  const legend = $("pick-legend");
  stage.replaceChildren();
  legend.replaceChildren();
  if (!imageUrl) {
    stage.append(h("div", { class: "empty", text: "No image to show." }));
    return;
  }
  const im = new Image();
  im.src = imageUrl;
  try {
    await im.decode();
  } catch (e) {
    stage.append(h("div", { class: "empty", text: "The browser cannot display this image (the service's answer is below)." }));
    return;
  }
  if (note) legend.append(h("span", { class: "tag-warn", text: note }));
  const ov = plan && plan.overlay;
  const W = ov ? ov.width_px : im.naturalWidth;
  const H = ov ? ov.height_px : im.naturalHeight;
  const svg = s("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": "The image with the overlay: blobs, tags and the grasp", id: "overlay", "data-natural-width": im.naturalWidth });
  svg.append(s("image", { href: imageUrl, x: 0, y: 0, width: W, height: H, preserveAspectRatio: "none" }));
  stage.append(svg);
  const zoom = $("pick-zoom");
  zoom.disabled = !ov;
  if (!ov) return;
  const full = [0, 0, W, H];
  const box = overlayBox(ov, W, H);
  const apply = () => {
    svg.setAttribute("viewBox", (zoomed ? box : full).join(" "));
    zoom.setAttribute("aria-pressed", String(zoomed));
    zoom.textContent = zoomed ? "Whole image" : "Zoom to parts";
  };
  zoom.onclick = () => {
    zoomed = !zoomed;
    apply();
  };
  apply();
  // Labels sized between the whole image and the zoomed view, legible in both.
  const fs = Math.max(8, Math.sqrt(box[2] * W) / 70);
  // OpenCV pixel centres are integers; SVG's 0 is the first pixel's left edge.
  const g = s("g", { transform: "translate(0.5 0.5)" });
  svg.append(
    s("defs", {}, s("marker", { id: "arrow", viewBox: "0 0 10 10", refX: "9", refY: "5", markerWidth: "7", markerHeight: "7", orient: "auto-start-reverse" }, s("path", { d: "M0 0 L10 5 L0 10 z", fill: "#ff3df2" }))),
    g
  );
  const colour = { part: "#2ee66b", split: "#3fa9ff", touching: "#ff9f1a", unrecognised: "#ff4d4d", border: "#ffd84d", not_measurable: "#ff9f1a", tag: "#9aa5b3" };
  const line = (a, b, stroke, width = 2, extra = {}) =>
    s("line", { x1: a[0], y1: a[1], x2: b[0], y2: b[1], stroke, "stroke-width": width, "vector-effect": "non-scaling-stroke", ...extra });
  const label = (p, text, fill) =>
    s("text", { x: p[0], y: p[1], fill, "font-size": fs, "paint-order": "stroke", stroke: "#000", "stroke-width": fs / 6 }, text);
  const targetBlob = ov.target ? ov.target.blob : null;
  ov.blobs.forEach((b, i) => {
    if (b.verdict === "tag") return;
    const c = colour[b.verdict] || "#ff4d4d";
    const pts = b.contour_px.map((p) => p.join(",")).join(" ");
    g.append(s("polygon", { points: pts, fill: "none", stroke: i === targetBlob ? "#ffe600" : c, "stroke-width": i === targetBlob ? 4 : 2, "vector-effect": "non-scaling-stroke", "data-blob": i }));
    g.append(s("circle", { cx: b.centroid_px[0], cy: b.centroid_px[1], r: fs / 4, fill: c }));
    if (b.axis_px) g.append(line(b.axis_px[0], b.axis_px[1], c, 1.5, b.direction_ambiguous ? { "stroke-dasharray": "6 4" } : {}));
    const name = b.part ? `${b.part} ${num(b.confidence, 2)}` : b.verdict;
    g.append(label([b.centroid_px[0] + fs / 2, b.centroid_px[1] - fs / 2], name, c));
  });
  for (const t of ov.tags) {
    const pts = t.corners_px.map((p) => p.join(",")).join(" ");
    g.append(s("polygon", { points: pts, fill: "none", stroke: t.ambiguous ? "#ff9f1a" : "#00e5ff", "stroke-width": 2, "vector-effect": "non-scaling-stroke", "data-tag": t.id }));
    if (t.axes) {
      g.append(line(t.axes.origin_px, t.axes.x_px, "#ff3b30", 2), line(t.axes.origin_px, t.axes.y_px, "#34c759", 2), line(t.axes.origin_px, t.axes.z_px, "#3d7bff", 2));
    }
    g.append(label([t.corners_px[3][0], t.corners_px[3][1] - fs / 3], `tag ${t.id}${t.ambiguous ? " (ambiguous)" : ""}`, "#00e5ff"));
  }
  if (ov.target) {
    const t = ov.target;
    if (t.axes) g.append(line(t.axes.origin_px, t.axes.x_px, "#ff3b30", 3), line(t.axes.origin_px, t.axes.y_px, "#34c759", 3));
    if (t.pregrasp_px && t.grasp_px) g.append(line(t.pregrasp_px, t.grasp_px, "#ff3df2", 3, { "marker-end": "url(#arrow)", id: "approach" }));
    if (t.grasp_px) {
      const [x, y] = t.grasp_px;
      g.append(
        s("circle", { cx: x, cy: y, r: fs / 1.5, fill: "none", stroke: "#ff3df2", "stroke-width": 3, "vector-effect": "non-scaling-stroke", id: "grasp-mark" }),
        line([x - fs, y], [x + fs, y], "#ff3df2", 1.5),
        line([x, y - fs], [x, y + fs], "#ff3df2", 1.5)
      );
    }
  }
  const sw = (c, text) => h("span", {}, h("span", { class: "sw", "data-colour": c }), text);
  legend.append(
    sw("#2ee66b", "recognised part"),
    sw("#ff4d4d", "unrecognised"),
    sw("#00e5ff", "tag (x red, y green, z blue)"),
    sw("#ffe600", "chosen target"),
    sw("#ff3df2", "grasp point, approach from the pre-grasp")
  );
  for (const el of legend.querySelectorAll(".sw")) el.style.background = el.dataset.colour;
}

/** The image region holding the blobs and tags (not those cut by the border), with a margin, at the
 * image's aspect ratio: the zoomed view. */
function overlayBox(ov, W, H) {
  const pts = ov.blobs.filter((b) => b.verdict !== "border").flatMap((b) => b.contour_px).concat(ov.tags.flatMap((t) => t.corners_px));
  if (!pts.length) return [0, 0, W, H];
  let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
  for (const [x, y] of pts) {
    x0 = Math.min(x0, x);
    y0 = Math.min(y0, y);
    x1 = Math.max(x1, x);
    y1 = Math.max(y1, y);
  }
  const m = 0.15 * Math.max(x1 - x0, y1 - y0) + 20;
  let w = x1 - x0 + 2 * m;
  let hh = y1 - y0 + 2 * m;
  if (w / hh < W / H) w = (hh * W) / H;
  else hh = (w * H) / W;
  w = Math.min(w, W);
  hh = Math.min(hh, H);
  const cx = (x0 + x1) / 2;
  const cy = (y0 + y1) / 2;
  const x = Math.min(Math.max(cx - w / 2, 0), W - w);
  const y = Math.min(Math.max(cy - hh / 2, 0), H - hh);
  return [x, y, w, hh].map((v) => Math.round(v * 10) / 10);
}

function targetRow(t, chosen) {
  return h(
    "tr",
    { class: chosen ? "chosen" : null },
    h("td", { text: t.name }),
    h("td", { text: t.kind }),
    h("td", { text: t.method }),
    h("td", { class: "num", text: t.tag_id ?? "—" }),
    h("td", { class: "num", text: num(t.confidence, 3) }),
    h("td", { class: t.status === "OK" ? "tag-ok" : "tag-bad", text: t.status }),
    h("td", { text: t.reason || "" })
  );
}

/** [side panels, wide panels] of a plan. */
function pickPanels(p) {
  const out = [];
  const wide = [];
  const rows = [];
  if (p.target) rows.push(targetRow(p.target, p.status === "OK"));
  for (const a of p.alternatives || []) rows.push(targetRow(a, false));
  out.push(panel("Target and alternatives", rows.length ? table(["name", "kind", "method", "tag", "confidence", "status", "reason"], rows, [3, 4]) : h("p", { class: "muted", text: "No candidate in the image." })));
  if (p.grasp) wide.push(panel("Joint solutions (grasp)", solutionsTable(p.grasp)));
  if (p.pregrasp) wide.push(panel("Joint solutions (pre-grasp)", solutionsTable(p.pregrasp)));
  if (p.gripper) {
    const g = p.gripper;
    out.push(
      panel(
        "Gripper",
        facts([
          ["opening", `${num(g.opening_m * 1e3, 1)} mm`],
          ["force", `${num(g.force_n, 1)} N`],
          ["speed", `${num(g.speed_m_s * 1e3, 1)} mm/s`],
        ]),
        table(["fired rule", "strength"], (g.fired_rules || []).map((r) => [h("span", { class: "mono", text: r.rule }), num(r.strength, 3)]), [1])
      )
    );
  }
  if (p.frames) {
    const vendorFmt = (v) => (v ? `${v.format}: pos ${v.position.map((x) => num(x, 2)).join(", ")} · ori ${v.orientation.map((x) => num(x, 4)).join(", ")}` : "—");
    wide.push(
      panel(
        "Frames",
        table(
          ["frame", "position (mm) · RPY (deg)", "vendor format"],
          Object.entries(p.frames).map(([name, f]) => [h("code", { text: name }), poseText(f.matrix), h("span", { class: "mono", text: vendorFmt(f.vendor) })])
        )
      )
    );
  }
  out.push(
    panel(
      "Uncertainty",
      facts([
        ["position σ", p.position_sigma_m == null ? "—" : `${num(p.position_sigma_m * 1e3, 3)} mm`],
        ["rotation σ", p.rotation_sigma_rad == null ? "—" : `${num(p.rotation_sigma_rad * DEG, 3)}°`],
        ["config hash", h("code", { text: p.config_hash })],
      ])
    )
  );
  if (p.timings_ms) out.push(panel("Timings", timingsChart(p.timings_ms)));
  if ((p.warnings || []).length) out.push(panel("Warnings", h("ul", { class: "plain" }, p.warnings.map((w) => h("li", { text: w })))));
  return [out, wide];
}

function solutionsTable(jt) {
  const rows = jt.solutions.map((sol, i) => {
    const b = sol.branch;
    const branch = b ? `${b.shoulder}, elbow ${b.elbow}, ${b.wrist}` : "—";
    return h(
      "tr",
      { class: i === 0 ? "chosen" : null },
      h("td", { class: "num", text: i + 1 }),
      h("td", { class: "nowrap", text: branch }),
      h("td", { class: "num mono", text: sol.joints_deg.map((q) => num(q, 2)).join("  ") }),
      h("td", { class: sol.within_limits ? "tag-ok" : "tag-bad", text: sol.within_limits ? "yes" : "no" }),
      h("td", { class: "num", text: num(sol.limit_margin, 3) }),
      h("td", { class: "num", text: num(sol.manipulability, 4) }),
      h("td", { text: (sol.singularities || []).join(", ") })
    );
  });
  return table(["#", "branch", "joints (deg)", "in limits", "limit margin (rad)", "manipulability", "singular"], rows, [0, 2, 4, 5]);
}

/** Horizontal bars of the per-stage timings (ms). */
function timingsChart(t) {
  const stages = ["decode", "tags", "parts", "tag_poses", "plan"].filter((k) => k in t);
  const max = Math.max(1e-3, ...stages.map((k) => t[k]));
  const rowH = 20;
  const svg = s("svg", { viewBox: `0 0 420 ${rowH * stages.length + 24}`, width: "100%", role: "img", "aria-label": "Stage timings" });
  stages.forEach((k, i) => {
    const y = i * rowH + 4;
    svg.append(s("text", { x: 0, y: y + 13 }, k), s("rect", { class: "bar", x: 80, y, width: Math.max(1, (260 * t[k]) / max), height: rowH - 6 }), s("text", { x: 346, y: y + 13 }, `${num(t[k], 2)} ms`));
  });
  svg.append(s("text", { x: 0, y: rowH * stages.length + 18 }, `total ${num(t.total, 2)} ms`));
  return svg;
}

// ---- Cell page ---------------------------------------------------------------------------------

async function showCell() {
  const status = $("cell-status");
  const body = $("cell-body");
  banner(status, "busy", "Loading…");
  const r = await api("/v1/cell/resolved");
  if (!r.ok) {
    bannerError(status, r);
    body.replaceChildren();
    return;
  }
  const c = r.json;
  banner(status, "ok", c.file, `${c.files.length} files`);
  const out = [];
  out.push(panel("Files", table(["file", "FNV-1a 64"], c.files.map((f) => [h("code", { text: f.file }), h("code", { text: f.fnv1a64 })]))));
  const cam = c.camera;
  out.push(
    panel(
      "Camera",
      facts([
        ["file", h("code", { text: cam.file })],
        ["size", `${cam.width_px} × ${cam.height_px} px`],
        ["focal", `fx ${num(cam.fx_px, 2)} · fy ${num(cam.fy_px, 2)} px`],
        ["principal point", `${num(cam.cx_px, 2)}, ${num(cam.cy_px, 2)} px`],
        ["distortion", h("span", { class: "mono", text: cam.distortion.map((d) => num(d, 5)).join(", ") })],
      ])
    )
  );
  const pl = c.plane;
  out.push(panel("Work plane", pl ? facts([["fixed in", pl.fixed_in], [pl.camera_from_plane ? "camera_from_plane" : "base_from_plane", poseText(pl.camera_from_plane || pl.base_from_plane)]]) : h("p", { class: "muted", text: "No work plane (tags only)." })));
  const rb = c.robot;
  if (rb) {
    const m = rb.mounting;
    const sf = rb.safety;
    const mm = (v) => v.map((x) => num(x * 1e3, 1)).join(", ");
    out.push(
      panel(
        "Robot, mounting and tool",
        facts([
          ["robot", `${rb.name} (${rb.dof} axes)`],
          ["vendor format", rb.vendor_format],
          ["mounting", m.kind],
          [m.base_from_camera ? "base_from_camera" : "flange_from_camera", poseText(m.base_from_camera || m.flange_from_camera)],
          ["world_from_base", poseText(rb.world_from_base)],
          ["flange_from_tcp", poseText(rb.flange_from_tcp)],
          ["gripper", `${rb.gripper.name}: ${rb.gripper.inputs} inputs, ${rb.gripper.rules} rules`],
          ["tagged objects", rb.tagged_objects.map((o) => `tag ${o.tag} → ${o.object}`).join(", ") || "—"],
        ])
      ),
      panel(
        "Safety",
        facts([
          ["workspace box min", `${mm(sf.workspace_min_m)} mm`],
          ["workspace box max", `${mm(sf.workspace_max_m)} mm`],
          ["approach", `${num(sf.approach_m * 1e3, 1)} mm`],
          ["max position σ", `${num(sf.max_position_sigma_m * 1e3, 3)} mm`],
          ["max rotation σ", `${num(sf.max_rotation_sigma_rad * DEG, 3)}°`],
        ]),
        boxDrawing(sf.workspace_min_m, sf.workspace_max_m)
      )
    );
  } else out.push(panel("Robot", h("p", { class: "muted", text: "No robot section: vision only." })));
  const t = c.tags;
  out.push(
    panel(
      "Tags",
      facts([
        ["family", t.family],
        ["default size", t.default_size_m == null ? "—" : `${num(t.default_size_m * 1e3, 1)} mm`],
        ["sizes", Object.entries(t.sizes_m || {}).map(([id, m]) => `${id}: ${num(m * 1e3, 1)} mm`).join(", ") || "—"],
        ["search", `${t.search}: ${t.search_note}`],
        ["bundles", (t.bundles || []).join(", ") || "—"],
        ["on plane", String(t.on_plane)],
      ])
    )
  );
  const v = c.vision;
  out.push(panel("Vision", facts(Object.entries(v).map(([k, x]) => [k, String(x)]))));
  if ((c.part_library || []).length) out.push(panel("Parts", h("div", { class: "parts" }, c.part_library.map(partDrawing))));
  out.push(panel("Cameras", (c.cameras || []).length ? h("p", { text: c.cameras.join(", ") }) : h("p", { class: "muted", text: "No camera sources." })));
  body.replaceChildren(...out);
}

/** The top view (x, y) of the workspace box, in the base frame (mm). */
function boxDrawing(min, max) {
  const w = max[0] - min[0];
  const d = max[1] - min[1];
  const k = 200 / Math.max(w, d, 1e-6);
  const svg = s("svg", { viewBox: `-30 -20 ${w * k + 60} ${d * k + 40}`, width: "200", role: "img", "aria-label": "Workspace box, top view" });
  // Base x to the right, y up.
  svg.append(
    s("rect", { x: 0, y: 0, width: w * k, height: d * k, fill: "#e8f0fa", stroke: "#1f5fa8" }),
    s("text", { x: 0, y: d * k + 14 }, `x ${num(min[0] * 1e3, 0)}…${num(max[0] * 1e3, 0)} mm`),
    s("text", { x: 0, y: -6 }, `y ${num(min[1] * 1e3, 0)}…${num(max[1] * 1e3, 0)} mm, z ${num(min[2] * 1e3, 0)}…${num(max[2] * 1e3, 0)} mm`)
  );
  if (min[0] <= 0 && max[0] >= 0 && min[1] <= 0 && max[1] >= 0) {
    svg.append(s("circle", { cx: -min[0] * k, cy: max[1] * k, r: 4, fill: "#b3261e" }), s("text", { x: -min[0] * k + 6, y: max[1] * k - 4 }, "base"));
  }
  return svg;
}

/** A part's top face in its object frame (x right, y up), with holes, axes and the grasp point. */
function partDrawing(p) {
  const all = p.outline_m.concat(...(p.holes_m || []));
  const ext = Math.max(1e-6, ...all.map((q) => Math.max(Math.abs(q[0]), Math.abs(q[1]))));
  const k = 70 / ext;
  const path = (poly) => `M${poly.map((q) => `${q[0] * k},${-q[1] * k}`).join("L")}Z`;
  const d = [path(p.outline_m), ...(p.holes_m || []).map(path)].join(" ");
  const svg = s("svg", { viewBox: "-90 -90 180 180", width: "150", height: "150", role: "img", "aria-label": `Part ${p.name}` });
  svg.append(
    s("path", { d, fill: "#dfe7f1", stroke: "#1b1f24", "fill-rule": "evenodd" }),
    s("line", { x1: 0, y1: 0, x2: 40, y2: 0, stroke: "#ff3b30", "stroke-width": 2 }),
    s("line", { x1: 0, y1: 0, x2: 0, y2: -40, stroke: "#34c759", "stroke-width": 2 })
  );
  for (const g of p.grasps || []) {
    const m = g.object_from_grasp;
    svg.append(s("circle", { cx: m[0][3] * k, cy: -m[1][3] * k, r: 5, fill: "none", stroke: "#ff3df2", "stroke-width": 2 }));
  }
  return h(
    "figure",
    { class: "part" },
    svg,
    h("figcaption", {}, h("strong", { text: p.name }), ` · ${num(p.thickness_m * 1e3, 1)} mm thick · ${num(p.mass_kg * 1e3, 0)} g · grip width ${num(p.width_m * 1e3, 1)} mm`)
  );
}

async function reloadCell() {
  const status = $("cell-status");
  banner(status, "busy", "Reloading…");
  const r = await api("/v1/cell/reload", { method: "POST" });
  if (!r.ok) {
    bannerError(status, r);
    return;
  }
  await showCell();
  const changed = r.json.changed || [];
  banner(status, "ok", "Reloaded", changed.length ? `changed: ${changed.join(", ")}` : "no file changed");
}

// ---- Calibration page --------------------------------------------------------------------------

function initCalibration() {
  const board = $("cal-board");
  const sync = () => {
    for (const f of document.querySelectorAll("#cal-form [data-for]")) f.hidden = !f.dataset.for.split(" ").includes(board.value);
  };
  board.addEventListener("change", sync);
  sync();
  $("cal-form").addEventListener("submit", (e) => {
    e.preventDefault();
    runCalibration(false);
  });
  $("cal-write").addEventListener("click", () => runCalibration(true));
}

function calRequest(write) {
  const board = $("cal-board").value;
  const n = (id) => Number($(id).value);
  const req = { board, size: [n("cal-cols"), n("cal-rows")], write, force: $("cal-force").checked };
  if (board === "chessboard" || board === "charuco") req.square_m = n("cal-square");
  if (board === "apriltag_grid") {
    req.tag_size_m = n("cal-tag");
    req.pitch_m = n("cal-pitch");
  }
  if (board.endsWith("circles_grid")) req.spacing_m = n("cal-spacing");
  if (board === "charuco") {
    req.marker_m = n("cal-marker");
    if ($("cal-dict").value.trim()) req.dictionary = $("cal-dict").value.trim();
  }
  if ($("cal-fix-aspect").checked) req.fix_aspect_ratio = true;
  if ($("cal-zero-tangent").checked) req.zero_tangent = true;
  if ($("cal-rational").checked) req.rational = true;
  return req;
}

async function runCalibration(write) {
  const status = $("cal-status");
  const files = [...$("cal-files").files];
  if (!files.length) {
    banner(status, "bad", "No views", "choose the board images first");
    return;
  }
  const fd = new FormData();
  fd.append("request", JSON.stringify(calRequest(write)));
  for (const f of files) fd.append("image", f, f.name);
  for (const b of [$("cal-run"), $("cal-write")]) b.disabled = true;
  banner(status, "busy", `Calibrating from ${files.length} views…`);
  const r = await api("/v1/calibrate/camera", { method: "POST", body: fd });
  for (const b of [$("cal-run"), $("cal-write")]) b.disabled = false;
  const body = $("cal-body");
  if (!r.ok) {
    bannerError(status, r);
    body.replaceChildren();
    return;
  }
  const c = r.json;
  banner(status, "ok", `RMS ${num(c.rms_px, 3)} px`, c.written ? `written: ${c.written}` : `${c.per_view.length} views used, not written`);
  const k = c.camera_matrix;
  const sd = c.std_dev || [];
  const out = [
    panel(
      "Intrinsics",
      facts([
        ["fx, fy", `${num(k[0][0], 2)} ± ${num(sd[0], 2)}, ${num(k[1][1], 2)} ± ${num(sd[1], 2)} px`],
        ["cx, cy", `${num(k[0][2], 2)} ± ${num(sd[2], 2)}, ${num(k[1][2], 2)} ± ${num(sd[3], 2)} px`],
        ["distortion", h("span", { class: "mono", text: c.distortion.map((d) => num(d, 5)).join(", ") })],
        ["RMS", `${num(c.rms_px, 4)} px`],
        ["coverage", `${num(c.coverage * 100, 0)} % of the image`],
      ])
    ),
    panel("Board coverage (corners per cell)", heatMap(c.coverage_grid)),
    panel("Views", perViewChart(c.per_view)),
  ];
  const refusals = (c.rejected || []).map((x) => [x.name, "rejected", x.reason]).concat((c.unreadable || []).map((x) => [x.name, "unreadable", x.reason]));
  out.push(panel("Rejected views", refusals.length ? table(["view", "", "reason"], refusals) : h("p", { class: "muted", text: "None." })));
  if ((c.warnings || []).length) out.push(panel("Warnings", h("ul", { class: "plain" }, c.warnings.map((w) => h("li", { text: w })))));
  body.replaceChildren(...out);
}

/** Corner counts over the image as a heat map (the grid the coverage figure counts). */
function heatMap(grid) {
  if (!grid || !grid.length) return h("p", { class: "muted", text: "No grid." });
  const rows = grid.length;
  const cols = grid[0].length;
  const max = Math.max(1, ...grid.flat());
  const cw = 48;
  const ch = 36;
  const svg = s("svg", { viewBox: `0 0 ${cols * cw} ${rows * ch}`, width: "100%", role: "img", "aria-label": "Board coverage heat map", id: "heatmap" });
  grid.forEach((row, y) =>
    row.forEach((n, x) => {
      const a = n / max;
      const fill = n === 0 ? "#f2f2f2" : `rgb(${Math.round(255 - 200 * a)}, ${Math.round(240 - 150 * a)}, ${Math.round(255 - 60 * a)})`;
      svg.append(s("rect", { x: x * cw, y: y * ch, width: cw - 1, height: ch - 1, fill }), s("text", { x: x * cw + cw / 2, y: y * ch + ch / 2 + 4, "text-anchor": "middle", fill: a > 0.6 ? "#fff" : "#333" }, n));
    })
  );
  return svg;
}

function perViewChart(views) {
  const max = Math.max(1e-6, ...views.map((v) => v.rms_px));
  const rows = views.map((v) =>
    h("tr", {}, h("td", { text: v.name }), h("td", { class: "num", text: v.points }), h("td", { class: "num", text: num(v.rms_px, 3) }), h("td", {}, s("svg", { viewBox: "0 0 100 10", width: "120", height: "12", "aria-hidden": "true" }, s("rect", { class: "bar", x: 0, y: 1, width: Math.max(1, (100 * v.rms_px) / max), height: 8 }))))
  );
  return table(["view", "points", "RMS (px)", ""], rows, [1, 2]);
}

// ---- Metrics page ------------------------------------------------------------------------------

let metricsTimer = null;
const history = [];
const HISTORY = 90;

function stopMetrics() {
  if (metricsTimer) clearInterval(metricsTimer);
  metricsTimer = null;
}

/** Prometheus text → [{name, labels, value}]. */
function parseMetrics(text) {
  const out = [];
  for (const lineText of text.split("\n")) {
    if (!lineText || lineText.startsWith("#")) continue;
    const m = lineText.match(/^([a-zA-Z_:][\w:]*)(?:\{(.*)\})?\s+(\S+)$/);
    if (!m) continue;
    const labels = {};
    for (const l of (m[2] || "").matchAll(/(\w+)="((?:[^"\\]|\\.)*)"/g)) labels[l[1]] = l[2];
    out.push({ name: m[1], labels, value: Number(m[3]) });
  }
  return out;
}

async function showMetrics() {
  await sampleMetrics();
  stopMetrics();
  if ($("metrics-live").checked) metricsTimer = setInterval(sampleMetrics, 2000);
  $("metrics-live").onchange = () => {
    stopMetrics();
    if ($("metrics-live").checked) metricsTimer = setInterval(sampleMetrics, 2000);
  };
}

async function sampleMetrics() {
  const r = await api("/metrics");
  const status = $("metrics-status");
  if (!r.ok) {
    bannerError(status, r);
    return;
  }
  const ms = parseMetrics(r.text || "");
  const totals = {};
  for (const m of ms.filter((m) => m.name === "workcell_requests_total")) totals[m.labels.route] = (totals[m.labels.route] || 0) + m.value;
  history.push({ t: performance.now() / 1e3, totals });
  if (history.length > HISTORY) history.shift();
  banner(status, "ok", `${Object.values(totals).reduce((a, b) => a + b, 0)} requests`, `sampled ${new Date().toLocaleTimeString()}`);
  const out = [panel("Request rate (per s)", rateChart()), panel("Requests by route and status", requestTable(ms))];
  out.push(...histograms(ms, "workcell_request_duration_seconds", "route", "Latency by route"));
  out.push(...histograms(ms, "workcell_stage_duration_seconds", "stage", "Pipeline stages"));
  const cams = ms.filter((m) => m.name.startsWith("workcell_camera_"));
  if (cams.length) out.push(panel("Cameras", table(["metric", "camera", "value"], cams.map((m) => [h("code", { text: m.name }), m.labels.camera, num(m.value, 3)]), [2])));
  $("metrics-body").replaceChildren(...out);
}

function requestTable(ms) {
  const rows = ms
    .filter((m) => m.name === "workcell_requests_total")
    .sort((a, b) => a.labels.route.localeCompare(b.labels.route) || a.labels.status.localeCompare(b.labels.status))
    .map((m) => [h("code", { text: m.labels.route }), m.labels.status, num(m.value, 0)]);
  return table(["route", "status", "count"], rows, [2]);
}

/** Rates between successive samples, one line per route. */
function rateChart() {
  if (history.length < 2) return h("p", { class: "muted", text: "Collecting samples…" });
  const routes = [...new Set(history.flatMap((x) => Object.keys(x.totals)))].sort();
  const series = routes.map((r) => history.slice(1).map((x, i) => ({ t: x.t, v: Math.max(0, ((x.totals[r] || 0) - (history[i].totals[r] || 0)) / Math.max(1e-3, x.t - history[i].t)) })));
  const t0 = history[0].t;
  const t1 = history[history.length - 1].t;
  const vmax = Math.max(0.1, ...series.flat().map((p) => p.v));
  const W = 460;
  const H = 160;
  const X = (t) => 40 + ((t - t0) / Math.max(1e-3, t1 - t0)) * (W - 50);
  const Y = (v) => H - 20 - (v / vmax) * (H - 35);
  const palette = ["#1f5fa8", "#d9480f", "#2b8a3e", "#862e9c", "#c2255c", "#0b7285", "#5c940d", "#e67700"];
  const svg = s("svg", { viewBox: `0 0 ${W} ${H + 16 * Math.ceil(routes.length / 3)}`, width: "100%", role: "img", "aria-label": "Request rate per route" });
  svg.append(s("line", { x1: 40, y1: H - 20, x2: W - 10, y2: H - 20, stroke: "#999" }), s("text", { x: 0, y: Y(vmax) + 4 }, num(vmax, 1)), s("text", { x: 0, y: H - 16 }, "0"));
  series.forEach((pts, i) => {
    const c = palette[i % palette.length];
    svg.append(s("polyline", { points: pts.map((p) => `${X(p.t)},${Y(p.v)}`).join(" "), fill: "none", stroke: c, "stroke-width": 2 }));
    svg.append(s("text", { x: 40 + (i % 3) * 140, y: H + 12 + 16 * Math.floor(i / 3), fill: c }, routes[i]));
  });
  return svg;
}

/** A table of one histogram family: per label value the count, mean, p50, p95 (from the buckets) and
 * the bucket counts as a small bar chart. */
function histograms(ms, name, label, title) {
  const byKey = {};
  for (const m of ms.filter((m) => m.name === `${name}_bucket`)) (byKey[m.labels[label]] ||= []).push(m);
  const keys = Object.keys(byKey).sort();
  if (!keys.length) return [];
  const rows = keys.map((key) => {
    const buckets = byKey[key].map((m) => ({ le: m.labels.le === "+Inf" ? Infinity : Number(m.labels.le), cum: m.value })).sort((a, b) => a.le - b.le);
    const count = buckets.length ? buckets[buckets.length - 1].cum : 0;
    const sum = (ms.find((m) => m.name === `${name}_sum` && m.labels[label] === key) || {}).value || 0;
    const quant = (q) => {
      const b = buckets.find((b) => b.cum >= q * count);
      return b && count ? (b.le === Infinity ? "> 1280" : `≤ ${num(b.le * 1e3, 0)}`) : "—";
    };
    const bars = buckets.map((b, i) => b.cum - (i ? buckets[i - 1].cum : 0));
    const max = Math.max(1, ...bars);
    const bw = 12;
    const svg = s("svg", { viewBox: `0 0 ${bars.length * bw} 24`, width: `${bars.length * bw}`, height: "24", role: "img", "aria-label": `${title} histogram of ${key}` });
    bars.forEach((n, i) => {
      const hgt = (22 * n) / max;
      svg.append(s("rect", { class: "bar", x: i * bw + 1, y: 23 - hgt, width: bw - 2, height: Math.max(n ? 1 : 0, hgt) }, s("title", {}, `${n} ≤ ${buckets[i].le === Infinity ? "∞" : buckets[i].le * 1e3} ms`)));
    });
    svg.append(s("line", { x1: 0, y1: 23.5, x2: bars.length * bw, y2: 23.5, stroke: "#999" }));
    return [h("code", { text: key }), num(count, 0), count ? num((sum / count) * 1e3, 2) : "—", quant(0.5), quant(0.95), svg];
  });
  const edges = (byKey[keys[0]] || []).map((m) => (m.labels.le === "+Inf" ? "∞" : `${Number(m.labels.le) * 1e3}`));
  const p = panel(
      `${title} (ms)`,
      table([label, "count", "mean", "p50", "p95", "histogram"], rows, [1, 2, 3, 4]),
      h("p", { class: "muted", text: `Bucket upper bounds (ms): ${edges.join(", ")}.` })
    );
  p.classList.add("span2");
  return [p];
}

// ---- Start -------------------------------------------------------------------------------------

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", () => {
  $("cell-refresh").addEventListener("click", showCell);
  $("cell-reload").addEventListener("click", reloadCell);
  route();
  showReady();
});
