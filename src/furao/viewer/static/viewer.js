// furao view: the page. Sends control changes over the WebSocket, draws the frames it gets.
// Changes made in one burst go as one message; the server renders only the newest.
"use strict";

const $ = (id) => document.getElementById(id);

const viewer = {
  ws: null,
  settings: {},
  model: null,
  nextId: 1,
  pending: {},
  pendingInputs: new Set(),
  sent: new Map(),  // message id → { params, inputs } of a change no frame has answered
  flushQueued: false,
  sentAt: new Map(),
  waiters: [],
  lastFrame: null,
  lastError: null,
  framesDrawn: 0,
  incoming: null,
  drawing: false,
  inputs: new Map(),
  initial: {},
  lengthBase: null,  // the texture's shorter side, px: what "N%" of a length box is of
  storeKey: null,

  // -- sending ------------------------------------------------------------------------
  change(params) {
    Object.assign(this.pending, params);
    Object.assign(this.settings, params);
    if ("light" in params) drawLight();
    if (!this.flushQueued) {
      this.flushQueued = true;
      setTimeout(() => this.flush(), 0);
    }
    return this.nextId;
  },
  flush() {
    this.flushQueued = false;
    if (!Object.keys(this.pending).length || !this.ws || this.ws.readyState !== 1) return;
    const id = this.nextId++;
    this.sentAt.set(id, performance.now());
    this.ws.send(JSON.stringify({ type: "set", id, params: this.pending }));
    this.sent.set(id, { params: this.pending, inputs: [...this.pendingInputs] });
    this.pending = {};
    this.pendingInputs = new Set();
  },
  // Set controls and resolve with the frame header (or the error) that answers them.
  set(params) {
    const id = this.change(params);
    return new Promise((resolve) => this.waiters.push({ id, resolve }));
  },
  save(what) {
    this.ws.send(JSON.stringify({ type: "save", what }));
  },
  settle(id, answer) {
    this.waiters = this.waiters.filter((w) => {
      if (w.id > id) return true;
      w.resolve(answer);
      return false;
    });
  },

  // -- receiving ------------------------------------------------------------------------
  connect() {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { badge("live", "live"); };
    ws.onclose = () => { badge("disconnected: reload the page", "down"); };
    ws.onmessage = (event) => {
      if (typeof event.data === "string") this.message(JSON.parse(event.data));
      else this.frame(event.data);
    };
    this.ws = ws;
  },
  message(m) {
    if (m.type === "init") this.init(m);
    else if (m.type === "error") this.error(m);
    else if (m.type === "saved") this.saved(m);
  },
  // Frames are drawn newest first: one that arrives while another decodes replaces the
  // waiting one, so a slow screen never queues up lag either.
  frame(buffer) {
    const queued = this.incoming !== null;
    this.incoming = { buffer, arrived: performance.now() };
    if (queued || this.drawing) return;
    this.drawing = true;
    this.drawNext().finally(() => { this.drawing = false; });
  },
  async drawNext() {
    while (this.incoming !== null) {
      const { buffer, arrived } = this.incoming;
      this.incoming = null;
      await this.draw(buffer, arrived);
    }
  },
  draw(buffer, arrived) {
    const view = new DataView(buffer);
    const length = view.getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, length)));
    const blob = new Blob([new Uint8Array(buffer, 4 + length)], { type: "image/jpeg" });
    return createImageBitmap(blob)
      .then((bitmap) => {
        const canvas = $("frame");
        if (canvas.width !== bitmap.width || canvas.height !== bitmap.height) {
          canvas.width = bitmap.width;
          canvas.height = bitmap.height;
        }
        canvas.getContext("2d").drawImage(bitmap, 0, 0);
        bitmap.close();
        const sent = this.sentAt.get(header.id);
        header.latency_ms = sent === undefined ? null : performance.now() - sent;
        header.decode_ms = performance.now() - arrived;
        for (const key of this.sentAt.keys()) if (key <= header.id) this.sentAt.delete(key);
        if (this.lastError && header.id > this.lastError.id && this.retouched(header.id)) {
          this.clearError();
        }
        for (const key of this.sent.keys()) if (key <= header.id) this.sent.delete(key);
        this.remember();
        this.lastFrame = header;
        this.framesDrawn += 1;
        showFrame(header);
        this.settle(header.id, header);
      });
  },
  init(m) {
    this.settings = { ...m.settings };
    this.initial = m.settings;
    this.model = m.model;
    this.lengthBase = m.length_base;
    $("source").textContent = `${m.source} · backend ${m.backend}`;
    buildDisplays(m.displays);
    buildControls(m.controls);
    buildLight();
    if (this.model) setupOrbit();
    $("hint").textContent = this.model ? "drag to orbit, scroll to zoom" : "";
    refreshControls();
    // a reload (or a new server on the same texture) goes on from this tab's last settings
    this.storeKey = `furao-view ${m.source} · ${m.backend}`;
    let stored = null;
    try { stored = JSON.parse(sessionStorage.getItem(this.storeKey) || "null"); } catch { /* none */ }
    const changes = changedFrom(stored || {}, m.settings);
    if (Object.keys(changes).length) { this.change(changes); refreshControls(); }
  },
  // The controls this tab changed from the viewer's starting settings (and the display),
  // kept across a reload (sessionStorage: per tab, gone with it); a restarted server's own
  // flags hold for every other control.
  remember() {
    if (this.storeKey === null) return;
    const changed = changedFrom(this.settings, this.initial);
    try { sessionStorage.setItem(this.storeKey, JSON.stringify(changed)); } catch { /* full */ }
  },
  reset() {
    const changes = changedFrom(this.initial, this.settings);
    this.clearError();
    if (Object.keys(changes).length) this.change(changes);
    refreshControls();
  },
  error(m) {
    // the inputs of the refused message (the server names it even when later ones
    // rendered), else the last one touched; of those, the refused controls' (a box typed
    // and a slider moved at once go as one message, and only the box may be refused)
    const touched = this.sent.get(m.id)?.inputs || (this.lastInput ? [this.lastInput] : []);
    const refused = m.controls ? touched.filter(
      (input) => m.controls.includes(input.closest("[data-control]")?.dataset.control)) : touched;
    // an earlier refusal's outlines go: its boxes show the server's settings again below
    for (const input of document.querySelectorAll(".refused")) {
      if (!refused.includes(input)) input.classList.remove("refused");
    }
    this.lastError = { id: m.id === null ? this.nextId - 1 : m.id, message: m.message, refused };
    const box = $("error");
    box.textContent = m.message;
    box.hidden = false;
    for (const input of refused) input.classList.add("refused");
    if (m.settings) {  // the server's settings: every control but the refused ones shows them
      // with the changes made after the refused one on top (the server may not have had them)
      this.settings = m.settings;
      for (const [key, change] of this.sent) {
        if (key > m.id) Object.assign(this.settings, change.params);
      }
      Object.assign(this.settings, this.pending);
      refreshControls(refused);
    }
    if (m.id !== null) this.settle(m.id, { error: m.message });
  },
  // Whether a frame up to message ``id`` carries a new value of a refused control: the error
  // stands until then (a frame of other controls leaves it, and the box, as they are).
  retouched(id) {
    const rows = this.lastError.refused.map((input) => input.closest("[data-control]"));
    if (!rows.length) return true;
    for (const [key, change] of this.sent) {
      if (key > this.lastError.id && key <= id &&
          change.inputs.some((input) => rows.includes(input.closest("[data-control]")))) return true;
    }
    return false;
  },
  clearError() {
    this.lastError = null;
    $("error").hidden = true;
    for (const input of document.querySelectorAll(".refused")) input.classList.remove("refused");
  },
  saved(m) {
    const box = $("saved");
    box.textContent = `wrote into ${m.outdir}: `;
    for (const name of m.files) {
      const a = document.createElement("a");
      a.href = `/outputs/${encodeURIComponent(name)}`;
      a.textContent = name;
      a.target = "_blank";
      box.append(a);
    }
    box.dataset.files = m.files.join(",");
    box.dataset.what = m.what;
  },
};
window.furaoViewer = viewer;

// The entries of ``values`` that ``base`` has with another value.
function changedFrom(values, base) {
  return Object.fromEntries(Object.entries(values).filter(
    ([name, value]) => name in base && JSON.stringify(value) !== JSON.stringify(base[name])));
}

function badge(text, cls) {
  const b = $("connection");
  b.textContent = text;
  b.className = `badge ${cls}`;
}

function showFrame(h) {
  const ran = h.stages.filter((s) => s.runs).map((s) => s.name);
  const table = $("stages");
  table.dataset.ran = ran.join(",");
  const body = table.tBodies[0];
  body.replaceChildren();
  for (const s of h.stages) {
    const row = body.insertRow();
    row.className = s.runs ? "ran" : "skipped";
    row.title = s.reason;
    const state = s.runs ? "ran" : (s.reason.startsWith("kept") ? "kept" : "skip");
    for (const text of [s.name, state, s.runs ? s.ms.toFixed(2) : ""]) row.insertCell().textContent = text;
  }
  const latency = h.latency_ms === null ? "" : ` · change to screen ${h.latency_ms.toFixed(1)} ms`;
  $("summary").textContent = `${h.backend} · ${h.width}×${h.height} · render ${h.render_ms.toFixed(1)} ms`
    + ` · encode ${h.encode_ms.toFixed(1)} ms${latency} · dropped ${h.dropped}`;
}

// -- controls -----------------------------------------------------------------------------
function buildDisplays(names) {
  const nav = $("displays");
  nav.replaceChildren();
  for (const name of names) {
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = name;
    b.dataset.display = name;
    b.onclick = () => { viewer.change({ display: name }); refreshControls(); };
    nav.append(b);
  }
}

function numberOf(text) {
  const trimmed = text.trim();
  return trimmed === "" || Number.isNaN(Number(trimmed)) ? trimmed : Number(trimmed);
}

// A length box: "12", "12px" or "2.3%" (of the texture's shorter side) → pixels; anything
// else (a negative percentage too) goes to the server as typed, which converts it the way
// the library does or refuses it with the reason, naming what was typed.
const DECIMAL = /^\s*(\d+\.?\d*|\.\d+)(e[+-]?\d+)?\s*(%|px)\s*$/i;
function lengthOf(text) {
  const m = DECIMAL.exec(text);
  if (!m) return numberOf(text);
  const value = Number(m[1] + (m[2] || ""));
  if (m[3] === "%") {
    return viewer.lengthBase ? Math.round(value * viewer.lengthBase * 10) / 1000 : text.trim();
  }
  return value;
}

function buildControls(groups) {
  const root = $("controls");
  root.replaceChildren();
  for (const g of groups) {
    const set = document.createElement("fieldset");
    const legend = document.createElement("legend");
    legend.textContent = g.group;
    set.append(legend);
    for (const c of g.controls) set.append(buildControl(c));
    root.append(set);
  }
}

function buildControl(c) {
  const row = document.createElement("div");
  row.className = "control";
  row.dataset.control = c.name;
  const label = document.createElement("label");
  label.textContent = c.label;
  label.title = c.label;
  label.htmlFor = `c-${c.name}`;
  row.append(label);
  const send = (value, input) => {
    viewer.change({ [c.name]: value });
    viewer.lastInput = input;
    viewer.pendingInputs.add(input);
    input.classList.remove("refused");
  };
  if (c.kind === "range") {
    const range = document.createElement("input");
    Object.assign(range, { type: "range", min: c.min, max: c.max, step: c.step, id: `c-${c.name}` });
    range.name = c.name;
    const box = document.createElement("input");
    // a length box takes "2.3%" too, which a number box would not let one type
    Object.assign(box, c.relative ? { type: "text", inputMode: "decimal" } : { type: "number", step: "any" });
    box.name = `${c.name}-value`;
    box.title = c.relative ? `${c.label}: px, or % of the texture's shorter side` : c.label;
    box.setAttribute("aria-label", c.label);
    range.title = c.label;
    range.oninput = () => { box.value = range.value; send(Number(range.value), range); };
    box.onchange = () => {
      const value = c.relative ? lengthOf(box.value) : numberOf(box.value);
      if (typeof value === "number") {
        range.value = value;
        if (/(%|px)\s*$/i.test(box.value)) box.value = value;  // the pixels it came to
      }
      send(value, box);
    };
    row.append(range, box);
    viewer.inputs.set(c.name, (v) => { range.value = v; box.value = v; });
  } else if (c.kind === "choice") {
    const select = document.createElement("select");
    select.id = `c-${c.name}`;
    select.name = c.name;
    for (const choice of c.choices) select.add(new Option(choice, choice));
    select.onchange = () => send(select.value, select);
    row.append(select);
    viewer.inputs.set(c.name, (v) => { select.value = v; });
  } else {
    const box = document.createElement("input");
    Object.assign(box, { type: "checkbox", id: `c-${c.name}` });
    box.name = c.name;
    box.onchange = () => send(box.checked, box);
    row.append(box);
    viewer.inputs.set(c.name, (v) => { box.checked = v; });
  }
  return row;
}

function refreshControls(keep = []) {  // keep: inputs that go on showing what was typed
  for (const [name, setValue] of viewer.inputs) {
    if (!keep.some((input) => input.closest(`[data-control="${name}"]`))) setValue(viewer.settings[name]);
  }
  for (const b of $("displays").children) {
    b.setAttribute("aria-pressed", String(b.dataset.display === viewer.settings.display));
  }
  drawLight();
}

// -- light: drag on a small sphere (view space: x right, y down, −z toward the viewer) -----
function buildLight() {
  const canvas = $("light");
  const move = (event) => {
    const r = canvas.getBoundingClientRect();
    let x = ((event.clientX - r.left) / r.width) * 2 - 1;
    let y = ((event.clientY - r.top) / r.height) * 2 - 1;
    const len = Math.hypot(x, y);
    if (len > 1) { x /= len; y /= len; }
    const z = -Math.sqrt(Math.max(0, 1 - x * x - y * y));
    const light = [x, y, z].map((v) => Math.round(v * 1e4) / 1e4);
    viewer.change({ light });
  };
  canvas.onpointerdown = (event) => { canvas.setPointerCapture(event.pointerId); move(event); };
  canvas.onpointermove = (event) => { if (canvas.hasPointerCapture(event.pointerId)) move(event); };
}

function drawLight() {
  const canvas = $("light");
  const [lx, ly, lz] = normalised(viewer.settings.light || [0, 0, -1]);
  const ctx = canvas.getContext("2d");
  const size = canvas.width;
  const image = ctx.createImageData(size, size);
  for (let j = 0; j < size; j++) {
    for (let i = 0; i < size; i++) {
      const x = ((i + 0.5) / size) * 2 - 1;
      const y = ((j + 0.5) / size) * 2 - 1;
      const rr = x * x + y * y;
      const k = 4 * (j * size + i);
      if (rr > 1) { image.data[k + 3] = 0; continue; }
      const z = -Math.sqrt(1 - rr);
      const shade = 30 + 200 * Math.max(0, x * lx + y * ly + z * lz);
      image.data.set([shade, shade * 0.85, shade * 0.65, 255], k);
    }
  }
  ctx.putImageData(image, 0, 0);
  if (lz <= 0) {
    ctx.beginPath();
    ctx.arc(((lx + 1) / 2) * size, ((ly + 1) / 2) * size, 5, 0, 2 * Math.PI);
    ctx.strokeStyle = "#e0a050";
    ctx.lineWidth = 2;
    ctx.stroke();
  }
  $("light-value").textContent = `(${[lx, ly, lz].map((v) => v.toFixed(2)).join(", ")})`;
}

function normalised(v) {
  const n = Math.hypot(...v) || 1;
  return v.map((c) => c / n);
}

// -- model: drag to orbit, scroll to zoom ---------------------------------------------------
function setupOrbit() {
  const canvas = $("frame");
  canvas.classList.add("orbit");
  let last = null;
  canvas.onpointerdown = (event) => { canvas.setPointerCapture(event.pointerId); last = [event.clientX, event.clientY]; };
  canvas.onpointerup = () => { last = null; };
  canvas.onpointermove = (event) => {
    if (!last) return;
    const s = viewer.settings;
    const yaw = ((s.yaw - (event.clientX - last[0]) * 0.5 + 540) % 360) - 180;
    const pitch = Math.max(-85, Math.min(85, s.pitch + (event.clientY - last[1]) * 0.5));
    last = [event.clientX, event.clientY];
    viewer.change({ yaw: Math.round(yaw * 100) / 100, pitch: Math.round(pitch * 100) / 100 });
  };
  canvas.onwheel = (event) => {
    event.preventDefault();
    const zoom = Math.max(0.3, Math.min(3, viewer.settings.zoom * Math.exp(-event.deltaY * 0.0015)));
    viewer.change({ zoom: Math.round(zoom * 1000) / 1000 });
  };
}

$("save-maps").onclick = () => viewer.save("maps");
$("reset").onclick = () => viewer.reset();
$("save-preset").onclick = () => viewer.save("preset");
viewer.connect();
