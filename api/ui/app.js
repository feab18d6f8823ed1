// The objectworld operator page: classes, instances, a map over time, changes, jobs.
// Plain JS over the public API (X-API-Key header). Everything the API returns is put on the
// page as text nodes or attribute values, never parsed as markup.
"use strict";

const KEY_STORE = "objectworld.key";
const state = { key: sessionStorage.getItem(KEY_STORE), me: null, route: 0, flash: null };

// ---- DOM helpers -------------------------------------------------------------------------
const SVG_NS = "http://www.w3.org/2000/svg";

function build(el, attrs, children) {
  for (const [name, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (name.startsWith("on")) el.addEventListener(name.slice(2), value);
    else el.setAttribute(name, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}
const h = (tag, attrs, ...children) => build(document.createElement(tag), attrs, children);
const s = (tag, attrs, ...children) => build(document.createElementNS(SVG_NS, tag), attrs, children);
const $ = (id) => document.getElementById(id);

function fmtTime(value) {
  if (!value) return "never";
  const d = new Date(value);
  return d.toISOString().slice(0, 19).replace("T", " ") + " UTC";
}
const fmtNum = (v, digits = 2) => Number(v).toFixed(digits);
const fmtPos = (p) => `(${fmtNum(p.x)}, ${fmtNum(p.y)}, ${fmtNum(p.z)}) m`;

function classColor(classId) {
  if (!classId) return "#888";
  const hue = (classId * 137.508) % 360; // golden angle: neighbours get distant hues
  return `hsl(${hue.toFixed(0)}, 65%, 45%)`;
}

// ---- API ---------------------------------------------------------------------------------
class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

async function api(path, { method = "GET", body, blob = false } = {}) {
  const headers = { "X-API-Key": state.key || "" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(path, {
    method, headers, body: body === undefined ? undefined : JSON.stringify(body),
    credentials: "omit", cache: "no-store",
  });
  if (r.status === 401) {
    logout("The key was refused (unknown or revoked): log in again.");
    throw new ApiError(401, "not logged in");
  }
  if (!r.ok) {
    let message = `${r.status} ${r.statusText}`;
    try {
      const err = (await r.json()).error;
      message = err.message + (err.field ? ` (${err.field})` : "");
    } catch (_) { /* not our error format */ }
    throw new ApiError(r.status, message);
  }
  if (r.status === 204) return null;
  return blob ? r.blob() : r.json();
}

const q = (params) => {
  const u = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== undefined && v !== null && v !== "") u.set(k, v);
  const text = u.toString();
  return text ? `?${text}` : "";
};
const enc = encodeURIComponent;

// Images need the key header, so they are fetched as blobs and shown by object URL; the
// most recent MAX_BLOBS are kept for views opened again.
const MAX_BLOBS = 400;
const blobUrls = new Map();
function blobUrl(path) {
  if (!blobUrls.has(path)) {
    const p = api(path, { blob: true }).then((b) => URL.createObjectURL(b));
    p.catch(() => blobUrls.delete(path));
    blobUrls.set(path, p);
    if (blobUrls.size > MAX_BLOBS) {
      const [oldest, url] = blobUrls.entries().next().value;
      blobUrls.delete(oldest);
      url.then((u) => setTimeout(() => URL.revokeObjectURL(u), 60000)).catch(() => {});
    }
  }
  return blobUrls.get(path);
}

function thumb(segmentId, label) {
  const img = h("img", { class: "thumb", alt: label || `segment ${segmentId}`, "data-segment": segmentId });
  blobUrl(`/v1/segments/${enc(segmentId)}/crop.png`).then((url) => { img.src = url; })
    .catch(() => img.classList.add("missing"));
  return img;
}

// ---- session -----------------------------------------------------------------------------
function logout(message) {
  state.key = null;
  state.me = null;
  sessionStorage.removeItem(KEY_STORE);
  for (const p of blobUrls.values()) p.then((u) => URL.revokeObjectURL(u)).catch(() => {});
  blobUrls.clear();
  showLogin(message || "");
}

function showLogin(message) {
  $("login").hidden = false;
  $("nav").hidden = true;
  $("logout").hidden = true;
  $("who").textContent = "";
  $("main").replaceChildren();
  $("login-error").textContent = message;
  $("key").focus();
}

async function login(key) {
  state.key = key;
  let me;
  try {
    me = await api("/v1/me");
  } catch (err) {
    if (err.status !== 401) showLogin(err.message);
    return;
  }
  if (me.role === "robot") {
    logout("This is a robot key: the page needs an operator or an admin key.");
    return;
  }
  state.me = me;
  sessionStorage.setItem(KEY_STORE, key);
  $("login").hidden = true;
  $("nav").hidden = false;
  $("logout").hidden = false;
  $("who").textContent = `${me.name || me.key_id} · ${me.role}`;
  $("who").dataset.role = me.role;
  render();
}

const isAdmin = () => state.me && state.me.role === "admin";

// ---- routing -----------------------------------------------------------------------------
const ROUTES = [
  [/^#\/classes$/, () => viewClasses()],
  [/^#\/class\/(\d+)$/, (m) => viewClass(Number(m[1]))],
  [/^#\/instance\/(\d+)$/, (m) => viewInstance(Number(m[1]))],
  [/^#\/maps$/, () => viewMaps()],
  [/^#\/map\/([A-Za-z0-9._:-]+)$/, (m) => viewMap(m[1])],
  [/^#\/jobs$/, () => viewJobs()],
];

async function render() {
  if (!state.me) return;
  const token = ++state.route;
  const hash = location.hash || "#/classes";
  const main = $("main");
  main.replaceChildren(h("p", { class: "loading" }, "Loading…"));
  const found = ROUTES.map(([re, view]) => [hash.match(re), view]).find(([m]) => m);
  try {
    const content = found ? await found[1](found[0]) : h("p", { class: "error" }, `No page ${hash}`);
    if (token === state.route) main.replaceChildren(content);
  } catch (err) {
    if (token === state.route && err.status !== 401) {
      main.replaceChildren(h("p", { class: "error" }, err.message));
    }
  }
}

// ---- classes -----------------------------------------------------------------------------
function seenLine(s) {
  if (!s) return "never seen";
  return `${fmtTime(s.stamp)} · ${s.map_id}${s.region ? ` · ${s.region}` : ""}`;
}

async function viewClasses() {
  const table = h("table", { class: "gallery", id: "classes" },
    h("thead", {}, h("tr", {}, h("th", {}, "class"), h("th", {}, "instances"),
      h("th", {}, "sightings"), h("th", {}, "last seen"), h("th", {}, "views"))));
  const body = h("tbody");
  table.append(body);
  const more = h("button", { type: "button", hidden: true }, "More classes");
  let cursor = null;
  async function page() {
    const found = await api(`/v1/classes${q({ limit: 50, cursor })}`);
    for (const c of found.data) {
      body.append(h("tr", { "data-class": c.class_id },
        h("td", {}, h("a", { href: `#/class/${c.class_id}` }, `Class ${c.class_id}`)),
        h("td", { class: "num" }, c.instance_count),
        h("td", { class: "num" }, c.sightings),
        h("td", {}, seenLine(c.last_seen)),
        h("td", { class: "thumbs" }, c.exemplar_segment_ids.map((sid) => thumb(sid, `class ${c.class_id}`)))));
    }
    cursor = found.next_cursor;
    more.hidden = !cursor;
    return found.count;
  }
  more.addEventListener("click", () => page().catch((e) => more.replaceWith(h("p", { class: "error" }, e.message))));
  const n = await page();
  return h("section", {}, h("h1", {}, "Classes"),
    n ? table : h("p", {}, "No classes yet: post frames and let the workers process them."), more);
}

function lastSeenAnswer(kind, id, s) {
  const where = [`map ${s.map_id}`];
  if (s.plane_id !== null && s.plane_id !== undefined) where.push(`plane ${s.plane_id}`);
  if (s.region) where.push(`region ${s.region}`);
  return h("p", {
    class: "answer", id: "last-seen-answer", "data-stamp": s.stamp, "data-segment": s.segment_id,
    "data-map": s.map_id,
  }, `${kind} ${id} was last seen ${fmtTime(s.stamp)} in ${where.join(", ")} at ${fmtPos(s.position)}, frame `,
  h("code", {}, s.frame_id), ".");
}

async function viewClass(classId) {
  const c = await api(`/v1/classes/${classId}`);
  const found = await api(`/v1/instances${q({ class_id: c.class_id, limit: 200 })}`);
  const cards = found.data.map((inst) => h("a", { class: "card", href: `#/instance/${inst.instance_id}`, "data-instance": inst.instance_id },
    inst.last_seen ? thumb(inst.last_seen.segment_id, `instance ${inst.instance_id}`) : null,
    h("strong", {}, `Instance ${inst.instance_id}`),
    h("span", {}, `${inst.sightings} sightings`),
    h("span", {}, seenLine(inst.last_seen))));
  return h("section", {},
    h("h1", {}, `Class ${c.class_id}`),
    c.resolved_from ? h("p", { class: "note" }, `Class ${c.resolved_from} was merged into this one.`) : null,
    h("p", {}, `${c.instance_count} instances, ${c.sightings} sightings, first seen ${fmtTime(c.first_seen && c.first_seen.stamp)}.`),
    c.last_seen ? lastSeenAnswer("Class", c.class_id, c.last_seen) : null,
    c.last_seen ? h("p", {}, h("a", { href: `#/map/${c.last_seen.map_id}` }, `Map ${c.last_seen.map_id}`)) : null,
    h("h2", {}, "Instances"),
    h("div", { class: "cards", id: "instances" }, cards),
    found.next_cursor ? h("p", { class: "note" }, "Showing the first 200 instances.") : null);
}

// ---- instance ----------------------------------------------------------------------------
function decodeMask(mask) {
  const [u0, v0, u1, v1] = mask.box;
  const w = u1 - u0, hgt = v1 - v0;
  const bits = new Uint8Array(Math.max(0, w * hgt));
  let at = 0, value = 0;
  for (const run of mask.counts) {
    if (value) bits.fill(1, at, Math.min(at + run, bits.length));
    at += run;
    value = 1 - value;
  }
  return { u0, v0, w, h: hgt, bits };
}

async function frameWithOutline(segmentId, frameId) {
  const [seg, url] = await Promise.all([
    api(`/v1/segments/${enc(segmentId)}`),
    blobUrl(`/v1/frames/${enc(frameId)}/color`),
  ]);
  const img = new Image();
  img.src = url;
  await img.decode();
  const canvas = h("canvas", { width: img.naturalWidth, height: img.naturalHeight, id: "frame-canvas", "data-segment": segmentId });
  const ctx = canvas.getContext("2d");
  ctx.drawImage(img, 0, 0);
  const m = decodeMask(seg.mask);
  const pixels = ctx.getImageData(0, 0, canvas.width, canvas.height);
  const inside = (x, y) => x >= 0 && y >= 0 && x < m.w && y < m.h && m.bits[y * m.w + x] === 1;
  for (let y = 0; y < m.h; y++) {
    for (let x = 0; x < m.w; x++) {
      if (!inside(x, y)) continue;
      if (inside(x - 1, y) && inside(x + 1, y) && inside(x, y - 1) && inside(x, y + 1)) continue;
      for (const [dx, dy] of [[0, 0], [1, 0], [0, 1]]) { // a 2-pixel line, visible when scaled
        const px = m.u0 + x + dx, py = m.v0 + y + dy;
        if (px >= canvas.width || py >= canvas.height) continue;
        const i = 4 * (py * canvas.width + px);
        pixels.data.set([255, 0, 200, 255], i);
      }
    }
  }
  ctx.putImageData(pixels, 0, 0);
  return h("figure", { class: "frame" }, canvas,
    h("figcaption", {}, `Frame ${frameId}, ${fmtTime(seg.stamp)}: segment ${segmentId} outlined (${seg.pixel_count} px, `
      + `${fmtNum(seg.dims.height * 100, 1)} × ${fmtNum(seg.dims.width * 100, 1)} × ${fmtNum(seg.dims.depth * 100, 1)} cm).`));
}

async function viewInstance(instanceId) {
  const inst = await api(`/v1/instances/${instanceId}`);
  const shown = h("div", { id: "frame-view" }, h("p", { class: "note" }, "Choose a sighting to see its frame."));
  async function show(s, card) {
    for (const c of document.querySelectorAll(".sighting.selected")) c.classList.remove("selected");
    card.classList.add("selected");
    shown.replaceChildren(h("p", { class: "loading" }, "Loading frame…"));
    try {
      shown.replaceChildren(await frameWithOutline(s.segment_id, s.frame_id));
    } catch (err) {
      shown.replaceChildren(h("p", { class: "error" }, err.message));
    }
  }
  const timeline = h("div", { class: "timeline", id: "timeline" });
  const more = h("button", { type: "button", hidden: true }, "Later sightings");
  let cursor = null;
  async function page() {
    const found = await api(`/v1/instances/${inst.instance_id}/history${q({ limit: 100, cursor })}`);
    for (const sg of found.data) {
      const card = h("button", { type: "button", class: "sighting", "data-segment": sg.segment_id, "data-frame": sg.frame_id },
        thumb(sg.segment_id, `sighting ${sg.segment_id}`),
        h("span", {}, fmtTime(sg.stamp)),
        h("span", {}, fmtPos(sg.position)),
        h("span", {}, sg.region ? `region ${sg.region}` : `plane ${sg.plane_id ?? "?"}`),
        h("span", { class: "frame-id" }, sg.frame_id));
      card.addEventListener("click", () => show(sg, card));
      timeline.append(card);
    }
    cursor = found.next_cursor;
    more.hidden = !cursor;
  }
  more.addEventListener("click", () => page().catch((e) => more.replaceWith(h("p", { class: "error" }, e.message))));
  await page();
  return h("section", {},
    h("h1", {}, `Instance ${inst.instance_id}`),
    inst.resolved_from ? h("p", { class: "note" }, `Instance ${inst.resolved_from} was merged into this one.`) : null,
    h("p", {}, inst.class_id ? h("a", { href: `#/class/${inst.class_id}` }, `Class ${inst.class_id}`) : "No class yet",
      ` · map `, h("a", { href: `#/map/${inst.map_id}` }, inst.map_id),
      ` · ${inst.sightings} sightings · first ${fmtTime(inst.first_seen && inst.first_seen.stamp)} · last ${fmtTime(inst.last_seen && inst.last_seen.stamp)}`),
    h("h2", {}, "Sightings"), timeline, more, shown);
}

// ---- maps --------------------------------------------------------------------------------
async function viewMaps() {
  const maps = await api("/v1/maps");
  if (!maps.count) return h("section", {}, h("h1", {}, "Maps"), h("p", {}, "No map yet: no frame was posted."));
  return h("section", {}, h("h1", {}, "Maps"), h("ul", { id: "maps" }, maps.data.map((m) => h("li", {},
    h("a", { href: `#/map/${m.map_id}` }, m.map_id),
    ` · frames from ${fmtTime(m.first_stamp)} to ${fmtTime(m.last_stamp)}`))));
}

class MapDrawing {
  // A top-down drawing in metres: x right, y up (the map frame), scaled to WIDTH pixels.
  constructor(points) {
    const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
    const span = (lo, hi) => { // at least 1 m across, 0.3 m margin
      const extra = Math.max(0, 1 - (hi - lo)) / 2 + 0.3;
      return [lo - extra, hi + extra];
    };
    [this.x0, this.x1] = span(Math.min(...xs), Math.max(...xs));
    [this.y0, this.y1] = span(Math.min(...ys), Math.max(...ys));
    this.k = 900 / Math.max(this.x1 - this.x0, this.y1 - this.y0);
    this.w = (this.x1 - this.x0) * this.k; this.h = (this.y1 - this.y0) * this.k;
    this.svg = s("svg", { id: "map-svg", viewBox: `0 0 ${this.w.toFixed(0)} ${this.h.toFixed(0)}`, role: "img" });
    this.svg.append(s("defs", {}, s("marker", { id: "arrow", viewBox: "0 0 10 10", refX: 9, refY: 5,
      markerWidth: 7, markerHeight: 7, orient: "auto-start-reverse" }, s("path", { d: "M 0 0 L 10 5 L 0 10 z", class: "arrow-head" }))));
    this.layers = {};
    for (const name of ["planes", "regions", "changes", "objects", "marks"]) {
      this.layers[name] = s("g", { class: name });
      this.svg.append(this.layers[name]);
    }
  }
  px(x, y) { return [(x - this.x0) * this.k, (this.y1 - y) * this.k]; }
  poly(points) { return points.map(([x, y]) => this.px(x, y).map((v) => v.toFixed(1)).join(",")).join(" "); }
  centre(points) {
    const n = points.length;
    return this.px(points.reduce((a, p) => a + p[0], 0) / n, points.reduce((a, p) => a + p[1], 0) / n);
  }
}

function drawObjects(d, objects) {
  d.layers.objects.replaceChildren(...objects.map((o) => {
    const [x, y] = d.px(o.sighting.position.x, o.sighting.position.y);
    return s("a", { href: `#/instance/${o.instance_id}` },
      s("circle", { cx: x.toFixed(1), cy: y.toFixed(1), r: 7, fill: classColor(o.class_id), class: "object",
        "data-instance": o.instance_id, "data-class": o.class_id ?? "" },
      s("title", {}, `instance ${o.instance_id} · class ${o.class_id ?? "none"} · seen ${fmtTime(o.sighting.stamp)}`)));
  }));
}

function drawChanges(d, changes) {
  const shapes = [];
  for (const c of changes) {
    const before = c.before && d.px(c.before.position.x, c.before.position.y);
    const after = c.after && d.px(c.after.position.x, c.after.position.y);
    const label = s("title", {}, `${c.kind}: instance ${c.instance_id}`);
    if (c.kind === "moved" && before && after) {
      shapes.push(s("line", { x1: before[0], y1: before[1], x2: after[0], y2: after[1], class: "moved",
        "marker-end": "url(#arrow)" }, label));
    } else if (c.kind === "appeared" && after) {
      shapes.push(s("circle", { cx: after[0], cy: after[1], r: 13, class: "appeared" }, label));
    } else if (c.kind === "disappeared" && before) {
      shapes.push(s("circle", { cx: before[0], cy: before[1], r: 13, class: "disappeared" }, label));
    }
  }
  d.layers.changes.replaceChildren(...shapes);
}

function toIso(text, field) {
  const t = new Date(text.trim().replace(" UTC", "Z").replace(" ", "T"));
  if (Number.isNaN(t.getTime())) throw new Error(`${field}: not a time (write 2026-12-17 10:00:00 UTC)`);
  return t.toISOString();
}

async function viewMap(mapId) {
  const [map, planes, regions] = await Promise.all([
    api(`/v1/maps/${enc(mapId)}`), api(`/v1/maps/${enc(mapId)}/planes`), api(`/v1/maps/${enc(mapId)}/regions`),
  ]);
  const first = map.first_stamp ? Date.parse(map.first_stamp) / 1000 : Date.now() / 1000;
  const last = map.last_stamp ? Date.parse(map.last_stamp) / 1000 : first;
  let objects = await api(`/v1/maps/${enc(mapId)}/objects${q({ at: (last + 1).toFixed(3) })}`);

  const points = [];
  for (const p of planes.data) if (!p.is_floor) points.push(...p.hull);
  for (const r of regions.data) points.push(...r.polygon);
  for (const o of objects.data) points.push([o.sighting.position.x, o.sighting.position.y]);
  const d = new MapDrawing(points.length ? points : [[0, 0]]);
  for (const p of planes.data) {
    if (p.is_floor || p.hull.length < 3) continue; // the floor is everywhere: not drawn
    const [cx, cy] = d.centre(p.hull);
    d.layers.planes.append(s("polygon", { points: d.poly(p.hull), class: "plane", "data-plane": p.plane_id },
      s("title", {}, `plane ${p.plane_id}: ${fmtNum(p.height)} m, ${fmtNum(p.area)} m²`)),
    s("text", { x: cx.toFixed(1), y: cy.toFixed(1), class: "plane-label" }, `plane ${p.plane_id} · ${fmtNum(p.height)} m`));
  }
  for (const r of regions.data) {
    const [cx, cy] = d.centre(r.polygon);
    d.layers.regions.append(s("polygon", { points: d.poly(r.polygon), class: "region" }),
      s("text", { x: cx.toFixed(1), y: (cy + 16).toFixed(1), class: "region-label" }, r.name));
  }
  drawObjects(d, objects.data);

  const slider = h("input", { type: "range", id: "time-slider", min: Math.floor(first), max: Math.ceil(last) + 1, step: 1, value: Math.ceil(last) + 1 });
  const timeLabel = h("output", { id: "time-label" });
  const countLine = h("span", { id: "object-count" });
  const showCount = () => {
    countLine.textContent = `${objects.count} instances at ${fmtTime(objects.at)}`;
  };
  showCount();
  timeLabel.textContent = fmtTime(Number(slider.value) * 1000);
  let pending = null;
  async function moveTo() {
    const at = Number(slider.value);
    const token = (pending = Symbol("at"));
    try {
      const found = await api(`/v1/maps/${enc(mapId)}/objects${q({ at: at.toFixed(3) })}`);
      if (token !== pending) return;
      objects = found;
      drawObjects(d, objects.data);
      showCount();
      d.svg.dataset.at = String(at);
    } catch (err) {
      countLine.textContent = err.message;
    }
  }
  slider.addEventListener("input", () => { timeLabel.textContent = fmtTime(Number(slider.value) * 1000); });
  slider.addEventListener("change", moveTo);

  const classInput = h("input", { type: "number", id: "last-seen-class", min: 1, step: 1, placeholder: "class id" });
  const answer = h("div", { id: "last-seen" });
  const lastSeenForm = h("form", { class: "inline", id: "last-seen-form" },
    h("label", {}, "Where was class ", classInput, " last seen? "), h("button", { type: "submit" }, "Ask"));
  lastSeenForm.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    d.layers.marks.replaceChildren();
    const cid = Number(classInput.value);
    if (!Number.isInteger(cid) || cid < 1) {
      answer.replaceChildren(h("p", { class: "error" }, "A class id is a whole number from 1."));
      return;
    }
    try {
      const ls = await api(`/v1/classes/${cid}/last-seen`);
      answer.replaceChildren(lastSeenAnswer("Class", cid, ls));
      if (ls.map_id === mapId) {
        const [x, y] = d.px(ls.position.x, ls.position.y);
        d.layers.marks.append(s("circle", { cx: x.toFixed(1), cy: y.toFixed(1), r: 16, class: "last-seen-mark", id: "last-seen-mark" }));
      }
    } catch (err) {
      answer.replaceChildren(h("p", { class: "error" }, err.message));
    }
  });

  // by default the later half of the map's time, at most the last day: the API compares a
  // window with as long a time before it, so its start is best after the first frame
  const fromInput = h("input", { type: "text", id: "changes-from", size: 24, value: fmtTime(Math.max((first + last) / 2, last - 86400) * 1000) });
  const toInput = h("input", { type: "text", id: "changes-to", size: 24, value: fmtTime((last + 1) * 1000) });
  const changeList = h("div", { id: "changes" });
  const changesForm = h("form", { class: "inline", id: "changes-form" },
    h("label", {}, "Changes from ", fromInput), h("label", {}, " to ", toInput), " ", h("button", { type: "submit" }, "Show"));
  changesForm.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    try {
      const found = await api(`/v1/maps/${enc(mapId)}/changes${q({ from: toIso(fromInput.value, "from"), to: toIso(toInput.value, "to") })}`);
      drawChanges(d, found.data);
      changeList.replaceChildren(found.count ? h("ul", {}, found.data.map((c) => h("li", { class: c.kind },
        `${c.kind}: `, h("a", { href: `#/instance/${c.instance_id}` }, `instance ${c.instance_id}`),
        c.class_id ? ` (class ${c.class_id})` : "",
        c.before ? ` · before ${fmtPos(c.before.position)} ${fmtTime(c.before.stamp)}` : "",
        c.after ? ` · after ${fmtPos(c.after.position)} ${fmtTime(c.after.stamp)}` : "")))
        : h("p", {}, "No change in that window."));
    } catch (err) {
      changeList.replaceChildren(h("p", { class: "error" }, err.message));
    }
  });

  return h("section", {},
    h("h1", {}, `Map ${map.map_id}`),
    h("p", {}, `Frames from ${fmtTime(map.first_stamp)} to ${fmtTime(map.last_stamp)}; ${planes.count} supporting planes (the floor is not drawn), ${regions.count} named regions.`),
    h("div", { class: "time" }, h("label", { for: "time-slider" }, "State at "), slider, timeLabel, " · ", countLine),
    d.svg,
    h("p", { class: "legend" }, "Planes (grey) with their heights; named regions (dashed); instances coloured by class; "
      + "changes: appeared (green ring), disappeared (red ring), moved (arrow)."),
    lastSeenForm, answer, changesForm, changeList,
    regions.count ? h("div", {}, h("h2", {}, "Named regions"), h("ul", { id: "regions" },
      regions.data.map((r) => h("li", { class: "region-name" }, r.name)))) : null);
}

// ---- jobs and frames ---------------------------------------------------------------------
async function viewJobs() {
  const [counts, dead, frames, clusterings] = await Promise.all([
    api("/v1/jobs/counts"), api("/v1/jobs?state=dead&limit=50"),
    api("/v1/frames?order=newest&limit=20"), api("/v1/clusterings?limit=20"),
  ]);
  // the outcome of the last action, shown again after the view is drawn anew
  const note = h("p", { id: "jobs-note", class: "note" }, state.flash || "");
  state.flash = null;
  const act = (button, path, done) => button.addEventListener("click", async () => {
    button.disabled = true;
    try {
      await api(path, { method: "POST" });
      note.textContent = done;
      state.flash = done;
      setTimeout(() => { if (location.hash === "#/jobs") render(); else state.flash = null; }, 500);
    } catch (err) {
      note.textContent = err.message;
      button.disabled = false;
    }
  });
  const deadRows = dead.data.map((j) => {
    const retry = isAdmin() ? h("button", { type: "button", class: "retry" }, "Retry") : null;
    if (retry) act(retry, `/v1/jobs/${enc(j.job_id)}/retry`, `job ${j.job_id} queued again`);
    return h("tr", { "data-job": j.job_id }, h("td", {}, h("code", {}, j.job_id)), h("td", {}, j.kind),
      h("td", { class: "num" }, `${j.attempts}/${j.max_attempts}`), h("td", { class: "error-text" }, j.error || ""),
      h("td", {}, retry));
  });
  const clusterRows = clusterings.data.map((c) => {
    const canActivate = c.state === "ready" || c.state === "inactive";
    const button = canActivate ? h("button", { type: "button", class: "activate" }, "Activate") : null;
    if (button) act(button, `/v1/clusterings/${c.clustering_id}/activate`, `clustering ${c.clustering_id} activating`);
    return h("tr", {}, h("td", { class: "num" }, c.clustering_id), h("td", {}, c.map_id), h("td", {}, c.algorithm),
      h("td", {}, c.state), h("td", {}, fmtTime(c.created_at)), h("td", {}, button));
  });
  const table = (heads, rows, id) => h("table", { id }, h("thead", {}, h("tr", {}, heads.map((t) => h("th", {}, t)))), h("tbody", {}, rows));
  return h("section", {},
    h("h1", {}, "Jobs and frames"),
    h("ul", { class: "badges", id: "job-counts" }, Object.entries(counts).map(([k, v]) => h("li", { "data-state": k }, `${k} ${v}`))),
    note,
    h("h2", {}, "Dead-lettered jobs"),
    dead.count ? table(["job", "kind", "attempts", "error", ""], deadRows, "dead-jobs") : h("p", {}, "None."),
    !isAdmin() && dead.count ? h("p", { class: "note" }, "Retrying a job needs an admin key.") : null,
    h("h2", {}, "Recent frames"),
    table(["frame", "robot", "map", "stamp", "state"], frames.data.map((f) => h("tr", { "data-frame": f.frame_id },
      h("td", {}, h("code", {}, f.frame_id)), h("td", {}, f.robot_id), h("td", {}, f.map_id),
      h("td", {}, fmtTime(f.stamp)), h("td", { class: `state-${f.state}` }, f.state))), "frames"),
    h("h2", {}, "Clusterings"),
    clusterings.count ? table(["id", "map", "algorithm", "state", "created", ""], clusterRows, "clusterings") : h("p", {}, "None yet."));
}

// ---- start -------------------------------------------------------------------------------
document.addEventListener("DOMContentLoaded", () => {
  $("login-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const key = $("key").value.trim();
    $("key").value = "";
    if (key) login(key);
  });
  $("logout").addEventListener("click", () => logout("Logged out."));
  window.addEventListener("hashchange", render);
  if (state.key) login(state.key);
  else showLogin("");
});
