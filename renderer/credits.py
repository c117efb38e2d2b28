"""Credit lines for pictures that show the shared CC-BY assets (../shared/assets/ATTRIBUTION.md:
"any picture or video that shows them keeps the credit"): drawn into the image and kept in its PNG text."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from PIL.PngImagePlugin import PngInfo

CESIUM_MAN = "CesiumMan: CC-BY 4.0, Cesium (Khronos glTF sample models)"


def arena_credit(model_name: str | None) -> str | None:
    """The credit a frame of the arena needs: only when its units are the shared CesiumMan."""
    return CESIUM_MAN if model_name and "cesium" in model_name.lower() else None


def save_png(image: np.ndarray | Image.Image, path: Path, credit: str | None, draw: bool = True) -> None:
    img = Image.fromarray(image) if isinstance(image, np.ndarray) else image
    info = PngInfo()
    if credit:
        info.add_text("Credit", credit)
        if draw and img.height >= 40 and img.width >= 160:
            img = img.convert("RGB").copy()
            d = ImageDraw.Draw(img)
            x, y = 4, img.height - 14
            d.text((x + 1, y + 1), credit, fill=(0, 0, 0))
            d.text((x, y), credit, fill=(230, 230, 230))
    img.save(path, pnginfo=info)
