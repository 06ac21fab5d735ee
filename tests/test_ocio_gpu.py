"""OCIO's GLSL for an exported look, run by moderngl on the headless EGL context, equals OCIO's CPU result."""

import numpy as np
import pytest

ocio = pytest.importorskip("PyOpenColorIO")
pytest.importorskip("moderngl")

from relight import ocio as rocio  # noqa: E402
from relight.request import RelightRequest  # noqa: E402
from relight.scenes.render.context import ContextError, context  # noqa: E402

FRAGMENT = """#version 400 core
uniform sampler2D image;
in vec2 uv;
out vec4 colour;
{ocio}
void main() {{ colour = OCIOMain(texelFetch(image, ivec2(gl_FragCoord.xy), 0)); }}
"""
VERTEX = """#version 400 core
in vec2 pos;
out vec2 uv;
void main() { uv = pos * 0.5 + 0.5; gl_Position = vec4(pos, 0.0, 1.0); }
"""


def gpu_apply(processor, rgba: np.ndarray) -> np.ndarray:
    desc = ocio.GpuShaderDesc.CreateShaderDesc(language=ocio.GPU_LANGUAGE_GLSL_4_0, functionName="OCIOMain")
    processor.getDefaultGPUProcessor().extractGpuShaderInfo(desc)
    assert not list(desc.getTextures()) and not list(desc.get3DTextures())  # a matrix needs no LUT texture
    ctx = context()
    h, w = rgba.shape[:2]
    src = ctx.texture((w, h), 4, np.ascontiguousarray(rgba, np.float32).tobytes(), dtype="f4")
    src.filter = (ctx.NEAREST, ctx.NEAREST)
    dst = ctx.texture((w, h), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[dst])
    prog = ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT.format(ocio=desc.getShaderText()))
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], np.float32).tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
    try:
        fbo.use()
        fbo.viewport = (0, 0, w, h)
        src.use(0)
        prog["image"].value = 0
        vao.render(mode=ctx.TRIANGLE_STRIP)
        return np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(h, w, 4)
    finally:
        for obj in (vao, quad, prog, fbo, dst, src):
            obj.release()


def test_exported_look_glsl_matches_ocio_cpu():
    try:
        context()
    except ContextError as exc:
        pytest.skip(str(exc))
    ex = rocio.build([rocio.Look(RelightRequest("0.4,0.9,1.0", "1.0,0.9,0.1", space="ACEScg"), "sky")])
    look = ocio.LookTransform(src="ACES2065-1", dst="ACES2065-1", looks="sky")
    # the look's FileTransform is resolved against the written CLF, so write it to a temporary folder
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        rocio.write(ex, tmp, archive=False)
        cfg = ocio.Config.CreateFromFile(f"{tmp}/{rocio.CONFIG_FILE}")
        processor = cfg.getProcessor(look)
    rng = np.random.default_rng(3)
    rgba = np.ones((32, 32, 4), np.float32)
    rgba[..., :3] = rng.uniform(0, 1, (32, 32, 3)) * np.exp(rng.uniform(np.log(1e-3), np.log(100.0), (32, 32, 1)))
    cpu = rgba.reshape(-1, 4).copy()
    processor.getDefaultCPUProcessor().apply(ocio.PackedImageDesc(cpu, cpu.shape[0], 1, 4))
    gpu = gpu_apply(processor, rgba)
    scale = np.abs(cpu.reshape(rgba.shape)[..., :3]).max(axis=-1, keepdims=True)
    err = (np.abs(gpu[..., :3].astype(np.float64) - cpu.reshape(rgba.shape)[..., :3]) / scale).max()
    print(f"GPU ({context().info['GL_RENDERER']}) vs CPU: max relative error {err:.3g}")
    assert err <= 1e-6, f"GPU vs CPU relative error {err:.3g}"
    np.testing.assert_array_equal(gpu[..., 3], 1.0)
    assert np.abs(gpu[..., :3] - rgba[..., :3]).max() > 0.1  # the shader did relight
