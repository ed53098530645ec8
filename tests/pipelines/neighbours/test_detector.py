"""The neighbours detector (pipelines/neighbours/detector.py): every output layout, pre-processing,
the two real models, and bad inputs.

Small ONNX graphs are built here with the ``onnx`` package: each emits a fixed tensor of one layout
(``output = const + 0 * mean(input)``, so the output is wired to the input). The expected boxes come
from a reference decode written here independently (plain loops, the formulas of each family's own
demo code), never from the code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from tests.helpers import DATA  # noqa: E402
from uavtune.pipelines.base import InputError  # noqa: E402
from uavtune.pipelines.neighbours.detector import Detector  # noqa: E402

YOLOX = DATA / "models" / "yolox_nano" / "yolox_nano.onnx"
FASTESTDET = DATA / "models" / "fastestdet" / "FastestDet.onnx"
VIDEO = DATA / "drones" / "svanstrom" / "videos" / "V_DRONE_001.mp4"


# -- building models -----------------------------------------------------------------------------------
def make_model(
    path: Path, out: np.ndarray, in_shape=(1, 3, 96, 128), metadata: dict | None = None, extra_outputs: tuple = ()
) -> Path:
    """An ONNX model whose output is the constant ``out`` (wired to the input through 0 * mean)."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, list(in_shape))
    outs = [("output", np.asarray(out, np.float32))] + [
        (f"extra{i}", np.asarray(e, np.float32)) for i, e in enumerate(extra_outputs)
    ]
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
    ]
    inits = [numpy_helper.from_array(np.zeros((), np.float32), "zero")]
    vis = []
    for name, arr in outs:
        inits.append(numpy_helper.from_array(arr, f"{name}_c"))
        nodes.append(helper.make_node("Add", [f"{name}_c", "z"], [name]))
        vis.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(arr.shape)))
    g = helper.make_graph(nodes, "g", [x], vis, initializer=inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    for k, v in (metadata or {}).items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(m, str(path))
    return path


W_NET, H_NET = 128, 96
STRIDES = (8, 16, 32)
NC = 3


def cells_list(w=W_NET, h=H_NET, strides=STRIDES):
    """(gx, gy, stride) per anchor, level by level, rows then columns (written out by hand)."""
    out = []
    for s in strides:
        for gy in range(math.ceil(h / s)):
            for gx in range(math.ceil(w / s)):
                out.append((gx, gy, s))
    return out


def _scores(rng, n, k=NC, hot=9):
    """Mostly low probabilities, a few confident anchors."""
    obj = rng.uniform(0.0, 0.15, n)
    cls = rng.uniform(0.0, 0.4, (n, k))
    idx = rng.choice(n, hot, replace=False)
    obj[idx] = rng.uniform(0.6, 0.99, hot)
    cls[idx, np.arange(hot) % k] = rng.uniform(0.6, 0.99, hot)
    return obj, cls


def v5_output(rng, anchors_per_cell=3):
    cells = cells_list()
    rows = []
    for _ in range(anchors_per_cell):
        for gx, gy, s in cells:
            rows.append(
                [
                    (gx + 0.5 + rng.normal(0, 0.3)) * s,
                    (gy + 0.5 + rng.normal(0, 0.3)) * s,
                    rng.uniform(4, 40),
                    rng.uniform(4, 40),
                ]
            )
    rows = np.array(rows)
    obj, cls = _scores(rng, len(rows))
    return np.column_stack((rows, obj, cls))[None]


def yolox_raw_output(rng):
    n = len(cells_list())
    p = np.column_stack(
        (rng.normal(0.4, 0.3, n), rng.normal(0.4, 0.3, n), rng.normal(0.5, 0.6, n), rng.normal(0.5, 0.6, n))
    )
    obj, cls = _scores(rng, n)
    return np.column_stack((p, obj, cls))[None]


def e2e_output(rng, k=300):
    x1 = rng.uniform(0, W_NET - 20, k)
    y1 = rng.uniform(0, H_NET - 20, k)
    w, h = rng.uniform(3, 20, k), rng.uniform(3, 20, k)
    sc = np.sort(rng.uniform(0, 1, k))[::-1] * np.r_[np.ones(12), np.full(k - 12, 0.2)]
    cl = rng.integers(0, NC, k).astype(float)
    return np.column_stack((x1, y1, x1 + w, y1 + h, sc, cl))[None]


def fastestdet_output(rng, gw=10, gh=8):
    o = np.zeros((5 + NC, gh, gw))
    o[0] = rng.uniform(0, 0.2, (gh, gw))
    o[1:5] = rng.normal(0, 1, (4, gh, gw))
    o[5:] = rng.dirichlet(np.ones(NC), (gh, gw)).transpose(2, 0, 1)
    for _ in range(5):
        r, c = rng.integers(0, gh), rng.integers(0, gw)
        o[0, r, c] = rng.uniform(0.7, 0.99)
    return o[None]


# -- reference decode (independent) ---------------------------------------------------------------------
def ref_nms(boxes, scores, thr):
    order = sorted(range(len(scores)), key=lambda i: (-scores[i], i))
    keep = []
    for i in order:
        ok = True
        for j in keep:
            a, b = boxes[i], boxes[j]
            iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
            ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
            inter = iw * ih
            union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
            if union > 0 and inter / union > thr:
                ok = False
                break
        if ok:
            keep.append(i)
    return keep


def ref_letterbox(frame_w, frame_h, net_w, net_h, centre):
    r = min(net_w / frame_w, net_h / frame_h)
    nw, nh = round(frame_w * r), round(frame_h * r)
    if centre:
        left, top = round((net_w - nw) / 2 - 0.1), round((net_h - nh) / 2 - 0.1)
    else:
        left = top = 0
    return nw / frame_w, nh / frame_h, left, top


def ref_finish(cands, conf, nms_thr, sx, sy, left, top):
    """cands: list of (x1, y1, x2, y2, score, cls) in network pixels -> frame boxes after NMS."""
    cands = [c for c in cands if c[4] >= conf]
    keep = ref_nms([c[:4] for c in cands], [c[4] for c in cands], nms_thr)
    out = []
    for i in keep:
        x1, y1, x2, y2, s, c = cands[i]
        out.append(((x1 - left) / sx - 0.5, (y1 - top) / sy - 0.5, (x2 - left) / sx - 0.5, (y2 - top) / sy - 0.5, s, c))
    return out


def ref_obj(out, classes, decode_raw=False):
    cells = cells_list()
    cands = []
    for i, row in enumerate(out[0]):
        if decode_raw:
            gx, gy, s = cells[i]
            cx, cy = (row[0] + gx) * s, (row[1] + gy) * s
            w, h = math.exp(row[2]) * s, math.exp(row[3]) * s
        else:
            cx, cy, w, h = row[:4]
        best, bc = -1.0, -1
        for c in classes:
            sc = row[4] * row[5 + c]
            if sc > best:
                best, bc = sc, c
        cands.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, best, bc))
    return cands


def assert_same(det, ref, tol=1e-3):
    got = sorted(zip(det.boxes.tolist(), det.scores.tolist(), det.classes.tolist()), key=lambda x: -x[1])
    exp = sorted([(list(r[:4]), r[4], r[5]) for r in ref], key=lambda x: -x[1])
    assert len(got) == len(exp), (len(got), len(exp))
    assert len(got) > 0
    for (gb, gs, gc), (eb, es, ec) in zip(got, exp):
        assert gc == ec
        assert abs(gs - es) < 1e-5
        assert np.allclose(gb, eb, atol=tol), (gb, eb)


FRAME = (256, 160)  # frame width, height used for decoding tests


def frame_image(w=FRAME[0], h=FRAME[1]):
    return np.full((h, w, 3), 90, np.uint8)


# -- layouts ---------------------------------------------------------------------------------------------
def test_yolov5_layout(tmp_path):
    rng = np.random.default_rng(1)
    out = v5_output(rng)
    assert out.shape == (1, 3 * 252, 5 + NC)
    d = Detector(make_model(tmp_path / "v5.onnx", out), threads=1)
    assert d.layout == "yolov5" and d.nc == NC
    assert (d.pre.resize, d.pre.pad, d.pre.channels, d.pre.scale) == ("letterbox", "center", "rgb", 1 / 255)
    det = d.detect(frame_image(), confidence=0.3, classes=[0, 1, 2], nms_iou=0.45)
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, True)
    assert_same(det, ref_finish(ref_obj(out, [0, 1, 2]), 0.3, 0.45, sx, sy, left, top))
    det1 = d.detect(frame_image(), confidence=0.3, classes=[1], nms_iou=0.45)
    assert_same(det1, ref_finish(ref_obj(out, [1]), 0.3, 0.45, sx, sy, left, top))


def test_yolox_raw_layout(tmp_path):
    rng = np.random.default_rng(2)
    out = yolox_raw_output(rng)
    d = Detector(make_model(tmp_path / "yolox.onnx", out), threads=1)
    assert d.layout == "yolox"
    assert (d.pre.pad, d.pre.channels, d.pre.scale) == ("topleft", "bgr", 1.0)
    det = d.detect(frame_image(), confidence=0.25, classes=None, nms_iou=0.5)
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, False)
    assert_same(det, ref_finish(ref_obj(out, range(NC), decode_raw=True), 0.25, 0.5, sx, sy, left, top))


def test_yolox_decoded_layout(tmp_path):
    """One box per cell holding pixel values: a YOLOX export with decode_in_inference, or a
    transposed YOLOv8 - the shape cannot tell, so without a statement it is an error."""
    rng = np.random.default_rng(3)
    out = v5_output(rng, anchors_per_cell=1)
    with pytest.raises(InputError) as e:
        Detector(make_model(tmp_path / "amb.onnx", out), threads=1)
    assert "yolox_decoded or yolov8_transposed" in str(e.value) and "[1,252,8]" in str(e.value)
    (tmp_path / "yoloxd.json").write_text(json.dumps({"names": ["a", "b", "c"]}))  # 8 - 5 classes
    d = Detector(make_model(tmp_path / "yoloxd.onnx", out), threads=1)
    assert d.layout == "yolox_decoded"
    det = d.detect(frame_image(), confidence=0.3, classes=[0, 2], nms_iou=0.45)
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, False)
    assert_same(det, ref_finish(ref_obj(out, [0, 2]), 0.3, 0.45, sx, sy, left, top))
    # the same tensor stated as a transposed YOLOv8: column 4 is class 0, four classes
    (tmp_path / "v8t.json").write_text(json.dumps({"layout": "yolov8_transposed"}))
    d = Detector(make_model(tmp_path / "v8t.onnx", out), threads=1)
    assert (d.layout, d.nc, d.pre.channels) == ("yolov8_transposed", 4, "rgb")
    det = d.detect(frame_image(), confidence=0.3, classes=None, nms_iou=0.45)
    cands = []
    for r in out[0]:
        c = int(np.argmax(r[4:]))
        cx, cy, w, h = r[:4]
        cands.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, r[4 + c], c))
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, True)
    assert_same(det, ref_finish(cands, 0.3, 0.45, sx, sy, left, top))


def test_yolov8_layout(tmp_path):
    rng = np.random.default_rng(4)
    o5 = v5_output(rng, anchors_per_cell=1)[0]
    rows = np.column_stack((o5[:, :4], o5[:, 5:] * o5[:, 4:5]))  # no objectness
    out = rows.T[None]
    assert out.shape == (1, 4 + NC, 252)
    d = Detector(make_model(tmp_path / "v8.onnx", out), threads=1)
    assert d.layout == "yolov8" and d.nc == NC
    det = d.detect(frame_image(), confidence=0.3, classes=[0, 1, 2], nms_iou=0.45)
    cands = []
    for r in rows:
        c = int(np.argmax(r[4:]))
        cx, cy, w, h = r[:4]
        cands.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, r[4 + c], c))
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, True)
    assert_same(det, ref_finish(cands, 0.3, 0.45, sx, sy, left, top))


def test_end_to_end_layout(tmp_path):
    rng = np.random.default_rng(5)
    out = e2e_output(rng)
    d = Detector(make_model(tmp_path / "e2e.onnx", out), threads=1)
    assert d.layout == "e2e"
    det = d.detect(frame_image(), confidence=0.3, classes=[0, 2], nms_iou=0.6)
    cands = [tuple(r[:5]) + (int(r[5]),) for r in out[0] if int(r[5]) in (0, 2)]
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, True)
    assert_same(det, ref_finish(cands, 0.3, 0.6, sx, sy, left, top))


def test_fastestdet_layout(tmp_path):
    rng = np.random.default_rng(6)
    out = fastestdet_output(rng)
    d = Detector(make_model(tmp_path / "fd.onnx", out, in_shape=(1, 3, 128, 160)), threads=1)
    assert d.layout == "fastestdet" and d.nc == NC
    assert (d.pre.resize, d.pre.channels) == ("stretch", "bgr")
    img = frame_image(320, 200)
    det = d.detect(img, confidence=0.3, classes=None, nms_iou=0.45)
    o = out[0]
    gh, gw = o.shape[1:]
    cands = []
    for r in range(gh):
        for c in range(gw):
            v = o[:, r, c]
            k = int(np.argmax(v[5:]))
            score = v[0] ** 0.6 * v[5 + k] ** 0.4
            cx = (c + math.tanh(v[1])) / gw * 160
            cy = (r + math.tanh(v[2])) / gh * 128
            w = 1 / (1 + math.exp(-v[3])) * 160
            h = 1 / (1 + math.exp(-v[4])) * 128
            cands.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, score, k))
    assert_same(det, ref_finish(cands, 0.3, 0.45, 160 / 320, 128 / 200, 0, 0))


def test_nhwc_input(tmp_path):
    """A TensorFlow-style [1, H, W, 3] input gets an HWC blob; the decode is the same."""
    rng = np.random.default_rng(14)
    out = v5_output(rng)
    d = Detector(make_model(tmp_path / "nhwc.onnx", out, in_shape=(1, H_NET, W_NET, 3)), threads=1)
    blob, _ = d.preprocess(frame_image())
    assert d.nhwc and blob.shape == (1, H_NET, W_NET, 3)
    det = d.detect(frame_image(), confidence=0.3, classes=None, nms_iou=0.45)
    sx, sy, left, top = ref_letterbox(*FRAME, W_NET, H_NET, True)
    assert_same(det, ref_finish(ref_obj(out, range(NC)), 0.3, 0.45, sx, sy, left, top))


def test_detector_picks_the_detection_output_among_several(tmp_path):
    rng = np.random.default_rng(7)
    out = v5_output(rng)
    d = Detector(make_model(tmp_path / "multi.onnx", out, extra_outputs=(np.zeros((1, 3, 12, 16, 8)),)), threads=1)
    assert d.layout == "yolov5" and d.output_name == "output"


# -- pre-processing --------------------------------------------------------------------------------------
def test_metadata_ultralytics_and_sidecar_preprocessing(tmp_path):
    rng = np.random.default_rng(8)
    img = rng.integers(0, 256, (160, 256, 3), dtype=np.uint8)
    # Ultralytics metadata on a YOLOX-shaped raw output: the metadata's convention wins over the family's
    md = {"names": "{0: 'a', 1: 'b', 2: 'c'}", "stride": "32", "author": "Ultralytics"}
    d = Detector(make_model(tmp_path / "u.onnx", yolox_raw_output(rng), metadata=md), threads=1)
    assert d.names == ["a", "b", "c"]
    assert d.sources["channels"].startswith("metadata")
    blob, _ = d.preprocess(img)
    # independent: letterbox 256x160 -> 128x80, centred (top 8), pad 114, RGB, /255
    exp = np.full((96, 128, 3), 114, np.uint8)
    exp[8:88] = cv2.resize(img, (128, 80), interpolation=cv2.INTER_LINEAR)
    exp = exp[:, :, ::-1].astype(np.float32) / 255.0
    assert np.allclose(blob[0].transpose(1, 2, 0), exp, atol=1e-6)

    # a sidecar: plain resize, BGR, no scaling, mean/std
    (tmp_path / "s.json").write_text(
        json.dumps(
            {
                "resize": "stretch",
                "channels": "bgr",
                "scale": 1.0,
                "mean": [1.0, 2.0, 3.0],
                "std": [2.0, 2.0, 2.0],
                "note": "x",
            }
        )
    )
    d2 = Detector(make_model(tmp_path / "s.onnx", v5_output(rng)), threads=1)
    assert d2.sources["resize"] == "sidecar s.json"
    blob2, lb = d2.preprocess(img)
    exp2 = (cv2.resize(img, (128, 96), interpolation=cv2.INTER_LINEAR).astype(np.float32) - [1, 2, 3]) / 2.0
    assert np.allclose(blob2[0].transpose(1, 2, 0), exp2, atol=1e-5)
    assert (lb.sx, lb.sy) == (0.5, 0.6)


def test_sidecar_layout_override_and_conflicts(tmp_path):
    rng = np.random.default_rng(9)
    raw = yolox_raw_output(rng)
    (tmp_path / "f.json").write_text(json.dumps({"layout": "yolox"}))
    assert Detector(make_model(tmp_path / "f.onnx", raw), threads=1).layout == "yolox"
    # stating a layout the values contradict is an error, not a silent decode
    (tmp_path / "g.json").write_text(json.dumps({"layout": "yolox_decoded"}))
    with pytest.raises(InputError) as e:
        Detector(make_model(tmp_path / "g.onnx", raw), threads=1)
    assert "\n" not in str(e.value) and "yolox_decoded" in str(e.value)
    # metadata 'uavtune' and a sidecar that disagree
    (tmp_path / "h.json").write_text(json.dumps({"channels": "bgr"}))
    with pytest.raises(InputError) as e:
        Detector(make_model(tmp_path / "h.onnx", raw, metadata={"uavtune": json.dumps({"channels": "rgb"})}), threads=1)
    assert "contradicts" in str(e.value) and "\n" not in str(e.value)


# -- bad inputs ------------------------------------------------------------------------------------------
def one_line(excinfo, *needles):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for n in needles:
        assert n in msg, f"{n!r} not in {msg!r}"
    return msg


def test_not_an_onnx_file(tmp_path):
    p = tmp_path / "junk.onnx"
    p.write_bytes(b"this is not a protobuf\x00\x01" * 10)
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "junk.onnx", "not a usable ONNX model")
    with pytest.raises(InputError) as e:
        Detector(tmp_path / "missing.onnx")
    one_line(e, "missing.onnx", "not found")


def test_unknown_output_layout(tmp_path):
    p = make_model(tmp_path / "odd.onnx", np.zeros((1, 100, 7)))
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "odd.onnx", "[1,100,7]", "cannot recognise", "input 128x96")
    # an anchor count that fits no stride set
    p = make_model(tmp_path / "odd2.onnx", np.zeros((1, 250, 8)))
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "[1,250,8]")
    # logits instead of probabilities
    rng = np.random.default_rng(10)
    out = v5_output(rng)
    out[0, :, 4] = rng.normal(0, 3, out.shape[1])
    with pytest.raises(InputError) as e:
        Detector(make_model(tmp_path / "logits.onnx", out))
    one_line(e, "logits.onnx", "scores outside [0, 1]")
    # a non-image input
    with pytest.raises(InputError) as e:
        Detector(make_model(tmp_path / "grey.onnx", v5_output(rng), in_shape=(1, 1, 96, 128)))
    one_line(e, "grey.onnx", "3 colour channels")


def test_image_size_the_model_cannot_take(tmp_path):
    rng = np.random.default_rng(11)
    p = make_model(tmp_path / "fixed.onnx", v5_output(rng))
    with pytest.raises(InputError) as e:
        Detector(p, input_size=320)
    one_line(e, "fixed.onnx", "fixed 128x96", "input_size=320")
    # a dynamic model: the size must be a multiple of the largest stride
    dyn = make_model(tmp_path / "dyn.onnx", v5_output(rng), in_shape=("batch", 3, "h", "w"))
    with pytest.raises(InputError) as e:
        Detector(dyn, input_size=100)
    one_line(e, "dyn.onnx", "not a multiple of 32")
    # a multiple of 32 whose anchor count does not match the model's output
    with pytest.raises(InputError) as e:
        Detector(dyn, input_size=320)
    one_line(e, "dyn.onnx", "input 320x320", "cannot recognise")
    # frames of any size and grey / BGRA frames are fine; an empty one is not
    d = Detector(p)
    assert len(d.detect(np.zeros((7, 3000), np.uint8), confidence=0.99)) == 0
    d.detect(np.zeros((50, 60, 4), np.uint8))
    with pytest.raises(InputError):
        d.detect(np.zeros((0, 10, 3), np.uint8))


def test_sidecar_with_a_wrong_key(tmp_path):
    rng = np.random.default_rng(12)
    p = make_model(tmp_path / "m.onnx", v5_output(rng))
    (tmp_path / "m.json").write_text(json.dumps({"chanels": "bgr"}))
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "m.json", "unknown key 'chanels'", "channels")
    (tmp_path / "m.json").write_text(json.dumps({"resize": "squash"}))
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "m.json", "resize = 'squash'", "letterbox or stretch")
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "m.json", "cannot read")
    (tmp_path / "m.json").write_text(json.dumps({"names": ["a", "b"]}))
    with pytest.raises(InputError) as e:
        Detector(p)
    one_line(e, "2 class names", "3 classes")


def test_classes_beyond_the_model(tmp_path):
    d = Detector(make_model(tmp_path / "m.onnx", v5_output(np.random.default_rng(13))))
    with pytest.raises(InputError) as e:
        d.check_classes([1, 4])
    one_line(e, "classes 4", "3 classes")


# -- the real models -------------------------------------------------------------------------------------
needs_data = pytest.mark.skipif(
    not (YOLOX.is_file() and FASTESTDET.is_file() and VIDEO.is_file()),
    reason=f"real models / videos not present under {DATA} (UAVTUNE_DATA)",
)


def _real_frame(index=19):
    cap = cv2.VideoCapture(str(VIDEO))
    img = None
    for _ in range(index + 1):
        ok, img = cap.read()
    cap.release()
    return img


@needs_data
def test_real_yolox_nano_against_reference():
    import onnxruntime as ort

    img = _real_frame()
    d = Detector(YOLOX, threads=2)
    assert (d.layout, d.nc, d.input_size) == ("yolox", 80, (416, 416))
    det = d.detect(img, confidence=0.05, classes=None, nms_iou=0.45)
    # reference: the conventions of $UAVTUNE_DATA/models/SOURCES.md (BGR 0-255, letterbox top-left pad 114),
    # written out here
    h, w = img.shape[:2]
    r = min(416 / w, 416 / h)
    canvas = np.full((416, 416, 3), 114, np.uint8)
    nw, nh = round(w * r), round(h * r)
    canvas[:nh, :nw] = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
    sess = ort.InferenceSession(str(YOLOX), providers=["CPUExecutionProvider"])
    out = sess.run(None, {"images": canvas.transpose(2, 0, 1)[None].astype(np.float32)})[0][0]
    cands, k = [], 0
    for s in (8, 16, 32):
        for gy in range(416 // s):
            for gx in range(416 // s):
                p = out[k]
                k += 1
                c = int(np.argmax(p[5:]))
                sc = p[4] * p[5 + c]
                if sc < 0.05:
                    continue
                cx, cy = (p[0] + gx) * s, (p[1] + gy) * s
                bw, bh = math.exp(p[2]) * s, math.exp(p[3]) * s
                cands.append((cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2, sc, c))
    ref = ref_finish(cands, 0.05, 0.45, nw / w, nh / h, 0, 0)
    assert_same(det, ref, tol=1e-2)
    # the close drone of V_DRONE_001 is found as class 4 "aeroplane"
    a = d.detect(img, confidence=0.3, classes=[4])
    assert len(a) >= 1 and a.classes[0] == 4


@needs_data
def test_real_fastestdet_against_reference():
    import onnxruntime as ort

    img = _real_frame()
    d = Detector(FASTESTDET, threads=1)
    assert (d.layout, d.nc, d.input_size) == ("fastestdet", 80, (352, 352))
    det = d.detect(img, confidence=0.2, classes=None, nms_iou=0.45)
    h, w = img.shape[:2]
    x = cv2.resize(img, (352, 352), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
    sess = ort.InferenceSession(str(FASTESTDET), providers=["CPUExecutionProvider"])
    fm = sess.run(None, {"input.1": x.transpose(2, 0, 1)[None]})[0][0].transpose(1, 2, 0)
    cands = []
    for row in range(22):
        for col in range(22):
            v = fm[row, col]
            c = int(np.argmax(v[5:]))
            sc = v[0] ** 0.6 * v[5 + c] ** 0.4
            if sc < 0.2:
                continue
            cx, cy = (col + math.tanh(v[1])) / 22 * 352, (row + math.tanh(v[2])) / 22 * 352
            bw, bh = 1 / (1 + math.exp(-v[3])) * 352, 1 / (1 + math.exp(-v[4])) * 352
            cands.append((cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2, sc, c))
    assert_same(det, ref_finish(cands, 0.2, 0.45, 352 / w, 352 / h, 0, 0), tol=1e-2)


def _three_class_model(tmp_path, uav_classes=(0,)) -> Path:
    """A YOLOv8-layout model with classes uav / bird / aircraft: a bird (its UAV score 0.6 below
    its bird score 0.9), a second box on the same bird scoring 0.55 as a UAV only, and a UAV
    elsewhere (0.8); every other cell scores 0."""
    n = 252
    out = np.zeros((1, 7, n), np.float32)
    out[0, 2:4] = 4.0  # every cell a 4 x 4 box at the origin
    for k, (cx, cy, w, h, s) in enumerate(
        [(30, 30, 10, 10, (0.6, 0.9, 0.1)), (31, 30, 10, 10, (0.55, 0.0, 0.0)), (90, 60, 8, 8, (0.8, 0.0, 0.0))]
    ):
        out[0, :4, 10 + k] = (cx, cy, w, h)
        out[0, 4:, 10 + k] = s
    md = {"layout": "yolov8", "names": ["uav", "bird", "aircraft"], "uav_classes": list(uav_classes)}
    return make_model(tmp_path / "three.onnx", out, metadata={"uavtune": json.dumps(md)})


def test_a_model_s_other_classes_compete_with_its_uav_class(tmp_path):
    d = Detector(_three_class_model(tmp_path), threads=1)
    assert d.names == ["uav", "bird", "aircraft"] and d.uav_classes == [0]
    img = np.zeros((H_NET, W_NET, 3), np.uint8)  # the network's own size: boxes in input pixels
    uav, other = d.detect_uavs(img, confidence=0.3, nms_iou=0.45)
    # the cell whose best class is "bird" is not a UAV, and it suppresses the UAV-only box on it
    # (frame boxes in the pixel-centre convention: input pixel edges - 0.5)
    np.testing.assert_allclose(uav.boxes, [[85.5, 55.5, 93.5, 63.5]], atol=1e-4)
    np.testing.assert_allclose(other.boxes, [[24.5, 24.5, 34.5, 34.5]], atol=1e-4)
    assert other.classes.tolist() == [1] and other.scores[0] == pytest.approx(0.9)
    # decoding the UAV class alone (an explicit ``classes``) would report the bird twice over
    only = d.detect(img, confidence=0.3, classes=[0], nms_iou=0.45)
    assert len(only) == 2 and only.scores.max() == pytest.approx(0.8)


def test_neighbours_reports_no_uav_on_the_bird_and_draws_it(tmp_path):
    from uavtune.families.neighbours import draw_neighbours, not_uav_boxes
    from uavtune.pipelines.base import Frame
    from uavtune.pipelines.neighbours import Neighbours

    p = Neighbours({"model": str(_three_class_model(tmp_path)), "min_hits": 1, "threads": 1})
    img = np.zeros((H_NET, W_NET, 3), np.uint8)
    res = p.step(Frame(0, 0.0, img))
    seen = [t.box for t in res.tracks if t.seen]
    assert len(seen) == 1 and np.allclose(seen[0], [85.5, 55.5, 93.5, 63.5], atol=0.5)
    assert [(n, round(s, 2)) for n, _, s in not_uav_boxes(res)] == [("bird", 0.9)]
    drawn = draw_neighbours(img.copy(), res)
    assert drawn[25:36, 25:36].any()  # the bird's box is drawn


def test_uav_classes_outside_the_model_is_one_line(tmp_path):
    with pytest.raises(InputError) as e:
        Detector(_three_class_model(tmp_path, uav_classes=(5,)), threads=1)
    assert "uav_classes 5" in str(e.value) and "3 classes" in str(e.value) and "\n" not in str(e.value)


# -- tiles: large frames detected at the network's own scale ---------------------------------------------
def test_tile_windows_cover_the_frame_with_the_stated_overlap():
    from uavtune.pipelines.neighbours.tiles import TILE_OVERLAP, tile_windows

    for w, h, tw, th in ((1920, 1080, 640, 512), (1280, 720, 640, 512), (3840, 2160, 1280, 1024), (700, 300, 640, 512)):
        wins = tile_windows(w, h, tw, th)
        seen = np.zeros((h, w), np.int32)
        for x0, y0, x1, y1 in wins:
            assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
            assert x1 - x0 == min(tw, w) and y1 - y0 == min(th, h)  # every tile at the full tile size
            seen[y0:y1, x0:x1] += 1
        assert seen.min() >= 1, (w, h)  # no pixel left out
        for axis, t in enumerate((tw, th)):
            starts = sorted({win[axis] for win in wins})
            for a, b in zip(starts, starts[1:]):
                assert a + t - b >= TILE_OVERLAP * t - 1, (w, h, axis, a, b)  # neighbours overlap enough
    assert tile_windows(640, 512, 640, 512) == [(0, 0, 640, 512)]
    assert tile_windows(600, 500, 640, 512) == [(0, 0, 600, 500)]


def _dets(boxes, scores, win):
    """One pass's boxes for merge_tiles, from the tile ``win`` (None: the whole frame)."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    return b, np.asarray(scores, float), np.zeros(len(b), np.int64), win


def _merge(*args):
    from uavtune.pipelines.neighbours.detector import Detections
    from uavtune.pipelines.neighbours.tiles import merge_tiles

    return Detections(*merge_tiles(*args))


def test_merge_tiles_keeps_one_box_per_object_across_tile_edges():
    W, H, tile = 1200, 500, (640, 500)
    a, b = (0, 0, 640, 500), (560, 0, 1200, 500)  # overlapping 80 px: 560..639
    # an object at x 630..660 is cut by tile a's right edge (a fragment 630..639.5) and whole in b
    frag, whole = [630, 100, 639.5, 120], [630, 100, 660, 120]
    for s_frag, s_whole in ((0.9, 0.6), (0.5, 0.8)):
        out = _merge([_dets([frag], [s_frag], a), _dets([whole], [s_whole], b)], W, H, tile, 0.45)
        assert len(out) == 1  # whichever scores higher stands for the object, drawn whole
        assert np.allclose(out.boxes[0], whole) and out.scores[0] == max(s_frag, s_whole)
    # two drones side by side in the overlap, seen whole by both tiles: two boxes
    d1, d2 = [570, 200, 590, 215], [600, 200, 620, 215]
    out = _merge(
        [_dets([d1, d2], [0.9, 0.8], a), _dets([np.add(d1, 0.5), np.add(d2, -0.5)], [0.85, 0.7], b)],
        W,
        H,
        tile,
        0.45,
    )
    assert len(out) == 2
    # a fragment that nothing covers stays (the object is seen nowhere else)
    out = _merge([_dets([frag], [0.7], a), _dets([], [], b)], W, H, tile, 0.45)
    assert len(out) == 1
    # the frame's own edges cut nothing: a box at x 0 of tile a is not a fragment, so a larger box
    # around it (IoU 0.25) is another object, not its whole view
    out = _merge([_dets([[-0.5, 100, 20, 130], [-0.5, 100, 60, 140]], [0.9, 0.5], a)], W, H, tile, 0.45)
    assert len(out) == 2


def test_merge_tiles_takes_from_the_whole_frame_only_what_tiles_cannot_hold():
    W, H, tile = 1200, 500, (640, 500)
    a, b = (0, 0, 640, 500), (560, 0, 1200, 500)
    small_loose = [600, 90, 680, 130]  # a small drone drawn loosely at the whole frame's scale
    small_tight = [630, 100, 650, 115]
    out = _merge(
        [_dets([small_loose], [0.9], None), _dets([small_tight], [0.6], a), _dets([small_tight], [0.6], b)],
        W,
        H,
        tile,
        0.45,
    )
    assert len(out) == 1 and np.allclose(out.boxes[0], small_tight)
    # an aircraft 300 px long crosses both tiles: each holds a fragment, the whole frame holds it whole
    big = [450, 100, 750, 200]
    out = _merge(
        [
            _dets([big], [0.5], None),
            _dets([[450, 100, 639.5, 200]], [0.8], a),
            _dets([[559.5, 100, 750, 200]], [0.7], b),
        ],
        W,
        H,
        tile,
        0.45,
    )
    assert len(out) == 1  # the best fragment stands for it, drawn as the whole frame's box
    assert np.allclose(out.boxes[0], big) and out.scores[0] == 0.8


def test_a_huge_frame_is_cut_into_at_most_max_tiles():
    from uavtune.pipelines.neighbours.tiles import MAX_TILES, tile_windows
    from uavtune.resources import default_model

    det = Detector(default_model())  # the shipped detector: a fixed 320x256 input
    assert det.input_size == (320, 256)
    assert len(det.tiles(1920, 1080, 2.0)) == len(tile_windows(1920, 1080, 640, 512)) == 12
    assert len(tile_windows(7680, 4320, 640, 512)) > MAX_TILES  # 8K at the asked scale: too many
    wins = det.tiles(7680, 4320, 2.0)
    assert 0 < len(wins) <= MAX_TILES
    tw, th = wins[0][2] - wins[0][0], wins[0][3] - wins[0][1]
    assert tw > 640 and abs(tw / th - 640 / 512) < 0.01  # larger tiles of the input's shape
    assert det.tiles(640, 512, 2.0) == [] and det.tiles(1920, 1080, 0.0) == []
