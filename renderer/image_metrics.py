"""Standard full-reference image metrics: PSNR and SSIM (Wang et al. 2004), as the references define them.

SSIM is scikit-image's `structural_similarity` in the paper's mode (gaussian_weights=True, sigma=1.5,
use_sample_covariance=False): the per-pixel map from an 11x11 Gaussian window (sigma 1.5, K1 = 0.01,
K2 = 0.03), averaged over the pixels at least the window's radius (5 px) from the border, where the
window lies wholly inside the image; tests/test_image_metrics.py holds it to scikit-image on real frames.
Colour images are compared by their Rec. 601 luma.

Data range: uint8 images are read as [0, 1] (their range is 255 levels); float images have no range of
their own, so the caller says what it is (`data_range=1.0` for [0, 1], 255.0 for 0-255 floats): a
silent guess gives 0-255 floats an SSIM of 0.694 instead of 0.788 and a PSNR of -23 dB.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter

# Wang, Bovik, Sheikh, Simoncelli, "Image quality assessment: from error visibility to structural
# similarity", IEEE TIP 13(4), 2004: 11x11 Gaussian window with sigma 1.5, K1 = 0.01, K2 = 0.03.
_SIGMA = 1.5
_TRUNCATE = 3.5  # scikit-image's: a radius of int(3.5 * 1.5 + 0.5) = 5 px, the paper's 11x11 window
_K1, _K2 = 0.01, 0.03
BORDER = int(_TRUNCATE * _SIGMA + 0.5)


def _as_float(img: np.ndarray, data_range: float | None) -> tuple[np.ndarray, float]:
    a = np.asarray(img)
    if a.dtype == np.uint8:
        if data_range not in (None, 255, 255.0):
            raise ValueError(f"uint8 images span 255 levels; data_range={data_range} does not apply")
        return a.astype(np.float64) / 255.0, 1.0
    if not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"images must be uint8 or float, got {a.dtype}")
    if data_range is None:
        raise ValueError("float images need data_range: 1.0 for values in [0, 1], 255.0 for 0-255 floats")
    if not data_range > 0:
        raise ValueError(f"data_range must be positive, got {data_range}")
    return a.astype(np.float64), float(data_range)


def _luma(a: np.ndarray) -> np.ndarray:
    """Rec. 601 luma of RGB(A); grey images pass through."""
    if a.ndim == 2:
        return a
    rgb = a[..., :3]
    return rgb @ np.array([0.299, 0.587, 0.114])


def mse(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared error over every channel, in the images' own units."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    _same_shape(x, y)
    return float(np.mean((x - y) ** 2))


def psnr(a: np.ndarray, b: np.ndarray, data_range: float | None = None) -> float:
    """Peak signal-to-noise ratio in dB over every channel (peak = the data range); identical images
    give +inf."""
    x, r = _as_float(a, data_range)
    y, _ = _as_float(b, data_range)
    m = mse(x, y)
    return float("inf") if m == 0.0 else float(10.0 * np.log10(r * r / m))


def ssim_map(a: np.ndarray, b: np.ndarray, data_range: float | None = None) -> np.ndarray:
    """The per-pixel SSIM of the luma of two images, the whole image (borders included)."""
    x, r = _as_float(a, data_range)
    y, _ = _as_float(b, data_range)
    x, y = _luma(x), _luma(y)
    _same_shape(x, y)
    c1, c2 = (_K1 * r) ** 2, (_K2 * r) ** 2
    # scikit-image pads by numpy's "reflect" (ndimage's "mirror"); inside the cropped border no window
    # reaches the padding, so the mean does not depend on it
    blur = lambda v: gaussian_filter(v, _SIGMA, truncate=_TRUNCATE, mode="mirror")  # noqa: E731
    mx, my = blur(x), blur(y)
    sxx = blur(x * x) - mx * mx
    syy = blur(y * y) - my * my
    sxy = blur(x * y) - mx * my
    return ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))


def ssim(a: np.ndarray, b: np.ndarray, data_range: float | None = None) -> float:
    """Mean SSIM of the luma of two images, scikit-image's Wang-2004 mode: the map's mean without the
    5 px border."""
    s = ssim_map(a, b, data_range)
    if min(s.shape) <= 2 * BORDER:
        raise ValueError(f"images must be larger than {2 * BORDER} px on each side for SSIM, got {s.shape}")
    return float(s[BORDER:-BORDER, BORDER:-BORDER].mean(dtype=np.float64))


def _same_shape(x: np.ndarray, y: np.ndarray) -> None:
    if x.shape != y.shape:
        raise ValueError(f"images differ in shape: {x.shape} vs {y.shape}")
