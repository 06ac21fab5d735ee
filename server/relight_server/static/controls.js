// Form controls the page builds: select options, the two lights' fieldsets, a download.

import { numberText } from "./command.js";

const $ = (id) => document.getElementById(id);

export const LIGHTS = {
  from: { rgb: [0.4, 0.9, 1.0], name: "D65", cct: 6500 }, // the paper's blue sky (section 7.2)
  to: { rgb: [1.0, 0.9, 0.1], name: "A", cct: 3200 }, // ... relit to a yellow light
};

export function options(select, items, selected) {
  select.textContent = "";
  for (const item of items) {
    const [value, text] = Array.isArray(item) ? item : [item, item];
    const option = new Option(text, value, false, value === selected);
    select.append(option);
  }
}

export function buildLight(which) {
  const d = LIGHTS[which];
  $(`light-${which}`).insertAdjacentHTML(
    "beforeend",
    `<label for="${which}-kind">Given as</label>
    <select id="${which}-kind">
      <option value="rgb">r,g,b in the working space</option>
      <option value="name">a named illuminant or light source</option>
      <option value="cct">a colour temperature (CCT)</option>
    </select>
    <div id="${which}-rgb-row" class="rgb">
      <span class="swatch" id="${which}-swatch" title="the triple as linear Rec.709, normalised"></span>
      <label for="${which}-r">r</label><input type="number" id="${which}-r" min="0" step="0.05" value="${d.rgb[0]}">
      <label for="${which}-g">g</label><input type="number" id="${which}-g" min="0" step="0.05" value="${d.rgb[1]}">
      <label for="${which}-b">b</label><input type="number" id="${which}-b" min="0" step="0.05" value="${d.rgb[2]}">
    </div>
    <div id="${which}-name-row" hidden><label for="${which}-name">Illuminant</label><select id="${which}-name"></select></div>
    <div id="${which}-cct-row" hidden>
      <label for="${which}-cct">CCT <output id="${which}-cct-value" for="${which}-cct"></output></label>
      <input type="range" id="${which}-cct" min="1000" max="25000" step="50" value="${d.cct}">
    </div>`,
  );
}

export function lightText(which) {
  const kind = $(`${which}-kind`).value;
  if (kind === "name") return $(`${which}-name`).value;
  if (kind === "cct") return `${$(`${which}-cct`).value}K`;
  return ["r", "g", "b"].map((c) => numberText($(`${which}-${c}`).value || 0)).join(",");
}

export function showLight(which) {
  const kind = $(`${which}-kind`).value;
  for (const k of ["rgb", "name", "cct"]) $(`${which}-${k}-row`).hidden = k !== kind;
  $(`${which}-cct-value`).textContent = `${$(`${which}-cct`).value} K`;
  const rgb = ["r", "g", "b"].map((c) => Math.max(0, Number($(`${which}-${c}`).value) || 0));
  const top = Math.max(...rgb) || 1;
  const encode = (v) => Math.round(255 * (v <= 0.0031308 ? 12.92 * v : 1.055 * v ** (1 / 2.4) - 0.055));
  $(`${which}-swatch`).style.background = `rgb(${rgb.map((v) => encode(v / top)).join(",")})`;
}

export function save(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 60000);
}
