"""Pre-processing for the YOLO-family ONNX detectors: the settings (where each comes from), the
sidecar JSON and ONNX metadata that state them, and the frame -> input blob transform with its
coordinate mapping (:class:`Letterbox`).

Pre-processing, per setting, from the first of:

1. explicit statements: the model's metadata key ``uavtune`` (a JSON object with the sidecar's
   keys) or a sidecar JSON next to the model (``model.onnx`` -> ``model.json``); when both
   state a key differently, loading fails (one line naming both);
2. conventions implied by the metadata: Ultralytics exports (metadata ``names`` with ``stride``
   or an Ultralytics ``author``) mean letterbox centred, pad 114, RGB, 1/255, and ``imgsz``;
3. the defaults of the layout's family (stated here):
   - yolov5 / yolov8 / e2e (Ultralytics): letterbox centred, pad 114, RGB, scale 1/255;
   - yolox, yolox_decoded (Megvii YOLOX, legacy=False): letterbox top-left, pad 114, BGR, scale 1
     (0..255);
   - fastestdet: plain resize (stretch), BGR, scale 1/255.

Sidecar keys (unknown keys are an error): ``layout`` (auto or one of the layouts of
:mod:`.layouts`), ``input_size`` (N or [width, height]), ``resize`` (letterbox|stretch), ``pad``
(center|topleft), ``pad_value``, ``channels`` (rgb|bgr), ``scale``, ``mean`` and ``std`` (3 numbers
each, applied after ``scale``: (x * scale - mean) / std, in the network's channel order),
``strides`` (list), ``names`` (class names), ``note``.

Coordinates: :meth:`Letterbox.to_frame` maps the network's continuous box edges back through the
letterbox/resize into frame pixels with the project's convention (integer coordinates are pixel
centres, as in CameraModel), i.e. minus half a pixel.
"""

from __future__ import annotations

import ast
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..base import InputError
from .layouts import LAYOUTS

SIDECAR_KEYS = (
    "layout",
    "input_size",
    "resize",
    "pad",
    "pad_value",
    "channels",
    "scale",
    "mean",
    "std",
    "strides",
    "names",
    "uav_classes",
    "note",
)


@dataclass(frozen=True)
class Preprocess:
    resize: str = "letterbox"  # letterbox | stretch
    pad: str = "center"  # center | topleft (letterbox only)
    pad_value: float = 114.0  # in input pixel units (before scale)
    channels: str = "rgb"  # rgb | bgr: the order the network wants
    scale: float = 1.0 / 255.0
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (1.0, 1.0, 1.0)


FAMILY_DEFAULTS = {
    "ultralytics": Preprocess("letterbox", "center", 114.0, "rgb", 1.0 / 255.0),
    "yolox": Preprocess("letterbox", "topleft", 114.0, "bgr", 1.0),
    "fastestdet": Preprocess("stretch", "center", 0.0, "bgr", 1.0 / 255.0),
}
FAMILY_OF = {
    "yolov5": "ultralytics",
    "yolov8": "ultralytics",
    "e2e": "ultralytics",
    "yolox": "yolox",
    "yolox_decoded": "yolox",
    "yolov8_transposed": "ultralytics",
    "fastestdet": "fastestdet",
}
PRE_KEYS = ("resize", "pad", "pad_value", "channels", "scale", "mean", "std")


@dataclass
class Letterbox:
    """How frame pixels map to network pixels: x_net = x_frame_cont * sx + px (continuous)."""

    sx: float
    sy: float
    px: float
    py: float
    frame_w: int
    frame_h: int

    def to_frame(self, boxes_net: np.ndarray) -> np.ndarray:
        """(N,4) continuous network x1,y1,x2,y2 -> frame pixels (pixel-centre convention)."""
        b = np.asarray(boxes_net, np.float64).reshape(-1, 4).copy()
        b[:, [0, 2]] = (b[:, [0, 2]] - self.px) / self.sx - 0.5
        b[:, [1, 3]] = (b[:, [1, 3]] - self.py) / self.sy - 0.5
        return b


# -- the frame -> the network's input -----------------------------------------------------------
def preprocess(
    image: np.ndarray, size: tuple[int, int], pre: Preprocess, *, nhwc: bool = False, dtype=np.float32
) -> tuple[np.ndarray, Letterbox]:
    """A frame (BGR uint8, or grey) -> the network's input blob and the coordinate mapping."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 1 or img.shape[1] < 1:
        raise InputError(f"frame of shape {tuple(img.shape)}: expected an HxWx3 BGR image")
    h, w = img.shape[:2]
    W, H = size
    if pre.resize == "stretch":
        canvas = cv2.resize(img, (W, H), interpolation=cv2.INTER_LINEAR) if (w, h) != (W, H) else img
        lb = Letterbox(W / w, H / h, 0.0, 0.0, w, h)
    else:
        r = min(W / w, H / h)
        nw, nh = max(1, int(round(w * r))), max(1, int(round(h * r)))
        if pre.pad == "center":
            left, top = int(round((W - nw) / 2 - 0.1)), int(round((H - nh) / 2 - 0.1))
        else:
            left = top = 0
        resized = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nw, nh) != (w, h) else img
        if (nw, nh) == (W, H):
            canvas = resized
        else:
            canvas = np.full((H, W, 3), np.uint8(np.clip(round(pre.pad_value), 0, 255)), np.uint8)
            canvas[top : top + nh, left : left + nw] = resized
        lb = Letterbox(nw / w, nh / h, float(left), float(top), w, h)
    if pre.channels == "rgb":
        canvas = cv2.cvtColor(canvas, cv2.COLOR_BGR2RGB)
    x = canvas.astype(np.float32)
    if pre.scale != 1.0:
        x *= np.float32(pre.scale)
    if pre.mean != (0.0, 0.0, 0.0) or pre.std != (1.0, 1.0, 1.0):
        x = (x - np.asarray(pre.mean, np.float32)) / np.asarray(pre.std, np.float32)
    blob = x[None] if nhwc else np.ascontiguousarray(x.transpose(2, 0, 1))[None]
    return blob.astype(dtype, copy=False), lb


# -- sidecar / metadata ------------------------------------------------------------------------------
def _bad(where: str, key: str, value: Any, expected: str) -> InputError:
    return InputError(f"{where}: {key} = {value!r} is not valid: expected {expected}")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def parse_statements(d: Any, where: str) -> dict[str, Any]:
    """Validate a sidecar / ``uavtune`` metadata object; return the settings it states."""
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected a JSON object with keys {', '.join(SIDECAR_KEYS)}")
    out: dict[str, Any] = {}
    for key, v in d.items():
        if key not in SIDECAR_KEYS:
            raise InputError(f"{where}: unknown key {key!r} (known: {', '.join(SIDECAR_KEYS)})")
        if key == "layout":
            if v not in ("auto",) + LAYOUTS:
                raise _bad(where, key, v, "one of auto, " + ", ".join(LAYOUTS))
            if v != "auto":
                out[key] = v
        elif key == "input_size":
            if _number(v) and v == int(v) and v > 0:
                out[key] = (int(v), int(v))
            elif isinstance(v, list) and len(v) == 2 and all(_number(x) and x == int(x) and x > 0 for x in v):
                out[key] = (int(v[0]), int(v[1]))
            else:
                raise _bad(where, key, v, "a positive integer or [width, height]")
        elif key == "resize":
            if v not in ("letterbox", "stretch"):
                raise _bad(where, key, v, "letterbox or stretch")
            out[key] = v
        elif key == "pad":
            if v not in ("center", "topleft"):
                raise _bad(where, key, v, "center or topleft")
            out[key] = v
        elif key == "channels":
            if not isinstance(v, str) or v.lower() not in ("rgb", "bgr"):
                raise _bad(where, key, v, "rgb or bgr")
            out[key] = v.lower()
        elif key in ("pad_value", "scale"):
            if not _number(v) or (key == "scale" and v <= 0):
                raise _bad(where, key, v, "a positive number" if key == "scale" else "a number")
            out[key] = float(v)
        elif key in ("mean", "std"):
            if not (isinstance(v, list) and len(v) == 3 and all(_number(x) for x in v)) or (
                key == "std" and any(x <= 0 for x in v)
            ):
                raise _bad(where, key, v, "a list of 3 numbers" + (" > 0" if key == "std" else ""))
            out[key] = tuple(float(x) for x in v)
        elif key == "strides":
            if not (isinstance(v, list) and v and all(_number(x) and x == int(x) and x > 0 for x in v)):
                raise _bad(where, key, v, "a list of positive integers, e.g. [8, 16, 32]")
            out[key] = tuple(int(x) for x in v)
        elif key == "names":
            if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
                raise _bad(where, key, v, "a list of class names")
            out[key] = list(v)
        elif key == "uav_classes":
            if not (isinstance(v, list) and v and all(_number(x) and x == int(x) and x >= 0 for x in v)):
                raise _bad(where, key, v, "a non-empty list of class ids, e.g. [0]")
            out[key] = [int(x) for x in v]
        # note: free text
    return out


def sidecar_path(model_path: str | os.PathLike) -> Path:
    p = Path(model_path)
    return p.with_suffix(".json")


def read_sidecar(model_path: str | os.PathLike) -> dict[str, Any]:
    """The settings a sidecar JSON next to the model states ({} when there is none)."""
    sp = sidecar_path(model_path)
    if not sp.is_file():
        return {}
    try:
        d = json.loads(sp.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{sp}: cannot read the model's sidecar JSON ({str(e).splitlines()[0]})") from None
    return parse_statements(d, str(sp))


def metadata_settings(meta: dict[str, str], where: str) -> tuple[dict[str, Any], dict[str, Any], str]:
    """(explicit statements, implied settings, description) from ONNX custom metadata."""
    explicit: dict[str, Any] = {}
    implied: dict[str, Any] = {}
    desc = ""
    if "uavtune" in meta:
        try:
            d = json.loads(meta["uavtune"])
        except ValueError as e:
            raise InputError(f"{where}: metadata 'uavtune' is not JSON ({e})") from None
        explicit = parse_statements(d, f"{where}: metadata 'uavtune'")
        desc = "uavtune metadata"
    ultra = "names" in meta and ("stride" in meta or "ultralytics" in meta.get("author", "").lower())
    if ultra:
        pre = FAMILY_DEFAULTS["ultralytics"]
        implied.update({k: getattr(pre, k) for k in PRE_KEYS})
        try:
            names = ast.literal_eval(meta["names"])
            if isinstance(names, dict):
                names = [str(names[k]) for k in sorted(names)]
            if isinstance(names, list):
                implied["names"] = [str(x) for x in names]
        except (ValueError, SyntaxError):
            pass
        if "imgsz" in meta:
            try:
                sz = ast.literal_eval(meta["imgsz"])
                if isinstance(sz, int):
                    implied["input_size"] = (sz, sz)
                elif isinstance(sz, (list, tuple)) and len(sz) == 2:
                    implied["input_size"] = (int(sz[1]), int(sz[0]))  # Ultralytics: [h, w]
            except (ValueError, SyntaxError):
                pass
        desc = (desc + ", " if desc else "") + "Ultralytics metadata"
    return explicit, implied, desc
