// The page: load an image, set the lights and the paper's control, see 2-4 methods side by side (relit
// and display-encoded by the service), a ΔE00 map and a wipe; export the relit file, the look and the
// `relight apply` line. Every number shown comes from the service; the page only draws its PNGs.

import { ServiceError, apiKey, call, onActivity, setApiKey, setConcurrency } from "./api.js";
import { applyCommand, numberText, relitName } from "./command.js";
import { LIGHTS, buildLight, lightText, options, save, showLight } from "./controls.js";
import { installLight } from "./light.js"; // issue 23: the old light measured on the image

const $ = (id) => document.getElementById(id);
const DEFAULT_METHODS = ["classical", "bilinear", "cat:cat16", "auto"]; // each works with r,g,b lights
const EXAMPLE_NAME = "MtTamWest.exr";

const state = {
  settings: null,
  methods: [],
  file: null, // the image as loaded: sent whole only for the full-frame download
  fileName: "",
  info: null,
  proxy: null, // its layer downscaled by the service (/v1/proxy): what every preview is made from
  drawn: new Map(), // canvas id -> the request it shows
  pending: new Map(), // canvas id -> AbortController of its request in flight
  bitmaps: new Map(),
  planKey: "",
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

function buildPanels() {
  const holder = $("panels");
  const kept = [...holder.querySelectorAll("select")].map((s) => s.value);
  const n = Number($("panel-count").value);
  holder.textContent = "";
  const methods = state.methods.map((m) => [m.name, `${m.name} (${m.needs})`]);
  for (let i = 0; i < n; i += 1) {
    const figure = document.createElement("figure");
    figure.className = "panel";
    figure.innerHTML = `<div class="panel-head"><label for="panel-${i}-method">Panel ${i + 1}</label>
      <select id="panel-${i}-method"></select></div>
      <canvas id="panel-${i}" role="img"></canvas>`;
    holder.append(figure);
    options($(`panel-${i}-method`), methods, kept[i] || DEFAULT_METHODS[i]);
    $(`panel-${i}-method`).addEventListener("change", schedule);
  }
  for (const id of state.drawn.keys()) if (id.startsWith("panel-") && Number(id.slice(6)) >= n) state.drawn.delete(id);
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

function panelMethod(i) {
  return $(`panel-${i}-method`).value;
}

// The relight query of one panel (as /v1/relight takes it; the CLI line is made from the same strings).
function relightParams(method) {
  const p = { from: lightText("from"), to: lightText("to"), space: $("space").value, method };
  if ($("input-space").value) p.input_space = $("input-space").value;
  if (method === "bilinear") {
    if ($("coefficients").value) p.coefficients = $("coefficients").value;
    const mode = $("control-mode").value;
    if (mode === "alpha") p.alpha = ["r", "g", "b"].map((c) => numberText($(`alpha-${c}`).value)).join(",");
    if (mode === "blend") p.blend = numberText($("blend").value);
  }
  return p;
}

function panelParams(which) {
  return which === "original" ? relightParams("original") : relightParams(panelMethod(Number(which)));
}

// The display of every preview: the proxy is already the chosen layer at the chosen size.
function displayParams() {
  return { preview: $("preview-size").value, exposure: numberText($("exposure").value), view: $("view").value };
}

function selectedLayer() {
  const [part, layer] = ($("layer").value || "0|").split("|");
  return { part, layer };
}

function exportParams() {
  return relightParams(panelMethod(Number($("export-panel").value)));
}

function updateCommand() {
  const input = state.fileName || "input.exr";
  $("command").value = applyCommand(input, relitName(input), exportParams());
}

// --- previews ---------------------------------------------------------------------------------------

async function drawTo(id, path, params, after) {
  const key = path + JSON.stringify(params);
  if (state.drawn.get(id) === key) return;
  state.pending.get(id)?.abort();
  const control = new AbortController();
  state.pending.set(id, control);
  try {
    const answer = await call("POST", path, {
      params,
      body: state.proxy,
      as: "blob",
      signal: control.signal,
      label: "Relighting the previews",
    });
    const bitmap = await createImageBitmap(answer.data, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    const canvas = $(id);
    if (canvas) {
      canvas.width = bitmap.width;
      canvas.height = bitmap.height;
      canvas.getContext("2d").drawImage(bitmap, 0, 0);
      canvas.dataset.query = JSON.stringify(params); // what it shows, for whoever checks it
    }
    state.bitmaps.set(id, bitmap);
    state.drawn.set(id, key);
    if (after) after(answer.headers);
  } catch (error) {
    state.drawn.delete(id);
    throw error;
  } finally {
    if (state.pending.get(id) === control) state.pending.delete(id);
  }
}

function deltaParams() {
  const a = panelParams($("delta-a").value);
  const b = panelParams($("delta-b").value);
  const p = { from: a.from, to: a.to, space: a.space, input_space: a.input_space };
  for (const name of ["method", "coefficients", "alpha", "blend"]) {
    p[name] = a[name];
    p["b_" + name] = b[name];
  }
  return { ...p, ...displayParams(), top: $("delta-top").value };
}

function drawDelta() {
  const name = (v) => (v === "original" ? "the original" : `panel ${Number(v) + 1} (${panelMethod(Number(v))})`);
  return drawTo("delta", "/v1/preview/delta", deltaParams(), (headers) => {
    const stats = Object.fromEntries(
      (headers("X-Relight-DeltaE") || "").split(" ").map((kv) => kv.split("=")).filter((kv) => kv.length === 2),
    );
    const f = (v) => Number(v).toFixed(2);
    $("delta-stats").textContent =
      `ΔE00 ${name($("delta-a").value)} against ${name($("delta-b").value)}: mean ${f(stats.mean)}, ` +
      `95% ${f(stats.p95)}, max ${f(stats.max)} (white at ${$("delta-top").value})`;
  });
}

function drawWipe() {
  const left = state.bitmaps.get("original");
  const right = state.bitmaps.get(`panel-${$("wipe-panel").value}`);
  const canvas = $("wipe");
  if (!left || !right) return;
  const { width, height } = left;
  canvas.width = width;
  canvas.height = height;
  const x = Math.round((width * Number($("wipe-position").value)) / 100);
  const ctx = canvas.getContext("2d");
  ctx.drawImage(left, 0, 0);
  if (x < width) ctx.drawImage(right, x, 0, width - x, height, x, 0, width - x, height);
  ctx.fillStyle = "#fff";
  ctx.fillRect(Math.min(x, width - 1), 0, 1, height);
}

async function updatePlan() {
  const params = exportParams();
  if (!params.input_space && state.info) params.input_space = state.info.colour_space;
  const key = JSON.stringify(params);
  if (key === state.planKey) return;
  const { data } = await call("GET", "/v1/plan", { params, label: "Planning" });
  state.planKey = key;
  const rows = (m) => m.map((r) => r.map((v) => v.toFixed(6).padStart(10)).join(" ")).join("\n");
  const lines = [
    `panel ${Number($("export-panel").value) + 1}: ${data.summary}`,
    `${data.from.name} → ${data.to.name}, working space ${data.working_space}`,
  ];
  if (data.matrix) lines.push("out = M @ in (working space):", rows(data.matrix));
  if (data.pixel_matrix && JSON.stringify(data.pixel_matrix) !== JSON.stringify(data.matrix)) {
    lines.push(`on the file's pixels (${data.input_space}):`, rows(data.pixel_matrix));
  }
  if (!data.matrix) lines.push("(a per-pixel method: no single matrix)");
  for (const w of data.warnings) lines.push("warning: " + w);
  $("matrix").textContent = lines.join("\n");
}

async function render() {
  updateCommand();
  labelPanels();
  const jobs = [updatePlan()];
  if (state.proxy) {
    const display = displayParams();
    jobs.push(drawTo("original", "/v1/preview", { ...relightParams("original"), ...display }));
    const n = Number($("panel-count").value);
    for (let i = 0; i < n; i += 1) {
      jobs.push(drawTo(`panel-${i}`, "/v1/preview", { ...relightParams(panelMethod(i)), ...display }));
    }
    jobs.push(drawDelta());
  }
  const results = await Promise.allSettled(jobs);
  const failed = results.find((r) => r.status === "rejected" && r.reason?.name !== "AbortError");
  drawWipe();
  if (failed) throw failed.reason;
}

let timer = null;
function schedule() {
  if (!timer) busy(+1);
  clearTimeout(timer);
  timer = setTimeout(() => {
    timer = null;
    clearError();
    track(render());
    busy(-1);
  }, 150);
}

// --- loading ----------------------------------------------------------------------------------------

function megabytes(n) {
  return `${(n / 1048576).toFixed(1)} MiB`;
}

function showInfo(info) {
  const dl = $("info");
  dl.textContent = "";
  const row = (term, text) => {
    const dt = document.createElement("dt");
    const dd = document.createElement("dd");
    dt.textContent = term;
    dd.textContent = text;
    dl.append(dt, dd);
  };
  row("File", `${state.fileName}: ${info.format}, ${megabytes(state.file.size)}`);
  row("Colour space", `${info.colour_space} (${info.reason})`);
  for (const part of info.parts) {
    const name = part.name ? ` “${part.name}”` : "";
    const types = [...new Set(part.formats)].join("/");
    const groups = part.layers.map((l) => (l ? l.slice(0, -1) : "RGB")).join(", ") || "none (not relit)";
    const data = (part.data_layers || []).map((d) => `${d.layer ? d.layer.slice(0, -1) : "RGB"} (${d.reason})`);
    const copied = data.length ? `; copied unchanged: ${data.join(", ")}` : "";
    row(`Part ${part.index}${name}`, `${part.width}×${part.height}, ${part.channels.join(" ")} (${types}); layers: ${groups}${copied}`);
  }
  $("input-space").options[0].textContent = `as detected (${info.colour_space})`;
}

function fillLayers(info) {
  const layers = [];
  for (const part of info.parts) {
    const name = part.name ? ` “${part.name}”` : "";
    for (const prefix of part.layers) {
      layers.push([`${part.index}|${prefix}`, `part ${part.index}${name}: ${prefix ? prefix.slice(0, -1) : "RGB"}`]);
    }
  }
  options($("layer"), layers, layers.length ? layers[0][0] : "");
  $("layer").disabled = layers.length < 2;
}

// The layer shown, downscaled by the service: what every preview is made from.
async function makeProxy(file = state.file) {
  const { part, layer } = selectedLayer();
  const { data } = await call("POST", "/v1/proxy", {
    params: { part, layer, preview: $("preview-size").value },
    body: file,
    as: "blob",
    label: "Downscaling for the previews",
  });
  return data;
}

async function useProxy() {
  state.proxy = await makeProxy();
  state.drawn.clear();
  await render();
}

// A new image replaces the one shown only once the service has read it: a file it refuses leaves the
// page as it was, with the one line that says why.
async function loadFile(file, name) {
  clearError();
  const limit = state.settings ? state.settings.max_body_bytes : 0;
  if (limit && file.size > limit) {
    throw new ServiceError(`${name} is ${megabytes(file.size)}: over the service's limit of ${megabytes(limit)} per file`);
  }
  const { data: info } = await call("POST", "/v1/info", { body: file, label: `Reading ${name}` });
  const layers = $("layer").innerHTML;
  const previous = $("layer").value;
  fillLayers(info);
  let proxy;
  try {
    proxy = await makeProxy(file);
  } catch (error) {
    $("layer").innerHTML = layers;
    $("layer").value = previous;
    throw error;
  }
  Object.assign(state, { file, fileName: name, info, proxy, planKey: "" });
  state.drawn.clear();
  showInfo(info);
  await render();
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
        schedule();
      });
    }
    showLight(which);
  }
  for (const id of ["space", "coefficients", "input-space", "exposure", "view", "delta-a", "delta-b", "delta-top"]) {
    on(id, "input", schedule);
  }
  on("export-panel", "input", schedule);
  for (const id of ["alpha-r", "alpha-g", "alpha-b", "blend"]) on(id, "input", () => (sliderText(), schedule()));
  on("control-mode", "input", () => track(changeMode()));
  on("exposure", "input", sliderText);
  on("layer", "input", () => track(useProxy()));
  on("preview-size", "input", () => state.file && track(useProxy()));
  on("panel-count", "input", () => (buildPanels(), schedule()));
  on("wipe-panel", "input", drawWipe);
  on("wipe-position", "input", drawWipe);
  on("download-relit", "click", () => track(downloadRelit()));
  on("download-clf", "click", () => track(downloadLook("clf")));
  on("download-lmt", "click", () => track(downloadLook("lmt")));
  on("download-ocioz", "click", () => track(downloadLook("ocioz")));
  on("copy-command", "click", () => track(copyCommand()));
  sliderText();
}

function sliderText() {
  for (const c of ["r", "g", "b"]) $(`alpha-${c}-value`).textContent = numberText($(`alpha-${c}`).value);
  $("blend-value").textContent = numberText($("blend").value);
  const ev = Number($("exposure").value);
  $("exposure-value").textContent = `${ev > 0 ? "+" : ""}${numberText(ev)} stops`;
}

// Entering the α control starts from the coefficients' own transfer (1 - k^i_ii), rounded to the slider.
async function changeMode() {
  const mode = $("control-mode").value;
  $("alpha-controls").hidden = mode !== "alpha";
  $("blend-controls").hidden = mode !== "blend";
  if (mode === "alpha") {
    const params = { ...relightParams("bilinear"), method: "bilinear" };
    delete params.alpha;
    const { data } = await call("GET", "/v1/plan", { params, label: "Reading the coefficients" });
    ["r", "g", "b"].forEach((c, i) => ($(`alpha-${c}`).value = data.native_alpha[i].toFixed(3)));
    $("alpha-note").textContent =
      `Native α of ${data.coefficients}: ${data.native_alpha.map((v) => numberText(v)).join(", ")}. ` +
      "α = 0: the classical product for that channel.";
    sliderText();
  }
  schedule();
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
  await render();
}

async function main() {
  document.body.dataset.busy = "0";
  buildLight("from");
  buildLight("to");
  wire();
  installLight(() => state.file); // light.js: the eyedropper and "Find the chart"
  if (apiKey()) $("api-key").placeholder = "a key is set for this tab";
  await track(
    connect().catch((error) => {
      if (error.status === 401) $("api-key").focus();
      throw error;
    }),
  );
}

main();
