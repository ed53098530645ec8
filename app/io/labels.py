"""The real drone videos' box labels (the public drone-detection dataset of Svanström et al.)."""

from __future__ import annotations


def read_drone_labels(path) -> dict[int, list[float] | None]:
    """The real drone videos' labels (``$UAVTUNE_DATA/drones/svanstrom/labels/*.csv``:
    ``frame,x,y,w,h``, frame and x/y MATLAB 1-based, empty = no target) as {frame (1-based):
    [x1, y1, x2, y2] or None} in 0-based continuous pixel edges. Label ``i`` belongs to decoded
    frame ``i - 1`` (0-based)."""
    import csv

    out: dict[int, list[float] | None] = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            k = int(r["frame"])
            out[k] = (
                None
                if r["x"] == ""
                else [
                    float(r["x"]) - 1,
                    float(r["y"]) - 1,
                    float(r["x"]) - 1 + float(r["w"]),
                    float(r["y"]) - 1 + float(r["h"]),
                ]
            )
    return out


#: a generated formation flight's truth counts a neighbour when its whole box is in the image and at
#: most this share of it is covered by nearer neighbours; the others are ignored (neither a miss nor
#: a false box when found)
MAX_OCCLUDED = 0.5


def read_box_truth(path) -> dict[int, dict]:
    """Truth boxes per frame for the neighbours family, from either layout:

    - a generated formation flight's ``truth.csv`` (``frame, drone_id, x1, y1, x2, y2, in_frame,
      occluded, ...``, one row per neighbour and frame, pixel-centre convention);
    - a drone video's labels (``frame,x,y,w,h``, :func:`read_drone_labels`; label ``i`` is decoded
      frame ``i - 1``, turned into the pixel-centre convention).

    Returns {frame (0-based): {"boxes": (M, 4) float x1, y1, x2, y2, "ignore": (K, 4)}}; {} when the
    file has neither layout or cannot be read."""
    import csv

    import numpy as np

    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return {}
    cols = {c.strip() for c in header}
    out: dict[int, dict] = {}
    if {"frame", "x1", "y1", "x2", "y2"} <= cols:
        counted: dict[int, list] = {}
        ignored: dict[int, list] = {}
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                try:
                    k = int(r["frame"])
                    box = [float(r[c]) for c in ("x1", "y1", "x2", "y2")]
                except (TypeError, ValueError):
                    try:  # a neighbour out of view: its frame still counts (no box to find there)
                        counted.setdefault(int(r["frame"]), [])
                    except (TypeError, ValueError):
                        pass
                    continue
                full = r.get("in_frame", "1") not in ("0", "0.0", "")
                occ = float(r.get("occluded") or 0.0)
                (counted if full and occ <= MAX_OCCLUDED else ignored).setdefault(k, []).append(box)
                counted.setdefault(k, [])
        for k in counted:
            out[k] = {
                "boxes": np.array(counted[k], np.float64).reshape(-1, 4),
                "ignore": np.array(ignored.get(k, []), np.float64).reshape(-1, 4),
            }
        return out
    if {"frame", "x", "y", "w", "h"} <= cols:
        try:
            labels = read_drone_labels(path)
        except (ValueError, KeyError):
            return {}
        for i, box in labels.items():
            b = [] if box is None else [[v - 0.5 for v in box]]  # pixel edges -> pixel centres
            out[i - 1] = {"boxes": np.array(b, np.float64).reshape(-1, 4), "ignore": np.zeros((0, 4))}
        return out
    return {}
