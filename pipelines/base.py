"""The pipeline contract and the registry.

A pipeline is a class with a ``name``, a list of declared ``PARAMS`` (see params.py), and
``step(frame) -> Result``. It is stateful across frames and must be ``reset()`` on a seek or on a
parameter change whose declaration has ``resets=True``. Results carry SI units and pixel geometry;
nothing here draws, logs or reads files.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .camera import CameraModel
from .params import Param, ParamSet, brief


class InputError(ValueError):
    """A pipeline's input (a model file, a reference, an image size) cannot be used.

    One line naming the input and what was expected; the app shows it as a user error."""


@dataclass
class Telemetry:
    """Per-frame telemetry, interpolated to the frame time. Angles in degrees; None = unknown.

    ``altitude_m`` is the height above the ground; ``lat_deg`` / ``lon_deg`` the position (WGS84)
    and ``vn_mps`` / ``ve_mps`` the horizontal velocity over the ground (north, east), where the
    flight log has them."""

    altitude_m: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    yaw_deg: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    vn_mps: float | None = None
    ve_mps: float | None = None


@dataclass
class Frame:
    index: int
    t: float  # seconds from the start of the source
    image: np.ndarray  # BGR uint8, HxWx3 (or HxW grey)
    telemetry: Telemetry | None = None


@dataclass
class Context:
    """What a pipeline knows about the world besides the pixels."""

    camera: CameraModel | None = None
    altitude_m: float | None = None  # fixed altitude above ground when no telemetry
    extra: dict[str, Any] = field(default_factory=dict)  # pipeline-specific inputs (arrays)

    def altitude_for(self, frame: Frame) -> float | None:
        if frame.telemetry is not None and frame.telemetry.altitude_m is not None:
            return frame.telemetry.altitude_m
        return self.altitude_m


class StageTimer:
    """Collects wall time per named stage of one ``step`` (milliseconds)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + (now - self._t) * 1e3
        self._t = now


class Pipeline:
    name: ClassVar[str] = ""
    title: ClassVar[str] = ""
    PARAMS: ClassVar[list[Param]] = []
    #: names of intermediate images a result may carry (for the GUI's view toggle)
    INTERMEDIATES: ClassVar[tuple[str, ...]] = ()
    #: what the pipeline needs from the context besides frames: "altitude", "camera"
    NEEDS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, params: dict[str, Any] | None = None, context: Context | None = None):
        self.paramset = self.param_set()
        self.params = self.paramset.resolve(params or {})
        self.context = context or Context()
        self.want: set[str] = set()  # intermediate images the caller wants (GUI view toggle)
        self.reset()

    @classmethod
    def param_set(cls) -> ParamSet:
        return ParamSet(cls.PARAMS)

    def reset(self) -> None:  # pragma: no cover - overridden
        pass

    def set_params(self, values: dict[str, Any]) -> bool:
        """Apply validated changes; reset when a changed parameter invalidates state.

        Returns True when the pipeline was reset."""
        values = self.paramset.validate(values)
        changed = {k for k, v in values.items() if self.params.get(k) != v}
        self.params.update(values)
        if any(self.paramset.by_name[k].resets for k in changed):
            self.reset()
            return True
        return False

    def step(self, frame: Frame) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError


REGISTRY: dict[str, type[Pipeline]] = {}


def register(cls: type[Pipeline]) -> type[Pipeline]:
    if not cls.name:
        raise TypeError(f"{cls.__name__} has no name")
    REGISTRY[cls.name] = cls
    return cls


class UnknownPipeline(KeyError):
    def __str__(self) -> str:  # one line, names what exists
        return f"unknown pipeline {brief(self.args[0])} (known: {', '.join(sorted(REGISTRY))})"


def get_pipeline(name: str) -> type[Pipeline]:
    try:
        return REGISTRY[name]
    except KeyError:
        raise UnknownPipeline(name) from None
