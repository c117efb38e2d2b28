"""PSNR and SSIM (renderer/image_metrics.py) against scikit-image, the reference implementation, on real
frame pairs: every tier's golden frame against ultra's, and the GGX and sRGB references against the
Blinn-Phong ultra frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from renderer.image_metrics import BORDER, psnr, ssim, ssim_map

GOLDEN = Path(__file__).with_name("golden")
PAIRS = [(p.stem, "ultra") for p in sorted(GOLDEN.glob("*.png")) if p.stem != "ultra"]


def _load(stem: str) -> np.ndarray:
    return np.asarray(Image.open(GOLDEN / f"{stem}.png").convert("RGB"))


def _luma(img: np.ndarray) -> np.ndarray:
    return (img.astype(np.float64) / 255.0) @ np.array([0.299, 0.587, 0.114])


@pytest.mark.parametrize(("a", "b"), PAIRS, ids=[f"{a}-vs-{b}" for a, b in PAIRS])
def test_ssim_and_psnr_match_scikit_image_on_real_frames(a: str, b: str) -> None:
    x, y = _load(a), _load(b)
    # Wang et al. 2004 as scikit-image documents it: Gaussian weights, sigma 1.5, no sample covariance
    want = structural_similarity(_luma(x), _luma(y), gaussian_weights=True, sigma=1.5,
                                 use_sample_covariance=False, data_range=1.0)
    assert ssim(x, y) == pytest.approx(want, abs=1e-9)
    assert psnr(x, y) == pytest.approx(peak_signal_noise_ratio(x, y, data_range=255), abs=1e-9)


def test_the_mean_leaves_out_the_5_px_border() -> None:
    # the per-pixel maps agree everywhere inside the border; scikit-image's mean is over that inside
    x, y = _load("very-low"), _load("ultra")
    _, full = structural_similarity(_luma(x), _luma(y), gaussian_weights=True, sigma=1.5,
                                    use_sample_covariance=False, data_range=1.0, full=True)
    ours = ssim_map(x, y)
    inner = (slice(BORDER, -BORDER), slice(BORDER, -BORDER))
    np.testing.assert_allclose(ours[inner], full[inner], atol=1e-9)
    assert BORDER == 5
    assert ssim(x, y) != pytest.approx(float(ours.mean()), abs=1e-4)  # the border would move the score


def test_float_images_need_a_data_range() -> None:
    x, y = _load("low"), _load("ultra")
    with pytest.raises(ValueError, match="data_range"):
        ssim(x.astype(np.float64), y.astype(np.float64))
    with pytest.raises(ValueError, match="data_range"):
        psnr(x.astype(np.float32), y.astype(np.float32))
    # the same frames as 0-255 floats and as [0, 1] floats give the uint8 figures once the range is said
    for scale, rng in ((1.0, 255.0), (1 / 255.0, 1.0)):
        fx, fy = x.astype(np.float64) * scale, y.astype(np.float64) * scale
        assert ssim(fx, fy, data_range=rng) == pytest.approx(ssim(x, y), abs=1e-9)
        assert psnr(fx, fy, data_range=rng) == pytest.approx(psnr(x, y), abs=1e-9)
    with pytest.raises(ValueError, match="uint8"):
        ssim(x, y, data_range=1.0)  # uint8 has its own range
    with pytest.raises(ValueError, match="larger than"):
        ssim(x[:8, :8], y[:8, :8])
