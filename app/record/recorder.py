"""Record a run to a Rerun file (``.rrd``).

The per-family part (overlay entities, metrics, their time-series views, how the camera is
mounted) comes from :func:`uavtune.families.family_for`; a pipeline no family covers still gets
image, pose and session documents. A default blueprint (2D camera + overlay, 3D world, the
family's time series, the session documents) is sent with the recording; the application id is
``"uavtune"``. The entity layout is in :mod:`uavtune.record.entities`.

Velocity arrow (pixels). The ground-speed result is the *vehicle's* velocity over the ground in
the (levelled) image axes, ``vx`` right, ``vy`` down, m/s, which is the opposite of the scene
flow. It is drawn from the principal point ``(cx, cy)`` as the vehicle's displacement over
``arrow_seconds``, projected at the ground at the frame's altitude::

    vector_px = (vx_mps, vy_mps) * f_px / altitude_m * arrow_seconds

with ``f_px = CameraModel.f_px`` (the mean of fx and fy) of the camera at the frame's size and
``altitude_m`` the altitude the estimate used (``result.altitude_m``). ``f_px / altitude_m`` is
the inverse of the ground sample distance: so at 1 s the arrow reaches the image point the
vehicle will be above a second later. :func:`uavtune.record.columns.velocity_arrow_px` is that formula.

Cost and memory. The picture of a frame (reading a folder's JPEG file, or encoding one: OpenCV
releases the GIL) is made on an encoder thread, at most ``queue_size`` frames ahead, so that it
overlaps the next ``pipeline.step``; that thread also sends the pictures, IMAGE_BATCH at a time,
with ``send_columns`` and their own frame and time. Everything else is logged from the caller's
thread: small per-frame entities (overlay, pose, metrics) are buffered for ``flush_every`` frames
and sent with ``send_columns`` (one call per entity instead of one ``rr.log`` per entity and
frame). Nothing else is kept: RecordingStream's batcher writes to the file sink as it goes. The
only large allocation is a referenced video's bytes (once).

Output. The recording is written to a temporary file beside the target and renamed into place
by ``close(ok=True)``; ``close(ok=False)`` removes it, so an interrupted run leaves no half file.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uavtune.errors import UserError, forget_temp, temp_beside
from uavtune.errors import check_output_path as _check_output_path
from uavtune.families import Family, family_for
from uavtune.pipelines.camera import CameraModel, level_from_camera, yaw_matrix
from uavtune.record.columns import (
    DEFAULT_ARROW_SECONDS,
    IMAGE_BATCH,
    ColumnBuffer,
    FrameContext,
    _rr,
    blobs_array,
    deferred_mat3x3,
)
from uavtune.record.documents import _json_block, printable
from uavtune.record.entities import (
    ARROW_COLOR,
    BODY_FROM_FORWARD_CAM,
    CLASSES,
    E_CAMERA,
    E_CAMERA_DOC,
    E_IMAGE,
    E_NEIGHBOURS,
    E_OVERLAY,
    E_PRESET,
    E_RECORDING_DOC,
    E_VIDEO,
    E_WORLD,
    E_WORLD_VELOCITY,
    WORLD_FROM_BODY,
)
from uavtune.record.media import jpeg_orientation, probe_video
from uavtune.session import with_default_files

APP_ID = "uavtune"
DEFAULT_JPEG_QUALITY = 75
VIDEO_MODES = ("auto", "jpeg", "reference")


# annotation classes of camera/overlay


# -- small pure helpers --------------------------------------------------------------------------
def _umask() -> int:
    """The process umask, without changing it where /proc tells (os.umask sets it, racily)."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    m = os.umask(0o022)
    os.umask(m)
    return m


def _free_bytes(path) -> int | None:
    try:
        st = os.statvfs(os.path.dirname(os.path.abspath(path)))
        return st.f_bavail * st.f_frsize
    except OSError:
        return None


def check_output_path(path: str | os.PathLike, flag: str = "--rrd") -> Path:
    return _check_output_path(path, flag)


def _blueprint(family: Family):
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(
                origin="camera",
                name="camera + overlay",
                overrides={f"/{e}": rrb.EntityBehavior(visible=False) for e in family.hidden_entities},
            ),
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="world"),
                rrb.Tabs(*family.record_views(), rrb.TextDocumentView(origin="session", name="preset / camera")),
                row_shares=[3, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class Recorder:
    """Streams one run into a ``.rrd`` file: ``log(frame, result)`` per frame, then ``close(ok)``.

    Parameters: ``params`` (what the pipeline runs with; default ``session.params``),
    ``jpeg_quality`` 1..100, ``image_every`` N >= 1 (JPEG frames only: log the image of every
    Nth logged frame; overlays, poses and metrics are logged on every frame), ``video`` "auto" |
    "jpeg" | "reference" (see the module docstring), ``arrow_seconds`` > 0 (velocity arrows),
    ``threaded`` (encode JPEG frames on a background thread; ``images``, ``image_bytes`` are
    final after ``close``), ``queue_size`` (frames being encoded at most), ``flush_every``
    (frames per columnar batch of the small entities).
    The output path is checked first (UserError, one line). Uses its own
    ``rr.RecordingStream``, never the global one, so the GUI can record while it is showing.
    """

    def __init__(
        self,
        session,
        path: str | os.PathLike,
        *,
        params: dict[str, Any] | None = None,
        jpeg_quality: int = DEFAULT_JPEG_QUALITY,
        image_every: int = 1,
        video: str = "auto",
        arrow_seconds: float = DEFAULT_ARROW_SECONDS,
        threaded: bool = True,
        queue_size: int = 4,
        flush_every: int = 128,
    ):
        self.path = check_output_path(path)
        if (
            isinstance(jpeg_quality, bool)
            or not isinstance(jpeg_quality, (int, np.integer))
            or not 1 <= jpeg_quality <= 100
        ):
            raise UserError(f"jpeg_quality = {jpeg_quality!r}: expected an integer 1..100")
        if isinstance(image_every, bool) or not isinstance(image_every, (int, np.integer)) or image_every < 1:
            raise UserError(f"image_every = {image_every!r}: expected an integer >= 1")
        if video not in VIDEO_MODES:
            raise UserError(f"video = {video!r}: expected one of {', '.join(VIDEO_MODES)}")
        if not (isinstance(arrow_seconds, (int, float)) and math.isfinite(arrow_seconds) and arrow_seconds > 0):
            raise UserError(f"arrow_seconds = {arrow_seconds!r}: expected a number > 0")
        rr = _rr()
        self.session = session
        # what the pipeline runs with, the app's default files included (e.g. the default detector)
        self.params = with_default_files(session.pipeline_name, dict(session.params if params is None else params))
        self.jpeg_quality = int(jpeg_quality)
        self.image_every = int(image_every)
        self.arrow_seconds = float(arrow_seconds)
        self.family = family_for(session.pipeline_name)
        self.frames = 0
        self.images = 0
        self.image_bytes = 0
        self._seen: set[str] = set()
        self._closed = False
        self._cams: dict[tuple[int, int], CameraModel] = {}
        self._pos = np.zeros(2)
        self._yaw_int = 0.0
        self._truth_half: float | None = None
        self._pinhole_size: tuple[int, int] | None = None
        self._cols: ColumnBuffer | None = None
        self._error: BaseException | None = None
        self._encoder: ThreadPoolExecutor | None = None
        self._pending: deque[Future] = deque()
        self._images_out: list[tuple[int, float, np.ndarray]] = []
        self._queue_size = max(1, int(queue_size))
        self._files: list[Path] | None = None

        # video referencing
        self.image_mode, self.video_note, self._video_ts = "jpeg", "", None
        src = session.source
        asset = None
        if getattr(src, "kind", "") == "video" and video != "jpeg":
            ok, why, got = probe_video(src.path)
            if ok:
                self.image_mode = "video"
                asset, self._video_ts = got
            elif video == "reference":
                raise UserError(f"{src.path}: cannot be referenced as video: {why}")
            self.video_note = why
        elif video == "reference":
            raise UserError(f"{getattr(src, 'path', src)}: video='reference' needs a video source")
        elif getattr(src, "kind", "") == "folder" and video == "auto" and isinstance(getattr(src, "files", None), list):
            self.image_mode = "files"
            self._files = src.files
            self.video_note = (
                "the folder's JPEG files are logged as they are (jpeg_quality applies to its other "
                "images and to JPEGs with an EXIF rotation)"
            )

        fd, tmp = temp_beside(self.path)
        os.close(fd)
        self._tmp = Path(tmp)
        try:
            self.rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
            self.rec.set_log_time_enabled(False)
            self.rec.set_log_tick_enabled(False)
            self.rec.save(self._tmp, default_blueprint=_blueprint(self.family))
            self._cols = ColumnBuffer(self.rec, every=flush_every)
            self._log_static(asset)
        except BaseException:
            rec = getattr(self, "rec", None)
            if rec is not None:
                rec.disconnect()
            self._discard()
            raise
        if threaded and self.image_mode in ("jpeg", "files"):
            self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="uavtune-jpeg")

    # -- static part -----------------------------------------------------------------------------
    def _log_static(self, asset) -> None:
        rr = _rr()
        from uavtune.io.presets import preset_to_json

        s = self.session
        rec = self.rec
        name = printable(f"{s.pipeline_name} on {s.inputs.source or getattr(s.source, 'spec', '')}")
        rec.send_recording_name(name)
        preset_text = preset_to_json(s.pipeline_name, self.params, s.preset_note or f"recorded by uavtune: {name}")
        rec.log(
            E_PRESET,
            rr.TextDocument(
                f"# Preset used for this recording\n\nPipeline `{s.pipeline_name}`; the block below is a preset "
                f"file (save it as .json and load it with --preset).\n\n" + _json_block(preset_text),
                media_type=rr.MediaType.MARKDOWN,
            ),
            static=True,
        )
        cam = s.camera
        cam_doc = {
            "camera_model": {
                "width": cam.width,
                "height": cam.height,
                "fx": cam.fx,
                "fy": cam.fy,
                "cx": cam.cx,
                "cy": cam.cy,
                "dist": [float(v) for v in cam.dist],
            },
            "camera": s.camera_desc,
            "hfov_deg": cam.hfov_deg,
            "altitude_m": s.altitude,
            "telemetry": s.inputs.telemetry,
            "source": s.inputs.source or getattr(s.source, "spec", None),
        }
        rec.log(
            E_CAMERA_DOC,
            rr.TextDocument("# Camera and inputs\n\n" + _json_block(cam_doc), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        import rerun

        rec_doc = {
            "image": self.image_mode,
            "video_note": self.video_note,
            "jpeg_quality": self.jpeg_quality,
            "image_every": self.image_every,
            "arrow_seconds": self.arrow_seconds,
            "velocity_arrow_px": "(vx_mps, vy_mps) * f_px / altitude_m * arrow_seconds, from (cx, cy)",
            "f_px": cam.f_px,
            "rerun_sdk": getattr(rerun, "__version__", "?"),
            "world_axes": "X right, Y back (image-down at yaw 0), Z down (the synthetic flights' world)",
        }
        rec.log(
            E_RECORDING_DOC,
            rr.TextDocument("# Recording settings\n\n" + _json_block(rec_doc), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        rec.log(
            E_OVERLAY,
            rr.AnnotationContext([rr.AnnotationInfo(id=i, label=l, color=c) for i, l, c in CLASSES]),
            static=True,
        )
        rec.log(E_WORLD, rr.ViewCoordinates.RBD, static=True)
        if E_NEIGHBOURS in self.family.overlay_entities:
            rec.log(E_NEIGHBOURS, rr.Transform3D(mat3x3=WORLD_FROM_BODY), static=True)
        if asset is not None:
            rec.log(E_VIDEO, asset, static=True)

    def _camera(self, w: int, h: int) -> CameraModel:
        cam = self._cams.get((w, h))
        if cam is None:
            cam = self._cams[(w, h)] = self.session.camera.for_size(w, h)
        return cam

    # -- per frame -------------------------------------------------------------------------------
    def log(self, frame, result) -> None:
        """Record one frame and its result. With ``threaded`` the frame's image is encoded on the
        encoder thread and logged by a later call (or ``close``): the caller must not modify
        ``frame.image`` afterwards (sources hand out a new array per frame)."""
        if self._closed:
            raise RuntimeError("Recorder.log after close")
        if self._error is not None:
            raise self._error
        try:
            self._log_now(frame, result)
        except BaseException as e:
            self._error = e
            raise

    def _source_jpeg(self, index: int) -> np.ndarray | None:
        """The bytes of the folder's file of frame ``index`` when it is a JPEG that can be logged
        as it is (upright: EXIF orientation 1), else None (the frame is encoded)."""
        files = self._files
        if files is None or not 0 <= index < len(files) or files[index].suffix.lower() not in (".jpg", ".jpeg"):
            return None
        try:
            data = np.fromfile(str(files[index]), dtype=np.uint8)
        except OSError:
            return None
        return data if jpeg_orientation(data) == 1 else None

    def _encode(self, image: np.ndarray) -> np.ndarray | None:
        ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return jpg if ok else None

    def _image_job(self, index: int, t: float, image: np.ndarray) -> int:
        """The frame's JPEG (the folder's own file, else encoded), queued for logging; runs on the
        encoder thread (or inline). Returns the bytes logged (0: none)."""
        data = self._source_jpeg(index) if self._files is not None else None
        if data is None:
            data = self._encode(image)
        if data is None:
            return 0
        self._images_out.append((index, t, data))
        if len(self._images_out) >= IMAGE_BATCH:
            self._send_images()
        return int(data.size)

    def _send_images(self) -> None:
        """Send the queued JPEGs in one ``send_columns`` with their own frame and time (so it
        works from any thread: ``set_time`` is per thread)."""
        batch, self._images_out = self._images_out, []
        if not batch:
            return
        rr = _rr()
        self.rec.send_columns(
            E_IMAGE,
            indexes=[
                rr.TimeColumn("frame", sequence=[b[0] for b in batch]),
                rr.TimeColumn("time", duration=[b[1] for b in batch]),
            ],
            columns=rr.EncodedImage.columns(
                blob=blobs_array([b[2] for b in batch]), media_type=["image/jpeg"] * len(batch)
            ),
        )

    def _drain(self, keep: int) -> None:
        """Count the images that are done, and wait for the oldest beyond ``keep``."""
        p = self._pending
        while p and (len(p) > keep or p[0].done()):
            self._count(p.popleft().result())

    def _count(self, nbytes: int) -> None:
        if nbytes:
            self.images += 1
            self.image_bytes += nbytes

    def _log_truth(self, ctx, frame) -> None:
        """The flight log's truth of the frame under ``metrics/truth/*`` (read half a frame
        earlier, as the estimate is the mean velocity since the previous frame)."""
        if self._truth_half is None:
            from uavtune.logtruth import frame_interval, has_log_truth

            self._truth_half = frame_interval(self.session) / 2.0 if has_log_truth(self.session) else -1.0
        if self._truth_half < 0:
            return
        row = self.session.truth_at(frame.t - self._truth_half)
        rr = _rr()
        for key in ("speed_mps", "vx_mps", "vy_mps", "vn_mps", "ve_mps", "altitude_m"):
            if key in row:
                ctx.add(f"metrics/truth/{key}", rr.Scalars, scalars=np.array([row[key]]))

    def _log_now(self, frame, result) -> None:
        rr = _rr()
        rec = self.rec
        h, w = frame.image.shape[:2]
        cam = self._camera(w, h)
        tel = frame.telemetry
        alt = tel.altitude_m if tel is not None and tel.altitude_m is not None else self.session.altitude
        if alt is None:
            alt = getattr(result, "altitude_m", None)

        # image
        if self.image_mode == "video":  # the one per-frame rec.log: the rest is columnar
            rec.set_time("frame", sequence=int(frame.index))
            rec.set_time("time", duration=float(frame.t))
            ts = self._video_ts
            if 0 <= frame.index < len(ts):
                rec.log(E_IMAGE, rr.VideoFrameReference(nanoseconds=int(ts[frame.index]), video_reference=E_VIDEO))
            else:
                rec.log(E_IMAGE, rr.VideoFrameReference(seconds=float(frame.t), video_reference=E_VIDEO))
        elif self.frames % self.image_every == 0:
            job = (int(frame.index), float(frame.t), frame.image)
            if self._encoder is not None:
                self._pending.append(self._encoder.submit(self._image_job, *job))
            else:
                self._count(self._image_job(*job))
        if self._pending:
            self._drain(self._queue_size)

        # overlay + metrics of the family
        cols = self._cols
        cols.start_frame(frame.index, frame.t)
        ctx = FrameContext(rec, cols, frame, cam, alt, self.arrow_seconds, self._seen)
        self.family.record(ctx, result)
        self._log_truth(ctx, frame)

        # camera pose
        if self._pinhole_size != (w, h):
            rec.log(
                E_CAMERA,
                rr.Pinhole(
                    image_from_camera=cam.K,
                    resolution=[w, h],
                    image_plane_distance=float(alt) if alt and self.family.mount == "nadir" else None,
                ),
                static=True,
            )
            self._pinhole_size = (w, h)
        m = ctx.motion
        if tel is not None and tel.yaw_deg is not None:
            yaw = float(tel.yaw_deg)
        else:
            if m.get("yaw_rate_dps") is not None and m.get("dt_s"):
                self._yaw_int += float(m["yaw_rate_dps"]) * float(m["dt_s"])
            yaw = self._yaw_int
        Ryaw = yaw_matrix(yaw)
        v_world = None
        if m.get("v_level") is not None:
            v_world = Ryaw @ np.asarray(m["v_level"], np.float64)
            if m.get("dt_s"):
                self._pos = self._pos + v_world[:2] * float(m["dt_s"])
        roll = tel.roll_deg if tel is not None and tel.roll_deg is not None else 0.0
        pitch = tel.pitch_deg if tel is not None and tel.pitch_deg is not None else 0.0
        if self.family.mount == "forward":
            R = Ryaw @ WORLD_FROM_BODY @ BODY_FROM_FORWARD_CAM
        else:
            R = Ryaw @ level_from_camera(roll, pitch)
        centre = np.array([[self._pos[0], self._pos[1], -float(alt) if alt else 0.0]], np.float32)
        cols.add(E_CAMERA, rr.Transform3D, translation=centre, mat3x3=deferred_mat3x3(R.reshape(1, 3, 3)))
        if v_world is not None:
            cols.add(
                E_WORLD_VELOCITY,
                rr.Arrows3D,
                vectors=(v_world * self.arrow_seconds).reshape(1, 3).astype(np.float32),
                origins=centre,
                colors=np.array([ARROW_COLOR], np.uint8),
            )
        else:
            cols.add(E_WORLD_VELOCITY, rr.Arrows3D, vectors=np.zeros((0, 3), np.float32))
        cols.end_frame()
        self.frames += 1

    # -- end -------------------------------------------------------------------------------------
    def _discard(self) -> None:
        forget_temp(self._tmp, remove=True)

    def _finished(self) -> bool:
        """Whether the file sink wrote the whole file: an .rrd ends with its footer, which a sink
        that hit a full disk or a write error never writes."""
        try:
            with open(self._tmp, "rb") as f:
                f.seek(max(0, os.path.getsize(self._tmp) - 64))
                return b"RRF2FOOT" in f.read()
        except OSError:
            return False

    def close(self, ok: bool = True) -> Path | None:
        """Finish the file: flush, write the footer, rename into place (``ok``) or delete it."""
        if self._closed:
            return self.path if ok else None
        self._closed = True
        if self._error is None:
            try:
                self._drain(0)
                self._send_images()
                self._cols.flush()
            except BaseException as e:  # noqa: BLE001
                self._error = e
        if self._encoder is not None:
            self._encoder.shutdown(wait=True, cancel_futures=True)
            self._pending.clear()
        if self._error is not None:
            ok = False
        checked = False  # a file is renamed into place only after it was seen whole
        try:
            sink_failed = False
            try:
                self.rec.flush()
            except RuntimeError:  # the file-writer thread stopped (a full disk, an I/O error)
                sink_failed = True
            self.rec.disconnect()  # drops the file sink: writes the footer and closes the file
            if ok and (sink_failed or not self._finished()):
                ok = False
                free = _free_bytes(self._tmp)
                why = "the disk is full" if free is not None and free < (1 << 20) else "a write failed"
                self._error = UserError(
                    f"--rrd {self.path}: the recording could not be finished ({why}); it was removed"
                    + (", the earlier file is unchanged" if self.path.exists() else "")
                )
            checked = True
        finally:
            if ok and checked:
                os.chmod(self._tmp, 0o666 & ~_umask())  # mkstemp made it 0600
                os.replace(self._tmp, self.path)
                forget_temp(self._tmp)
            else:
                self._discard()
        if self._error is not None:
            raise self._error
        return self.path if ok else None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(exc_type is None)


@dataclass
class RecordSummary:
    path: Path | None
    frames: int
    estimates: int
    images: int
    image_bytes: int
    file_bytes: int
    seconds: float
    cancelled: bool = False
    image_mode: str = "jpeg"


def record_session(
    session,
    path: str | os.PathLike,
    params: dict[str, Any] | None = None,
    progress: Callable[[int, int], Any] | None = None,
    **options,
) -> RecordSummary:
    """Run the whole source through a fresh pipeline (``params`` or the session's) and record it.

    ``progress(done, total)`` is called after every frame (``total`` is ``len(source)``, which
    may be an estimate for some containers); returning ``False`` cancels: the partial file is
    removed and the summary says ``cancelled``. ``options`` go to :class:`Recorder`."""
    t0 = time.perf_counter()
    rec = Recorder(session, path, params=params, **options)
    pipe = session.make_pipeline(rec.params)
    total = len(session.source)
    n = n_est = 0
    ok = cancelled = False
    try:
        for frame in session.frames():
            res = pipe.step(frame)
            rec.log(frame, res)
            n += 1
            n_est += bool(getattr(res, "ok", False))
            if progress is not None and progress(n, max(total, n)) is False:
                cancelled = True
                break
        ok = not cancelled
    finally:
        out = rec.close(ok)
    return RecordSummary(
        out,
        n,
        n_est,
        rec.images,
        rec.image_bytes,
        out.stat().st_size if out else 0,
        time.perf_counter() - t0,
        cancelled,
        rec.image_mode,
    )
