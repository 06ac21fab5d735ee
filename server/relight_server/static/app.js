// The page: load an image, set the lights and the paper's control, see 2-4 methods side by side, a ΔE00
// map and a wipe; export the relit file, the look and the `relight apply` line.
//
// The image goes to the service once (/v1/images: kept under its content id); the page then fetches its
// proxy, sized to the panels in device pixels, as half floats, and draws every panel on the GPU (gpu.js).
// A matrix method's 3x3 comes from /v1/plan (a few hundred bytes, once per lights and method); the
// bilinear method's coefficients come once per working space and the GPU applies α and the blend itself,
// so the paper's sliders, the exposure, the view, the ΔE00 map and the wipe ask the service for nothing.
// Only the per-pixel methods (their relight is no matrix) are relit by the service, on its kept copy,
// and marked so. Each redraw is a User Timing measure named `relight-frame`.

import { ServiceError, apiKey, call, onActivity, setApiKey, setConcurrency } from "./api.js";
import { applyCommand, numberText, relitName } from "./command.js";
import { LIGHTS, buildLight, options, save, showLight } from "./controls.js";
import { GPUView, IDENTITY, canvasSize, parseGrid } from "./gpu.js";
import { fillLayers, megabytes, showInfo } from "./info.js";
import {
  controlOf,
  exportParams,
  keyOf,
  panelMethod,
  panelParams,
  planQuery,
  proxyParams,
  relightParams,
} from "./params.js";
import { installProbe } from "./probe.js";
import { bilinearMatrix, transferProblem } from "./operators.js";
import { installLight, originalDrawn } from "./light.js"; // issue 23: the old light measured on the image

const $ = (id) => document.getElementById(id);
const DEFAULT_METHODS = ["classical", "bilinear", "cat:cat16", "auto"]; // each works with r,g,b lights
const EXAMPLE_NAME = "MtTamWest.exr";
const QUIET_MS = 120; // requests wait for the controls to rest this long: a drag asks once, at its end

const state = {
  settings: null,
  methods: [],
  file: null, // the image as loaded: sent again only for the full-frame download
  fileName: "",
  image: null, // {id, info} from /v1/images
  proxy: null, // {key, grid}: the chosen layer at the panels' size, scene-linear Rec.709 half floats
  plans: new Map(), // plan query -> the plan (JSON)
  relit: new Map(), // per-pixel panel query -> its grid relit by the service
  luts: new Map(), // view -> {grid, error}
  wanted: new Set(), // the keys the page needs now: a request for another is dropped while it waits
  fetching: false,
  pending: new Map(), // key -> {promise, control}
  views: new Map(), // canvas id -> GPUView
  frameStart: null, // the input event the next frame answers
  drawn: 0,
};

// --- status, errors, busy ---------------------------------------------------------------------------

let working = 0;
function busy(delta) {
  working += delta;
  document.body.dataset.busy = working > 0 ? "1" : "0";
}

function showError(error) {
  if (!error || error.name === "AbortError") return;
  const line = error instanceof ServiceError ? error.message : `The page failed: ${error.message || error}`;
  $("error").textContent = line;
  $("error").hidden = false;
}

function clearError() {
  $("error").hidden = true;
  $("error").textContent = "";
}

function say(text) {
  $("status-text").textContent = text;
}

async function track(promise) {
  busy(+1);
  try {
    return await promise;
  } catch (error) {
    showError(error);
  } finally {
    busy(-1);
  }
}

onActivity((n, label, fraction) => {
  const bar = $("progress");
  bar.hidden = n === 0;
  if (fraction === null) bar.removeAttribute("value");
  else bar.value = fraction;
  say(n ? `${label}… (${n} at the service)` : state.file ? "Ready" : "Open an image, or load the example");
});

// --- building the controls --------------------------------------------------------------------------

function view(id, kind = "relight") {
  if (!state.views.has(id)) state.views.set(id, new GPUView($(id), kind));
  return state.views.get(id);
}

// The panels' figures: those kept keep their canvas and its WebGL context (a page holds 16 at most).
function buildPanels() {
  const holder = $("panels");
  const n = Number($("panel-count").value);
  const methods = state.methods.map((m) => [m.name, `${m.name} (${m.needs})`]);
  for (let i = holder.children.length - 1; i >= n; i -= 1) {
    holder.children[i].remove();
    state.views.delete(`panel-${i}`);
  }
  for (let i = 0; i < n; i += 1) {
    const kept = $(`panel-${i}-method`)?.value;
    if (!$(`panel-${i}-figure`)) {
      const figure = document.createElement("figure");
      figure.className = "panel";
      figure.id = `panel-${i}-figure`;
      figure.innerHTML = `<div class="panel-head"><label for="panel-${i}-method">Panel ${i + 1}</label>
        <select id="panel-${i}-method"></select></div>
        <canvas id="panel-${i}" role="img"></canvas>`;
      holder.append(figure);
      $(`panel-${i}-method`).addEventListener("change", () => changed());
    }
    options($(`panel-${i}-method`), methods, kept || DEFAULT_METHODS[i]);
  }
  const panels = [...Array(n).keys()].map((i) => [String(i), `panel ${i + 1}`]);
  const pick = (id, fallback) => {
    const old = $(id).value;
    return old && Number(old) < n ? old : fallback;
  };
  const bilinear = String(Math.max(0, [...Array(n).keys()].findIndex((i) => panelMethod(i) === "bilinear")));
  options($("export-panel"), panels, pick("export-panel", bilinear));
  options($("wipe-panel"), panels, pick("wipe-panel", bilinear));
  const pairs = [["original", "the original"], ...panels];
  options($("delta-a"), pairs, $("delta-a").value && $("delta-a").value !== "original" ? pick("delta-a", bilinear) : bilinear);
  options($("delta-b"), pairs, $("delta-b").value === "original" ? "original" : pick("delta-b", "0"));
  labelPanels();
}

function labelPanels() {
  const n = Number($("panel-count").value);
  for (let i = 0; i < n; i += 1) $(`panel-${i}`).setAttribute("aria-label", `panel ${i + 1}: ${panelMethod(i)}`);
}

// --- what is on screen, as the service's parameters ---------------------------------------------------

function updateCommand() {
  const input = state.fileName || "input.exr";
  $("command").value = applyCommand(input, relitName(input), exportParams());
}

// --- what the page asks the service for, once per key -------------------------------------------------


// `fetcher(signal)` once per key; keys not wanted any more are dropped while they wait for a place.
// Only fetchWanted asks (state.fetching): a frame drawn during a drag uses what is already here.
function need(key, fetcher, store, bound = 24) {
  state.wanted.add(key);
  if (store.has(key)) return store.get(key);
  if (state.fetching && !state.pending.has(key)) {
    const control = new AbortController();
    const promise = fetcher(control.signal)
      .then((value) => {
        store.set(key, value);
        if (store.size > bound) store.delete(store.keys().next().value); // bounded: the oldest go
        return value;
      })
      .finally(() => state.pending.delete(key));
    state.pending.set(key, { promise, control });
  }
  return null;
}

function dropUnwanted() {
  for (const [key, { control }] of state.pending) if (!state.wanted.has(key)) control.abort();
}

async function grid(path, params, label, signal) {
  const answer = await call("GET", path, { params, as: "arraybuffer", label, signal });
  return { grid: parseGrid(answer.data), headers: answer.headers };
}

// --- a panel's relight, for the GPU -------------------------------------------------------------------

// {relight, image} of what `which` ("original" or a panel index) shows, or null while it is not known.
function panelSource(which) {
  if (which === "original") return { relight: IDENTITY, image: "proxy" };
  const i = Number(which);
  const method = panelMethod(i);
  const query = planQuery(method);
  const plan = need(keyOf("/v1/plan", query), (signal) => fetchPlan(query, signal), state.plans);
  if (!plan) return null;
  if (plan.K && method === "bilinear") {
    const relight = {
      mode: 1,
      K: plan.K,
      ...controlOf(),
      lightOld: plan.from.rgb,
      lightNew: plan.to.rgb,
      toWorking: plan.to_working,
      fromWorking: plan.from_working,
      threshold: plan.threshold,
    };
    return { relight, image: "proxy", plan };
  }
  if (plan.pixel_matrix) return { relight: { mode: 0, matrix: plan.pixel_matrix }, image: "proxy", plan };
  // a per-pixel method: the service relights its kept copy of the image
  if (!state.image || !state.proxy) return null;
  const params = { ...proxyParams(), ...relightParams(method) };
  const path = `/v1/images/${state.image.id}/proxy`;
  const fetcher = (signal) => fetchImageGrid(path, params, `Relighting (${method})`, signal);
  const relit = need(keyOf(path, params), fetcher, state.relit, 6);
  if (!relit) return null;
  return { relight: IDENTITY, image: `relit:${keyOf(path, params)}`, grid: relit.grid, plan, served: true };
}

function fetchPlan(params, signal) {
  return call("GET", "/v1/plan", { params, label: "Planning", signal }).then((a) => a.data);
}

// A grid made from the kept image; an image the service no longer keeps is sent again, once.
async function fetchImageGrid(path, params, label, signal) {
  try {
    return await grid(path, params, label, signal);
  } catch (error) {
    if (error.status !== 404 || !state.file) throw error;
    await keepImage(state.file, state.fileName);
    return grid(`/v1/images/${state.image.id}/proxy`, params, label, signal);
  }
}

// The view's textures: the proxy and what its sources show; the service's relit proxies it no longer
// shows are let go (each is a proxy's size on the GPU).
function textures(gpu, ...sources) {
  gpu.setTexture("proxy", state.proxy.grid);
  const shown = new Set(sources.map((s) => s.image));
  for (const name of [...gpu.textures.keys()]) {
    if (name.startsWith("relit:") && !gpu.isCopy(name) && !shown.has(name)) gpu.setTexture(name, null); // and its copy
  }
  for (const s of sources) if (s.grid) gpu.setTexture(s.image, s.grid);
}

// --- drawing ------------------------------------------------------------------------------------------

// Every input event marks the start of the frame that answers it; the frame is drawn at the next
// animation frame, and measured (`relight-frame`) once the GPU has finished it.
function changed() {
  if (state.frameStart === null) state.frameStart = performance.mark("relight-input").startTime;
  if (!pointerDown) scheduleRequests(); // a slider being dragged asks once, when it is let go
  requestFrame();
}

let pointerDown = false;
window.addEventListener("pointerdown", () => (pointerDown = true), true);
window.addEventListener(
  "pointerup",
  () => {
    pointerDown = false;
    scheduleRequests();
  },
  true,
);

let frameRequested = false;
function requestFrame() {
  if (frameRequested) return;
  frameRequested = true;
  busy(+1); // a frame to come counts as work in progress (document.body.dataset.busy)
  requestAnimationFrame(() => {
    frameRequested = false;
    try {
      drawAll();
    } catch (error) {
      showError(error);
    } finally {
      busy(-1);
    }
  });
}

function displayOf() {
  const name = $("view").value;
  if (name === "srgb") return "srgb";
  return state.luts.get(`lut:${name}`) ? "lut" : null;
}

function drawAll() {
  if (!state.settings) return; // not connected yet: no panels
  const start = state.frameStart;
  state.frameStart = null;
  updateCommand();
  labelPanels();
  updateMatrix();
  const problem = transferProblem(controlOf(), state.plans.get(keyOf("/v1/plan", planQuery("bilinear"))));
  if (problem) showError(new ServiceError(problem));
  if (!state.proxy) return;
  const display = displayOf();
  if (!display) return; // the view's LUT is on its way
  const gain = 2 ** Number($("exposure").value);
  const lut = state.luts.get(`lut:${$("view").value}`);
  const drawn = [];
  const n = Number($("panel-count").value);
  for (let i = 0; i < n; i += 1) {
    const source = panelSource(String(i));
    $(`panel-${i}-figure`).classList.toggle("served", !!source?.served);
    if (!source || (problem && panelMethod(i) === "bilinear")) continue;
    const gpu = view(`panel-${i}`);
    textures(gpu, source);
    gpu.setTexture("lut", lut?.grid || null);
    const [w, h] = canvasSize($(`panel-${i}`), state.proxy.grid);
    if (paint(gpu, { relight: source.relight, image: source.image, gain, display }, w, h)) drawn.push(gpu);
    $(`panel-${i}`).dataset.query = JSON.stringify(relightParams(panelMethod(i)));
  }
  const wipe = panelSource($("wipe-panel").value);
  if (wipe) {
    const gpu = view("wipe");
    textures(gpu, wipe);
    gpu.setTexture("lut", lut?.grid || null);
    const [w, h] = canvasSize($("wipe"), state.proxy.grid);
    const split = Number($("wipe-position").value) / 100;
    if (paint(gpu, { relight: wipe.relight, image: wipe.image, original: "proxy", gain, display, split }, w, h)) {
      drawn.push(gpu);
    }
  }
  if ($("light-measure")?.open) { // the eyedropper's original, while its box is open (a closed box still lays out)
    const gpu = view("light-original");
    textures(gpu, { image: "proxy" });
    gpu.setTexture("lut", lut?.grid || null);
    const [w, h] = canvasSize($("light-original"), state.proxy.grid);
    if (paint(gpu, { relight: IDENTITY, image: "proxy", gain, display }, w, h)) drawn.push(gpu);
    originalDrawn();
  }
  const delta = deltaFrame(gain);
  if (delta) {
    const gpu = view("delta", "delta");
    textures(gpu, ...delta.sources);
    const [w, h] = canvasSize($("delta"), state.proxy.grid);
    if (paint(gpu, delta.frame, w, h)) {
      drawn.push(gpu);
      scheduleStats();
    }
    $("delta").dataset.query = JSON.stringify(delta.query);
  }
  const queued = performance.now(); // every view's commands sent: what follows is the wait for the GPU
  for (const gpu of drawn) gpu.finish();
  state.drawn += 1;
  document.body.dataset.frames = String(state.drawn);
  if (start !== null && drawn.length) {
    const end = performance.now();
    performance.measure("relight-frame", { start, end, detail: { panels: drawn.length, gpu_wait: end - queued } });
    performance.clearMarks("relight-input");
  }
}

// Draw a view unless it already shows this frame (the canvas keeps its drawing): a blend drag redraws only
// the views that show a bilinear panel. True when it drew.
function paint(gpu, frame, width, height) {
  const lut = frame.display === "lut" ? $("view").value : "";
  const key = JSON.stringify([frame, width, height, state.proxy.key, lut]);
  if (gpu.shown === key) return false;
  gpu.draw(frame, width, height);
  gpu.shown = key;
  return true;
}

function deltaFrame(gain) {
  const a = panelSource($("delta-a").value);
  const b = panelSource($("delta-b").value);
  if (!a || !b) return null;
  const top = Number($("delta-top").value);
  const frame = { a: a.relight, b: b.relight, imageA: a.image, imageB: b.image, gain, top };
  const query = { a: panelParams($("delta-a").value), b: panelParams($("delta-b").value), top };
  return { frame, sources: [a, b], query };
}

// The ΔE00 statistics: read back from a float target once the controls rest (not every frame of a drag).
let statsTimer = null;
function scheduleStats() {
  clearTimeout(statsTimer);
  statsTimer = setTimeout(() => {
    const delta = deltaFrame(2 ** Number($("exposure").value));
    if (!delta || !state.proxy) return;
    const gpu = view("delta", "delta");
    textures(gpu, ...delta.sources);
    const [w, h] = canvasSize($("delta"), state.proxy.grid);
    const values = gpu.read({ ...delta.frame, values: true }, w, h);
    const de = new Float32Array(w * h);
    for (let i = 0; i < de.length; i += 1) de[i] = values[4 * i];
    let sum = 0;
    for (const v of de) sum += v;
    const sorted = de.slice().sort();
    const p95 = sorted[Math.min(sorted.length - 1, Math.floor(0.95 * (sorted.length - 1)))];
    const name = (v) => (v === "original" ? "the original" : `panel ${Number(v) + 1} (${panelMethod(Number(v))})`);
    const f = (v) => Number(v).toFixed(2);
    $("delta-stats").textContent =
      `ΔE00 ${name($("delta-a").value)} against ${name($("delta-b").value)}: mean ${f(sum / de.length)}, ` +
      `95% ${f(p95)}, max ${f(sorted[sorted.length - 1])} (white at ${$("delta-top").value})`;
  }, QUIET_MS);
}

function updateMatrix() {
  const i = Number($("export-panel").value);
  const plan = state.plans.get(keyOf("/v1/plan", planQuery(panelMethod(i))));
  if (!plan) return;
  const rows = (m) => m.map((r) => r.map((v) => v.toFixed(6).padStart(10)).join(" ")).join("\n");
  const bilinear = plan.K && panelMethod(i) === "bilinear";
  const matrix = bilinear ? bilinearMatrix(plan, controlOf()) : plan.matrix;
  const lines = [
    `panel ${i + 1}: ${plan.summary}`,
    `${plan.from.name} → ${plan.to.name}, working space ${plan.working_space}`,
  ];
  const { alpha, blend } = relightParams("bilinear");
  if (bilinear && (alpha || blend)) lines.push(alpha ? `control: α ${alpha}` : `control: blend ${blend}`);
  if (matrix) lines.push("out = M @ in (working space):", rows(matrix));
  else lines.push("(a per-pixel method: no single matrix; relit by the service)");
  for (const w of plan.warnings) lines.push("warning: " + w);
  $("matrix").textContent = lines.join("\n");
}

// --- requests: once the controls rest ----------------------------------------------------------------

let requestTimer = null;
function scheduleRequests() {
  if (!requestTimer) busy(+1);
  clearTimeout(requestTimer);
  requestTimer = setTimeout(() => {
    requestTimer = null;
    track(fetchWanted());
    busy(-1);
  }, QUIET_MS);
}

// Ask for what the screen needs now (plans, relit proxies, the view's LUT); drop what waits and is stale.
// A per-pixel panel needs its plan first, then its pixels: a few rounds.
async function fetchWanted() {
  if (!state.settings) return;
  const start = performance.now();
  for (let round = 0; round < 3; round += 1) {
    state.wanted = new Set();
    state.fetching = true;
    try {
      const n = Number($("panel-count").value);
      for (let i = 0; i < n; i += 1) panelSource(String(i));
      for (const id of ["export-panel", "wipe-panel", "delta-a", "delta-b"]) panelSource($(id).value);
      const name = $("view").value;
      if (name !== "srgb") need(`lut:${name}`, (signal) => fetchLut(name, signal), state.luts);
    } finally {
      state.fetching = false;
    }
    dropUnwanted();
    const waiting = [...state.pending.values()].map((p) => p.promise);
    if (!waiting.length) return;
    const results = await Promise.allSettled(waiting);
    if (state.frameStart === null) state.frameStart = start; // the frame that shows the service's answers
    requestFrame();
    const failed = results.find((r) => r.status === "rejected" && r.reason?.name !== "AbortError");
    if (failed) throw failed.reason;
  }
}

async function fetchLut(name, signal) {
  const { grid: lut, headers } = await grid("/v1/view-lut", { view: name }, "Baking the view", signal);
  const error = headers("X-Relight-LUT-Error") || "";
  $("view-note").textContent = `${name}: a ${lut.width}³ LUT of the service's OCIO view; its error ${error} (of 255)`;
  return { grid: lut, error };
}

// --- loading ----------------------------------------------------------------------------------------

function shownFile() {
  return { fileName: state.fileName, fileSize: state.file.size, proxy: state.proxy?.grid };
}

async function keepImage(file, name) {
  const { data } = await call("POST", "/v1/images", { body: file, label: `Sending ${name} (once)` });
  state.image = { id: data.id, info: data.info };
  return data;
}

// The layer shown, fitted to the panels: what every panel is drawn from.
async function fetchProxy() {
  const params = proxyParams();
  const key = JSON.stringify(params);
  if (state.proxy && state.proxy.key === key) return;
  const { grid: proxy } = await fetchImageGrid(`/v1/images/${state.image.id}/proxy`, params, "Fetching the proxy");
  state.proxy = { key, grid: proxy };
  state.relit.clear();
}

async function useProxy() {
  if (!state.image) return;
  await fetchProxy();
  if (state.info) showInfo(state.info, shownFile());
  changed();
}

// A new image replaces the one shown only once the service has read it: a file it refuses leaves the
// page as it was, with the one line that says why.
async function loadFile(file, name) {
  clearError();
  const limit = state.settings ? state.settings.max_body_bytes : 0;
  if (limit && file.size > limit) {
    throw new ServiceError(`${name} is ${megabytes(file.size)}: over the service's limit of ${megabytes(limit)} per file`);
  }
  const before = { image: state.image, layers: $("layer").innerHTML, layer: $("layer").value };
  try {
    const data = await keepImage(file, name);
    fillLayers(data.info);
    Object.assign(state, { file, fileName: name, info: data.info, proxy: null });
    await fetchProxy();
  } catch (error) {
    state.image = before.image;
    $("layer").innerHTML = before.layers;
    $("layer").value = before.layer;
    throw error;
  }
  showInfo(state.info, shownFile());
  changed();
}

async function loadExample() {
  const { data } = await call("GET", "/v1/example", { as: "blob", label: "Fetching the example" });
  await loadFile(data, EXAMPLE_NAME);
}

// --- export -----------------------------------------------------------------------------------------

async function downloadRelit() {
  if (!state.file) throw new ServiceError("Open an image first: the relit file is made from the whole frame");
  const { data } = await call("POST", "/v1/relight", {
    params: exportParams(),
    body: state.file,
    as: "blob",
    label: "Relighting the full frame",
  });
  save(data, relitName(state.fileName));
  say(`Saved ${relitName(state.fileName)}`);
}

async function downloadLook(variant) {
  const params = exportParams();
  delete params.input_space; // a look works on working-space pixels
  if (variant === "lmt") params.lmt = "true";
  if (variant === "ocioz") params.archive = "true";
  const { data, headers } = await call("POST", "/v1/ocio/export", { params, as: "blob", label: "Exporting the look" });
  const name = /filename="([^"]+)"/.exec(headers("Content-Disposition") || "")?.[1] || "look.clf";
  save(data, name);
  say(`Saved ${name}`);
}

async function copyCommand() {
  const text = $("command").value;
  try {
    await navigator.clipboard.writeText(text);
  } catch (_) {
    $("command").select(); // no clipboard permission: the older way
    document.execCommand("copy");
  }
  say("Copied the command");
}

// --- wiring -----------------------------------------------------------------------------------------

function wire() {
  // a select reports on "change" (mouse, keyboard and scripts alike), the other fields on "input"
  const on = (id, event, fn) => $(id).addEventListener($(id).tagName === "SELECT" ? "change" : event, fn);
  on("key-form", "submit", (e) => {
    e.preventDefault();
    setApiKey($("api-key").value.trim());
    $("api-key").value = "";
    $("api-key").placeholder = apiKey() ? "a key is set for this tab" : "only if the service has one";
    track(connect());
  });
  on("file", "change", () => {
    const file = $("file").files[0];
    if (file) track(loadFile(file, file.name));
  });
  const drop = $("drop");
  drop.addEventListener("dragover", (e) => {
    e.preventDefault();
    drop.classList.add("over");
  });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => {
    e.preventDefault();
    drop.classList.remove("over");
    const file = e.dataTransfer.files[0];
    if (file) track(loadFile(file, file.name));
  });
  on("example", "click", () => track(loadExample()));
  for (const which of ["from", "to"]) {
    for (const part of ["kind", "r", "g", "b", "name", "cct"]) {
      on(`${which}-${part}`, "input", () => {
        showLight(which);
        changed();
      });
    }
    showLight(which);
  }
  for (const id of ["space", "coefficients", "exposure", "view", "delta-a", "delta-b", "delta-top", "export-panel"]) {
    on(id, "input", () => (clearError(), sliderText(), changed()));
  }
  for (const id of ["alpha-r", "alpha-g", "alpha-b", "blend", "wipe-position", "wipe-panel"]) {
    on(id, "input", () => (sliderText(), changed()));
  }
  on("control-mode", "input", () => track(changeMode()));
  on("input-space", "input", () => track(useProxy()));
  on("layer", "input", () => track(useProxy()));
  on("panel-count", "input", () => (buildPanels(), changed(), resized()));
  on("download-relit", "click", () => track(downloadRelit()));
  on("download-clf", "click", () => track(downloadLook("clf")));
  on("download-lmt", "click", () => track(downloadLook("lmt")));
  on("download-ocioz", "click", () => track(downloadLook("ocioz")));
  on("copy-command", "click", () => track(copyCommand()));
  new ResizeObserver(resized).observe($("panels"));
  sliderText();
}

// A new panel size: the proxy follows once the layout rests (small changes keep it: panelBox rounds).
let resizeTimer = null;
function resized() {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => {
    requestFrame();
    if (state.image && state.proxy && state.proxy.key !== JSON.stringify(proxyParams())) track(useProxy());
  }, 250);
}

function sliderText() {
  for (const c of ["r", "g", "b"]) $(`alpha-${c}-value`).textContent = numberText($(`alpha-${c}`).value);
  $("blend-value").textContent = numberText($("blend").value);
  const ev = Number($("exposure").value);
  $("exposure-value").textContent = `${ev > 0 ? "+" : ""}${numberText(ev)} stops`;
  if ($("view").value === "srgb") {
    $("view-note").textContent = "sRGB: exposure, clip to [0, 1], the sRGB encoding (on the GPU)";
  }
}

// Entering the α control starts from the coefficients' own transfer (1 - k^i_ii), rounded to the slider.
async function changeMode() {
  const mode = $("control-mode").value;
  $("alpha-controls").hidden = mode !== "alpha";
  $("blend-controls").hidden = mode !== "blend";
  if (mode === "alpha") {
    const params = planQuery("bilinear");
    const key = keyOf("/v1/plan", params);
    const data = state.plans.get(key) || (await fetchPlan(params));
    state.plans.set(key, data);
    ["r", "g", "b"].forEach((c, i) => ($(`alpha-${c}`).value = data.native_alpha[i].toFixed(3)));
    $("alpha-note").textContent =
      `Native α of ${data.coefficients}: ${data.native_alpha.map((v) => numberText(v)).join(", ")}. ` +
      "α = 0: the classical product for that channel.";
    sliderText();
  }
  clearError();
  changed();
}

async function connect() {
  clearError();
  const [settings, spaces, illuminants, methods] = await Promise.all(
    ["/v1/page", "/v1/spaces", "/v1/illuminants", "/v1/methods"].map((p) => call("GET", p, { label: "Connecting" })),
  ).then((answers) => answers.map((a) => a.data));
  state.settings = settings;
  state.methods = methods;
  setConcurrency(settings.jobs);
  options($("space"), spaces, settings.default_space);
  options($("input-space"), [["", "as detected"], ...settings.input_spaces], "");
  options($("view"), settings.views.map((v) => [v, v === "srgb" ? "sRGB: exposure, clip, encode" : `${settings.display}: ${v}`]), "srgb");
  options($("coefficients"), [["", "computed for the working space"], ...settings.coefficients], "");
  for (const which of ["from", "to"]) {
    options($(`${which}-name`), illuminants, LIGHTS[which].name);
    $(`${which}-cct`).min = settings.cct_range[0];
    $(`${which}-cct`).max = settings.cct_range[1];
  }
  buildPanels();
  say(state.file ? "Ready" : "Open an image, or load the example");
  sliderText();
  changed();
}

installProbe({ state, panelSource, view, textures });

async function main() {
  document.body.dataset.busy = "0";
  buildLight("from");
  buildLight("to");
  wire();
  installLight(() => state.image); // light.js: the eyedropper and "Find the chart"
  $("light-measure").addEventListener("toggle", changed); // opened: its original is drawn
  if (apiKey()) $("api-key").placeholder = "a key is set for this tab";
  await track(
    connect().catch((error) => {
      if (error.status === 401) $("api-key").focus();
      throw error;
    }),
  );
}

main();
