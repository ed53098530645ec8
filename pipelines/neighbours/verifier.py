"""A second look at each detection: is this patch a UAV, or a bird, an aircraft, a twig, a cloud?

The detector sees the frame shrunk to its input (320x256 for the bundled model, half of a 640x512
frame), where a distant aircraft of a few pixels and a drone of a few pixels look alike. The
verifier looks again at every box the tracker receives, at the frame's own resolution: a square
patch around the box centre, ``context`` times the box's longer side (at least ``min_side_px``),
resampled to ``patch`` x ``patch`` pixels, through a small classifier that gives the probability
that the patch shows a UAV. The tracker averages these probabilities over each track's detections
(tracking.py: ``verify``), so a track is judged on its whole history, not on one frame.

A model may look at the box at several scales at once: ``context`` is then a list (such as
1.25 and 3; the bundled verifier uses one scale, 1.25, see the model card), and its patches are
stacked along the channels, three per scale, all centred on the box. The tight patch resolves a
drone of a few pixels; a wide one shows what the detector's box may have cut off (an aeroplane's
wings around the fuselage it boxed, a helicopter's rotor above its cabin) and the sky or ground
around it. The wider patches keep
their ratio to the first one at the ``min_side_px`` floor too, so every scale of a tiny box is
the same picture a larger box would give, only closer.

The model is an ONNX file with one input ``patches`` ``[N, 3 K, P, P]`` (float, BGR, 0-255, K
scales; any normalisation is inside the graph) and one output ``p_uav`` ``[N]`` in [0, 1]; its
metadata key ``uavtune_verifier`` holds ``{"patch": P, "context": c or [c1, ..., cK],
"min_side_px": m}``. The training command and the measured figures are in the model card
(docs/detector.md).
"""

from __future__ import annotations

import json
import os

import cv2
import numpy as np

from ..base import InputError
from .detector import onnx_source

#: the patch settings of a model that states none
DEFAULTS = {"patch": 32, "context": 2.5, "min_side_px": 16.0}


def patch_sides(boxes: np.ndarray, context: float, min_side_px: float) -> np.ndarray:
    """The side (frame pixels) of the square patch around each box."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    side = np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) + 1.0  # pixel-centre boxes: +1 = the pixel extent
    return np.maximum(context * side, min_side_px)


def scale_patches(
    image: np.ndarray, boxes: np.ndarray, patch: int, contexts: tuple[float, ...], min_side_px: float
) -> np.ndarray:
    """``(N, 3 K, patch, patch)`` patches at the K ``contexts`` (module docstring): the floor of the
    k-th scale is ``min_side_px * contexts[k] / contexts[0]``."""
    c0 = contexts[0]
    return np.concatenate([crop_patches(image, boxes, patch, c, min_side_px * c / c0) for c in contexts], axis=1)


def crop_patches(image: np.ndarray, boxes: np.ndarray, patch: int, context: float, min_side_px: float) -> np.ndarray:
    """``(N, 3, patch, patch)`` float32 patches (BGR, 0-255) centred on the boxes (pixel-centre
    convention). Outside the image the border pixels repeat, so a box at the edge gets a patch of
    the same scale as one in the middle."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    out = np.empty((len(b), 3, patch, patch), np.float32)
    sides = patch_sides(b, context, min_side_px)
    for i, (x1, y1, x2, y2) in enumerate(b):
        n = max(int(round(sides[i])), 1)
        cx, cy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
        # the n x n frame pixels around the centre (sub-pixel shift), then to patch x patch: an area
        # average when shrinking, bilinear when enlarging
        m = np.array([[1.0, 0.0, n / 2 - 0.5 - cx], [0.0, 1.0, n / 2 - 0.5 - cy]])
        region = cv2.warpAffine(img, m, (n, n), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        interp = cv2.INTER_AREA if n > patch else cv2.INTER_LINEAR
        out[i] = cv2.resize(region, (patch, patch), interpolation=interp).transpose(2, 0, 1)
    return out


class Verifier:
    """The patch classifier (module docstring) on onnxruntime."""

    def __init__(self, path: str | os.PathLike, *, threads: int = 1):
        import onnxruntime as ort

        self.path = str(path)
        try:
            so = ort.SessionOptions()
            # one thread by default: a few 32x32 patches per frame are too little work to share,
            # and a second session's spinning thread pool slows the detector's inference beside it
            # (2.2 ms -> 6.3 ms per 640x512 frame, measured with two 2-thread sessions in one process)
            so.intra_op_num_threads = int(threads)
            so.inter_op_num_threads = 1
            so.add_session_config_entry("session.intra_op.allow_spinning", "0")
            self.session = ort.InferenceSession(onnx_source(self.path), so, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises several types for unreadable files
            first = (str(e).strip().splitlines() or [type(e).__name__])[0]
            raise InputError(f"{self.path}: not a readable ONNX model ({first[:200]})") from None
        ins, outs = self.session.get_inputs(), self.session.get_outputs()
        if len(ins) != 1 or len(ins[0].shape) != 4 or len(outs) != 1:
            raise InputError(
                f"{self.path}: not a patch verifier: expected one input [N, 3 K, P, P] and one output [N], "
                f"got inputs {[i.shape for i in ins]} and outputs {[o.shape for o in outs]}"
            )
        self.input_name = ins[0].name
        meta = self.session.get_modelmeta().custom_metadata_map.get("uavtune_verifier")
        settings = dict(DEFAULTS)
        if meta:
            try:
                settings.update(json.loads(meta))
            except (json.JSONDecodeError, TypeError):
                raise InputError(f"{self.path}: metadata uavtune_verifier is not a JSON object") from None
        try:
            self.patch = int(settings["patch"])
            c = settings["context"]
            self.contexts = tuple(float(v) for v in (c if isinstance(c, list) else [c]))
            self.min_side_px = float(settings["min_side_px"])
        except (TypeError, ValueError):
            raise InputError(
                f"{self.path}: metadata uavtune_verifier: expected a whole patch, a context number or list "
                f"of numbers and a min_side_px number, got {meta}"
            ) from None
        #: the command that trained it (the training code's metadata; empty for other files)
        self.note = str(settings.get("note", ""))
        if not self.contexts or min(self.contexts) <= 0:
            raise InputError(f"{self.path}: metadata uavtune_verifier: context must be > 0, got {settings['context']}")
        shape = ins[0].shape
        if isinstance(shape[2], int) and shape[2] != self.patch:
            raise InputError(f"{self.path}: input side {shape[2]} differs from the metadata's patch {self.patch}")
        if isinstance(shape[1], int) and shape[1] != 3 * len(self.contexts):
            raise InputError(
                f"{self.path}: input has {shape[1]} channels, the metadata's {len(self.contexts)} context(s) "
                f"need {3 * len(self.contexts)}"
            )

    def patches(self, image: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        return scale_patches(image, boxes, self.patch, self.contexts, self.min_side_px)

    def score_patches(self, patches: np.ndarray) -> np.ndarray:
        if not len(patches):
            return np.zeros(0)
        p = self.session.run(None, {self.input_name: np.ascontiguousarray(patches, np.float32)})[0]
        return np.clip(np.asarray(p, np.float64).reshape(-1), 0.0, 1.0)

    def score(self, image: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """P(UAV) per box."""
        b = np.asarray(boxes, np.float64).reshape(-1, 4)
        return self.score_patches(self.patches(image, b)) if len(b) else np.zeros(0)

    def describe(self) -> str:
        ctx = " + ".join(f"x{c:g}" for c in self.contexts)
        return f"{os.path.basename(self.path)} ({self.patch}px patches, {ctx} context)"
