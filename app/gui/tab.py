"""One browser tab: :class:`Tab`, its panels, its 3D scene and its worker.

The tab composes the control panel's folders (``panels/``), the Frame panel (``picture.py``) and
the 3D scene (``scene.py``), and owns the worker thread (:class:`~uavtune.gui.worker.LatestWorker`)
that computes the newest desired state: open the session when the inputs changed, run set A (and
B in compare mode) on the frame asked for, paint the picture or the 3D scene, then the readouts.
Playback runs on the worker's clock (:meth:`Tab._poll`). Everything the worker owns (the
session, the frame cache, the two runners) is touched only on the worker thread.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import traceback
from typing import Any

import uavtune.pipelines as pipelines
from uavtune.errors import UserError
from uavtune.families import draw as overlay
from uavtune.gui.panels.compare import ComparePanel
from uavtune.gui.panels.display import DisplayPanel, view_options
from uavtune.gui.panels.parameters import ParametersPanel
from uavtune.gui.panels.pipeline import PipelinePanel
from uavtune.gui.panels.playback import PlaybackPanel
from uavtune.gui.panels.presets import PresetsPanel
from uavtune.gui.panels.readouts import READOUT_DELAY_S, READOUT_PERIOD_S, ReadoutsPanel, log_truth
from uavtune.gui.panels.recording import RecordingPanel
from uavtune.gui.panels.source import SourcePanel
from uavtune.gui.panels.tune import TunePanel
from uavtune.gui.picture import JPEG_QUALITY, FramePanel, compose, letterbox, picture_html
from uavtune.gui.runner import FrameCache, Runner, freeze
from uavtune.gui.scene import SceneView
from uavtune.gui.state import VIEWPORTS, Desired, TabContext, gui_words, snapshot, speed_factor
from uavtune.gui.worker import LatestWorker
from uavtune.pipelines.base import InputError
from uavtune.pipelines.params import ParamError
from uavtune.session import Session, build_session, load_truth, with_default_files

#: at most this many pictures per second while playback is behind its clock (``_skip_picture``)
MAX_PICTURE_FPS = 30.0
_DEBUG = bool(os.environ.get("UAVTUNE_DEBUG"))


class Tab:
    """One browser tab (a viser client): its own desired state, panels, scene and worker.

    ``bench`` is the server-level workbench (``server.Workbench``): the start-up state and
    session, the path policy and the upload folder."""

    def __init__(self, bench, client):
        self.bench = bench
        self.client = client
        self.gui = client.gui
        self.scene = client.scene
        self._gui_lock = threading.RLock()
        d = snapshot(bench.initial)
        self.worker: LatestWorker | None = None
        self._d0 = d
        self.ctx = TabContext(
            gui=self.gui,
            client=client,
            lock=self._gui_lock,
            policy=bench.policy,
            upload_dir=bench.upload_dir,
            request=self.request,
            read=lambda fn: self.worker.read(fn),
            notify=self.notify,
            max_upload=bench.max_upload,
        )
        # the panels, each given the panels it acts on
        ctx = self.ctx
        self.picture = FramePanel(ctx)  # the docked Frame panel
        self.playback = PlaybackPanel(ctx, n_frames=lambda: self.n_frames)
        self.readouts = ReadoutsPanel(ctx)
        self.parameters = ParametersPanel(ctx)
        self.display = DisplayPanel(ctx)
        self.pipeline = PipelinePanel(ctx, self.parameters, self.display)
        self.source = SourcePanel(ctx, self.pipeline, self.playback)
        self.compare = ComparePanel(ctx, self.parameters)
        self.presets = PresetsPanel(ctx, self.pipeline, self.parameters)
        self.recording = RecordingPanel(ctx, self.presets)
        self.tune = TunePanel(ctx, self.compare)
        self.scene3d = SceneView(client)
        # worker-owned state
        self.sess: Session | None = None
        self.sess_key: tuple | None = None
        self.good: Desired | None = None
        self.cache: FrameCache | None = None
        self.runner_a: Runner | None = None
        self.runner_b: Runner | None = None
        self.n_frames = 1
        self.fps = 30.0
        self._last_picture = 0.0
        self._next_due: float | None = None
        self._last_readout = 0.0
        self._fps_times: list[float] = []
        self._viewport_shown = ""
        self.last_painted: dict[str, Any] = {}  # what is on screen (tests read it)
        self.pic_shape: tuple = ()
        self._t_req = time.perf_counter()
        self._t_req_wall = time.time()

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        d = self._d0
        # in the order of the control panel (viser keeps the order things were added in)
        for panel in (
            self.picture,
            self.source,
            self.pipeline,
            self.playback,
            self.readouts,
            self.parameters,
            self.display,
            self.compare,
            self.presets,
            self.recording,
            self.tune,
        ):
            panel.build(d)
        self.scene3d.build()
        self.worker = LatestWorker(
            self._d0,
            self._compute,
            snapshot=snapshot,
            poll=self._poll,
            on_error=self._on_error,
            on_exit=self._release,
            name=f"uavtune-client-{self.client.client_id}",
        )

        self.worker.update()

    def close(self, wait: bool = False) -> None:
        """The tab went away: stop its worker and a tuning study; the worker closes the source."""
        self.tune.close()
        self.picture.close()
        if self.worker is not None:
            self.worker.close(wait=wait)
        else:
            self._release()

    def _release(self) -> None:
        if self.sess is not None:
            try:
                self.sess.source.close()
            except Exception:
                pass

    # -- helpers -----------------------------------------------------------------------------
    def notify(self, title: str, body: str, *, error: bool = False) -> None:
        try:
            self.client.add_notification(
                title,
                body,
                auto_close_seconds=8.0 if error else 4.0,
                color="red" if error else "blue",
                with_close_button=True,
            )
        except Exception:
            pass

    def _on_error(self, e: BaseException) -> None:
        traceback.print_exception(type(e), e, e.__traceback__, file=sys.stderr)
        self.notify("internal error", f"{type(e).__name__}: {e}", error=True)

    def request(self, edit) -> None:
        self._t_req = time.perf_counter()
        self._t_req_wall = time.time()
        if self.worker is not None and not self.worker.closed:
            self.worker.update(edit)

    # -- the worker ----------------------------------------------------------------------------
    def _poll(self, d: Desired, now: float) -> tuple[bool, float | None]:
        """Playback: advance one frame when the next one is due (called under the lock).

        Frames are due on a fixed clock (one source frame period / speed), not a period after
        the last paint, so the computation time does not add to the period; when computing is
        slower than the clock, frames follow each other at once and the clock catches up."""
        if not d.playing:
            self._next_due = None
            return False, None
        if d.frame >= self.n_frames - 1:
            d.playing = False
            self._next_due = None
            return True, None
        f = speed_factor(d.speed)
        period = 0.0 if f is None else 1.0 / (max(1e-3, self.fps) * f)
        if self._next_due is None:
            self._next_due = now + period
        if now >= self._next_due:
            d.frame += 1
            self._next_due = max(self._next_due + period, now - period)
            return True, None
        return False, self._next_due - now

    def _skip_picture(self, d: Desired, i: int) -> bool:
        """True for a playback frame whose picture is not sent: when playback is behind its clock
        (at "max", or computing slower than the frame period) at most MAX_PICTURE_FPS pictures
        go out per second. Drawing and encoding a picture costs about as much as a pipeline step,
        and the browser (often on the same cores) decodes every one it gets: at "max" the
        pipeline would spend half its time on pictures nobody sees. The last frame and every
        frame while paused are always shown."""
        if not d.playing or i >= self.n_frames - 1:
            return False
        now = time.monotonic()
        behind = self._next_due is None or now >= self._next_due
        return behind and now - self._last_picture < 1.0 / MAX_PICTURE_FPS

    def _ensure_session(self, d: Desired) -> bool:
        key = d.inputs_key()
        if key == self.sess_key and self.sess is not None:
            return True
        old = self.sess
        try:
            sess = self.bench.take_first_session(key) or build_session(d.inputs())
        except UserError as e:
            self._revert(d, str(e))
            return False
        if old is not None:
            try:
                old.source.close()
            except Exception:
                pass
        same_source = old is not None and old.inputs.source == sess.inputs.source
        same_pipe = old is not None and old.pipeline_name == sess.pipeline_name
        self.sess, self.sess_key = sess, key
        self.cache = FrameCache(sess.read)
        self.runner_a = Runner(sess.make_pipeline)
        self.runner_b = Runner(sess.make_pipeline)
        self.n_frames = max(1, len(sess.source))
        self.fps = float(sess.source.fps or 30.0)
        if not same_source or (old is not None and old.telemetry is not sess.telemetry):
            self.readouts.truth = load_truth(d.source) or log_truth(sess)
        if not (same_source and same_pipe):
            self.readouts.hist = {"A": {}, "B": {}}
        self.good = snapshot(d)
        self.scene3d.key = None
        # GUI facts about the session
        with self._gui_lock:
            self.playback.show_length(self.n_frames)
            self.source.show_info(sess.source, bool(self.readouts.truth), d)
            self.pipeline.show_session(sess, d)
            if not same_pipe:
                self.tune.set_stages(sess.pipeline_cls.param_set().stages())
        return True

    def _revert(self, d: Desired, msg: str) -> None:
        """A request that cannot be opened: say why and go back to the last inputs that worked."""
        msg = gui_words(msg)
        self.notify("cannot open", msg, error=True)
        self.source.g_src_info.content = f"**error:** {msg}"
        good = self.good
        if good is None:
            self.readouts.g_readout.content = f"**error:** {msg}"
            return
        pipeline_changed = good.pipeline != d.pipeline

        def edit(cur: Desired) -> None:
            for k in (
                "source",
                "pipeline",
                "camera",
                "telemetry",
                "use_telemetry",
                "telemetry_offset",
                "altitude",
                "altitude_given",
                "fps",
                "fps_given",
            ):
                setattr(cur, k, getattr(good, k))
            if pipeline_changed:
                cur.params, cur.params_b = dict(good.params), dict(good.params_b)

        self.request(edit)
        with self._gui_lock:
            self.source.show_source(good.source)
            self.pipeline.g_use_tel.value = good.use_telemetry
            self.pipeline.g_alt.value = float(good.altitude)
            self.pipeline.g_offset.value = float(good.telemetry_offset)
            if good.fps is not None:
                self.source.g_fps.value = float(good.fps)
            if pipeline_changed:
                self.pipeline.g_pipe.value = good.pipeline
                self.parameters.build_controls(pipelines.get_pipeline(good.pipeline), good.edited(), good.editing)
                self.display.g_view.options = view_options(good.pipeline)

    def _compute(self, d: Desired) -> None:
        t0 = time.perf_counter()
        if not self._ensure_session(d):
            return
        sess = self.sess
        name = sess.pipeline_name
        i = max(0, min(self.n_frames - 1, int(d.frame)))
        want = {d.view} if d.view in sess.pipeline_cls.INTERMEDIATES else set()
        try:
            ps = sess.pipeline_cls.param_set()
            # the app's default files where a file parameter is empty (the default detector): a running
            # pipeline takes new parameters with set_params, which knows no paths
            pa = with_default_files(sess.pipeline_name, ps.resolve(d.params))
            pb = with_default_files(sess.pipeline_name, ps.resolve(d.params_b)) if d.compare else None
        except ParamError as e:
            self.notify("parameters", str(e), error=True)
            return
        try:
            t1 = time.perf_counter()
            frame = self.cache(i)
            t_read = (time.perf_counter() - t1) * 1e3
            t1 = time.perf_counter()
            res_a = self.runner_a.run(i, pa, self.cache, want)
            t_a = (time.perf_counter() - t1) * 1e3
            res_b, t_b = None, 0.0
            if pb is not None:
                if self.runner_a.last_how != "reset+2" and self.runner_b.will_reset(i, pb, want):
                    # B starts over: so must A, or they would differ by history, not parameters
                    self.runner_a.force_fresh(i)
                    res_a = self.runner_a.run(i, pa, self.cache, want)
                    t_a = (time.perf_counter() - t1) * 1e3
                elif self.runner_a.last_how == "reset+2":
                    self.runner_b.force_fresh(i)
                t1 = time.perf_counter()
                res_b = self.runner_b.run(i, pb, self.cache, want)
                t_b = (time.perf_counter() - t1) * 1e3
        except (UserError, ParamError, InputError) as e:  # a corrupt frame, a model file that is not one, ...
            title = "parameters" if isinstance(e, ParamError) else f"frame {i}"
            e = gui_words(str(e))
            self.notify(title, e, error=True)
            self.readouts.g_readout.content = f"**frame {i}:** {e}"
            self.runner_a.invalidate()
            self.runner_b.invalidate()
            try:  # show the frame with the reason rather than a stale picture
                img = overlay.to_bgr(self.cache(i).image)
                overlay.hud(img, [f"{name}: {e}"[:160]])
                if d.viewport == VIEWPORTS[0]:
                    self.picture.g_picture.content = picture_html(letterbox(img, None), JPEG_QUALITY)
            except Exception:
                pass
            return

        self.readouts.remember(name, i, res_a, res_b)  # history for the plot

        if self._skip_picture(d, i):
            return  # playback ahead of what the browser can show: the pipeline stepped, the picture waits

        # the picture
        t1 = time.perf_counter()
        pic = compose(name, frame.image, res_a, res_b, d, self.picture.aspect)
        t_draw = (time.perf_counter() - t1) * 1e3
        t1 = time.perf_counter()
        if d.viewport == VIEWPORTS[0]:
            self.picture.g_picture.content = picture_html(pic, JPEG_QUALITY)
            try:
                self.client.flush()  # skip viser's 1/60 s message window: latency matters here
            except Exception:
                pass
            if self._viewport_shown != d.viewport:
                self.picture.set_visible(True)
                self.scene3d.s_root.visible = False
                self.scene.set_global_visibility(False)  # an idle canvas costs the browser nothing
        else:
            if self._viewport_shown != d.viewport:
                self.picture.set_visible(False)
                self.scene.set_global_visibility(True)
                self.scene3d.s_root.visible = True
                self.scene3d.key = None
            self.scene3d.update(d, sess, frame, res_a, res_b)
        self._viewport_shown = d.viewport
        self._last_picture = time.monotonic()
        t_send = (time.perf_counter() - t1) * 1e3
        if _DEBUG:
            print(
                f"[uavtune] frame {i} read {t_read:.1f} A {t_a:.1f} ({self.runner_a.last_how}) B {t_b:.1f} "
                f"draw {t_draw:.1f} send {t_send:.1f} total {(time.perf_counter() - t0) * 1e3:.1f} ms "
                f"since request {(time.perf_counter() - self._t_req) * 1e3:.1f} ms "
                f"(request at {self._t_req_wall:.3f}, queued at {time.time():.3f})",
                file=sys.stderr,
                flush=True,
            )
        now = time.monotonic()
        self.pic_shape = pic.shape
        self.last_painted = {
            "frame": i,
            "params": freeze(pa),
            "params_b": freeze(pb) if pb else None,
            "view": d.view,
            "speed_mps": getattr(res_a, "speed_mps", None),
        }

        # playback GUI
        self._fps_times.append(now)
        self._fps_times = [t for t in self._fps_times if now - t < 1.0]
        fps_txt = f"{len(self._fps_times) - 1:d} frames/s shown" if d.playing and len(self._fps_times) > 1 else "paused"
        play_txt = f"frame **{i}** / {self.n_frames - 1}, t = {frame.t:.2f} s — {fps_txt}"
        self.playback.follow(i, d.playing, now, play_txt)  # the status line moves with the slider
        total = (time.perf_counter() - t0) * 1e3
        text = self.readouts.text(
            name,
            i,
            res_a,
            res_b,
            t_a,
            t_b,
            (self.runner_a.last_how, self.runner_b.last_how),
            {"read": t_read, "draw": t_draw, "send": t_send, "total": total},
        )
        compare = d.compare
        sets = (dict(d.params), dict(d.params_b))

        def show_readouts() -> None:
            if self.worker.closed:  # the tab went away meanwhile: nothing to send it
                return
            self.compare.show_diff(*sets)
            self._last_readout = time.monotonic()
            self.readouts.g_readout.content = text
            self.readouts.update_plot(compare)

        # The readouts cost the browser more than the picture (markdown and plot re-render):
        # while paused they follow the picture once nothing newer was asked for (a dragged slider
        # repaints only the picture); during playback at most every READOUT_PERIOD_S.
        if d.playing:
            if now - self._last_readout >= READOUT_PERIOD_S:
                show_readouts()
        else:
            self.worker.defer(show_readouts, READOUT_DELAY_S)
