"""The headless OpenGL context: EGL (Mesa llvmpipe here, NVIDIA on a GPU machine), one per process."""

from __future__ import annotations

import threading

import moderngl

from contracts.cli import Unavailable

# What a Debian machine needs for a headless EGL context; named in the error so it is actionable.
EGL_PACKAGES = ("libegl1", "libegl-mesa0", "libgl1-mesa-dri")
ES3_EXTENSION = "GL_ARB_ES3_compatibility"


class RendererUnavailable(Unavailable):
    """No usable OpenGL context: the message says what is missing."""


_lock = threading.Lock()
_context: moderngl.Context | None = None


def create_context() -> moderngl.Context:
    """A new standalone EGL context that compiles `#version 300 es` shaders, or RendererUnavailable."""
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # glcontext raises bare Exceptions whose text names the failing EGL call
        raise RendererUnavailable(
            f"cannot create a headless OpenGL context through EGL ({exc}); install the Debian packages "
            f"{', '.join(EGL_PACKAGES)} (apt-get install {' '.join(EGL_PACKAGES)}) or a GPU driver with EGL"
        ) from exc
    if ES3_EXTENSION not in ctx.extensions and ctx.version_code < 430:
        renderer = ctx.info.get("GL_RENDERER", "?")
        ctx.release()
        raise RendererUnavailable(
            f"the OpenGL driver ({renderer}) cannot compile GLSL ES 3.00 shaders: it lacks {ES3_EXTENSION}"
        )
    return ctx


def shared_context() -> moderngl.Context:
    """The process's context, made on first use. A GL context is current on one thread at a time."""
    global _context
    with _lock:
        if _context is None:
            _context = create_context()
        return _context


def describe(ctx: moderngl.Context) -> dict[str, str]:
    return {
        "renderer": str(ctx.info.get("GL_RENDERER", "")),
        "version": str(ctx.info.get("GL_VERSION", "")),
        "vendor": str(ctx.info.get("GL_VENDOR", "")),
    }
