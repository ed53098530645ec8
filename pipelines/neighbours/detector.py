"""YOLO-family ONNX detectors on onnxruntime, the output layout recognised from the shapes.

The layouts and how each is recognised and decoded are listed in :mod:`.layouts`; the
pre-processing settings (explicit statements in the model's metadata or a sidecar JSON next to
the model, else the conventions its metadata implies, else the layout family's defaults) and the
sidecar keys in :mod:`.preprocess`.

Nothing is guessed silently. Raw and decoded ``[1, N, 5+nc]`` outputs have the same shape, so a
probe inference at load time (a deterministic synthetic image) tells them apart: raw outputs
have xy offsets of a few cells at most, decoded ones lie within a few strides of their anchor
cell's centre. When neither (or both) holds, or scores are outside [0, 1] (logits), or no output
matches a layout, loading fails with one line naming the shapes seen. A sidecar (see
:mod:`.preprocess`) may force ``"layout"``; the shapes must still agree. One ambiguity is left,
knowingly: a YOLOX head transposed to ``[1, 5+nc, N]`` (no exporter writes that) would read as
YOLOv8 with one class more.

Output: :class:`Detections`, boxes in frame pixels with the project's convention (integer
coordinates are pixel centres, as in CameraModel), i.e. the network's continuous box edges mapped
back through the letterbox/resize, minus half a pixel; scores and NMS as :mod:`.layouts`
describes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..base import InputError
from .layouts import (
    STRIDE_SETS,
    anchor_grid,
    decode_e2e,
    decode_fastestdet,
    decode_obj,
    decode_v8,
    decode_yolox,
    iou_matrix,
    n_cells,
    nms,
)
from .preprocess import (
    FAMILY_DEFAULTS,
    FAMILY_OF,
    PRE_KEYS,
    Letterbox,
    Preprocess,
    metadata_settings,
    preprocess,
    read_sidecar,
    sidecar_path,
)
from .tiles import merge_tiles, plan_tiles, tile_windows

__all__ = ["Detections", "Detector", "iou_matrix", "tile_windows"]

DEFAULT_DYNAMIC_SIZE = 640
MAX_CANDIDATES = 300  # best-scoring boxes handed to NMS

_EXPECTED = (
    "expected YOLOv5/v7 [1,N,5+nc], YOLOv8/11 [1,4+nc,N], end-to-end [1,K,6], "
    "YOLOX [1,N,5+nc] or FastestDet [1,5+nc,H/16,W/16]"
)


@dataclass
class Detections:
    """Boxes in frame pixels: x1, y1, x2, y2 (pixel-centre convention), score, class id."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    #: the verifier's P(UAV) per box (uavtune.pipelines.neighbours.verifier), when it has run
    verify: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.scores)

    def subset(self, mask) -> Detections:
        v = None if self.verify is None else np.asarray(self.verify)[mask]
        return Detections(self.boxes[mask], self.scores[mask], self.classes[mask], v)

    def plausible(self, width: int, height: int) -> tuple[Detections, int]:
        """The boxes a frame of ``width`` x ``height`` can hold, and how many others were dropped:
        non-finite coordinates or scores, an empty or inverted box, a centre more than half a frame
        outside the image, a side over twice the frame's (a broken model or detector, never a UAV)."""
        if not len(self):
            return self, 0
        b = np.asarray(self.boxes, np.float64).reshape(-1, 4)
        s = np.asarray(self.scores, np.float64)
        with np.errstate(invalid="ignore", over="ignore"):
            w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
            cu, cv = 0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])
            ok = np.all(np.isfinite(b), axis=1) & np.isfinite(s)
            ok &= (w > 0) & (h > 0) & (w <= 2 * width) & (h <= 2 * height)
            ok &= (cu >= -0.5 * width) & (cu <= 1.5 * width) & (cv >= -0.5 * height) & (cv <= 1.5 * height)
        n_bad = int(np.count_nonzero(~ok))
        return (self if n_bad == 0 else self.subset(ok)), n_bad


def _probe_image(width: int, height: int) -> np.ndarray:
    """A deterministic, natural-looking BGR image (smooth noise and a few shapes)."""
    rng = np.random.default_rng(12345)
    img = np.zeros((height, width, 3), np.float32)
    for cell, amp in ((64, 90.0), (16, 40.0), (4, 15.0)):
        small = rng.standard_normal((max(2, height // cell + 2), max(2, width // cell + 2), 3)).astype(np.float32)
        img += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    img += 120.0
    for _ in range(6):
        c = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        cv2.circle(
            img, c, int(rng.integers(4, max(5, width // 8))), tuple(float(x) for x in rng.uniform(0, 255, 3)), -1
        )
    return np.clip(img, 0, 255).astype(np.uint8)


def _shape_text(shapes: Sequence[tuple]) -> str:
    return ", ".join("[" + ",".join(str(d) for d in s) + "]" for s in shapes)


def onnx_source(path: str) -> str | bytes:
    """What ``onnxruntime.InferenceSession`` is given for the model file at ``path``: the name, or the
    file's bytes when the name is not valid UTF-8 (onnxruntime takes only UTF-8 names, and refused
    such a file as "incompatible constructor arguments", as if it were no model)."""
    try:
        path.encode("utf-8")
    except UnicodeEncodeError:
        return Path(path).read_bytes()
    return path


def _first_line(e: BaseException) -> str:
    s = str(e).strip().splitlines()
    s = s[0] if s else type(e).__name__
    return s if len(s) <= 160 else s[:157] + "..."


class Detector:
    """A YOLO-family ONNX model. ``detect(image_bgr, confidence, classes, nms_iou)``.

    Attributes after loading: ``layout``, ``nc``, ``input_size`` (width, height), ``strides``,
    ``pre`` (Preprocess), ``sources`` (where each pre-processing setting came from),
    ``names`` (class names or None), ``uav_classes`` (the classes the model declares as UAVs, or
    None: a model that declares them has other classes, e.g. birds and aircraft, that compete with
    them: see :meth:`detect_uavs`), ``threads``."""

    def __init__(self, path: str | os.PathLike, *, threads: int = 2, input_size: int = 0):
        self.path = str(path)
        self.threads = int(threads)
        p = Path(self.path)
        if not p.is_file():
            raise InputError(f"{self.path}: model file not found")
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = max(1, self.threads)
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(onnx_source(self.path), so, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise InputError(f"{self.path}: not a usable ONNX model ({_first_line(e)})") from None

        # input tensor
        ins = self.session.get_inputs()
        if len(ins) != 1:
            raise InputError(
                f"{self.path}: expected one image input, the model has {len(ins)} ({', '.join(i.name for i in ins)})"
            )
        inp = ins[0]
        self.input_name = inp.name
        shp = list(inp.shape)
        if len(shp) != 4:
            raise InputError(f"{self.path}: input {inp.name} has shape {shp}: expected [1,3,H,W] (or [1,H,W,3])")
        if shp[1] == 3:
            self.nhwc = False
            fh, fw = shp[2], shp[3]
        elif shp[3] == 3:
            self.nhwc = True
            fh, fw = shp[1], shp[2]
        else:
            raise InputError(
                f"{self.path}: input {inp.name} has shape {shp}: expected 3 colour channels ([1,3,H,W] or [1,H,W,3])"
            )
        self.input_dtype = np.float16 if "float16" in inp.type else np.float32
        if "float" not in inp.type:
            raise InputError(f"{self.path}: input {inp.name} is {inp.type}: expected a float tensor")
        fixed = isinstance(fh, int) and isinstance(fw, int) and fh > 0 and fw > 0

        # statements
        meta = dict(self.session.get_modelmeta().custom_metadata_map or {})
        explicit_md, implied, md_desc = metadata_settings(meta, self.path)
        side = read_sidecar(self.path)
        side_path = str(sidecar_path(self.path))
        for k in set(explicit_md) & set(side):
            if explicit_md[k] != side[k]:
                raise InputError(
                    f"{side_path}: {k} = {side[k]!r} contradicts the model's metadata ({explicit_md[k]!r})"
                )
        stated: dict[str, Any] = {}
        self.sources: dict[str, str] = {}
        for k, v in implied.items():
            stated[k] = v
            self.sources[k] = "metadata (Ultralytics convention)"
        for k, v in side.items():
            stated[k] = v
            self.sources[k] = f"sidecar {Path(side_path).name}"
        for k, v in explicit_md.items():
            stated[k] = v
            self.sources[k] = "metadata 'uavtune'"
        self.names = stated.get("names")
        self.uav_classes = stated.get("uav_classes")
        self.metadata_desc = md_desc

        # input size
        req = int(input_size or 0)
        if fixed:
            size = (int(fw), int(fh))
            if req and (req, req) != size:
                raise InputError(
                    f"{self.path}: the model takes a fixed {size[0]}x{size[1]} input; "
                    f"input_size={req} cannot be used (0 = the model's own)"
                )
            if (
                "input_size" in stated
                and stated["input_size"] != size
                and self.sources["input_size"] != "metadata (Ultralytics convention)"
            ):
                raise InputError(
                    f"{self.path}: {self.sources['input_size']} states input_size "
                    f"{stated['input_size'][0]}x{stated['input_size'][1]} but the model takes "
                    f"{size[0]}x{size[1]}"
                )
            self.sources["input_size"] = "model input shape"
        else:
            if req:
                size = (req, req)
                self.sources["input_size"] = "input_size parameter"
            elif "input_size" in stated:
                size = stated["input_size"]
            else:
                size = (DEFAULT_DYNAMIC_SIZE, DEFAULT_DYNAMIC_SIZE)
                self.sources["input_size"] = f"default {DEFAULT_DYNAMIC_SIZE} (dynamic input)"
            mult = max(stated.get("strides", (32,)))
            if size[0] % mult or size[1] % mult:
                raise InputError(
                    f"{self.path}: input size {size[0]}x{size[1]} is not a multiple of "
                    f"{mult} (the model's largest stride)"
                )
        self.input_size = size

        # layout: shapes first, then the values of a probe inference
        self._stated = stated
        W, H = size
        forced = stated.get("layout")
        outs = self._probe(self._pre_for(forced or "yolov5"))
        shapes = [tuple(o.shape) for o in outs]
        cands = []
        for i, o in enumerate(outs):
            c = self._candidates(o.shape, W, H, stated.get("strides"))
            if forced:
                want = "obj-cells" if forced in ("yolox", "yolox_decoded", "yolov8_transposed") else forced
                c = [x for x in c if x[0] == want]
            cands += [(i,) + x for x in c]
        if not cands:
            what = (
                f"layout {forced!r} ({self.sources.get('layout')}) does not fit the shapes: "
                if forced
                else "cannot recognise the output layout: "
            )
            raise InputError(f"{self.path}: {what}outputs {_shape_text(shapes)} for input {W}x{H}; {_EXPECTED}")
        if len(cands) > 1:
            raise InputError(
                f"{self.path}: several outputs look like detections ({_shape_text(shapes)}); cannot tell which to use"
            )
        self.output_index, kind, self.nc, self.strides = cands[0]
        self.output_name = self.session.get_outputs()[self.output_index].name
        self.output_shape = shapes[self.output_index]
        if kind == "obj-cells":
            # raw YOLOX, or decoded (a YOLOX export with decode_in_inference): the values tell
            o = self._probe(self._pre_for("yolox"))[self.output_index][0]
            kind = self._raw_or_decoded(o, W, H, self.strides)
            if kind == "yolox_decoded":
                kind = self._decoded_which(forced)
            if kind == "yolov8_transposed":
                self.nc = self.output_shape[2] - 4
            if forced and forced != kind:
                raise InputError(
                    f"{self.path}: {self.sources.get('layout')} states layout {forced!r} but "
                    f"output {_shape_text([self.output_shape])} holds {kind!r} values"
                )
        self.layout = kind
        self.sources.setdefault("layout", "output shapes")
        self.pre = self._pre_for(kind)
        self._check_values(self._probe(self.pre)[self.output_index])
        if self.names is not None and self.nc is not None and len(self.names) != self.nc:
            raise InputError(
                f"{self.path}: {self.sources.get('names')} lists {len(self.names)} class names, "
                f"the output has {self.nc} classes"
            )
        if self.uav_classes is not None and self.nc is not None:
            bad = [c for c in self.uav_classes if c >= self.nc]
            if bad:
                raise InputError(
                    f"{self.path}: {self.sources.get('uav_classes')} declares uav_classes "
                    f"{','.join(map(str, bad))}, but the output has {self.nc} classes (0..{self.nc - 1})"
                )
        if kind == "yolox":
            self._grid, self._stride = anchor_grid(W, H, self.strides)
        else:
            self._grid = self._stride = None

    # -- loading helpers -----------------------------------------------------------------------------
    def _pre_for(self, layout: str) -> Preprocess:
        base = FAMILY_DEFAULTS[FAMILY_OF[layout]]
        kw = {}
        for k in PRE_KEYS:
            if k in self._stated:
                kw[k] = self._stated[k]
            else:
                self.sources[k] = f"default ({FAMILY_OF[layout]} convention)"
        return replace(base, **kw)

    def _probe(self, pre: Preprocess) -> list[np.ndarray]:
        W, H = self.input_size
        blob, _ = preprocess(_probe_image(W, H), (W, H), pre, nhwc=self.nhwc, dtype=self.input_dtype)
        try:
            outs = self.session.run(None, {self.input_name: blob})
        except Exception as e:
            raise InputError(f"{self.path}: the model cannot take a {W}x{H} input ({_first_line(e)})") from None
        return [np.asarray(o, np.float32) for o in outs]

    def _candidates(self, shape: tuple, W: int, H: int, strides_stated) -> list[tuple]:
        """(kind, nc, strides) for every layout the shape fits."""
        out = []
        sets = [tuple(strides_stated)] if strides_stated else list(STRIDE_SETS)
        if len(shape) == 4 and shape[0] == 1:
            c, gh, gw = shape[1:]
            if c >= 6 and gh * 16 == H and gw * 16 == W:
                out.append(("fastestdet", c - 5, (16,)))
            return out
        if len(shape) != 3 or shape[0] != 1:
            return out
        a, c = shape[1], shape[2]
        anchor_counts = False
        for S in sets:
            n = n_cells(W, H, S)
            if a == 3 * n and c >= 6:
                out.append(("yolov5", c - 5, S))
                anchor_counts = True
            if a == n and c >= 6:
                out.append(("obj-cells", c - 5, S))
                anchor_counts = True
            if c == n and a >= 5:
                out.append(("yolov8", a - 4, S))
                anchor_counts = True
        if c == 6 and not anchor_counts and a >= 1:
            out.append(("e2e", None, ()))
        if len(out) > 1:
            kinds = ", ".join(k for k, _, _ in out)
            raise InputError(
                f"{self.path}: output [{','.join(map(str, shape))}] fits several layouts "
                f'({kinds}) for input {W}x{H}; state "layout" in {sidecar_path(self.path).name}'
            )
        return out

    def _raw_or_decoded(self, o: np.ndarray, W: int, H: int, strides) -> str:
        g, s = anchor_grid(W, H, strides)
        x, y = o[:, 0], o[:, 1]
        raw_like = np.percentile(np.abs(x), 99) < 4.0 and np.percentile(np.abs(y), 99) < 4.0
        dx = np.abs(x - (g[:, 0] + 0.5) * s) / s
        dy = np.abs(y - (g[:, 1] + 0.5) * s) / s
        dec_like = np.median(dx) < 3.0 and np.median(dy) < 3.0 and float(np.median(o[:, 2])) > 0
        if raw_like and not dec_like:
            return "yolox"
        if dec_like and not raw_like:
            return "yolox_decoded"
        raise InputError(
            f"{self.path}: output {_shape_text([self.output_shape])} has one box per "
            f"cell but its values are neither raw YOLOX offsets nor decoded pixels "
            f"(p99 |x| {np.percentile(np.abs(x), 99):.3g}, median cell offset {np.median(dx):.3g}); "
            f'state "layout" in {sidecar_path(self.path).name}'
        )

    def _decoded_which(self, forced) -> str:
        """[1, cells, C] of decoded pixel boxes: a YOLOX export with decode_in_inference (C = 5 + nc)
        or a transposed YOLOv8 (C = 4 + nc). The shape cannot tell; a stated layout or the number
        of class names can."""
        C = self.output_shape[2]
        if forced in ("yolox_decoded", "yolov8_transposed"):
            return forced
        if self.names is not None and len(self.names) in (C - 4, C - 5):
            return "yolov8_transposed" if len(self.names) == C - 4 else "yolox_decoded"
        raise InputError(
            f"{self.path}: output {_shape_text([self.output_shape])} holds decoded boxes, one per "
            f"cell: a decoded YOLOX ({C - 5} classes) or a transposed YOLOv8 ({C - 4} classes); "
            f'state "layout" (yolox_decoded or yolov8_transposed) or "names" in '
            f"{sidecar_path(self.path).name}"
        )

    def _check_values(self, out: np.ndarray) -> None:
        o = out[0]
        where = f"{self.path}: output {_shape_text([self.output_shape])} ({self.layout})"
        if self.layout in ("yolov5", "yolox", "yolox_decoded", "yolov8_transposed"):
            sc = o[:, 4:]
        elif self.layout == "yolov8":
            sc = o[4:]
            W, H = self.input_size
            g, s = anchor_grid(W, H, self.strides)
            dx = np.abs(o[0] - (g[:, 0] + 0.5) * s) / s
            if not np.median(dx) < 8.0:
                raise InputError(
                    f"{where}: box centres are not near their anchor cells (median offset "
                    f"{np.median(dx):.3g} cells): not decoded YOLOv8 boxes"
                )
        elif self.layout == "e2e":
            sc = o[:, 4:5]
            cl = o[:, 5]
            if np.any(np.abs(cl - np.round(cl)) > 1e-3) or np.any(cl < -1e-3):
                raise InputError(
                    f"{where}: column 6 holds non-integer values: not class ids of x1,y1,x2,y2,score,class"
                )
            self.nc = None
        else:
            sc = np.concatenate([o[0:1].ravel(), o[5:].ravel()])
        if sc.size and (float(np.min(sc)) < -1e-3 or float(np.max(sc)) > 1.0 + 1e-3):
            raise InputError(
                f"{where}: scores outside [0, 1] (min {float(np.min(sc)):.3g}, max "
                f"{float(np.max(sc)):.3g}): logits, not probabilities"
            )

    # -- running --------------------------------------------------------------------------------------
    def check_classes(self, classes: Sequence[int] | None) -> None:
        if classes is None or self.nc is None:
            return
        bad = [c for c in classes if not 0 <= c < self.nc]
        if bad:
            raise InputError(
                f"{self.path}: classes {','.join(map(str, bad))} do not exist: the model has "
                f"{self.nc} classes (0..{self.nc - 1})"
            )

    def preprocess(self, image: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        return preprocess(image, self.input_size, self.pre, nhwc=self.nhwc, dtype=self.input_dtype)

    def infer(self, blob: np.ndarray) -> np.ndarray:
        return np.asarray(self.session.run([self.output_name], {self.input_name: blob})[0], np.float32)

    def decode(
        self, out: np.ndarray, lb: Letterbox, *, confidence: float, classes: Sequence[int] | None, nms_iou: float
    ) -> Detections:
        cls = None if classes is None else np.asarray(sorted(set(int(c) for c in classes)), np.int64)
        o = out[0]
        W, H = self.input_size
        if self.layout in ("yolov5", "yolox_decoded"):
            b, s, c = decode_obj(o, confidence, cls)
        elif self.layout == "yolox":
            b, s, c = decode_yolox(o, self._grid, self._stride, confidence, cls)
        elif self.layout == "yolov8":
            b, s, c = decode_v8(o, confidence, cls)
        elif self.layout == "yolov8_transposed":
            b, s, c = decode_v8(o.T, confidence, cls)
        elif self.layout == "e2e":
            b, s, c = decode_e2e(o, confidence, cls)
        else:
            b, s, c = decode_fastestdet(o, W, H, confidence, cls)
        if len(s) > MAX_CANDIDATES:
            top = np.argsort(-s, kind="stable")[:MAX_CANDIDATES]
            b, s, c = b[top], s[top], c[top]
        if len(s) > 1:
            k = nms(b, s, nms_iou)
            b, s, c = b[k], s[k], c[k]
        return Detections(lb.to_frame(b), np.asarray(s, np.float64), np.asarray(c, np.int64))

    def detect(
        self,
        image: np.ndarray,
        *,
        confidence: float = 0.3,
        classes: Sequence[int] | None = None,
        nms_iou: float = 0.45,
        tile_scale: float = 0.0,
        timer=None,
    ) -> Detections:
        """The boxes of one frame. With ``tile_scale`` > 0 a frame larger than the network input
        times ``tile_scale`` is also cut into overlapping tiles of that size (:func:`tile_windows`),
        each detected at that scale, besides the whole frame in one pass (which finds what is
        larger than a tile); :func:`merge_tiles` joins them. A frame within that size, or
        ``tile_scale`` 0: the whole frame in one pass only."""
        wins = self.tiles(image.shape[1], image.shape[0], tile_scale)
        parts = []
        for win in [None, *wins]:
            part = image if win is None else image[win[1] : win[3], win[0] : win[2]]
            blob, lb = self.preprocess(part)
            if timer is not None:
                timer.lap("preprocess")
            out = self.infer(blob)
            if timer is not None:
                timer.lap("inference")
            det = self.decode(out, lb, confidence=confidence, classes=classes, nms_iou=nms_iou)
            if win is not None and len(det):
                det.boxes = det.boxes + np.asarray([win[0], win[1], win[0], win[1]], np.float64)
            parts.append((det.boxes, det.scores, det.classes, win))
            if timer is not None:
                timer.lap("decode")
        if not wins:
            return det
        tile = (max(w[2] - w[0] for w in wins), max(w[3] - w[1] for w in wins))
        det = Detections(*merge_tiles(parts, image.shape[1], image.shape[0], tile, nms_iou, MAX_CANDIDATES))
        if timer is not None:
            timer.lap("decode")
        return det

    def tiles(self, width: int, height: int, tile_scale: float) -> list[tuple[int, int, int, int]]:
        """The tiles :meth:`detect` cuts a ``width`` x ``height`` frame into at ``tile_scale``
        (none when the frame fits in one tile or ``tile_scale`` is 0); at most MAX_TILES, the tiles
        growing by a quarter at a time until they fit."""
        return list(plan_tiles(int(width), int(height), tuple(self.input_size), float(tile_scale)))

    def detect_uavs(
        self, image: np.ndarray, *, confidence: float = 0.3, nms_iou: float = 0.45, tile_scale: float = 0.0, timer=None
    ) -> tuple[Detections, Detections]:
        """(UAVs, the rest) for a model that declares ``uav_classes``: every class is decoded, each
        cell keeps its best class and the class-agnostic NMS runs over all of them, so a box the
        model finds more bird- than drone-like suppresses the drone box on the same object; then
        the boxes split by class. For a model without ``uav_classes``: (every box, none)."""
        det = self.detect(
            image, confidence=confidence, classes=None, nms_iou=nms_iou, tile_scale=tile_scale, timer=timer
        )
        if self.uav_classes is None or not len(det):
            return det, det.subset(np.zeros(len(det), bool))
        uav = np.isin(det.classes, self.uav_classes)
        return det.subset(uav), det.subset(~uav)

    def describe(self) -> str:
        W, H = self.input_size
        pre = self.pre
        how = f"{pre.resize}" + (f" {pre.pad} pad {pre.pad_value:g}" if pre.resize == "letterbox" else "")
        nc = "?" if self.nc is None else str(self.nc)
        return (
            f"{Path(self.path).name}: {self.layout}, {nc} classes, input {W}x{H}, {how}, "
            f"{pre.channels.upper()}, scale {pre.scale:g}, {self.threads} thread(s)"
        )
