"""The nuScenes image path: every decoding method keeps the image where the intrinsics say."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from helpers import require_fixture
from lara.data.nuscenes.images import METHODS, can_reduce, load_image
from lara.geometry import adjust_intrinsics, resize_crop_for


def blob_jpeg(path, hw=(900, 1600), centre=(803.0, 601.0), sigma=6.0):
    yy, xx = np.mgrid[0 : hw[0], 0 : hw[1]]
    g = np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * sigma**2))
    cv2.imwrite(str(path), np.repeat((g * 255).astype(np.uint8)[..., None], 3, axis=2), [cv2.IMWRITE_JPEG_QUALITY, 98])
    return path


def centroid(rgb):
    a = np.clip(rgb.astype(np.float64).mean(-1) - 5.0, 0, None)
    yy, xx = np.mgrid[0 : a.shape[0], 0 : a.shape[1]]
    return np.array([(a * xx).sum() / a.sum(), (a * yy).sum() / a.sum()])


@pytest.mark.parametrize("method", METHODS)
def test_a_point_lands_where_the_adjusted_intrinsics_project_it(method, tmp_path):
    # A point at pixel (803, 601) of a 1600 x 900 image, K = identity-like: its image after
    # resize 0.3 + crop 46 must be at K' applied to the same ray, to a few hundredths of a pixel.
    path = blob_jpeg(tmp_path / "blob.jpg")
    k = np.array([[1000.0, 0, 800.0], [0, 1000.0, 450.0], [0, 0, 1]])
    ray = np.linalg.inv(k) @ np.array([803.0, 601.0, 1.0])
    k2 = adjust_intrinsics(k, resize_crop_for((900, 1600), (224, 480)))
    expected = (k2 @ ray)[:2]
    got = centroid(load_image(path, (900, 1600), (224, 480), method))
    np.testing.assert_allclose(got, expected, atol=0.02)


def test_reduced_decoding_only_where_the_half_size_image_is_exact():
    op = resize_crop_for((900, 1600), (224, 480))
    assert can_reduce((900, 1600), op)
    assert not can_reduce((901, 1600), resize_crop_for((901, 1600), (224, 480)))  # odd: 1/2 is not exact
    assert not can_reduce((900, 1600), resize_crop_for((900, 1600), (448, 960)))  # would upsample


def test_fast_and_official_paths_give_the_same_picture():
    path = next((require_fixture() / "samples" / "CAM_FRONT").glob("*.jpg"))
    fast = load_image(path, (900, 1600), (224, 480), "cv2_reduced").astype(np.float64)
    official = load_image(path, (900, 1600), (224, 480), "pil_bicubic").astype(np.float64)
    assert fast.shape == official.shape == (224, 480, 3)
    # Same geometry and colours; only the resampling filter differs (bicubic vs area).
    assert np.abs(fast - official).mean() < 3.0


def test_an_image_of_another_size_than_its_record_is_refused(tmp_path):
    path = blob_jpeg(tmp_path / "small.jpg", hw=(450, 800), centre=(400.0, 300.0))
    for method in METHODS:
        with pytest.raises(ValueError, match="small.jpg decodes to"):
            load_image(path, (900, 1600), (224, 480), method)
