"""Controls from the declarations: which GUI control each declared parameter gets
(:func:`control_spec`), its hover hint, and a control's value coerced back by the declaration
(:func:`value_from_control`). Used by the Parameters folder (``panels/parameters.py``)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from uavtune.pipelines.params import Param

#: a bounded number with more positions than this gets a number field, not a slider
MAX_SLIDER_STEPS = 10000


@dataclass(frozen=True)
class ControlSpec:
    """The GUI control of one declared parameter (derived, never written by hand)."""

    name: str
    control: str  # "slider" | "number" | "dropdown" | "checkbox" | "text"
    label: str
    hint: str
    initial: Any
    min: float | None = None
    max: float | None = None
    step: float | None = None
    options: tuple[str, ...] = ()
    stage: str = "general"


def hint_for(p: Param) -> str:
    """The one-line help, its unit and its range (what the hover hint shows)."""
    bits = [p.help.strip()] if p.help else []
    extra = []
    if p.unit:
        extra.append(f"unit: {p.unit}")
    if p.kind in ("int", "float"):
        extra.append(p.range_text())
    elif p.kind == "file" and p.extensions:
        extra.append("accepts " + ", ".join(p.extensions))
    if not p.resets:
        extra.append("does not reset tracking")
    if extra:
        bits.append("(" + "; ".join(extra) + ")")
    return " ".join(bits) or p.name


def control_spec(p: Param, value: Any | None = None) -> ControlSpec:
    """Int/float with both bounds and at most :data:`MAX_SLIDER_STEPS` steps: a slider (with
    viser's number box beside it for typing); unbounded or huge ranges: a number field (a slider
    over 1..1e7 cannot be aimed); enum: dropdown; bool: checkbox; file/str: text field."""
    v = p.default if value is None else value
    label = p.name + (f" ({p.unit})" if p.unit else "")
    hint = hint_for(p)
    if p.kind in ("int", "float"):
        step = p.step
        if step is None:
            if p.kind == "int":
                step = 1
            elif p.min is not None and p.max is not None:
                step = _nice_step((p.max - p.min) / 100.0)
            else:
                step = _nice_step(abs(float(p.default)) / 100.0 if p.default else 0.01)
        if p.kind == "int":
            step = max(1, int(round(step)))
        bounded = p.min is not None and p.max is not None
        n = (p.max - p.min) / step if bounded else math.inf
        kind = "slider" if bounded and n <= MAX_SLIDER_STEPS else "number"
        cast = int if p.kind == "int" else float
        return ControlSpec(
            p.name,
            kind,
            label,
            hint,
            cast(v),
            None if p.min is None else cast(p.min),
            None if p.max is None else cast(p.max),
            cast(step),
            stage=p.stage,
        )
    if p.kind == "enum":
        return ControlSpec(p.name, "dropdown", label, hint, str(v), options=tuple(p.choices), stage=p.stage)
    if p.kind == "bool":
        return ControlSpec(p.name, "checkbox", label, hint, bool(v), stage=p.stage)
    return ControlSpec(p.name, "text", label, hint, "" if v is None else str(v), stage=p.stage)


def control_specs(params: Iterable[Param], values: dict[str, Any] | None = None) -> list[ControlSpec]:
    values = values or {}
    return [control_spec(p, values.get(p.name)) for p in params]


def _decimals(step: float | None) -> int:
    """Decimal digits of a step (0.0005 -> 4, 0.1 -> 1, 5 -> 0)."""
    if not step:
        return 6
    txt = f"{step:.10f}".rstrip("0")
    return len(txt.split(".")[1]) if "." in txt else 0


def _nice_step(x: float) -> float:
    if not x > 0 or not math.isfinite(x):
        return 0.01
    e = math.floor(math.log10(x))
    return float(10.0**e)


def value_from_control(p: Param, raw: Any) -> Any:
    """A control's value coerced by the declaration (ParamError when it is not acceptable).

    Sliders can deliver floats such as 0.30000000000000004: snap to the step grid first."""
    if p.kind == "int" and isinstance(raw, float) and raw == round(raw):
        raw = int(round(raw))
    if p.kind == "float" and isinstance(raw, (int, float)) and not isinstance(raw, bool):
        raw = round(float(raw), _decimals(p.step) + 3)
    if p.kind == "file" and isinstance(raw, str) and not raw.strip():
        raw = ""
    return p.coerce(raw)


def checked_dropdown(gui, label: str, options, **kw):
    """``gui.add_dropdown`` whose value is always one of its options. A client can send any value
    for a dropdown (viser does not check it against the options): a file path sent as the
    Sample, say, would open a file outside the allowed folders, and an unknown speed or
    pipeline would fail in a callback. A check registered first, on the event loop, puts such a
    value back to the last good one before any other callback runs or reads it."""
    handle = gui.add_dropdown(label, options, **kw)
    last = [handle.value]

    async def check(_event) -> None:
        if handle.value in tuple(handle.options):
            last[0] = handle.value
            return
        good = last[0] if last[0] in tuple(handle.options) else tuple(handle.options)[0]
        handle.value = good

    handle.on_update(check)
    return handle
