"""Texture formats that an OpenGL ES 3.0 phone can use the way the renderer uses them.

The renderer runs on desktop GL here (Mesa llvmpipe, NVIDIA), which filters and renders formats that
ES 3.0 core does not: a texture that works here can read as black on a phone. So every texture the
renderer creates is described by its sized format, its filter and its use (`TextureUse`), and checked
against ES 3.0 core (`es3_formats.toml`, with its source): it must be legal there, or name the
extension it needs, and that extension must be present (`check`). Render targets are checked the same
way (`describe_target`): renderbuffers and multisampled targets too, since ES 3.0 multisamples only
renderbuffers (RenderbufferStorageMultisample, up to the 4 samples every ES 3.0 device has); a
multisampled texture is ES 3.1 (TexStorage2DMultisample), which `requirements` names like an extension.
`available_extensions` answers for the context at hand: an ES context lists its extensions (and ES 3.1
where its version is 3.1 or later); desktop GL 3.3+ has the functionality of the ES float extensions
and of multisampled textures in core, and anisotropy where it lists the EXT or ARB extension.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import moderngl
from pydantic import BaseModel, ConfigDict

FORMATS_FILE = Path(__file__).with_name("es3_formats.toml")

Usage = Literal["sample", "fetch", "compare", "render", "depth"]  # depth: a depth attachment
Storage = Literal["texture", "renderbuffer"]
FLOAT32_LINEAR = "GL_OES_texture_float_linear"
# what a multisampled texture needs: not an extension, the next core version (listed like one)
ES31 = "OpenGL ES 3.1"
# every ES 3.0 device supports this many samples for colour and depth renderbuffers (MAX_SAMPLES >= 4)
ES3_MIN_MAX_SAMPLES = 4
# ES 3.0 extensions (and ES 3.1 features) whose functionality desktop OpenGL 3.3 core has
_DESKTOP_CORE = frozenset({FLOAT32_LINEAR, "GL_EXT_color_buffer_half_float", "GL_EXT_color_buffer_float",
                           ES31})
_NEAREST = (moderngl.NEAREST, moderngl.NEAREST_MIPMAP_NEAREST)


class TextureFormatError(RuntimeError):
    """A texture the renderer would create is not usable that way on an ES 3.0 device without an
    extension this context lacks (or at all)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FormatRules(_Strict):
    filterable: bool
    renderable: bool
    compare_filterable: bool = False
    depth_renderable: bool = False
    filter_extension: str | None = None
    render_extension: str | None = None


class FormatTable(_Strict):
    source: str
    anisotropy_extension: str
    formats: dict[str, FormatRules]


@lru_cache(maxsize=1)
def load_table(path: Path = FORMATS_FILE) -> FormatTable:
    with path.open("rb") as fh:
        return FormatTable.model_validate(tomllib.load(fh))


@dataclass(frozen=True)
class TextureUse:
    name: str  # what it holds ("floor albedo")
    format: str  # sized internal format, as the table names it
    filtered: bool  # LINEAR or mipmapped filtering (False: NEAREST)
    usage: Usage
    anisotropic: bool = False
    samples: int = 1  # > 1: a multisampled target
    storage: Storage = "texture"


def requirements(use: TextureUse) -> tuple[str, ...]:
    """The extensions this use needs on ES 3.0 (empty: core); TextureFormatError if none can make it legal."""
    table = load_table()
    rules = table.formats.get(use.format)
    if rules is None:
        raise TextureFormatError(f"{use.name}: format {use.format} is not in {FORMATS_FILE.name}")
    need: list[str] = []
    if use.filtered and not rules.filterable and not (use.usage == "compare" and rules.compare_filterable):
        if rules.filter_extension is None:
            raise TextureFormatError(f"{use.name}: {use.format} cannot be filtered on ES 3.0 (use NEAREST)")
        need.append(rules.filter_extension)
    if use.usage == "render" and not rules.renderable:
        if rules.render_extension is None:
            raise TextureFormatError(f"{use.name}: {use.format} is not colour-renderable on ES 3.0")
        need.append(rules.render_extension)
    if use.usage == "depth" and not rules.depth_renderable:
        raise TextureFormatError(f"{use.name}: {use.format} is not depth-renderable")
    if use.samples > 1:
        if use.usage not in ("render", "depth"):
            raise TextureFormatError(f"{use.name}: only render targets are multisampled")
        if use.samples > ES3_MIN_MAX_SAMPLES:
            raise TextureFormatError(f"{use.name}: {use.samples} samples; ES 3.0 guarantees "
                                     f"{ES3_MIN_MAX_SAMPLES} (GL_MAX_SAMPLES)")
        if use.storage == "texture":
            need.append(ES31)  # ES 3.0 multisamples renderbuffers only
    if use.anisotropic:
        need.append(table.anisotropy_extension)
    return tuple(need)


def available_extensions(ctx: moderngl.Context) -> frozenset[str]:
    exts = frozenset(ctx.extensions)
    version = str(ctx.info.get("GL_VERSION", ""))
    if version.startswith("OpenGL ES"):
        return exts | ({ES31} if ctx.version_code >= 310 else set())
    out = set(exts) | _DESKTOP_CORE
    if "GL_ARB_texture_filter_anisotropic" in exts:
        out.add("GL_EXT_texture_filter_anisotropic")
    return frozenset(out)


def check(ctx: moderngl.Context, use: TextureUse) -> TextureUse:
    """The use, once its ES 3.0 requirements are met here; TextureFormatError naming what is missing."""
    missing = [e for e in requirements(use) if e not in available_extensions(ctx)]
    if missing:
        raise TextureFormatError(f"{use.name}: {use.format} {'filtered' if use.filtered else 'unfiltered'} "
                                 f"for {use.usage} needs {', '.join(missing)}, which this context lacks")
    return use


def describe(name: str, tex: moderngl.Texture | moderngl.TextureCube, usage: Usage,
             srgb: bool = False) -> TextureUse:
    """A moderngl texture's format, filter and anisotropy as the table sees them."""
    if getattr(tex, "depth", False):
        fmt = "DEPTH_COMPONENT24"
    else:
        kind = {("f1", 4): "SRGB8_ALPHA8" if srgb else "RGBA8", ("f1", 3): "RGB8", ("f1", 1): "R8",
                ("u1", 1): "R8UI", ("f2", 4): "RGBA16F", ("f4", 4): "RGBA32F"}
        fmt = kind.get((tex.dtype, tex.components), f"{tex.dtype}x{tex.components}")
    min_f, mag_f = tex.filter
    filtered = min_f not in _NEAREST or mag_f != moderngl.NEAREST
    return TextureUse(name, fmt, filtered, usage, anisotropic=float(tex.anisotropy) > 1.0)


def describe_target(name: str, target: moderngl.Texture | moderngl.Renderbuffer, usage: Usage,
                    storage: Storage, srgb: bool = False) -> TextureUse:
    """A render target (texture or renderbuffer, multisampled or not) as the table sees it: never
    filtered (a resolve is a blit, not a filtered read)."""
    if target.depth:
        fmt = "DEPTH_COMPONENT24"
    else:
        kind = {("f1", 4): "SRGB8_ALPHA8" if srgb else "RGBA8", ("f2", 4): "RGBA16F", ("f4", 4): "RGBA32F"}
        fmt = kind.get((target.dtype, target.components), f"{target.dtype}x{target.components}")
    return TextureUse(name, fmt, False, usage, samples=max(1, int(target.samples)), storage=storage)
