// The old light from the image (issue 23): an eyedropper on the original (click, or drag a rectangle, on a
// neutral surface) and "Find the chart" (a ColorChecker, outlined where it was found), both measured by the
// service (POST /v1/light) on a proxy of the image; the measured r,g,b (Y = 1) becomes the old light.
//
// The hook: app.js calls installLight(() => state.file) once. Everything else is here and in light.css:
// the page's own controls are reached by their ids (layer, input-space, space, exposure, from-*), and the
// old light is set as a user would set it (its inputs changed, their events dispatched), so app.js needs
// to know nothing more of this.

import { ServiceError, call } from "./api.js";

const $ = (id) => document.getElementById(id);
const EDGE = 1024; // the proxy's long edge: what the eyedropper and the chart detector see
const CLICK = 3; // a click measures the (2 CLICK + 1)² pixels around it
const POLL_MS = 300; // how often a new image is looked for (no request unless it changed)

const picker = {
  file: null, // the image the proxy was made from
  proxy: null, // its layer downscaled by the service (/v1/proxy): what is measured
  key: "",
  bitmap: null,
  drag: null, // {x0, y0, x1, y1} in proxy pixels while the pointer is down
  outline: null, // what the last reading found: {rect} or {corners}
  loading: null,
  failed: null, // an image the service refused: not asked again
};

function value(id, fallback = "") {
  const el = $(id);
  return el && el.value !== undefined && el.value !== "" ? el.value : fallback;
}

function build() {
  const link = document.createElement("link");
  link.rel = "stylesheet";
  link.href = "/static/light.css";
  document.head.append(link);
  const box = document.createElement("div");
  box.id = "light-measure";
  box.className = "light-measure";
  box.innerHTML = `<p class="note">Or measure the old light on the image: click or drag a rectangle on a
      neutral surface below (the eyedropper), or find its ColorChecker.</p>
    <button type="button" id="find-chart">Find the chart</button>
    <button type="button" id="estimate-light">Estimate from the image</button>
    <canvas id="light-picker" role="img" tabindex="0"
      aria-label="the original: click or drag a rectangle on a neutral surface to set the old light"></canvas>
    <p id="light-reading" class="note" role="status" aria-live="polite">Open an image to measure its light.</p>`;
  const from = $("light-from");
  from.after(box);
}

function say(text, bad = false) {
  const line = $("light-reading");
  line.textContent = text;
  line.classList.toggle("light-error", bad);
}

// The proxy of the layer shown, and its original drawn for the eyedropper (once per image and layer).
async function ensurePicker(file) {
  const [part, layer] = value("layer", "0|").split("|");
  const key = JSON.stringify([part, layer, value("input-space"), value("exposure", "0")]);
  if (picker.file === file && picker.key === key && picker.proxy) return;
  const { data: proxy } = await call("POST", "/v1/proxy", {
    params: { part, layer, preview: EDGE },
    body: file,
    as: "blob",
    label: "Preparing the eyedropper",
  });
  const params = { from: "D65", to: "D65", method: "original", preview: EDGE, exposure: value("exposure", "0") };
  if (value("input-space")) params.input_space = value("input-space");
  const { data: png } = await call("POST", "/v1/preview", { params, body: proxy, as: "blob", label: "Drawing the original" });
  const bitmap = await createImageBitmap(png, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
  Object.assign(picker, { file, key, proxy, bitmap, outline: null, drag: null });
  draw();
}

function draw() {
  const canvas = $("light-picker");
  const { bitmap } = picker;
  if (!bitmap) return;
  canvas.width = bitmap.width;
  canvas.height = bitmap.height;
  const ctx = canvas.getContext("2d");
  ctx.drawImage(bitmap, 0, 0);
  ctx.lineWidth = Math.max(1, Math.round(bitmap.width / 400));
  const rect = picker.drag || picker.outline?.rect;
  if (rect) {
    ctx.strokeStyle = "#3cdc3c";
    ctx.strokeRect(rect.x + 0.5, rect.y + 0.5, rect.w, rect.h);
  }
  const corners = picker.outline?.corners;
  if (corners) {
    ctx.strokeStyle = "#3cdc3c";
    ctx.lineWidth *= 2;
    ctx.beginPath();
    corners.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.closePath();
    ctx.stroke();
  }
}

// Pointer position in proxy pixels.
function at(event) {
  const canvas = $("light-picker");
  const box = canvas.getBoundingClientRect();
  const x = ((event.clientX - box.left) * canvas.width) / box.width;
  const y = ((event.clientY - box.top) * canvas.height) / box.height;
  return [Math.min(canvas.width - 1, Math.max(0, Math.floor(x))), Math.min(canvas.height - 1, Math.max(0, Math.floor(y)))];
}

function rectOf(x0, y0, x1, y1) {
  const canvas = $("light-picker");
  if (Math.abs(x1 - x0) < 2 && Math.abs(y1 - y0) < 2) [x0, y0, x1, y1] = [x0 - CLICK, y0 - CLICK, x0 + CLICK, y0 + CLICK];
  const x = Math.max(0, Math.min(x0, x1));
  const y = Math.max(0, Math.min(y0, y1));
  return { x, y, w: Math.min(canvas.width, Math.max(x0, x1) + 1) - x, h: Math.min(canvas.height, Math.max(y0, y1) + 1) - y };
}

// The reading's r,g,b becomes the old light, set as a user would set it.
function setOldLight(rgb) {
  const kind = $("from-kind");
  kind.value = "rgb";
  kind.dispatchEvent(new Event("change", { bubbles: true }));
  ["r", "g", "b"].forEach((c, i) => {
    const input = $(`from-${c}`);
    input.value = Number(rgb[i]).toPrecision(4);
    input.dispatchEvent(new Event("input", { bubbles: true }));
  });
}

function describe(reading) {
  const rgb = reading.rgb.map((v) => Number(v).toPrecision(4)).join(", ");
  const cct = reading.cct === null ? "" : `, CCT ${Math.round(reading.cct)} K, Duv ${reading.duv >= 0 ? "+" : ""}${Number(reading.duv).toFixed(4)}`;
  const d = reading.details || {};
  let found = "";
  if (reading.source === "chart") found = `; chart patches ΔE00 mean ${d.delta_e00_mean.toFixed(2)}, max ${d.delta_e00_max.toFixed(2)}`;
  if (reading.source === "region") found = `; ${d.pixels} pixels`;
  if (reading.source.startsWith("estimate")) found = `; confidence ${Number(d.confidence).toFixed(2)}`;
  const warnings = reading.warnings.length ? ` Warning: ${reading.warnings.join("; ")}` : "";
  return `Old light from the ${reading.source}: ${rgb}${cct}${found}.${warnings}`;
}

async function measure(how, outline) {
  const file = installed.image();
  if (!file) throw new ServiceError("Open an image first: its light is measured on it");
  await ensurePicker(file);
  const params = { how, space: value("space", "lin_rec709") };
  if (value("input-space")) params.input_space = value("input-space");
  const { data: reading } = await call("POST", "/v1/light", { params, body: picker.proxy, label: "Measuring the light" });
  picker.outline = reading.source === "chart" ? { corners: reading.details.corners } : outline;
  draw();
  const line = $("light-reading");
  line.dataset.rgb = JSON.stringify(reading.rgb);
  line.dataset.source = reading.source;
  if (reading.details.corners) line.dataset.corners = JSON.stringify(reading.details.corners);
  say(describe(reading));
  setOldLight(reading.rgb);
  return reading;
}

async function guarded(work) {
  document.body.dataset.lightBusy = "1";
  try {
    await work();
  } catch (error) {
    if (error && error.name !== "AbortError") say(error instanceof ServiceError ? error.message : String(error), true);
  } finally {
    document.body.dataset.lightBusy = "0";
  }
}

function wire() {
  const canvas = $("light-picker");
  canvas.addEventListener("pointerdown", (e) => {
    if (!picker.bitmap) return;
    canvas.setPointerCapture(e.pointerId);
    const [x, y] = at(e);
    picker.drag = { x0: x, y0: y, ...rectOf(x, y, x, y) };
    draw();
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!picker.drag) return;
    const [x, y] = at(e);
    picker.drag = { ...picker.drag, ...rectOf(picker.drag.x0, picker.drag.y0, x, y) };
    draw();
  });
  canvas.addEventListener("pointerup", (e) => {
    if (!picker.drag) return;
    const [x, y] = at(e);
    const rect = rectOf(picker.drag.x0, picker.drag.y0, x, y);
    picker.drag = null;
    guarded(() => measure(`region:${rect.x},${rect.y},${rect.w},${rect.h}`, { rect }));
  });
  $("find-chart").addEventListener("click", () => guarded(() => measure("chart", null)));
  $("estimate-light").addEventListener("click", () => guarded(() => measure("estimate", null)));
  for (const id of ["layer", "input-space", "exposure"]) {
    $(id)?.addEventListener($(id).tagName === "SELECT" ? "change" : "input", () => {
      picker.key = "";
      picker.failed = null;
    });
  }
}

// A new image (or layer) is drawn for the eyedropper once it is loaded.
function watch() {
  const file = installed.image();
  const stale = file !== picker.file || picker.key === "";
  if (file && stale && file !== picker.failed && !picker.loading) {
    picker.loading = guarded(async () => {
      try {
        await ensurePicker(file);
      } catch (error) {
        picker.failed = file;
        throw error;
      }
      say("Click or drag on a neutral surface, or find the chart, to set the old light.");
    }).finally(() => (picker.loading = null));
  }
}

const installed = { image: () => null };

export function installLight(image) {
  installed.image = image;
  build();
  wire();
  setInterval(watch, POLL_MS);
}
