"""The detector's input/output contract and the fixed choices of its training recipe.

Every module of uavtune.train reads these; none needs torch. The figures beside a choice are
from benchmarks/detector_eval.py (generated AP50 on scenes the training never draws; "real" =
best recall at precision >= 0.8 on the held-out CC0 videos at IoU 0.3).
"""

from __future__ import annotations

from uavtune.resources import public_data_dir

#: the network input (pixels): the export takes the full frame, training runs on crops of it
IN_W, IN_H = 320, 256
#: the default output stride (``--stride``). 4 rather than 8: finer centre offsets for boxes of a
#: few pixels; at equal training stride 4 scored far scenes 0.30 against 0.11 and terrain 0.48
#: against 0.28 (sky and near scenes alike at both)
STRIDE = 4
GW, GH = IN_W // STRIDE, IN_H // STRIDE
#: crop origins lie on this grid (a multiple of every output stride). It is part of the recipe: a
#: grid of 4 gave a different model (generated AP50 0.74 against 0.71, but the held-out bird video
#: became a confident UAV, 201 false alarms at confidence 0.3)
CROP_GRID = 8
#: the letterbox grey, in training crops and at inference (the loader reads it from METADATA)
PAD = 114
#: smallest labelled box (w, h) kept after augmentation / cropping, in input pixels (``--min-box``)
MIN_BOX = (2.5, 2.0)
#: weight of the L1 loss on centre offsets and log sizes (``--l1``; the GIoU term weighs 2)
L1_WEIGHT = 0.5
#: weight of the box regression on real CC0 frames (``--real-box-weight``): their labels are drawn
#: 1.5-5x the visible drone, the generated truth is the drone's extent (see uavtune.train.detector)
REAL_BOX_WEIGHT = 0.25
#: the classes of the 3-class head (``--classes 3``): "uav" is what the neighbour tracker follows;
#: birds and aircraft are classes of their own rather than background, so that a box the network
#: finds more bird- or aircraft-like than drone-like is not a UAV (the loader decodes every class,
#: the best class of a cell wins, and only ``uav_classes`` reach the tracker). The recipe's default
#: is the one-class head (``--classes 1``: birds and aircraft as background): trained the same way,
#: the 3-class head put fewer false UAVs on the birds and aircraft themselves but more on clutter,
#: 0.57 / 0.61 / 0.72 false UAVs per frame on the validation split's bird / aeroplane / helicopter
#: clips at its best settings against 0.27 / 0.38 / 0.23 (docs/detector.md)
NAMES = ["uav", "bird", "aircraft"]
#: the class of each CC0 clip class (uavtune.train.splits.CLASSES) in the 3-class head
CLIP_CLASS = {"drone": 0, "bird": 1, "airplane": 2, "helicopter": 2}
#: the drone-detection dataset of Svanström et al. (CC0) in the public data folder (UAVTUNE_DATA)
DRONES_DIR = public_data_dir() / "drones" / "svanstrom"
#: the pre-processing and layout the ONNX file declares (metadata key ``uavtune``): no sidecar needed
METADATA = {
    "layout": "yolov8",
    "input_size": [IN_W, IN_H],
    "resize": "letterbox",
    "pad": "center",
    "pad_value": float(PAD),
    "channels": "bgr",
    "scale": 1.0 / 255.0,
    "strides": [STRIDE],
    "names": NAMES,
    "uav_classes": [0],
}
