// The page's hooks for checks and benchmarks (server/tests/test_page_browser.py, benchmarks/bench_page.py),
// as window.relightPage: what a panel shows, drawn into a float target (at the proxy's own size, or at
// `size` through the view's resampled copy of the proxy, or `direct`ly from the proxy), before (display
// "linear") or after display; the textures a view holds; the ΔE00 shader on given pixels; one panel's pass
// timed alone.

import { GPUView, IDENTITY } from "./gpu.js";

const $ = (id) => document.getElementById(id);

export function installProbe({ state, panelSource, view, textures }) {
  window.relightPage = {
    state,
    read(which, display = "linear", size = null, direct = false) {
      const source = panelSource(String(which));
      if (!source || !state.proxy) return null;
      const gpu = which === "original" ? view("wipe") : view(`panel-${which}`);
      textures(gpu, source);
      const [width, height] = size || [state.proxy.grid.width, state.proxy.grid.height];
      const gain = 2 ** Number($("exposure").value);
      gpu.resample = !direct;
      let values;
      try {
        values = gpu.read({ relight: source.relight, image: source.image, gain, display }, width, height);
      } finally {
        gpu.resample = true;
      }
      const bytes = new Uint8Array(values.buffer);
      let text = "";
      for (let i = 0; i < bytes.length; i += 32768) text += String.fromCharCode(...bytes.subarray(i, i + 32768));
      return { width, height, data: btoa(text) };
    },
    // The textures a panel's view holds (the proxy, the service's relit proxy shown, their copies "name@"),
    // and how many copies it has made.
    textureNames(which) {
      return [...view(`panel-${which}`).textures.keys()];
    },
    copies(which) {
      return view(`panel-${which}`).copies;
    },
    // The ΔE00 shader on two images of scene-linear Rec.709 (flat r,g,b arrays, width × height, top row
    // first), at the exposure 0: ΔE00 a pixel, top row first.
    deltaOf(a, b, width, height) {
      const gpu = new GPUView(document.createElement("canvas"), "delta");
      const grid = (values) => ({ width, height, depth: 1, channels: 3, half: false, data: new Float32Array(values), params: [] });
      gpu.setTexture("a", grid(a));
      gpu.setTexture("b", grid(b));
      const frame = { a: IDENTITY, b: IDENTITY, imageA: "a", imageB: "b", gain: 1, top: 10, values: true };
      const values = gpu.read(frame, width, height);
      gpu.gl.getExtension("WEBGL_lose_context")?.loseContext();
      return Array.from({ length: width * height }, (_, i) => values[4 * i]);
    },
    // One panel's pass alone, `count` times into a width × height 8-bit target, each to the GPU's finish:
    // the shader's own time (benchmarks/bench_page.py compares the methods with it), in milliseconds.
    timePass(which, width, height, count) {
      const source = panelSource(String(which));
      if (!source || !state.proxy) return null;
      const gpu = view(`panel-${which}`);
      const gl = gpu.gl;
      const { texture, fbo } = gpu.target(gl.RGBA8, width, height);
      const frame = { relight: source.relight, image: source.image, gain: 1, display: "srgb" };
      const times = [];
      for (let i = 0; i < count; i += 1) {
        const t0 = performance.now();
        gpu.draw(frame, width, height, fbo);
        gpu.finish();
        times.push(performance.now() - t0);
      }
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.deleteFramebuffer(fbo);
      gl.deleteTexture(texture);
      return times;
    },
  };
}
