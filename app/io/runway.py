"""Files of the ``runway`` pipeline: the reference image, the runway JSON, and the CSV rows.

The runway JSON describes the runway in *reference-image pixels* (see
pipelines/runway/geometry.py)::

    {
      "name": "LFST 23",                       optional
      "reference_size": [960, 540],            required: the reference image's width, height
      "corners": [[x, y], [x, y], [x, y], [x, y]],   required: threshold-left, threshold-right,
                                               far-right, far-left (a simple quadrilateral)
      "touchdown": [x, y],                     required: the touchdown aim point
      "threshold": [[x, y], [x, y]],           optional (default corners 0-1)
      "centreline": [[x, y], [x, y]]           optional, far end first (default: edge midpoints)
    }

Every problem is a one-line :class:`UserError` naming the file. The check that the reference
image has the size the JSON says needs both files; the pipeline makes it when it is built
(an InputError, shown as a user error by the session).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uavtune.errors import UserError
from uavtune.io.limits import check_image_header, parse_json, read_text
from uavtune.io.loaders import register_loader
from uavtune.pipelines.runway.geometry import RunwaySpec, outline_problem


def load_reference(path: str) -> np.ndarray:
    """The reference image as BGR uint8."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{path}: reference image not found")
    data = np.fromfile(str(p), np.uint8)
    check_image_header(data, f"{path}: reference")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise UserError(f"{path}: the reference image cannot be decoded (expected PNG, JPEG, ...)")
    if min(img.shape[:2]) < 16:
        raise UserError(f"{path}: the reference image is {img.shape[1]}x{img.shape[0]} px, too small (>= 16 px)")
    return img


#: how far outside the reference image a runway point may lie, in image sizes: a runway may run
#: out of the reference's view, but a point much farther is a typo (and overflows the mapping)
FAR_OUTSIDE = 10.0


def _point(v: Any, what: str, size: tuple[int, int] | None = None) -> np.ndarray:
    a = None
    if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        try:
            a = np.asarray(v, np.float64)
        except (TypeError, ValueError):
            a = None
    if a is None or a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be an [x, y] pixel pair, got {json.dumps(v)[:60]}")
    if size is not None:
        w, h = size
        if not (
            -FAR_OUTSIDE * w <= a[0] <= (FAR_OUTSIDE + 1) * w and -FAR_OUTSIDE * h <= a[1] <= (FAR_OUTSIDE + 1) * h
        ):
            raise ValueError(
                f"{what} = {json.dumps(v)[:60]} lies far outside the {w}x{h} px reference "
                f"(expected pixels of the reference image, within {FAR_OUTSIDE:g} image sizes of it)"
            )
    return a


def runway_from_dict(d: Any, source: str = "") -> RunwaySpec:
    """Validate a parsed runway JSON; ValueError with a one-line reason."""
    if not isinstance(d, dict):
        raise ValueError("expected a JSON object with reference_size, corners and touchdown")
    for key in ("reference_size", "corners", "touchdown"):
        if key not in d:
            raise ValueError(f"missing key {key!r}")
    known = {
        "name",
        "reference_size",
        "corners",
        "touchdown",
        "threshold",
        "centreline",
        "runway_length_m",
        "runway_width_m",
        "note",
    }
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    rs = d["reference_size"]
    if (
        not isinstance(rs, (list, tuple))
        or len(rs) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in rs)
    ):
        raise ValueError(f"reference_size must be [width, height] in pixels, got {json.dumps(rs)[:60]}")
    c = d["corners"]
    if not isinstance(c, list):
        raise ValueError("corners must be a list of four [x, y] pixel pairs")
    size = (int(rs[0]), int(rs[1]))
    corners = np.array([_point(v, f"corners[{i}]", size) for i, v in enumerate(c)]).reshape(-1, 2)
    why = outline_problem(corners)
    if why:
        raise ValueError(why)
    inside = (
        (corners[:, 0] >= -0.5)
        & (corners[:, 0] <= size[0] - 0.5)
        & (corners[:, 1] >= -0.5)
        & (corners[:, 1] <= size[1] - 0.5)
    )
    if not inside.any():
        raise ValueError(f"no corner of the runway lies in the {size[0]}x{size[1]} px reference (expected its pixels)")
    td = _point(d["touchdown"], "touchdown", size)
    margin = 0.05 * float(np.linalg.norm(corners.max(axis=0) - corners.min(axis=0)))
    off = -cv2.pointPolygonTest(corners.astype(np.float32).reshape(-1, 1, 2), (float(td[0]), float(td[1])), True)
    if off > margin:
        raise ValueError(
            f"touchdown {json.dumps(d['touchdown'])[:60]} lies {off:.0f} px off the runway outline "
            "(expected the aim point on the runway)"
        )
    thr = cl = None
    for key in ("threshold", "centreline"):
        if d.get(key) is not None:
            v = d[key]
            if not isinstance(v, list) or len(v) != 2:
                raise ValueError(f"{key} must be two [x, y] pixel pairs")
            arr = np.array([_point(q, f"{key}[{i}]", size) for i, q in enumerate(v)])
            if np.linalg.norm(arr[0] - arr[1]) < 1e-6:
                raise ValueError(f"{key}: the two points coincide")
            if key == "threshold":
                thr = arr
            else:
                cl = arr
    for key in ("runway_length_m", "runway_width_m"):
        v = d.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1e5):
            raise ValueError(f"{key} must be a length in metres > 0, got {json.dumps(v)[:60]}")
    name = d.get("name", "")
    if not isinstance(name, str):
        raise ValueError(f"name must be text, got {json.dumps(name)[:60]}")
    return RunwaySpec(
        corners=corners,
        touchdown=td,
        reference_size=(int(rs[0]), int(rs[1])),
        threshold=thr,
        centreline=cl,
        name=str(name) if name else "",
        source=source,
    )


def load_runway(path: str) -> RunwaySpec:
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{path}: runway JSON not found")
    try:
        d = parse_json(read_text(p, str(path)), str(path))
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file (expected the runway JSON)") from None
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: not valid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except OSError as e:
        raise UserError(f"{path}: cannot be read ({e.strerror})") from None
    try:
        return runway_from_dict(d, source=str(path))
    except ValueError as e:
        raise UserError(f"{path}: {e}") from None


register_loader("reference", load_reference)
register_loader("runway", load_runway)
