"""Camera files: read and write :class:`uavtune.pipelines.camera.CameraModel`.

Accepted formats (recognised by content, not by extension):

- uavtune JSON: ``{"width", "height", "fx", "fy", "cx", "cy", "dist": [k1, k2, p1, p2, k3]}``
  (``dist`` optional) or ``{"width", "height", "hfov_deg"}`` (square pixels, centred principal
  point, no distortion). An optional ``"note"`` is allowed; any other key is an error so that a
  typo (``"dsit"``) does not silently drop the distortion.
- OpenCV calibration YAML/XML as written by ``cv2.FileStorage`` (OpenCV's calibration sample):
  ``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``.
- ROS ``camera_info`` YAML: ``image_width``, ``image_height``, ``camera_matrix: {rows, cols,
  data}``, ``distortion_model`` (``plumb_bob``) and ``distortion_coefficients: {data}``.

Distortion: the model is OpenCV's 5-coefficient radial-tangential one (k1, k2, p1, p2, k3).
Shorter lists (0..5 coefficients, e.g. the common 4) are padded with zeros. Longer lists from
OpenCV's rational (8), thin-prism (12) or tilted (14) models keep the first five *only when the
extra coefficients are zero*; otherwise the file is refused, because dropping non-zero k4..k6
(the denominator of the rational model) would give a badly wrong camera rather than an
approximation.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from uavtune.errors import UserError
from uavtune.io.files import opencv_path
from uavtune.io.limits import parse_json, parse_yaml, read_text
from uavtune.pipelines.camera import CameraModel
from uavtune.pipelines.params import brief

_EXPECTED = "expected width, height, fx, fy, cx, cy[, dist] or width, height, hfov_deg"
_JSON_KEYS = {"width", "height", "fx", "fy", "cx", "cy", "dist", "hfov_deg", "note"}


def _num(where: str, key: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"{where}: {key} = {brief(value)} is not valid: expected a number")
    if positive and value <= 0:
        raise UserError(f"{where}: {key} = {brief(value)} is not valid: expected a positive number")
    return float(value)


def _size(where: str, key: str, value: Any) -> int:
    v = _num(where, key, value, positive=True)
    if v != int(v):
        raise UserError(f"{where}: {key} = {brief(value)} is not valid: expected a positive integer (pixels)")
    return int(v)


def _dist(where: str, key: str, values: Any) -> tuple[float, ...]:
    if values is None:
        values = []
    if isinstance(values, np.ndarray):
        values = values.reshape(-1).tolist()
    if not isinstance(values, (list, tuple)):
        raise UserError(
            f"{where}: {key} = {brief(values)} is not valid: expected a list of up to 5 numbers (k1, k2, p1, p2, k3)"
        )
    d = [_num(where, f"{key}[{i}]", v) for i, v in enumerate(values)]
    if len(d) > 5:
        if len(d) not in (8, 12, 14):
            raise UserError(
                f"{where}: {key} has {len(d)} coefficients: expected 0..5 (k1, k2, p1, p2, k3), "
                f"or 8, 12, 14 with the extra ones zero"
            )
        if any(v != 0.0 for v in d[5:]):
            raise UserError(
                f"{where}: {key} has non-zero coefficients beyond k3 (OpenCV's rational/thin-prism "
                f"model), which is not supported: expected k1, k2, p1, p2, k3 only"
            )
        d = d[:5]
    if len(d) == 3:  # k1, k2, p1 (OpenCV) or k1, k2, k3 (radial-only tools): ambiguous, never guessed
        raise UserError(
            f"{where}: {key} has 3 coefficients, which is ambiguous: expected k1[, k2] (radial), "
            f"k1, k2, p1, p2 or k1, k2, p1, p2, k3"
        )
    return tuple(d + [0.0] * (5 - len(d)))


def _from_K(where: str, width: Any, height: Any, K: np.ndarray, dist: Any, key: str = "camera_matrix") -> CameraModel:
    w, h = _size(where, "image_width", width), _size(where, "image_height", height)
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise UserError(f"{where}: {key} is not valid: expected a 3x3 matrix of numbers")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if (
        fx <= 0
        or fy <= 0
        or abs(K[1, 0]) > 1e-9
        or abs(K[2, 0]) > 1e-9
        or abs(K[2, 1]) > 1e-9
        or abs(K[2, 2] - 1.0) > 1e-9
    ):
        raise UserError(f"{where}: {key} is not valid: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    if abs(K[0, 1]) > 1e-6 * fx:
        raise UserError(f"{where}: {key} has a skew of {K[0, 1]:g}, which is not supported: expected 0")
    return CameraModel(w, h, float(fx), float(fy), float(cx), float(cy), _dist(where, "distortion_coefficients", dist))


# -- formats -------------------------------------------------------------------------------------
def _from_json(where: str, data: Any) -> CameraModel:
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a JSON object ({_EXPECTED})")
    unknown = sorted(set(data) - _JSON_KEYS)
    if unknown:
        raise UserError(f"{where}: unknown key {brief(unknown[0])} ({_EXPECTED})")
    for key in ("width", "height"):
        if key not in data:
            raise UserError(f"{where}: missing key {key!r} ({_EXPECTED})")
    w, h = _size(where, "width", data["width"]), _size(where, "height", data["height"])
    intrinsic = [k for k in ("fx", "fy", "cx", "cy") if k in data]
    if "hfov_deg" in data:
        if intrinsic or "dist" in data:
            raise UserError(f"{where}: give either hfov_deg or fx, fy, cx, cy[, dist], not both")
        hfov = _num(where, "hfov_deg", data["hfov_deg"])
        lo, hi = FOV_RANGE_DEG
        if not lo <= hfov <= hi:
            raise UserError(
                f"{where}: hfov_deg = {brief(data['hfov_deg'])} is not valid: expected a number in [{lo:g}, {hi:g}]"
            )
        return CameraModel.from_hfov(w, h, hfov)
    for key in ("fx", "fy", "cx", "cy"):
        if key not in data:
            raise UserError(f"{where}: missing key {key!r} ({_EXPECTED})")
    fx = _num(where, "fx", data["fx"], positive=True)
    fy = _num(where, "fy", data["fy"], positive=True)
    cx = _num(where, "cx", data["cx"])
    cy = _num(where, "cy", data["cy"])
    return CameraModel(w, h, fx, fy, cx, cy, _dist(where, "dist", data.get("dist")))


def _from_filestorage(where: str, path: str) -> CameraModel:
    import cv2

    try:
        fs = cv2.FileStorage(opencv_path(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # cv2 can wrap its parse error in a SystemError
        err = e if isinstance(e, cv2.error) else (e.__cause__ or e)
        msg = " ".join(str(err).split())
        m = re.search(r"\((\d+)\): (.*?)'?$", msg)
        detail = f"line {m.group(1)}: {m.group(2)}" if m else msg[-160:]
        raise UserError(f"{where}: not a valid OpenCV YAML/XML file ({detail})") from None
    try:
        if not fs.isOpened():
            raise UserError(f"{where}: not a valid OpenCV YAML/XML file")
        nodes = {}
        for key in ("camera_matrix", "distortion_coefficients", "image_width", "image_height"):
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                if key == "distortion_coefficients":
                    nodes[key] = None
                    continue
                raise UserError(
                    f"{where}: missing key {key!r} (expected an OpenCV calibration file with "
                    f"camera_matrix, distortion_coefficients, image_width, image_height)"
                )
            nodes[key] = node
        K = nodes["camera_matrix"].mat()
        if K is None:
            raise UserError(f"{where}: camera_matrix is not valid: expected a 3x3 !!opencv-matrix")
        d = nodes["distortion_coefficients"]
        dist = None
        if d is not None:
            dist = d.mat()
            if dist is None:
                raise UserError(f"{where}: distortion_coefficients is not valid: expected an !!opencv-matrix")
        sizes = []
        for key in ("image_width", "image_height"):
            n = nodes[key]
            if not (n.isInt() or n.isReal()):
                raise UserError(f"{where}: {key} is not valid: expected a positive integer (pixels)")
            sizes.append(n.real())
        return _from_K(where, sizes[0], sizes[1], K, dist)
    finally:
        fs.release()


def _from_ros(where: str, data: Any) -> CameraModel:
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a ROS camera_info YAML mapping")
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            raise UserError(
                f"{where}: missing key {key!r} (expected a ROS camera_info file with image_width, "
                f"image_height, camera_matrix, distortion_model, distortion_coefficients)"
            )
    model = data.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        raise UserError(f"{where}: distortion_model = {brief(model)} is not supported: expected plumb_bob")

    def matrix(key: str, shape: tuple[int, int] | None) -> np.ndarray | None:
        m = data.get(key)
        if m is None:
            return None
        values = m.get("data") if isinstance(m, dict) else m
        if not isinstance(values, list):
            raise UserError(f"{where}: {key} is not valid: expected {{rows, cols, data: [...]}}")
        arr = np.array([_num(where, f"{key}.data[{i}]", v) for i, v in enumerate(values)], dtype=np.float64)
        if shape is not None:
            if arr.size != shape[0] * shape[1]:
                raise UserError(f"{where}: {key}.data has {arr.size} numbers: expected {shape[0] * shape[1]}")
            arr = arr.reshape(shape)
        return arr

    K = matrix("camera_matrix", (3, 3))
    D = matrix("distortion_coefficients", None)
    return _from_K(where, data["image_width"], data["image_height"], K, D)


#: the largest distortion coefficient taken as a lens's: real ones stay within a few tens even for
#: fisheye-like lenses in the rational model; 1e10 is a typo that would fold the image
MAX_DISTORTION = 1e4

#: the largest image side a camera file may describe: no sensor has more pixels a side, and a
#: larger number is a typo (or a file meant to overflow the scaling to the frames)
MAX_SIDE_PX = 100_000

#: the horizontal field of view a pinhole camera file may give (and the most along the vertical
#: axis), in degrees: a 0.1 deg lens is a telescope (a 2000 mm lens on a small sensor still sees
#: more), and past 175 deg the pinhole model puts the image edge at infinity (a fisheye is
#: calibrated with a smaller focal length plus its distortion, well inside this); beyond either,
#: metres per pixel are nonsense
FOV_RANGE_DEG = (0.1, 175.0)

#: the largest ratio of fy to fx (or fx to fy): anamorphic lenses squeeze by 2 at most
MAX_PIXEL_ASPECT = 4.0


def _plausible(where: str, cam: CameraModel) -> CameraModel:
    """UserError (one line) for intrinsics no lens has: an image side over MAX_SIDE_PX, a
    horizontal field of view outside FOV_RANGE_DEG (a vertical one over its upper bound), pixels
    stretched by more than MAX_PIXEL_ASPECT, a principal point more than an image size outside the
    image, or a distortion coefficient beyond MAX_DISTORTION."""
    w, h = cam.width, cam.height
    if max(w, h) > MAX_SIDE_PX:
        raise UserError(
            f"{where}: the image size {_short(w)}x{_short(h)} px is not a camera's "
            f"(expected at most {MAX_SIDE_PX} px a side)"
        )
    lo, hi = FOV_RANGE_DEG
    for axis, side, f in (("horizontal", w, cam.fx), ("vertical", h, cam.fy)):
        fov = math.degrees(2.0 * math.atan2(side / 2.0, f))
        if fov > hi or (axis == "horizontal" and fov < lo):  # the vertical one follows fx by the pixel aspect
            raise UserError(
                f"{where}: f{'x' if axis == 'horizontal' else 'y'} = {f:g} px gives a {axis} field of view of "
                f"{fov:.3g} deg over {side} px (expected {lo:g} to {hi:g} deg: a focal length in pixels)"
            )
    if not 1.0 / MAX_PIXEL_ASPECT <= cam.fy / cam.fx <= MAX_PIXEL_ASPECT:
        raise UserError(
            f"{where}: fx = {cam.fx:g} and fy = {cam.fy:g} px differ by more than {MAX_PIXEL_ASPECT:g} times "
            "(expected nearly square pixels)"
        )
    if not (-w <= cam.cx <= 2 * w and -h <= cam.cy <= 2 * h):
        raise UserError(
            f"{where}: principal point ({cam.cx:g}, {cam.cy:g}) lies far outside the {w}x{h} image "
            "(expected cx, cy in pixels, near the image centre)"
        )
    big = [d for d in cam.dist if abs(d) > MAX_DISTORTION]
    if big:
        raise UserError(
            f"{where}: distortion coefficient {big[0]:g} is not a lens's (expected |k| <= {MAX_DISTORTION:g})"
        )
    return cam


def _short(n: int) -> str:
    return f"{n:.3g}" if n > 10**9 else str(n)


def load_camera(path: str | os.PathLike) -> CameraModel:
    """Read a camera file (see the module docstring for the formats). Bad files raise UserError."""
    return _plausible(os.fspath(path), _load_camera(path))


def _load_camera(path: str | os.PathLike) -> CameraModel:
    where = os.fspath(path)
    p = Path(where)
    if not p.is_file():
        raise UserError(f"{where}: no such camera file")
    try:
        text = read_text(p, where, encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise UserError(
            f"{where}: not a text file (expected a camera JSON, OpenCV YAML/XML or ROS camera_info YAML)"
        ) from None
    except OSError as e:
        raise UserError(f"{where}: cannot be read ({e.strerror or e})") from None
    head = text.lstrip()
    if head.startswith("{") or p.suffix.lower() == ".json":
        data = parse_json(text, where)
        return _from_json(where, data)
    if head.startswith("%YAML") or head.startswith("<?xml") or "!!opencv-matrix" in text or "<opencv_storage>" in text:
        return _from_filestorage(where, where)
    import yaml

    try:
        data = parse_yaml(text, where)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or "syntax error"
        raise UserError(f"{where}: not valid YAML{at}: {problem}") from None
    if isinstance(data, dict):
        if "image_width" in data or "camera_matrix" in data:
            return _from_ros(where, data)
        return _from_json(where, data)  # the JSON keys written as YAML
    raise UserError(f"{where}: not a camera file (expected a camera JSON, OpenCV YAML/XML or ROS camera_info YAML)")


def camera_to_dict(cam: CameraModel) -> dict[str, Any]:
    return {
        "width": int(cam.width),
        "height": int(cam.height),
        "fx": float(cam.fx),
        "fy": float(cam.fy),
        "cx": float(cam.cx),
        "cy": float(cam.cy),
        "dist": [float(v) for v in cam.dist],
    }


def save_camera(cam: CameraModel, path: str | os.PathLike) -> None:
    """Write ``cam`` as uavtune camera JSON (atomically: a temp file in the folder, then rename)."""
    from uavtune.io.presets import atomic_write_text

    atomic_write_text(Path(path), json.dumps(camera_to_dict(cam), indent=2) + "\n", what="camera file")


def camera_for_source(cam: CameraModel, width: int, height: int, *, where: str = "camera") -> CameraModel:
    """The camera for frames of ``width`` x ``height``.

    Same size: ``cam``. Same aspect ratio (within the rounding of a resize, one pixel): the
    camera scaled to the frames (:meth:`CameraModel.for_size`). Another aspect ratio: the
    calibration is for another sensor crop and cannot be used -> UserError."""
    width, height = int(width), int(height)
    if (width, height) == (cam.width, cam.height):
        return cam
    expected_h = cam.height * width / cam.width
    expected_w = cam.width * height / cam.height
    if abs(expected_h - height) <= 1.0 or abs(expected_w - width) <= 1.0:
        return cam.for_size(width, height)
    raise UserError(
        f"{where}: the camera is {cam.width}x{cam.height} (aspect {cam.width / cam.height:.3f}) "
        f"but the frames are {width}x{height} (aspect {width / height:.3f}): "
        f"expected a camera file for this image size or aspect ratio"
    )
