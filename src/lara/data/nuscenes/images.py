"""Camera image path: decode + resize + crop a nuScenes JPEG, with the intrinsics to match.

Two ways, measured in benchmarks/bench_images.py (numbers in docs/nuscenes.md, "Image path"):
- "pil_bicubic": the official LaRa code's way (PIL full decode, bicubic resize, crop);
- "cv2_reduced" (default): OpenCV decodes at half size in the DCT domain
  (IMREAD_REDUCED_COLOR_2: 1600 x 900 -> 800 x 450), then INTER_AREA to the target.

Both produce the same geometry: JPEG half-size decoding maps output pixel i to source pixels
2i .. 2i + 1 (centre 2i + 0.5), the pixel-centre convention that lara.geometry.adjust_intrinsics
uses, so resize(s2) after decode(1/2) composes to one resize by s2 / 2 and K follows the single
ResizeCrop of the original size exactly. Reduced decoding is used only when both source sides
are even and the target is no larger than the half-size image; otherwise it falls back to a
full decode, so the scale factors are always the exact ones.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from lara.geometry import ResizeCrop, resize_crop_for

METHODS = ("cv2_reduced", "cv2_full", "pil_bicubic")


def _read_jpeg_bytes(path: Path) -> bytes:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"camera image is missing: {path}")
    data = path.read_bytes()
    # A truncated JPEG still decodes (grey bottom rows) in OpenCV: insist on SOI and EOI markers.
    if not data.startswith(b"\xff\xd8") or b"\xff\xd9" not in data[-64:]:
        raise ValueError(f"camera image {path} is not a complete JPEG (missing start or end marker): corrupt or truncated")
    return data


def can_reduce(source_hw: tuple[int, int], op: ResizeCrop) -> bool:
    h, w = source_hw
    return h % 2 == 0 and w % 2 == 0 and op.resized_hw[0] <= h // 2 and op.resized_hw[1] <= w // 2


def load_image(path, source_hw: tuple[int, int], out_hw: tuple[int, int], method: str = "cv2_reduced") -> np.ndarray:
    """[H, W, 3] uint8 RGB of `path` resized-and-cropped to `out_hw` (nuScenes semantics).

    `source_hw` is the size recorded in sample_data; a decoded image of another size is an error
    (its intrinsics would not match).
    """
    if method not in METHODS:
        raise ValueError(f"data.image_method={method!r} is unknown; choose one of {list(METHODS)}")
    op = resize_crop_for(source_hw, out_hw)
    data = _read_jpeg_bytes(path)
    if method == "pil_bicubic":
        import io

        try:
            img = Image.open(io.BytesIO(data))
            img.load()
        except OSError as err:
            raise ValueError(f"camera image {path} could not be decoded: {err}") from err
        decoded_hw = (img.height, img.width)
        _check_size(path, decoded_hw, source_hw)
        img = img.convert("RGB").resize((op.resized_hw[1], op.resized_hw[0]), Image.BICUBIC)
        rgb = np.asarray(img)
    else:
        reduce = method == "cv2_reduced" and can_reduce(source_hw, op)
        flag = cv2.IMREAD_REDUCED_COLOR_2 if reduce else cv2.IMREAD_COLOR
        bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flag)
        if bgr is None:
            raise ValueError(f"camera image {path} could not be decoded by OpenCV: corrupt JPEG")
        expected = (source_hw[0] // 2, source_hw[1] // 2) if reduce else tuple(source_hw)
        _check_size(path, bgr.shape[:2], expected)
        bgr = cv2.resize(bgr, (op.resized_hw[1], op.resized_hw[0]), interpolation=cv2.INTER_AREA)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    top, left = op.crop_top, op.crop_left
    return np.ascontiguousarray(rgb[top : top + op.out_hw[0], left : left + op.out_hw[1]])


def _check_size(path, decoded_hw, expected_hw) -> None:
    if tuple(decoded_hw) != tuple(expected_hw):
        raise ValueError(
            f"camera image {path} decodes to {tuple(decoded_hw)} (H, W) but {tuple(expected_hw)} was expected "
            "from its sample_data record: the intrinsics would not match"
        )
