"""Output frame sizes: the accepted range, checked before any GL work."""

from __future__ import annotations

# GL_MAX_TEXTURE_SIZE of common mobile GPUs and of llvmpipe; larger frames are not a phone's
MAX_SIZE = 8192


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    w, h = size
    if not (1 <= w <= MAX_SIZE and 1 <= h <= MAX_SIZE):
        raise ValueError(f"size {w}x{h} is out of range: each side must be 1..{MAX_SIZE} pixels")
    return int(w), int(h)
