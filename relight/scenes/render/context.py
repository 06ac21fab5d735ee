"""The one place that creates moderngl contexts and builds GLSL programs.

A standalone EGL context: Mesa's llvmpipe where there is no GPU, the GPU where there is one. If EGL
is missing this raises (with what to install), it never falls back silently. Each program is one
``shaders/<name>.glsl`` file holding both stages under ``VERTEX_SHADER`` / ``FRAGMENT_SHADER``; shared
snippets are ``shaders/_<name>.glsl``, pulled in with ``#include "<name>"``.
"""

from __future__ import annotations

import functools
from importlib import resources


class ContextError(RuntimeError):
    """No OpenGL 3.3 context could be created."""


@functools.lru_cache(maxsize=1)
def context():
    """The process's shared standalone context (OpenGL >= 3.3 core, EGL backend)."""
    import moderngl

    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as exc:  # moderngl raises bare Exceptions from the EGL loader
        raise ContextError(
            f"cannot create a headless OpenGL context through EGL ({exc}); on Debian/Ubuntu install "
            "libegl1 and libgl1-mesa-dri (Mesa llvmpipe) or a GPU driver"
        ) from None
    for path in resources.files("relight.scenes.render").joinpath("shaders").iterdir():
        if path.name.startswith("_") and path.name.endswith(".glsl"):
            ctx.includes[path.name[1:-5]] = path.read_text()
    return ctx


def renderer_name() -> str:
    return context().info["GL_RENDERER"]


def program(name: str, **defines):
    """Build ``shaders/<name>.glsl`` with ``#define KEY VALUE`` lines inserted after ``#version``."""
    ctx = context()
    source = resources.files("relight.scenes.render").joinpath(f"shaders/{name}.glsl").read_text()
    version, _, body = source.partition("\n")
    extra = "".join(f"#define {k} {v}\n" for k, v in defines.items())
    stage = lambda s: f"{version}\n#define {s}\n{extra}{body}"  # noqa: E731
    return ctx.program(vertex_shader=stage("VERTEX_SHADER"), fragment_shader=stage("FRAGMENT_SHADER"))
