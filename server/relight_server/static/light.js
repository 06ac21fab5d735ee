// The old light from the image (issue 23): an eyedropper on the original (click, or drag a rectangle, on a
// neutral surface) and "Find the chart" (a ColorChecker, outlined where it was found), both measured by the
// service on its kept copy of the image (GET /v1/images/{id}/light: no pixels are sent); the measured r,g,b
// (Y = 1) becomes the old light.
//
// The original is drawn on the GPU by app.js, into the canvas `light-original`, like every other view (so
// exposure and the display view follow without a request); this module draws only the outline above it,
// on the canvas `light-picker`, which takes the pointer. The hook: app.js calls installLight(() => state.image)
// once; the old light is set as a user would set it (its inputs changed, their events dispatched).

import { ServiceError, call } from "./api.js";

const $ = (id) => document.getElementById(id);
const CLICK = 3; // a click measures the (2 CLICK + 1)² image pixels around it

const picker = {
  drag: null, // {x0, y0, x, y, w, h} in image pixels while the pointer is down
  outline: null, // what the last reading found: {rect} or {corners}, in image pixels
  image: null, // the id the outline belongs to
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
  const box = document.createElement("details");
  box.id = "light-measure";
  box.className = "light-measure";
  box.innerHTML = `<summary>Measure the old light on the image</summary>
    <p class="note">Click or drag a rectangle on a neutral surface (the eyedropper), or find its ColorChecker.</p>
    <button type="button" id="find-chart">Find the chart</button>
    <button type="button" id="estimate-light">Estimate from the image</button>
    <div class="light-stack">
      <canvas id="light-original" aria-hidden="true"></canvas>
      <canvas id="light-picker" role="img" tabindex="0"
        aria-label="the original: click or drag a rectangle on a neutral surface to set the old light"></canvas>
    </div>
    <p id="light-reading" class="note" role="status" aria-live="polite">Open an image to measure its light.</p>`;
  $("light-from").after(box);
}

function say(text, bad = false) {
  const line = $("light-reading");
  line.textContent = text;
  line.classList.toggle("light-error", bad);
}

// The part and layer shown (the page's layer menu: "part|layer"): what the service measures.
function shownLayer() {
  const [part, layer] = value("layer", "0|").split("|");
  return { part: Number(part), layer };
}

// The size of the part measured, whose data window a region's and the chart's coordinates are in.
function imageSize() {
  const part = (installed.image()?.info?.parts || [])[shownLayer().part];
  return part ? [part.width, part.height] : null;
}

// The outline, drawn over the GPU's original at the original's size.
function draw() {
  const canvas = $("light-picker");
  const under = $("light-original");
  const size = imageSize();
  if (canvas.width !== under.width || canvas.height !== under.height) {
    canvas.width = under.width;
    canvas.height = under.height;
  }
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (!size || picker.image !== installed.image()?.id) return;
  const s = canvas.width / size[0];
  ctx.lineWidth = Math.max(1, Math.round(canvas.width / 300));
  ctx.strokeStyle = "#3cdc3c";
  const rect = picker.drag || picker.outline?.rect;
  if (rect) ctx.strokeRect(rect.x * s + 0.5, rect.y * s + 0.5, rect.w * s, rect.h * s);
  const corners = picker.outline?.corners;
  if (corners) {
    ctx.lineWidth *= 2;
    ctx.beginPath();
    corners.forEach(([x, y], i) => (i ? ctx.lineTo(x * s, y * s) : ctx.moveTo(x * s, y * s)));
    ctx.closePath();
    ctx.stroke();
  }
}

// Pointer position in image pixels.
function at(event) {
  const [width, height] = imageSize();
  const box = $("light-picker").getBoundingClientRect();
  const x = ((event.clientX - box.left) * width) / box.width;
  const y = ((event.clientY - box.top) * height) / box.height;
  return [Math.min(width - 1, Math.max(0, Math.floor(x))), Math.min(height - 1, Math.max(0, Math.floor(y)))];
}

// A rectangle in image pixels; a click (a drag of under 2 display pixels) is the square around it.
function rectOf(x0, y0, x1, y1) {
  const [width, height] = imageSize();
  const near = (2 * width) / Math.max(1, $("light-picker").getBoundingClientRect().width);
  if (Math.abs(x1 - x0) < near && Math.abs(y1 - y0) < near) [x0, y0, x1, y1] = [x0 - CLICK, y0 - CLICK, x0 + CLICK, y0 + CLICK];
  const x = Math.max(0, Math.min(x0, x1));
  const y = Math.max(0, Math.min(y0, y1));
  return { x, y, w: Math.min(width, Math.max(x0, x1) + 1) - x, h: Math.min(height, Math.max(y0, y1) + 1) - y };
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
  const image = installed.image();
  if (!image) throw new ServiceError("Open an image first: its light is measured on it");
  const params = { how, space: value("space", "lin_rec709"), ...shownLayer() };
  if (value("input-space")) params.input_space = value("input-space");
  const path = `/v1/images/${image.id}/light`;
  const { data: reading } = await call("GET", path, { params, label: "Measuring the light" });
  picker.image = image.id;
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
    if (!installed.image() || !imageSize()) return;
    canvas.setPointerCapture(e.pointerId);
    const [x, y] = at(e);
    picker.image = installed.image().id;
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
}

const installed = { image: () => null };

// app.js calls this after each frame that drew the original: the outline follows its size.
export function originalDrawn() {
  draw();
  if (installed.image() && $("light-reading").textContent.startsWith("Open an image")) {
    say("Click or drag on a neutral surface, or find the chart, to set the old light.");
  }
}

export function installLight(image) {
  installed.image = image;
  build();
  wire();
}
