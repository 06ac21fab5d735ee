// What the page shows of an image: its parts, layers and colour space (from /v1/images), the layer menu.

import { options } from "./controls.js";

const $ = (id) => document.getElementById(id);

export function megabytes(n) {
  return `${(n / 1048576).toFixed(1)} MiB`;
}

export function showInfo(info, { fileName, fileSize, proxy }) {
  const dl = $("info");
  dl.textContent = "";
  const row = (term, text) => {
    const dt = document.createElement("dt");
    const dd = document.createElement("dd");
    dt.textContent = term;
    dd.textContent = text;
    dl.append(dt, dd);
  };
  row("File", `${fileName}: ${info.format}, ${megabytes(fileSize)}`);
  row("Colour space", `${info.colour_space} (${info.reason})`);
  for (const part of info.parts) {
    const name = part.name ? ` “${part.name}”` : "";
    const types = [...new Set(part.formats)].join("/");
    const groups = part.layers.map((l) => (l ? l.slice(0, -1) : "RGB")).join(", ") || "none (not relit)";
    const data = (part.data_layers || []).map((d) => `${d.layer ? d.layer.slice(0, -1) : "RGB"} (${d.reason})`);
    const copied = data.length ? `; copied unchanged: ${data.join(", ")}` : "";
    row(`Part ${part.index}${name}`, `${part.width}×${part.height}, ${part.channels.join(" ")} (${types}); layers: ${groups}${copied}`);
  }
  if (proxy) row("On the GPU", `${proxy.width}×${proxy.height} half floats, scene-linear Rec.709`);
  $("input-space").options[0].textContent = `as detected (${info.colour_space})`;
}

export function fillLayers(info) {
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
