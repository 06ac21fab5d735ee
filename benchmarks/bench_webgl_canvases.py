"""What a WebGL view costs on SwiftShader, apart from the page: N small canvases each drawn and waited for,
against one canvas drawn N times (viewport and scissor per view), with the page's context attributes.

    python benchmarks/bench_webgl_canvases.py

Headless Chromium (``bench_page.browser``: SwiftShader, 1280×800) opens a page of its own (no service):
a 1920×1080 half-float texture sampled by a 3x3 matrix and a gain into views of 331×186 (the page's panel
size), every frame at requestAnimationFrame, ended by a one-pixel ``readPixels`` per context (the page's
wait for the GPU). It prints each layout's frame time, median and 95th percentile, over 70 frames after
10 of warm-up. It asks whether the page's frame time (docs/page_benchmark.md) is its shaders' work or the
cost of a canvas, and so whether one WebGL context for every view would meet issue 24's 33 ms.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import bench_page
import numpy as np

PAGE = """<!doctype html><html><body style="margin:0">
<div id="views" style="display:grid;grid-template-columns:repeat(3,331px);gap:8px;padding:8px"></div>
<script>
const VS = `#version 300 es
in vec2 p; out vec2 uv; void main() { uv = p * 0.5 + 0.5; gl_Position = vec4(p, 0, 1); }`;
const FS = `#version 300 es
precision highp float; in vec2 uv; uniform sampler2D t; uniform mat3 m; uniform float g; out vec4 o;
void main() { o = vec4(sqrt(clamp(m * texture(t, uv).rgb * g, 0., 1.)), 1); }`;
const q = new URLSearchParams(location.search);
const N = Number(q.get("n")), ONE = q.get("layout") === "one", W = 331, H = 186;
const ATTRIBUTES = { antialias: false, depth: false, preserveDrawingBuffer: true }; // gpu.js's
function context(canvas) {
  const gl = canvas.getContext("webgl2", ATTRIBUTES);
  const program = gl.createProgram();
  for (const [type, source] of [[gl.VERTEX_SHADER, VS], [gl.FRAGMENT_SHADER, FS]]) {
    const s = gl.createShader(type);
    gl.shaderSource(s, source);
    gl.compileShader(s);
    gl.attachShader(program, s);
  }
  gl.linkProgram(program);
  gl.useProgram(program);
  gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 3, -1, -1, 3]), gl.STATIC_DRAW);
  gl.enableVertexAttribArray(0);
  gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
  gl.bindTexture(gl.TEXTURE_2D, gl.createTexture());
  const data = new Uint16Array(1920 * 1080 * 3).map((_, i) => 0x3800 + (i % 997));
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB16F, 1920, 1080, 0, gl.RGB, gl.HALF_FLOAT, data);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
  gl.enable(gl.SCISSOR_TEST);
  return { gl, m: gl.getUniformLocation(program, "m"), g: gl.getUniformLocation(program, "g") };
}
const canvases = [];
for (let i = 0; i < (ONE ? 1 : N); i += 1) {
  const c = document.createElement("canvas");
  [c.width, c.height] = ONE ? [3 * W + 16, Math.ceil(N / 3) * (H + 8)] : [W, H];
  if (ONE) c.style.gridColumn = "1 / span 3";
  document.getElementById("views").append(c);
  canvases.push(context(c));
}
const pixel = new Uint8Array(4);
window.times = [];
function frame() {
  const t0 = performance.now();
  const gain = 1 + (window.times.length % 10) / 10;
  for (let i = 0; i < N; i += 1) {
    const { gl, m, g } = canvases[ONE ? 0 : i];
    const [x, y] = ONE ? [(i % 3) * (W + 8), Math.floor(i / 3) * (H + 8)] : [0, 0];
    gl.viewport(x, y, W, H);
    gl.scissor(x, y, W, H);
    gl.uniformMatrix3fv(m, false, [1, 0, 0, 0, 1, 0, 0, 0, 1]);
    gl.uniform1f(g, gain);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }
  for (const { gl } of canvases) gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
  window.times.push(performance.now() - t0);
  if (window.times.length < 80) requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
</script></body></html>
"""


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "canvases.html"
        page.write_text(PAGE)
        driver = bench_page.browser()
        try:
            print("views of 331x186 from a 1920x1080 half texture; frame ms, median / 95th percentile")
            for n, layout in ((1, "many"), (5, "many"), (5, "one"), (1, "many"), (5, "many"), (5, "one")):
                driver.get(f"{page.as_uri()}?n={n}&layout={layout}")
                deadline = time.monotonic() + 60
                while driver.execute_script("return window.times.length") < 80 and time.monotonic() < deadline:
                    time.sleep(0.1)
                t = np.array(driver.execute_script("return window.times"))[10:]
                what = f"{n} canvas" if n == 1 else (f"{n} canvases" if layout == "many" else f"one canvas, {n} views")
                print(f"{what:22s} {np.percentile(t, 50):5.1f} / {np.percentile(t, 95):5.1f}")
        finally:
            driver.quit()


if __name__ == "__main__":
    main()
