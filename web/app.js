// npr-post serve's page: controls generated from the pipeline's node declarations
// (/api/schema), live images over a WebSocket (/ws), the state in the URL's #fragment.
// Plain JS, no build step. Colours in the pipeline are linear RGB; the colour pickers show sRGB.
"use strict";

const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const SLIDER_STEPS = 1000;

const state = {
  schema: null,
  base: {},        // "node.param" -> the pipeline file's value
  settings: {},    // "node.param" -> value, only those that differ from base
  view: "color",
  frame: null,
  zoom: null,      // null: fit to the window; else CSS pixels per image pixel
  pan: [0, 0],
  controls: {},    // "node.param" -> {set(value)} to show a value
  nextId: 1,
  sent: {},        // request id -> performance.now() of the input event
  shownId: 0,
  ws: null,
  beforeUrl: null,
};

// What tests and benchmarks read: every preview's latency, the last image shown.
window.__npr = { latencies: [], renderMs: [], lastShown: null, fullShown: 0, previewShown: 0, lastRequest: 0,
                 beforeShown: null, errors: [] };

function api(path, body) {
  const options = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) };
  return fetch(`${path}?token=${encodeURIComponent(token)}`, options).then(async (response) => {
    if (!response.ok) throw new Error((await response.text()).trim() || response.statusText);
    return response;
  });
}

// --- colours: linear <-> sRGB hex, for <input type=color>

const toSrgb = (x) => (x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055);
const toLinear = (s) => (s <= 0.04045 ? s / 12.92 : Math.pow((s + 0.055) / 1.055, 2.4));
const round = (x, digits = 4) => Number(x.toFixed(digits));

function linearToHex(rgb) {
  return "#" + rgb.map((c) => Math.round(Math.min(1, Math.max(0, toSrgb(c))) * 255)
    .toString(16).padStart(2, "0")).join("");
}

function hexToLinear(hex) {
  return [1, 3, 5].map((i) => round(toLinear(parseInt(hex.slice(i, i + 2), 16) / 255)));
}

// --- sliders: linear or log travel, from the schema

function sliderToValue(p, t) {
  if (t <= 0) return p.min;
  let value = p.log ? p.floor * Math.pow(p.max / p.floor, t) : p.min + t * (p.max - p.min);
  if (p.kind === "int") return Math.round(value);
  return Number(value.toPrecision(4));
}

function valueToSlider(p, value) {
  if (p.log) {
    if (value <= p.floor) return 0;
    return Math.log(value / p.floor) / Math.log(p.max / p.floor);
  }
  return p.max > p.min ? (value - p.min) / (p.max - p.min) : 0;
}

// --- controls

function same(a, b) { return JSON.stringify(a) === JSON.stringify(b); }

function markChanged() {
  for (const row of document.querySelectorAll(".param")) {
    row.classList.toggle("changed", row.dataset.key in state.settings);
  }
}

function setValue(key, value, eventTime) {
  if (same(value, state.base[key])) delete state.settings[key];
  else state.settings[key] = value;
  markChanged();
  saveUrl();
  requestImage(eventTime);
}

function buildControls() {
  const form = $("controls");
  form.textContent = "";
  for (const node of state.schema.nodes) {
    const group = document.createElement("fieldset");
    const legend = document.createElement("legend");
    legend.textContent = `${node.name} (${node.type})`;
    legend.title = node.doc;
    group.append(legend);
    for (const p of node.params) {
      const key = `${node.name}.${p.name}`;
      state.base[key] = p.value;
      group.append(control(key, p));
    }
    form.append(group);
  }
}

function control(key, p) {
  const row = document.createElement("div");
  row.className = `param ${p.kind}`;
  row.dataset.key = key;
  const label = document.createElement("label");
  label.textContent = p.name;
  label.title = `${p.doc}\nrange ${p.range}; pipeline value ${JSON.stringify(p.value)}` +
    (same(p.value, p.type_default) ? "" : `; node default ${JSON.stringify(p.type_default)}`);
  row.append(label);
  const reset = document.createElement("button");
  reset.type = "button";
  reset.className = "reset";
  reset.textContent = "↺";
  reset.title = `reset to ${JSON.stringify(p.value)}`;
  let set;
  if (p.kind === "float" || p.kind === "int") {
    const range = document.createElement("input");
    range.type = "range";
    range.min = 0; range.max = SLIDER_STEPS; range.step = 1;
    range.name = key;
    range.title = p.doc + (p.log ? " (log scale)" : "");
    const number = document.createElement("input");
    number.type = "number";
    number.step = p.kind === "int" ? 1 : "any";
    number.min = p.min; number.max = p.max;
    number.title = p.doc;
    set = (value) => {
      range.value = Math.round(valueToSlider(p, value) * SLIDER_STEPS);
      number.value = value;
    };
    range.addEventListener("input", (event) => {
      const value = sliderToValue(p, range.value / SLIDER_STEPS);
      number.value = value;
      setValue(key, value, event.timeStamp);
    });
    number.addEventListener("change", (event) => {
      const value = p.kind === "int" ? parseInt(number.value, 10) : parseFloat(number.value);
      if (Number.isNaN(value)) return;
      range.value = Math.round(valueToSlider(p, value) * SLIDER_STEPS);
      setValue(key, value, event.timeStamp);
    });
    row.append(range, number);
  } else if (p.kind === "bool") {
    const box = document.createElement("input");
    box.type = "checkbox";
    box.name = key;
    box.title = p.doc;
    set = (value) => { box.checked = value; };
    box.addEventListener("change", (event) => setValue(key, box.checked, event.timeStamp));
    row.append(box);
  } else if (p.kind === "color") {
    const picker = document.createElement("input");
    picker.type = "color";
    picker.name = key;
    picker.title = `${p.doc} (linear RGB, shown in sRGB)`;
    set = (value) => { picker.value = linearToHex(value); };
    picker.addEventListener("input", (event) => setValue(key, hexToLinear(picker.value), event.timeStamp));
    row.append(picker);
  } else if (p.kind === "ramp") {
    const editor = document.createElement("div");
    editor.className = "ramp-editor";
    let stops = [];
    const changed = (event) => {
      stops.sort((a, b) => a[0] - b[0]);
      setValue(key, stops.map((s) => s.slice()), event.timeStamp);
    };
    set = (value) => {
      stops = value.map((s) => s.slice());
      editor.textContent = "";
      stops.forEach((stop, i) => {
        const line = document.createElement("div");
        const at = document.createElement("input");
        at.type = "number"; at.min = 0; at.max = 1; at.step = 0.01; at.value = stop[0];
        at.title = "position on N·L from 0 (dark) to 1 (lit)";
        at.addEventListener("change", (event) => { stop[0] = Math.min(1, Math.max(0, parseFloat(at.value) || 0)); changed(event); set(stops); });
        const colour = document.createElement("input");
        colour.type = "color"; colour.value = linearToHex(stop.slice(1));
        colour.addEventListener("input", (event) => { stop.splice(1, 3, ...hexToLinear(colour.value)); changed(event); });
        const remove = document.createElement("button");
        remove.type = "button"; remove.textContent = "×"; remove.title = "remove this stop";
        remove.addEventListener("click", (event) => { stops.splice(i, 1); changed(event); set(stops); });
        line.append(at, colour, remove);
        editor.append(line);
      });
      const add = document.createElement("button");
      add.type = "button";
      add.textContent = stops.length ? "+ stop" : "+ stop (the ramp is off)";
      add.disabled = stops.length >= p.max_stops;
      add.addEventListener("click", (event) => {
        // A first stop at 0, dark; each next one a quarter further and halfway to white, so
        // that a new ramp is visible at once and each stop can then be coloured.
        const last = stops[stops.length - 1];
        stops.push(last ? [Math.min(1, round(last[0] + 0.25, 2)), ...last.slice(1).map((c) => round(c + (1 - c) / 2))]
          : [0, 0.1, 0.1, 0.1]);
        changed(event); set(stops);
      });
      editor.append(add);
    };
    row.append(editor);
  }
  reset.addEventListener("click", (event) => {
    set(state.base[key]);
    setValue(key, state.base[key], event.timeStamp);
  });
  row.append(reset);
  state.controls[key] = { set };
  return row;
}

function showSettings() {
  for (const [key, c] of Object.entries(state.controls)) {
    c.set(key in state.settings ? state.settings[key] : state.base[key]);
  }
  markChanged();
}

// --- the URL holds the settings, the view and the frame (the #fragment never reaches the server)

function saveUrl() {
  const fragment = new URLSearchParams();
  if (Object.keys(state.settings).length) fragment.set("settings", JSON.stringify(state.settings));
  if (state.view !== "color") fragment.set("view", state.view);
  if (state.frame !== null) fragment.set("frame", state.frame);
  history.replaceState(null, "", `${location.pathname}${location.search}#${fragment}`);
}

function loadUrl() {
  const fragment = new URLSearchParams(location.hash.slice(1));
  try {
    const settings = JSON.parse(fragment.get("settings") || "{}");
    for (const [key, value] of Object.entries(settings)) {
      if (key in state.base) state.settings[key] = value;
    }
  } catch (error) { showError(`the URL's settings are not readable: ${error.message}`); }
  const view = fragment.get("view");
  if (view && state.schema.views.includes(view)) state.view = view;
  const frame = parseInt(fragment.get("frame"), 10);
  if (state.schema.frames.includes(frame)) state.frame = frame;
}

// --- images

function showError(message) {
  const box = $("error");
  box.hidden = !message;
  box.textContent = message || "";
  if (message) window.__npr.errors.push(message);
}

function request() {
  return { settings: state.settings, view: state.view, frame: state.frame };
}

function requestImage(eventTime) {
  const id = state.nextId++;
  state.sent[id] = eventTime === undefined ? performance.now() : eventTime;
  window.__npr.lastRequest = id;
  if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify({ id, ...request() }));
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/ws?token=${encodeURIComponent(token)}`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { state.ws = ws; requestImage(); };
  ws.onclose = () => { state.ws = null; $("timing").textContent = "disconnected: is the server still running?"; };
  ws.onmessage = (event) => {
    if (typeof event.data === "string") {
      const message = JSON.parse(event.data);
      if (message.error) showError(message.error);
      return;
    }
    const view = new DataView(event.data);
    const length = view.getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(event.data, 4, length)));
    const png = new Blob([new Uint8Array(event.data, 4 + length)], { type: "image/png" });
    show(header, png);
  };
}

async function show(header, png) {
  if (header.id < state.shownId) return;  // an older setting's image came late
  const img = $("after");
  const url = URL.createObjectURL(png);
  const loaded = new Image();
  loaded.src = url;
  try { await loaded.decode(); } catch (error) { URL.revokeObjectURL(url); return; }
  if (header.id < state.shownId) { URL.revokeObjectURL(url); return; }
  state.shownId = header.id;
  const old = img.src;
  img.src = url;
  if (old.startsWith("blob:")) URL.revokeObjectURL(old);
  showError("");
  const latency = performance.now() - state.sent[header.id];
  const npr = window.__npr;
  if (header.stage === "preview") {
    npr.latencies.push(latency);
    npr.renderMs.push(header.render_ms);
    npr.previewShown = header.id;
    state.previewText = `preview ${header.width}×${header.height} on screen ${latency.toFixed(0)} ms after the ` +
      `change (${header.render_ms.toFixed(1)} ms on the GPU thread)`;
    $("timing").textContent = state.previewText;
  } else {
    npr.fullShown = header.id;
    $("timing").textContent = `${npr.previewShown === header.id ? state.previewText + "; " : ""}full ` +
      `${header.width}×${header.height} ${header.render_ms.toFixed(1)} ms on the GPU thread, once the controls rested`;
  }
  npr.lastShown = header;
  npr.shownPng = png;  // the bytes on screen, for tests (the CSP keeps fetch() off blob: URLs)
}

async function loadBefore() {
  if (!$("split").checked) return;
  const asked = { view: state.view, frame: state.frame, id: (state.beforeId = (state.beforeId || 0) + 1) };
  try {
    const response = await api("/api/render", { settings: {}, view: asked.view, frame: asked.frame });
    const url = URL.createObjectURL(await response.blob());
    const loaded = new Image();
    loaded.src = url;
    await loaded.decode();
    if (asked.id !== state.beforeId) { URL.revokeObjectURL(url); return; }  // a newer view or frame was asked for
    if (state.beforeUrl) URL.revokeObjectURL(state.beforeUrl);
    state.beforeUrl = url;
    $("before").src = url;
    window.__npr.beforeShown = `${asked.view}@${asked.frame}`;
  } catch (error) { showError(error.message); }
}

// --- zoom, pan, before/after

function layout() {
  const [w, h] = state.schema.size;
  const box = $("viewport").getBoundingClientRect();
  const scale = state.zoom === null ? Math.min(box.width / w, box.height / h) : state.zoom;
  const [px, py] = state.zoom === null ? [0, 0] : state.pan;
  const x = (box.width - w * scale) / 2 + px;
  const y = (box.height - h * scale) / 2 + py;
  const stage = $("stage");
  stage.style.width = `${w}px`;
  stage.style.height = `${h}px`;
  stage.style.transform = `translate(${x}px, ${y}px) scale(${scale})`;
  stage.classList.toggle("pixels", scale > 1.01);
  const at = $("split-at").value;
  $("before").style.clipPath = `inset(0 ${100 - at}% 0 0)`;
  $("divider").style.left = `${at}%`;
}

function setupView() {
  $("fit").addEventListener("click", () => { state.zoom = null; state.pan = [0, 0]; layout(); });
  $("one").addEventListener("click", () => { state.zoom = 1 / window.devicePixelRatio; state.pan = [0, 0]; layout(); });
  const viewport = $("viewport");
  viewport.addEventListener("wheel", (event) => {
    event.preventDefault();
    const [w, h] = state.schema.size;
    const box = viewport.getBoundingClientRect();
    const current = state.zoom === null ? Math.min(box.width / w, box.height / h) : state.zoom;
    state.zoom = Math.min(32, Math.max(0.05, current * Math.pow(1.0015, -event.deltaY)));
    layout();
  }, { passive: false });
  let drag = null;
  viewport.addEventListener("pointerdown", (event) => {
    if (event.target.id === "split-at") return;
    if (state.zoom === null) {
      const [w, h] = state.schema.size;
      const box = viewport.getBoundingClientRect();
      state.zoom = Math.min(box.width / w, box.height / h);
    }
    drag = [event.clientX - state.pan[0], event.clientY - state.pan[1]];
    viewport.setPointerCapture(event.pointerId);
  });
  viewport.addEventListener("pointermove", (event) => {
    if (!drag) return;
    state.pan = [event.clientX - drag[0], event.clientY - drag[1]];
    layout();
  });
  viewport.addEventListener("pointerup", () => { drag = null; });
  window.addEventListener("resize", layout);
  $("split").addEventListener("change", () => {
    const on = $("split").checked;
    $("before").hidden = $("divider").hidden = $("split-at").hidden = !on;
    if (on) loadBefore();
    layout();
  });
  $("split-at").addEventListener("input", layout);
}

function setupTools() {
  const select = $("view");
  for (const name of state.schema.views) {
    const option = document.createElement("option");
    option.value = option.textContent = name;
    select.append(option);
  }
  select.value = state.view;
  select.addEventListener("change", (event) => {
    state.view = select.value;
    saveUrl(); showLegend(); loadBefore(); requestImage(event.timeStamp);
  });
  const frames = state.schema.frames;
  if (frames.length) {
    $("frame-row").hidden = false;
    const slider = $("frame");
    slider.max = frames.length - 1;
    if (state.frame === null) state.frame = frames[0];
    slider.value = frames.indexOf(state.frame);
    $("frame-label").textContent = state.frame;
    slider.addEventListener("input", (event) => {
      state.frame = frames[slider.value];
      $("frame-label").textContent = state.frame;
      saveUrl(); loadBefore(); requestImage(event.timeStamp);
    });
  }
  $("save").addEventListener("click", async () => {
    try {
      const response = await api("/api/pipeline.toml", { settings: state.settings });
      const name = (response.headers.get("Content-Disposition") || "").match(/filename="([^"]+)"/);
      const link = document.createElement("a");
      link.href = URL.createObjectURL(await response.blob());
      link.download = name ? name[1] : "pipeline.toml";
      document.body.append(link);
      link.click();
      link.remove();
    } catch (error) { showError(error.message); }
  });
  $("reset-all").addEventListener("click", (event) => {
    state.settings = {};
    showSettings(); saveUrl(); requestImage(event.timeStamp);
  });
  $("tune-folder").addEventListener("change", (event) => {
    const file = [...event.target.files].find((f) => f.name === "results.json");
    if (file) loadTune(file); else showError("that folder has no results.json: choose a tune output folder");
  });
  $("tune-file").addEventListener("change", (event) => {
    if (event.target.files.length) loadTune(event.target.files[0]);
  });
}

function showLegend() {
  const legend = $("legend");
  legend.hidden = state.view !== "edge_type";
  legend.textContent = "";
  for (const [name, rgb] of state.schema.edge_type_colours) {
    const item = document.createElement("span");
    const swatch = document.createElement("i");
    swatch.style.background = `rgb(${rgb.join(",")})`;
    item.append(swatch, name);
    legend.append(item);
  }
}

// --- a tune output folder: its table of settings, each row a setting to jump to

async function loadTune(file) {
  let results;
  try { results = JSON.parse(await file.text()); } catch (error) {
    showError(`${file.name} is not a tune results.json: ${error.message}`); return;
  }
  if (!Array.isArray(results.settings) || !Array.isArray(results.sweeps)) {
    showError(`${file.name} is not a tune results.json (no settings table)`); return;
  }
  const names = results.sweeps.map((s) => s.name);
  const unknown = names.filter((n) => !(n in state.base));
  if (unknown.length) showError(`this pipeline has no ${unknown.join(", ")}: those columns are shown, not applied`);
  const table = $("tune-table");
  table.textContent = "";
  const head = table.insertRow();
  for (const name of ["#", "f1", ...names, "precision", "recall"]) {
    const cell = document.createElement("th");
    cell.textContent = name;
    head.append(cell);
  }
  const best = results.best ? results.best.setting : null;
  for (const row of results.settings) {
    const line = table.insertRow();
    line.className = row.setting === best ? "best" : "";
    line.title = "click to apply this setting";
    const score = (name) => { line.insertCell().textContent = typeof row[name] === "number" ? row[name].toFixed(4) : ""; };
    line.insertCell().textContent = row.setting;
    score("f1");
    for (const name of names) line.insertCell().textContent = JSON.stringify(row[name]);
    score("precision");
    score("recall");
    line.addEventListener("click", (event) => {
      for (const name of names) {
        if (!(name in state.base)) continue;
        if (same(row[name], state.base[name])) delete state.settings[name];
        else state.settings[name] = row[name];
      }
      for (const other of table.querySelectorAll("tr.chosen")) other.classList.remove("chosen");
      line.classList.add("chosen");
      showSettings(); saveUrl(); requestImage(event.timeStamp);
    });
  }
  $("tune-name").textContent = `${results.settings.length} settings`;
  $("tune").hidden = false;
}

async function main() {
  try {
    state.schema = await (await api("/api/schema")).json();
  } catch (error) { showError(error.message); return; }
  $("title").textContent = state.schema.pipeline;
  $("doc").textContent = state.schema.doc;
  document.title = `${state.schema.pipeline} — npr-post serve`;
  buildControls();
  loadUrl();
  showSettings();
  setupTools();
  setupView();
  showLegend();
  layout();
  connect();
}

main();
