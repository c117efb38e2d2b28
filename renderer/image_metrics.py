"""Standard full-reference image metrics: PSNR and SSIM (Wang et al. 2004), on float images in [0, 1]."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

# Wang, Bovik, Sheikh, Simoncelli, "Image quality assessment: from error visibility to structural
# similarity", IEEE TIP 13(4), 2004: 11x11 Gaussian window with sigma 1.5, K1 = 0.01, K2 = 0.03.
_SIGMA = 1.5
_K1, _K2 = 0.01, 0.03


def _as_float(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    return a.astype(np.float64)


def _luma(a: np.ndarray) -> np.ndarray:
    """Rec. 601 luma of RGB(A); grey images pass through."""
    if a.ndim == 2:
        return a
    rgb = a[..., :3]
    return rgb @ np.array([0.299, 0.587, 0.114])


def mse(a: np.ndarray, b: np.ndarray) -> float:
    x, y = _as_float(a), _as_float(b)
    _same_shape(x, y)
    return float(np.mean((x - y) ** 2))


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB over every channel; identical images give +inf."""
    m = mse(a, b)
    return float("inf") if m == 0.0 else float(10.0 * np.log10(peak * peak / m))


def ssim(a: np.ndarray, b: np.ndarray, data_range: float = 1.0) -> float:
    """Mean SSIM of the luma of two images (Gaussian-window SSIM, the paper's constants)."""
    x, y = _luma(_as_float(a)), _luma(_as_float(b))
    _same_shape(x, y)
    c1, c2 = (_K1 * data_range) ** 2, (_K2 * data_range) ** 2
    # truncate=3.5 gives the paper's 11x11 window for sigma 1.5
    blur = lambda v: gaussian_filter(v, _SIGMA, truncate=3.5, mode="reflect")  # noqa: E731
    mx, my = blur(x), blur(y)
    sxx = blur(x * x) - mx * mx
    syy = blur(y * y) - my * my
    sxy = blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return float(np.mean(s))


def _same_shape(x: np.ndarray, y: np.ndarray) -> None:
    if x.shape != y.shape:
        raise ValueError(f"images differ in shape: {x.shape} vs {y.shape}")
