"""The family protocol: :class:`Family`, and :data:`GENERIC` for a pipeline no family covers."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtune.families import draw as _draw
from uavtune.families.draw import Style


@dataclass(frozen=True)
class Family:
    """The protocol every family module fills in (all callables take a result of the family)."""

    name: str
    #: pipeline names of the family: a name equal to it, or starting with it when it ends in "."
    prefix: str
    #: ``draw(img_bgr, result, style) -> img_bgr``: the overlay, drawn in place on a copy
    draw: Callable[[np.ndarray, Any, Style | None], np.ndarray]
    #: the CSV header and ``csv_rows(result) -> rows`` (zero, one or many rows per frame)
    csv_columns: tuple[str, ...] | None = None
    csv_rows: Callable[[Any], list[list[str]]] | None = None
    #: ``record(ctx, result)``: the per-frame Rerun logging (``uavtune.record.columns.FrameContext``)
    record: Callable[[Any, Any], None] = lambda ctx, res: None
    #: ``record_views() -> [rerun.blueprint views]``: the family's time series in the blueprint
    record_views: Callable[[], list] = lambda: _generic_views()
    overlay_entities: tuple[str, ...] = ()  # the overlay entities ``record`` may write
    hidden_entities: tuple[str, ...] = ()  # recorded, but hidden by the default blueprint
    #: how the camera looks: "nadir" (down, image-up = forward) or "forward" (the nose camera);
    #: decides the recording's camera pose and the workbench's 3D scene
    mount: str = "nadir"
    #: ``readouts(result) -> {label: value}``: the numbers a person tuning the pipeline watches
    readouts: Callable[[Any], dict[str, Any]] = lambda res: {n: getattr(res, n, None) for n in scalar_fields(res)}
    #: ``truth_readouts(truth_row) -> {label: value}``: the sample's truth under the same labels
    truth_readouts: Callable[[dict], dict[str, Any]] | None = None
    #: ``primary(result) -> (label, value or None)``: the value plotted over the frames
    primary: Callable[[Any], tuple[str, float | None]] = lambda res: ("", None)
    #: ``frame_error(result, truth_row) -> error``: how far one frame's estimate is from the truth,
    #: ``inf`` when the frame has no estimate, None when the row holds no truth for it (the tuner's
    #: objective; ``error_cap`` is what a missed frame counts, ``error_unit`` the unit)
    frame_error: Callable[[Any, dict], float | None] | None = None
    error_unit: str = ""
    error_cap: float = math.inf
    #: ``frame_counts(result, truth_row) -> (hits, misses, false)``: for a family that finds objects,
    #: one frame matched against the truth; the tuner's objective is then pooled over the frames,
    #: 100 - F1 (%), instead of the 95th percentile of ``frame_error``
    frame_counts: Callable[[Any, dict], tuple[int, int, int] | None] | None = None
    #: ``truth_reader(path) -> {frame: truth_row}``: the family's truth file (None: the generators'
    #: one-row-per-frame ``truth.csv``, uavtune.io.truth.read_truth)
    truth_reader: Callable[[Any], dict[int, Any]] | None = None
    #: ``scene_objects(result) -> [(track id, (x, y, z), range m)]``: what the 3D view of a forward
    #: camera places around the observer (body frame: X forward, Y left, Z up, metres)
    scene_objects: Callable[[Any], list[tuple[int, tuple[float, float, float], float]]] | None = None
    #: the truth column plotted beside ``primary`` (None: the truth measures something else)
    truth_primary: str | None = None
    #: what a frame whose result is ``ok`` has, for the run's summary line ("317 frames processed,
    #: 12 with an estimate")
    ok_words: str = "with an estimate"

    def covers(self, pipeline_name: str) -> bool:
        if self.prefix.endswith("."):
            return pipeline_name.startswith(self.prefix)
        return pipeline_name == self.prefix


def _generic_views() -> list:
    import rerun.blueprint as rrb

    return [rrb.TimeSeriesView(origin="metrics", name="metrics")]


def scalar_fields(res: Any) -> list[str]:
    """The numeric / boolean fields of a result dataclass (the readouts of a family without its own)."""
    if not dataclasses.is_dataclass(res):
        return []
    out = []
    for f in dataclasses.fields(res):
        v = getattr(res, f.name, None)
        if f.name in ("frame", "t_s", "note") or isinstance(v, np.ndarray | list | dict | tuple):
            continue
        t = str(f.type)
        if v is None and ("ndarray" in t or not any(k in t for k in ("float", "int", "bool"))):
            continue  # absent geometry, not a missing number
        if v is None or isinstance(v, bool | int | float | np.integer | np.floating):
            out.append(f.name)
    return out[:16]


GENERIC = Family(name="generic", prefix="", draw=_draw.draw_note_only)
