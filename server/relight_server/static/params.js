// What is on screen, as the service's parameters: read from the page's controls (no state of its own).
// The relight query of a panel is /v1/relight's; the CLI line is made from the same strings.

import { numberText } from "./command.js";
import { lightText } from "./controls.js";

const $ = (id) => document.getElementById(id);
export const TEXTURE_SPACE = "lin_rec709"; // the proxy's space on the GPU: what the exposure and display work in

export const keyOf = (path, params) => path + JSON.stringify(params);

export function panelMethod(i) {
  return $(`panel-${i}-method`).value;
}

// The relight query of one panel (as /v1/relight takes it; the CLI line is made from the same strings).
export function relightParams(method) {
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

export function panelParams(which) {
  return which === "original" ? relightParams("original") : relightParams(panelMethod(Number(which)));
}

// The plan the GPU needs for a method: on the texture's pixels (scene-linear Rec.709), and for the
// bilinear method without α or blend (the GPU applies those).
export function planQuery(method) {
  const p = relightParams(method);
  delete p.alpha;
  delete p.blend;
  p.input_space = TEXTURE_SPACE;
  return p;
}

export function selectedLayer() {
  const [part, layer] = ($("layer").value || "0|").split("|");
  return { part, layer };
}

export function exportParams() {
  return relightParams(panelMethod(Number($("export-panel").value)));
}

export function controlOf() {
  const mode = $("control-mode").value;
  if (mode === "alpha") return { control: 1, alpha: ["r", "g", "b"].map((c) => Number($(`alpha-${c}`).value)) };
  if (mode === "blend") return { control: 2, blend: Number($("blend").value) };
  return { control: 0 };
}

// The largest view's box in device pixels (its CSS size × devicePixelRatio): what the proxy is fetched at,
// not more; each view draws at its own size.
export function panelBox() {
  const forced = new URLSearchParams(location.search).get("proxy"); // WxH: the benchmark's 2 MP proxy
  if (forced && /^\d+x\d+$/.test(forced)) return forced.split("x").map(Number);
  const dpr = window.devicePixelRatio || 1;
  const rects = [...document.querySelectorAll("#views canvas")].map((c) => c.getBoundingClientRect());
  const round = (v) => Math.max(64, Math.ceil((v * dpr) / 32) * 32); // small resizes keep the proxy
  return [round(Math.max(...rects.map((r) => r.width))), round(Math.max(...rects.map((r) => r.height)))];
}

export function proxyParams() {
  const { part, layer } = selectedLayer();
  const [width, height] = panelBox();
  const p = { part, layer, width, height };
  if ($("input-space").value) p.input_space = $("input-space").value;
  return p;
}
