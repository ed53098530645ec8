"""Everything a run needs, built from user inputs: source, pipeline, parameters, camera, telemetry.

Shared by ``uavtune run``, the GUI and the recorder, so that the three agree on how inputs are
resolved. Resolution order for parameters: the pipeline's defaults, then the preset, then
``--set`` overrides. A bundled sample (``sample:NAME``) brings its own camera, telemetry and
default pipeline; explicit options win over them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import uavtune.pipelines as pipelines
from uavtune.errors import UserError, check_input_file
from uavtune.io.telemetry import MAX_ALTITUDE_M
from uavtune.io.truth import read_truth
from uavtune.pipelines.base import Context, Frame, InputError, Pipeline
from uavtune.pipelines.camera import CameraModel
from uavtune.pipelines.params import ParamError
from uavtune.resources import default_model, default_verifier

DEFAULT_SAMPLE = "nadir"

#: command-line file options and the pipeline parameter each one sets
FILE_OPTIONS = {"reference": "--reference", "runway": "--runway", "model": "--model"}


#: Files the app supplies when a pipeline's file parameter is left empty: pipelines/ knows no paths
#: and no file formats. ``neighbours`` runs the project's own detector, trained by
#: uavtune.train.detector and shipped in samples/; ``--model`` / a preset override it. Its patch
#: verifier (uavtune.train.verifier) is filled in the same way; it runs only while ``verify`` > 0,
#: which the shipped detector's settings (DEFAULT_FILE_PARAMS) turn on.
DEFAULT_FILES: dict[tuple[str, str], Path] = {
    ("neighbours", "model"): default_model(),
    ("neighbours", "verifier"): default_verifier(),
}


#: Parameters that go with a default file, applied when that file is the one used and the
#: parameter was not given (sample, preset, --set): the shipped detector's scores are its own, and
#: its verifier runs behind it. The declared defaults (verifier off, confidence 0.3, temporal rule
#: off) suit COCO exports such as YOLOX-nano. For the shipped model the settings are chosen on the
#: validation split of the CC0 clips, never on the test split (``python -m
#: uavtune.benchmarks.detector_tracks --split val --grid``: the grid point with the fewest false UAVs
#: per frame on the bird / aeroplane / helicopter clips, worst class, among those whose drone recall
#: and precision both reach 0.92, and within 0.01 of it the one reporting soonest): confidence 0.3,
#: min_hits 2, no track score and, for the shipped verifier (its verify and verify_stat swept at
#: those settings), the median of a track's P(UAV) at verify 0.8: recall 0.937, precision 0.990 and
#: 0.000 / 0.000 / 0.005 false UAVs per frame there (the mean at 0.75: 0.929, 0.998 and 0.014 on the
#: worst class; without the verifier, at its best settings: recall 0.932 and 0.27 / 0.38 / 0.23;
#: docs/detector.md). At that point the verifier's hold, swept after it (verify_hold_after 10-50,
#: verify_hold 0.3-0.7): a track passed over 30 detections stays while its median stays >= 0.7
#: (a hysteresis, the mildest of the points with the most recall and no more false UAVs: recall
#: 0.964, the same 0.005 on the worst class; holds after 10 or 20 let a helicopter clip in).
#: The full grid ties confidence 0.3 / 0.4 / 0.5 on false UAVs and gives 0.5 0.3 points more recall;
#: confidence stays 0.3, which reports 2.5 points more of the far validation clips' drones
#: (docs/detector.md, "Where the app departs from the rule").
#: tile_scale 2 is the scale the shipped detector learnt at (640x512 clips into its 320x256 input):
#: larger frames are detected in 640x512 tiles as well (docs/neighbours.md, "Large frames: tiles");
#: 640x512 and smaller stay one pass.
DEFAULT_FILE_PARAMS: dict[tuple[str, str], dict[str, Any]] = {
    ("neighbours", "model"): {
        "verify": 0.8,
        "verify_stat": "median",
        "verify_hold_after": 30,
        "verify_hold": 0.7,
        "tile_scale": 2.0,
    },
}


def with_default_file_params(
    pipeline_name: str, params: dict[str, Any], explicit: Iterable[str] = ()
) -> dict[str, Any]:
    """``params`` with DEFAULT_FILE_PARAMS applied where the default file will be used (its
    parameter is empty and the file exists), except for the names in ``explicit``."""
    out = dict(params)
    explicit = set(explicit)
    for (name, key), extra in DEFAULT_FILE_PARAMS.items():
        path = DEFAULT_FILES.get((name, key))
        if name == pipeline_name and not out.get(key) and path is not None and path.is_file():
            out.update({k: v for k, v in extra.items() if k not in explicit})
    return out


def app_defaults(pipeline_name: str) -> dict[str, Any]:
    """The declared defaults of a pipeline as the app runs it (with DEFAULT_FILE_PARAMS): what a
    pipeline switch or "Reset to defaults" in the GUI sets."""
    return with_default_file_params(pipeline_name, pipelines.get_pipeline(pipeline_name).param_set().defaults())


def file_switch_params(pipeline_name: str, key: str, value: Any, params: dict[str, Any]) -> dict[str, Any]:
    """The parameters that follow a file parameter changed to ``value`` (the GUI's file field):
    moving off the default file (another path) takes the values DEFAULT_FILE_PARAMS brought for it
    back to the declared defaults; back to the default file (empty, or its own path) brings them
    again. A value the user changed (neither side's default) stays."""
    extra = DEFAULT_FILE_PARAMS.get((pipeline_name, key))
    if not extra:
        return {}
    default = DEFAULT_FILES.get((pipeline_name, key))
    to_default = not value or (default is not None and Path(str(value)).resolve() == default.resolve())
    declared = pipelines.get_pipeline(pipeline_name).param_set().defaults()
    out = {}
    for k, v_file in extra.items():
        was, now = (declared[k], v_file) if to_default else (v_file, declared[k])
        if params.get(k) == was:
            out[k] = now
    return out


def with_default_files(pipeline_name: str, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` with the app's default files filled in where the parameter is empty and the
    file exists (a missing default leaves it empty: the pipeline then says what to pass)."""
    out = dict(params)
    for (name, key), path in DEFAULT_FILES.items():
        if name == pipeline_name and not out.get(key) and path.is_file():
            out[key] = str(path)
    return out


def given_source(
    text: str | None, what: str = "SOURCE", expected: str = "a video, an image, an image folder or sample:NAME"
) -> str | None:
    """``text`` unless it is empty or blank: a source that is given must name something (an empty
    one is refused rather than taken as the default sample or the current folder)."""
    if text is not None and not text.strip():
        raise UserError(f"{what} {text!r}: empty, expected {expected}")
    return text


@dataclass
class Inputs:
    source: str | None = None
    pipeline: str | None = None
    preset: str | None = None
    overrides: list[str] = field(default_factory=list)
    camera: str | None = None
    altitude: float | None = None
    telemetry: str | None = None
    fps: float | None = None
    files: dict[str, str | None] = field(default_factory=dict)  # reference / runway / model
    #: the log time of the first frame: seconds, "auto" (estimated by the run), or None (0)
    telemetry_offset: str | float | None = None
    #: a ROS bag's topics: the frames, the telemetry (when the bag holds several candidates)
    image_topic: str | None = None
    telemetry_topic: str | None = None

    @classmethod
    def from_args(cls, a) -> Inputs:
        """The inputs named by parsed command-line options (those a command does not have stay unset)."""

        def opt(name: str, default=None):
            return getattr(a, name, default)

        from uavtune.io.presets import preset_arg

        files = {k: opt(k) for k in ("reference", "runway", "model")}
        return cls(
            source=given_source(opt("source")),
            pipeline=opt("pipeline"),
            preset=preset_arg(opt("preset")),
            overrides=list(opt("overrides", []) or []),
            camera=opt("camera"),
            altitude=opt("altitude"),
            telemetry=opt("telemetry"),
            fps=opt("fps"),
            files={k: v for k, v in files.items() if v is not None},
            telemetry_offset=opt("telemetry_offset"),
            image_topic=opt("image_topic"),
            telemetry_topic=opt("telemetry_topic"),
        )


@dataclass
class Session:
    inputs: Inputs
    source: Any
    pipeline_cls: type[Pipeline]
    params: dict[str, Any]
    camera: CameraModel
    camera_desc: str
    telemetry: Any | None
    altitude: float | None
    preset_note: str = ""
    #: where the telemetry came from ("--telemetry", "the sample", "found beside the video")
    telemetry_origin: str = ""
    offset_auto: bool = False
    #: no camera file: the default field of view (``camera_desc`` says which)
    camera_default: bool = False
    #: the camera file read (given, or the sample's); None without one
    camera_path: str | None = None

    def truth_at(self, t: float) -> dict[str, float]:
        """The flight log's truth at video time ``t`` (uavtune.io.truth), empty without one."""
        tel = self.telemetry
        if tel is None or tel.kind == "csv" or not tel.has_velocity:
            return {}
        from uavtune.io.truth import truth_row

        return truth_row(tel, t)

    @property
    def pipeline_name(self) -> str:
        return self.pipeline_cls.name

    def input_files(self) -> dict[str, str]:
        """Every file the run reads, by what it is: the source, the preset, the camera, the
        telemetry and each file parameter (the runway reference and JSON, the detector and its
        verifier), whether given by an option, ``--set``, the preset, the sample or the app's
        defaults. An output must be none of them."""
        files = {
            **self.source.files_read(),
            "preset": self.inputs.preset,
            "camera": self.camera_path,
            "telemetry": getattr(self.telemetry, "path", None),
        }
        params = with_default_files(self.pipeline_name, self.params)
        for p in self.pipeline_cls.param_set().params:
            if p.kind == "file" and params.get(p.name):
                files.setdefault(p.name, str(params[p.name]))
        return {k: str(v) for k, v in files.items() if v}

    def context(self, params: dict[str, Any] | None = None) -> Context:
        """The pipeline's context; file parameters (a runway reference image, ...) are loaded
        by uavtune.io.loaders and passed in ``extra``."""
        from uavtune.io.loaders import load_file_params

        params = self.params if params is None else params
        ps = self.pipeline_cls.param_set()
        # loaded once per set of file paths: the GUI makes a pipeline on every parameter change
        key = tuple((p.name, params.get(p.name)) for p in ps.params if p.kind == "file")
        cache = self.__dict__.setdefault("_extra_cache", {})
        if key not in cache:
            cache.clear()
            cache[key] = load_file_params(ps, params)
        return Context(camera=self.camera, altitude_m=self.altitude, extra=dict(cache[key]))

    def make_pipeline(self, params: dict[str, Any] | None = None) -> Pipeline:
        params = with_default_files(self.pipeline_name, dict(self.params if params is None else params))
        try:
            return self.pipeline_cls(params, self.context(params))
        except (ParamError, InputError) as e:
            raise UserError(str(e)) from None

    def attach(self, frame: Frame) -> Frame:
        if self.telemetry is not None:
            frame.telemetry = self.telemetry.at(frame.t)
        return frame

    def frames(self, prefetch: int = 4) -> Iterator[Frame]:
        """The frames in order, telemetry attached. With ``prefetch`` > 0 a reader thread decodes
        ahead (OpenCV releases the GIL while decoding), so decoding overlaps processing on a
        second core."""
        if prefetch <= 0:
            for fr in self.source:
                yield self.attach(fr)
            return
        import queue
        import threading

        q: queue.Queue = queue.Queue(maxsize=prefetch)
        stop = threading.Event()
        END = object()

        def reader():
            try:
                for fr in self.source:
                    if stop.is_set():
                        return
                    q.put(fr)
                q.put(END)
            except BaseException as e:  # handed to the consumer
                q.put(e)

        th = threading.Thread(target=reader, name="uavtune-reader", daemon=True)
        th.start()
        try:
            while True:
                item = q.get()
                if item is END:
                    break
                if isinstance(item, BaseException):
                    raise item
                yield self.attach(item)
        finally:
            stop.set()
            while th.is_alive():
                try:
                    q.get_nowait()
                except queue.Empty:
                    th.join(0.05)

    def read(self, index: int) -> Frame:
        return self.attach(self.source.read(index))

    def describe(self) -> dict[str, Any]:
        """What produced a result: logged with recordings and shown in the GUI."""
        cam = self.camera
        return {
            "pipeline": self.pipeline_name,
            "params": self.params,
            "source": self.inputs.source,
            "camera": self.camera_desc,
            "camera_model": {
                "width": cam.width,
                "height": cam.height,
                "fx": cam.fx,
                "fy": cam.fy,
                "cx": cam.cx,
                "cy": cam.cy,
                "dist": list(cam.dist),
            },
            "altitude_m": self.altitude,
            "telemetry": self.inputs.telemetry,
            "telemetry_offset_s": None if self.telemetry is None else self.telemetry.offset_s,
        }


def sample_info(spec: str) -> tuple[Path, dict] | None:
    if not spec.startswith("sample:"):
        return None
    from uavtune.synth.samples import sample_path

    name = spec.split(":", 1)[1]
    if not name.strip():
        from uavtune.synth.samples import list_samples

        known = ", ".join(f"sample:{s['name']}" for s in list_samples()) or "none"
        raise UserError(f"{spec!r}: no sample name, expected sample:NAME (known: {known})")
    try:
        folder = Path(sample_path(name))
    except KeyError as e:
        raise UserError(str(e).strip("'\"")) from None
    meta_path = folder / "sample.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise UserError(f"{meta_path}: cannot read the sample description ({e})") from None
    return folder, meta


def sample_start(spec: str) -> tuple[str, dict[str, Any]] | None:
    """A sample's pipeline and the parameters it opens with (the declared defaults, the sample's
    own parameters and file inputs, DEFAULT_FILE_PARAMS): what :func:`build_session` resolves for
    it without a preset. None for a source that is not a sample or a sample without a pipeline."""
    info = sample_info(spec)
    if not info or not info[1].get("pipeline"):
        return None
    folder, meta = info
    name = meta["pipeline"]
    ps = pipelines.get_pipeline(name).param_set()
    own = meta.get("params", {})
    try:
        params = ps.resolve(own, where="sample.json")
    except ParamError as e:
        raise UserError(str(e)) from None
    for key in FILE_OPTIONS:
        if key in ps.by_name and not params.get(key) and isinstance(meta.get(key), str):
            params[key] = str(folder / meta[key])
    return name, with_default_file_params(name, params, explicit=set(own))


def folder_needs_fps(spec: str) -> bool:
    """True for an image folder that names no frame rate of its own (``fps.txt``, ``source.json``)."""
    from uavtune.io.sources import _sidecar_fps

    p = Path(spec)
    if spec.startswith("sample:") or not p.is_dir():
        return False
    try:
        return _sidecar_fps(p) is None
    except UserError:
        return False  # a broken sidecar: opening the folder says what is wrong with it


def _pipeline_class(name: str, preset, preset_path: str | None) -> type:
    """The pipeline ``name``, and the preset (read from ``preset_path``) made for it; UserError else."""
    try:
        cls = pipelines.get_pipeline(name)
    except pipelines.UnknownPipeline as e:
        raise UserError(str(e)) from None
    if preset and preset.pipeline != name:
        raise UserError(f"{preset_path}: preset is for pipeline {preset.pipeline!r}, not {name!r}")
    return cls


def check_parameters(pipeline: str | None, preset_path: str | None, overrides: list[str]) -> str | None:
    """The pipeline, the preset and the ``--set`` overrides checked without a source, as
    :func:`build_session` resolves them (UserError, one line, on the first fault): for a command
    that applies them to many sources (``uavtune batch``) and must refuse them once, before the
    first. Returns the pipeline's name, or None when only a source would tell it (a sample's)."""
    from uavtune.io.presets import load_preset

    if preset_path:
        check_input_file(preset_path, "--preset")
    preset = load_preset(preset_path) if preset_path else None
    name = pipeline or (preset.pipeline if preset else None)
    if not name:
        for text in overrides:
            if "=" not in text:
                raise UserError(f"--set {text}: expected KEY=VALUE")
        return None
    ps = _pipeline_class(name, preset, preset_path).param_set()
    try:
        ps.resolve({}, preset.params if preset else {}, where="sample.json")
        ps.parse_overrides(list(overrides))
    except ParamError as e:
        raise UserError(str(e)) from None
    return name


def build_session(inp: Inputs) -> Session:
    from uavtune.io.camera import camera_for_source, load_camera
    from uavtune.io.flightlog import load_any, srt_beside
    from uavtune.io.presets import load_preset
    from uavtune.io.sources import open_source

    source_spec = inp.source or f"sample:{DEFAULT_SAMPLE}"
    for flag, val in (("--preset", inp.preset), ("--camera", inp.camera), ("--telemetry", inp.telemetry)) + tuple(
        (f"--{k}", v) for k, v in (inp.files or {}).items()
    ):
        if val:  # a FIFO, a socket or a device would block the reader or never end
            check_input_file(val, flag)
    sample = sample_info(source_spec)

    # pipeline and parameters
    preset = load_preset(inp.preset) if inp.preset else None
    name = inp.pipeline or (preset.pipeline if preset else None) or (sample[1].get("pipeline") if sample else None)
    if not name:
        raise UserError("no pipeline given: pass --pipeline NAME (see `uavtune params`)")
    cls = _pipeline_class(name, preset, inp.preset)
    ps = cls.param_set()
    try:
        # a sample may bring parameters of its scene (e.g. the airframe width): under the preset
        sample_params = sample[1].get("params", {}) if sample and sample[1].get("pipeline") == name else {}
        params = ps.resolve(sample_params, preset.params if preset else {}, where="sample.json")
        overrides = ps.parse_overrides(inp.overrides)
        params.update(overrides)
        for key, flag in FILE_OPTIONS.items():
            val = inp.files.get(key)
            if val is None:
                continue
            if key not in ps.by_name:
                raise UserError(f"{flag} is not used by pipeline {name!r}")
            params.update(ps.validate({key: val}, where=flag))
    except ParamError as e:
        raise UserError(str(e)) from None
    if sample:  # a sample may bring its file inputs (the runway sample: reference.png, runway.json)
        for key in FILE_OPTIONS:
            if key in ps.by_name and not params.get(key) and isinstance(sample[1].get(key), str):
                params[key] = str(sample[0] / sample[1][key])
    for key in FILE_OPTIONS:
        val = params.get(key) if key in ps.by_name else None
        if val and not Path(val).is_file():
            raise UserError(f"{val}: {key} file not found")
    params = with_default_file_params(
        name, params, explicit=set(sample_params) | set(overrides) | set(preset.params if preset else ())
    )

    # source
    source = open_source(
        source_spec if not sample else str(sample[0] / sample[1]["source"]), fps=inp.fps, image_topic=inp.image_topic
    )
    from uavtune.io.sources import MIN_FRAME_PX

    if min(source.width, source.height) < MIN_FRAME_PX:
        source.close()
        raise UserError(
            f"{source.path}: the frames are {source.width}x{source.height} px, "
            f"expected at least {MIN_FRAME_PX} px a side"
        )
    bag = source.kind == "bag"
    if inp.telemetry_topic and not bag:
        raise UserError("--telemetry-topic: the source is not a ROS bag")

    # camera
    cam_path = inp.camera or (str(sample[0] / sample[1]["camera"]) if sample and sample[1].get("camera") else None)
    bag_camera = source.camera() if bag and not cam_path else None
    if bag_camera is not None:
        camera_desc = f"{source_spec}'s camera_info"
        camera = camera_for_source(bag_camera, source.width, source.height, where=camera_desc)
    elif cam_path:
        camera = camera_for_source(load_camera(cam_path), source.width, source.height, where=str(cam_path))
        # a sample's own camera is named by the sample (its path is inside the installed package)
        camera_desc = f"{source_spec}'s {sample[1]['camera']}" if sample and not inp.camera else str(cam_path)
    else:
        camera = CameraModel.default_for(source.width, source.height)
        camera_desc = f"default: {camera.hfov_deg:.0f} deg horizontal field of view, no distortion (pass --camera)"

    # altitude / telemetry
    telemetry, origin, found = None, "", False
    if inp.telemetry:
        tel_path, origin = inp.telemetry, "--telemetry"
    elif sample and sample[1].get("telemetry") and inp.altitude is None:
        tel_path, origin = str(sample[0] / sample[1]["telemetry"]), "the sample"
    elif not sample and source.kind == "video" and srt_beside(source_spec):
        tel_path, origin, found = srt_beside(source_spec), "found beside the video", True
    else:
        tel_path = None
    if bag and not tel_path:
        telemetry = source.telemetry(inp.telemetry_topic)
        origin = "the bag" if telemetry is not None else ""
    if inp.altitude is not None and not (0 < inp.altitude < MAX_ALTITUDE_M):
        raise UserError(f"--altitude {inp.altitude:g}: expected a height above ground in (0, {MAX_ALTITUDE_M:.0f}) m")
    offset, auto = parse_offset(inp.telemetry_offset)
    if tel_path:
        telemetry = load_any(tel_path)
        if not telemetry.columns:  # subtitles without telemetry (a film's dialogue, a cut DJI file)
            if found:  # not named by the user: the video simply has no log
                telemetry, tel_path, origin = None, None, ""
            else:
                raise UserError(
                    f"{tel_path}: holds no telemetry (no height, position or heading in any of its records)"
                )
    if telemetry is not None:
        tel_path = telemetry.path
        if inp.altitude is not None:  # an explicit height wins over the log's
            telemetry.columns.pop("altitude_m", None)
            telemetry.height_ref = f"--altitude {inp.altitude:g} (the log's height not used)"
        if offset is not None:
            telemetry.offset_s = offset
        n = len(source)
        if n and source.kind != "image" and not auto:
            telemetry.check_covers(0.0, _last_time(source), tel_path)
        if "altitude" in cls.NEEDS and inp.altitude is None and "altitude_m" not in telemetry.columns:
            raise UserError(
                f"{tel_path}: no height above the ground in the log ({telemetry.height_ref.split(': ', 1)[-1]}); "
                "pass --altitude M"
            )
    elif inp.telemetry_offset is not None:
        raise UserError("--telemetry-offset: there is no telemetry (pass --telemetry F)")
    if "altitude" in cls.NEEDS and telemetry is None and inp.altitude is None:
        raise UserError(f"{name} needs the height above ground: pass --altitude M or --telemetry F")
    return Session(
        inp,
        source,
        cls,
        params,
        camera,
        camera_desc,
        telemetry,
        inp.altitude,
        preset.note if preset else "",
        telemetry_origin=origin,
        offset_auto=auto,
        camera_default=not (bag_camera is not None or cam_path),
        camera_path=str(cam_path) if cam_path else None,
    )


def parse_offset(value) -> tuple[float | None, bool]:
    """``--telemetry-offset``: (seconds or None, auto?)."""
    if value is None or value == "":
        return None, False
    if isinstance(value, str) and value.strip().lower() == "auto":
        return None, True
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(
            f"--telemetry-offset {value}: expected seconds (the log time of the first frame) or auto"
        ) from None
    if not math.isfinite(v):
        raise UserError(f"--telemetry-offset {value}: expected a finite number of seconds or auto")
    return v, False


def _last_time(source) -> float:
    n = len(source)
    if source.fps:
        return (n - 1) / source.fps
    try:
        return source.read(n - 1).t
    except Exception:
        return 0.0


def load_truth(source: str) -> dict[int, dict[str, float]]:
    """Ground truth per frame of a bundled sample (its truth.csv), else empty."""
    try:
        info = sample_info(source)
    except UserError:
        return {}
    if not info or not info[1].get("truth"):
        return {}
    return read_truth(info[0] / info[1]["truth"])
