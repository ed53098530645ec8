"""The GUI's logic without a browser: newest-value-wins scheduling, controls generated from the
parameter declarations, the path policy, the re-run rules, picture composition and overlays, and a
whole tab (uavtune.gui.tab.Tab) driven through fake viser handles from many threads."""

from __future__ import annotations

import random
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from unittest import mock

import numpy as np
import pytest

import uavtune.families as families
import uavtune.pipelines as pipelines
from uavtune.errors import UserError
from uavtune.families import draw as overlay
from uavtune.gui.controls import MAX_SLIDER_STEPS, control_specs, hint_for, value_from_control
from uavtune.gui.paths import PathPolicy, safe_name
from uavtune.gui.picture import letterbox, side_by_side, wipe
from uavtune.gui.runner import FrameCache, Runner
from uavtune.gui.worker import LatestWorker
from uavtune.pipelines.params import Param, ParamError
from uavtune.synth.nadir import FlightSpec, write_flight


# -- LatestWorker ----------------------------------------------------------------------------------
class Recorder:
    """A compute function that checks it never runs twice at once and records what it computed."""

    def __init__(self, delay=0.002):
        self.delay = delay
        self.active = 0
        self.max_active = 0
        self.computed = []
        self.shown = None
        self.lock = threading.Lock()

    def __call__(self, snap):
        with self.lock:
            self.active += 1
            self.max_active = max(self.max_active, self.active)
        time.sleep(self.delay * random.random())
        with self.lock:
            self.active -= 1
        self.computed.append(snap["v"])
        self.shown = snap["v"]


def test_many_updates_from_many_threads_end_on_the_last_value():
    rec = Recorder()
    order = []  # values in the order the lock saw them
    w = LatestWorker({"v": None}, rec, snapshot=dict)

    def edit_to(v):
        def edit(s):
            s["v"] = v
            order.append(v)

        return edit

    def hammer(k):
        for j in range(60):
            w.update(edit_to((k, j)))
            if random.random() < 0.3:
                time.sleep(0.0005)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert w.wait_idle(10)
    w.close()
    assert rec.max_active == 1  # never two computations at once
    assert rec.shown == order[-1]  # the newest value is the one shown
    assert rec.computed[-1] == order[-1]
    assert len(rec.computed) < len(order)  # intermediate states were dropped, not queued
    assert len(set(rec.computed)) == len(rec.computed)  # nothing computed twice


def test_stale_requests_are_dropped_while_computing():
    rec = Recorder(delay=0.1)
    w = LatestWorker({"v": None}, rec, snapshot=dict)
    for i in range(200):
        w.update(lambda s, i=i: s.__setitem__("v", i))
    assert w.wait_idle(10)
    w.close()
    assert rec.computed[-1] == 199
    assert len(rec.computed) <= 3  # the first, maybe one in between, the last


def test_poll_drives_playback_and_defer_waits_for_quiet():
    state = {"v": 0, "playing": True}
    seen = []

    def compute(snap):
        seen.append(snap["v"])

    def poll(s, now):
        if s["playing"] and s["v"] < 5:
            s["v"] += 1
            return True, None
        s["playing"] = False
        return False, None

    w = LatestWorker(state, compute, snapshot=dict, poll=poll)
    w.update()
    deadline = time.monotonic() + 5
    while seen[-1:] != [5] and time.monotonic() < deadline:
        time.sleep(0.01)
    assert seen[-1] == 5 and seen == sorted(seen)
    ran = []
    w.defer(lambda: ran.append("late"), 0.2)
    w.update()  # a newer request cancels the deferred task
    time.sleep(0.3)
    assert ran == []
    w.defer(lambda: ran.append("quiet"), 0.05)
    assert w.wait_idle(5)
    assert ran == ["quiet"]
    w.close()


def test_an_exception_does_not_kill_the_worker():
    errors = []
    calls = []

    def compute(snap):
        calls.append(snap["v"])
        if snap["v"] == 1:
            raise RuntimeError("boom")

    w = LatestWorker({"v": 0}, compute, snapshot=dict, on_error=errors.append)
    w.update(lambda s: s.__setitem__("v", 1))
    assert w.wait_idle(5)
    w.update(lambda s: s.__setitem__("v", 2))
    assert w.wait_idle(5)
    w.close()
    assert calls[-1] == 2 and len(errors) == 1


# -- controls from the declarations ----------------------------------------------------------------
KIND_TO_CONTROL = {
    "enum": {"dropdown"},
    "bool": {"checkbox"},
    "file": {"text"},
    "str": {"text"},
    "int": {"slider", "number"},
    "float": {"slider", "number"},
}


@pytest.mark.parametrize("name", sorted(pipelines.REGISTRY))
def test_every_declared_parameter_gets_the_right_control(name):
    cls = pipelines.get_pipeline(name)
    specs = control_specs(cls.PARAMS)
    assert [s.name for s in specs] == [p.name for p in cls.PARAMS]
    for p, s in zip(cls.PARAMS, specs):
        assert s.control in KIND_TO_CONTROL[p.kind], (p.name, s.control)
        assert s.stage == p.stage
        if p.help:
            assert p.help.strip() in s.hint
        if p.unit:
            assert p.unit in s.hint and p.unit in s.label
        if p.kind in ("int", "float"):
            assert s.min == p.min and s.max == p.max
            if p.step is not None:
                assert s.step == pytest.approx(p.step)
            bounded = p.min is not None and p.max is not None
            if s.control == "slider":
                assert bounded and (p.max - p.min) / s.step <= MAX_SLIDER_STEPS
            else:
                assert not bounded or (p.max - p.min) / s.step > MAX_SLIDER_STEPS
            assert s.initial == p.default and type(s.initial) is (int if p.kind == "int" else float)
            assert value_from_control(p, s.initial) == p.default
        elif p.kind == "enum":
            assert s.options == tuple(p.choices) and s.initial == p.default
        elif p.kind == "bool":
            assert s.initial is bool(p.default)


def test_control_rules_on_synthetic_declarations():
    ps = [
        Param("a", 5, kind="int", min=0, max=10, step=1, unit="px", help="an int", stage="s1"),
        Param("b", 0.5, kind="float", min=0.0, max=1.0, step=None, unit="", help="no step", stage="s1"),
        Param("c", 100.0, kind="float", min=1.0, max=1e7, step=1.0, unit="px²", help="huge range", stage="s2"),
        Param("d", 3.0, kind="float", min=0.0, max=None, step=0.5, unit="m", help="unbounded", stage="s2"),
        Param("e", "x", kind="enum", choices=("x", "y"), stage="s3", help="pick"),
        Param("f", True, kind="bool", stage="s3"),
        Param("g", None, kind="file", stage="s3", extensions=(".onnx",), help="model"),
    ]
    s = {sp.name: sp for sp in control_specs(ps, {"a": 7})}
    assert (s["a"].control, s["a"].initial, s["a"].step) == ("slider", 7, 1)
    assert s["b"].control == "slider" and 0 < s["b"].step <= 0.01
    assert s["c"].control == "number"  # a slider over 1e7 positions cannot be aimed
    assert s["d"].control == "number" and s["d"].max is None
    assert (s["e"].control, s["e"].options) == ("dropdown", ("x", "y"))
    assert s["f"].control == "checkbox"
    assert s["g"].control == "text" and s["g"].initial == "" and ".onnx" in s["g"].hint
    assert "unit: px" in hint_for(ps[0]) and "[0, 10]" in hint_for(ps[0])


def test_value_from_control_coerces_and_rejects():
    p = Param("q", 0.01, kind="float", min=0.0005, max=0.5, step=0.0005)
    assert value_from_control(p, 0.30000000000000004) == 0.3
    assert value_from_control(Param("n", 3, kind="int", min=0, max=9, step=1), 4.0) == 4
    with pytest.raises(ParamError, match="q"):
        value_from_control(p, 0.9)
    with pytest.raises(ParamError):
        value_from_control(Param("m", None, kind="file", extensions=(".onnx",)), "model.txt")
    assert value_from_control(Param("m", None, kind="file"), "  ") is None


# -- files the browser may open --------------------------------------------------------------------
def test_path_policy(tmp_path):
    allowed = tmp_path / "allowed"
    other = tmp_path / "other"
    allowed.mkdir()
    other.mkdir()
    (allowed / "v.mp4").write_bytes(b"x")
    (other / "secret.mp4").write_bytes(b"x")
    (allowed / "link.mp4").symlink_to(other / "secret.mp4")
    pol = PathPolicy([allowed], cwd=allowed)
    assert pol.check(str(allowed / "v.mp4")) == (allowed / "v.mp4").resolve()
    assert pol.check("v.mp4") == (allowed / "v.mp4").resolve()  # relative to the cwd
    for bad in (str(other / "secret.mp4"), "../other/secret.mp4", str(allowed / "link.mp4")):
        with pytest.raises(UserError, match="outside the folders"):
            pol.check(bad)
    with pytest.raises(UserError, match="no such"):
        pol.check(str(allowed / "missing.mp4"))
    with pytest.raises(UserError, match="no file"):
        pol.check("  ")
    assert safe_name("../../etc/passwd") == "passwd"
    assert safe_name("my preset!", suffix=".json") == "my_preset.json"
    assert safe_name("", default="preset") == "preset"


# -- the re-run rules ------------------------------------------------------------------------------
class FakePipe:
    def __init__(self, params):
        self.params = dict(params)
        self.want = set()
        self.log = []

    def set_params(self, p):
        self.params.update(p)
        self.log.append("set")

    def reset(self):
        self.log.append("reset")

    def step(self, frame):
        self.log.append(frame)
        return SimpleNamespace(frame=frame, params=dict(self.params), want=set(self.want))


def test_runner_steps_sequentially_and_restarts_on_seek_or_change():
    made = []
    r = Runner(lambda p: made.append(FakePipe(p)) or made[-1])
    read = lambda i: i
    res = r.run(5, {"k": 1}, read)
    pipe = made[0]
    assert pipe.log == ["reset", 4, 5] and r.last_how == "reset+2" and r.fresh
    r.run(6, {"k": 1}, read)
    assert pipe.log[-1] == 6 and r.last_how == "step" and not r.fresh
    assert r.run(6, {"k": 1}, read).frame == 6 and r.last_how == "cached"
    r.run(6, {"k": 2}, read)  # a parameter change re-runs the pair
    assert pipe.log[-4:] == ["set", "reset", 5, 6]
    r.run(0, {"k": 2}, read)  # frame 0 has no previous frame
    assert pipe.log[-2:] == ["reset", 0]
    res = r.run(0, {"k": 2}, read, want={"edges"})
    assert res.want == {"edges"} and r.last_how == "reset+2"
    assert len(made) == 1  # one pipeline instance, re-parameterised
    assert r.will_reset(7, {"k": 2}, {"edges"}) and not r.will_reset(1, {"k": 2}, {"edges"})
    r.force_fresh(0)  # already fresh at 0: stays cached
    r.run(0, {"k": 2}, read, want={"edges"})
    assert r.last_how == "cached"


def test_frame_cache():
    calls = []
    c = FrameCache(lambda i: calls.append(i) or i * 10, size=2)
    assert [c(1), c(1), c(2), c(3), c(1)] == [10, 10, 20, 30, 10]
    assert calls == [1, 2, 3, 1]


# -- composing the picture -------------------------------------------------------------------------
def test_letterbox_side_by_side_and_wipe():
    a = np.full((540, 960, 3), 100, np.uint8)
    b = np.full((540, 960, 3), 200, np.uint8)
    out = letterbox(a, 1076 / 850)
    assert out.shape[1] == 960 and abs(out.shape[1] / out.shape[0] - 1076 / 850) < 0.01
    assert out.shape[0] > 540 and (out[0] != 100).any() and (out[out.shape[0] // 2] == 100).all()
    out = letterbox(a, 3.0)
    assert out.shape[0] == 540 and abs(out.shape[1] / 540 - 3.0) < 0.01
    assert letterbox(a, None) is a
    wide = side_by_side(a, b)
    tall = side_by_side(a, b, above=True)
    assert (wide[:, :960] == 100).all() and (wide[:, -960:] == 200).all()
    assert wide.shape[1] > 2 * 960 and wide.shape[0] == 540
    assert tall.shape[0] > 2 * 540 and tall.shape[1] == 960
    w = wipe(a, b, 0.25)
    assert (w[:, :200] == 100).all() and (w[:, 260:] == 200).all()


# -- overlays --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("guiflight") / "f"
    write_flight(
        FlightSpec(
            width=320,
            height=180,
            fps=30.0,
            n_frames=12,
            altitude_m=30.0,
            speed_mps=5.0,
            course_deg=20.0,
            yaw_rate_dps=4.0,
            seed=3,
        ),
        d,
    )
    return d


@pytest.mark.parametrize("name", sorted(n for n in pipelines.REGISTRY if n.startswith("groundspeed.")))
def test_groundspeed_overlay_views(tiny_flight, name):
    from uavtune.session import Inputs, build_session

    s = build_session(
        Inputs(
            source=str(tiny_flight / "flight.mp4"),
            pipeline=name,
            camera=str(tiny_flight / "camera.json"),
            telemetry=str(tiny_flight / "telemetry.csv"),
        )
    )
    pipe = s.make_pipeline()
    pipe.want = set(pipe.INTERMEDIATES)
    for i in range(4):
        fr = s.read(i)
        res = pipe.step(fr)
    s.source.close()
    assert res.ok
    raw = families.render(name, fr.image, res, "raw")
    assert np.array_equal(raw, fr.image)
    drawn = families.render(name, fr.image, res, "overlay")
    assert drawn.shape == fr.image.shape and drawn is not fr.image
    assert (np.abs(drawn.astype(int) - fr.image).sum(axis=2) > 60).mean() > 0.01
    assert np.array_equal(s.read(i).image, fr.image)  # the frame itself is untouched
    # the arrow is longer at a larger scale (scaled to the speed, Fig. 8)
    bare = overlay.Style(points=False, tails=False, lost=False, regions=False, matches=False, hud=False)
    short = families.render(name, fr.image, res, "overlay", overlay.Style(**{**bare.__dict__, "arrow_px_per_mps": 2}))
    long_ = families.render(name, fr.image, res, "overlay", overlay.Style(**{**bare.__dict__, "arrow_px_per_mps": 12}))
    blue = lambda im: ((im[..., 0] > 180) & (im[..., 2] < 90)).sum()
    assert blue(long_) > blue(short) > 0
    for inter in pipelines.get_pipeline(name).INTERMEDIATES:
        im = families.render(name, fr.image, res, inter)
        assert im.shape == fr.image.shape and not np.array_equal(im, drawn)
    assert families.family_for(name).draw is families.groundspeed.draw_groundspeed
    assert families.family_for("something.else") is families.GENERIC
    assert families.family_for("something.else").draw is overlay.draw_note_only
    assert families.family_for("groundspeedX").draw is overlay.draw_note_only  # a prefix ends at its "."


def test_overlay_without_estimate_and_note():
    from uavtune.pipelines.groundspeed.common import GroundSpeedResult

    img = np.full((120, 200, 3), 90, np.uint8)
    res = GroundSpeedResult(frame=0, t_s=0.0, note="first frame")
    out = families.render("groundspeed.corners", img, res, "overlay")
    assert out.shape == img.shape and not np.array_equal(out, img)
    out = families.render("unknown.family", img, res, "overlay", overlay.Style(label="B"))
    assert not np.array_equal(out, img)


# -- a whole tab through fake viser handles -------------------------------------------------------
class PictureHandle:
    """What viser's GuiHtmlHandle is to the app's Frame panel: assigning ``content`` shows it;
    a picture (a JPEG data URL, uavtune.gui.picture.picture_html) is decoded and recorded in ``shown``."""

    def __init__(self, shown: list, content: str = ""):
        self._shown = shown
        self._content = content
        self.visible = True

    @property
    def content(self) -> str:
        return self._content

    @content.setter
    def content(self, html: str) -> None:
        import base64
        import re as _re

        import cv2

        self._content = html
        m = _re.search(r'src="data:image/jpeg;base64,([^"]+)"', html)
        if m:
            self._shown.append(cv2.imdecode(np.frombuffer(base64.b64decode(m.group(1)), np.uint8), cv2.IMREAD_COLOR))


class FakeGui:
    """``add_*`` returns a fresh MagicMock handle per call, with ``value`` set as viser would;
    ``add_html`` a PictureHandle that records the pictures in ``shown`` (BGR arrays)."""

    def __init__(self):
        self.shown: list = []

    def __getattr__(self, name):
        if not name.startswith("add_"):
            return mock.MagicMock(name=name)

        def add(*a, **k):
            if name == "add_html":
                return PictureHandle(self.shown, a[0] if a else "")
            h = mock.MagicMock(name=f"{name}({a[0] if a else ''})")
            if name == "add_slider":
                h.value = a[4] if len(a) > 4 else k.get("initial_value")
            elif name in ("add_text", "add_checkbox", "add_number"):
                h.value = a[1] if len(a) > 1 else k.get("initial_value")
            elif name == "add_dropdown":
                opts = tuple(a[1])
                h.options = opts
                h.value = k.get("initial_value") or opts[0]
            return h

        return add


class FakeClient:
    """What a Tab uses of a viser ClientHandle; every GUI handle is a MagicMock."""

    def __init__(self, cid):
        self.client_id = cid
        self.gui = FakeGui()
        self.scene = mock.MagicMock(name=f"scene{cid}")
        self.camera = mock.MagicMock(name=f"camera{cid}")
        self.camera.aspect = 16 / 9
        self.images = self.gui.shown  # the pictures shown in the Frame panel, in order
        self.notes = []
        self.downloads = []

    def add_notification(self, title, body, **kw):
        self.notes.append((title, body))

    def send_file_download(self, name, content, **kw):
        self.downloads.append((name, content))


def _callback(handle):
    return handle.on_update.call_args[0][0]


@pytest.fixture
def bench(tiny_flight, tmp_path):
    from uavtune.gui.server import Workbench
    from uavtune.session import Inputs, build_session

    inp = Inputs(
        source=str(tiny_flight / "flight.mp4"),
        pipeline="groundspeed.corners",
        camera=str(tiny_flight / "camera.json"),
        telemetry=str(tiny_flight / "telemetry.csv"),
    )
    wb = Workbench(
        mock.MagicMock(name="server"),
        inp,
        build_session(inp),
        PathPolicy([tiny_flight, tmp_path], cwd=tmp_path),
        tmp_path,
    )
    yield wb
    wb.close()


def _connect(wb, cid):
    c = FakeClient(cid)
    wb._connect(c)
    app = wb.apps[cid]
    app.errors = []
    app._on_error = lambda e: app.errors.append(e)
    app.worker._on_error = app._on_error
    assert app.worker.wait_idle(30)
    return c, app


def test_two_tabs_hammered_from_many_threads_end_on_their_last_value(bench):
    """The issue's target: 200 slider events in about 2 s from two tabs, no exception, each tab
    ends on its own last value (per-tab state)."""
    tabs = [_connect(bench, 1), _connect(bench, 2)]
    for c, app in tabs:
        assert c.images and app.last_painted["frame"] == 1
    p = pipelines.get_pipeline("groundspeed.corners").param_set().by_name["max_corners"]
    finals = {1: 130, 2: 470}

    def hammer(c, app):
        cb = _callback(app.parameters.g_param["max_corners"])
        for _ in range(25):
            v = random.randrange(int(p.min), int(p.max) + 1, int(p.step))
            cb(SimpleNamespace(client=c, target=SimpleNamespace(value=v)))
            time.sleep(0.08 * random.random())

    threads = [threading.Thread(target=hammer, args=tab) for tab in tabs for _ in range(4)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert time.monotonic() - t0 < 10
    for c, app in tabs:
        cb = _callback(app.parameters.g_param["max_corners"])
        cb(SimpleNamespace(client=c, target=SimpleNamespace(value=finals[c.client_id])))
    for c, app in tabs:
        assert app.worker.wait_idle(30)
        assert app.errors == []
        assert dict(app.last_painted["params"])["max_corners"] == finals[c.client_id]
        assert app.worker.computed < 1 + 100 + 1 + 5  # coalesced, not one per event
    # a programmatic update (event.client None) is not a request
    c, app = tabs[0]
    n = app.worker.computed
    _callback(app.parameters.g_param["max_corners"])(SimpleNamespace(client=None, target=SimpleNamespace(value=10)))
    assert app.worker.wait_idle(10) and app.worker.computed == n


def test_tab_compare_preset_and_pipeline_switch(bench, tmp_path, monkeypatch):
    import uavtune.io.presets as presets

    monkeypatch.setenv("UAVTUNE_HOME", str(tmp_path / "home"))
    c, app = _connect(bench, 3)
    # A/B: copy A to B, edit B, both run on the same frame
    app.compare.g_copy.on_click.call_args[0][0](SimpleNamespace(client=c))
    edit_cb = _callback(app.compare.g_editing)
    app.compare.g_editing.value = "B"
    edit_cb(SimpleNamespace(client=c, target=SimpleNamespace(value="B")))
    _callback(app.parameters.g_param["max_corners"])(SimpleNamespace(client=c, target=SimpleNamespace(value=60)))
    assert app.worker.wait_idle(30) and app.errors == []
    lp = app.last_painted
    assert dict(lp["params_b"])["max_corners"] == 60 and dict(lp["params"])["max_corners"] != 60
    w_single = c.images[0].shape[1]
    assert c.images[-1].shape[1] > w_single or c.images[-1].shape[0] > c.images[0].shape[0]
    # save and download the edited set (B)
    app.presets.g_name.value = "tuned"
    app.presets.g_note.value = "B with fewer corners"
    app.presets.g_overwrite.value = False
    app.presets.save()
    saved = presets.load_preset(tmp_path / "home" / "presets" / "tuned.json")
    assert saved.pipeline == "groundspeed.corners" and saved.params["max_corners"] == 60
    app.presets.save()  # exists and Overwrite not ticked: refused
    assert any("exists" in b for _, b in c.notes)
    app.presets.download(c)
    name, content = c.downloads[-1]
    assert name == "tuned.json"
    assert presets.parse_preset(content.decode()).params["max_corners"] == 60
    # switch pipeline: controls regenerate, the picture follows
    n_img = len(c.images)
    _callback(app.pipeline.g_pipe)(SimpleNamespace(client=c, target=SimpleNamespace(value="groundspeed.edges")))
    assert app.worker.wait_idle(30) and app.errors == []
    assert app.sess.pipeline_name == "groundspeed.edges" and len(c.images) > n_img
    assert set(app.parameters.g_param) == {p.name for p in pipelines.get_pipeline("groundspeed.edges").PARAMS}
    # upload a preset (for the corners pipeline: the pipeline switches back) and a video
    text = presets.preset_to_json("groundspeed.corners", {"max_corners": 90}, "uploaded")
    app.compare.g_editing.value = "A"
    _callback(app.compare.g_editing)(SimpleNamespace(client=c, target=SimpleNamespace(value="A")))
    app.presets.g_preset_upload.on_upload.call_args[0][0](
        SimpleNamespace(client=c, target=SimpleNamespace(value=SimpleNamespace(name="up.json", content=text.encode())))
    )
    assert app.worker.wait_idle(30) and app.errors == []
    assert app.sess.pipeline_name == "groundspeed.corners"
    assert dict(app.last_painted["params"])["max_corners"] == 90
    app.presets.g_preset_upload.on_upload.call_args[0][0](
        SimpleNamespace(client=c, target=SimpleNamespace(value=SimpleNamespace(name="bad.json", content=b"{")))
    )
    assert any("not valid JSON" in b for _, b in c.notes)
    video = (Path(app.sess.inputs.source)).read_bytes()
    app.source.g_upload.on_upload.call_args[0][0](
        SimpleNamespace(client=c, target=SimpleNamespace(value=SimpleNamespace(name="../clip one.mp4", content=video)))
    )
    assert app.worker.wait_idle(30) and app.errors == []
    up = Path(app.sess.inputs.source)
    assert up.name == "clip_one.mp4" and up.parent.parent == bench.upload_dir
    assert app.sess.telemetry is None and app.sess.altitude == pytest.approx(30.0)  # fixed altitude
    # reset to defaults, scrub, step
    app.parameters.g_reset.on_click.call_args[0][0](SimpleNamespace(client=c))
    _callback(app.playback.g_frame)(SimpleNamespace(client=c, target=SimpleNamespace(value=7)))
    assert app.worker.wait_idle(30)
    defaults = pipelines.get_pipeline("groundspeed.corners").param_set().defaults()
    assert dict(app.last_painted["params"]) == defaults and app.last_painted["frame"] == 7
    app.playback.g_step.on_click.call_args[0][0](SimpleNamespace(client=c, target=SimpleNamespace(value="forward ▶")))
    assert app.worker.wait_idle(30) and app.last_painted["frame"] == 8
    # playback runs to the end of the source and stops
    app.playback.g_play.on_click.call_args[0][0](SimpleNamespace(client=c))
    deadline = time.monotonic() + 30
    while app.worker.read(lambda d: d.playing) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert app.worker.wait_idle(30) and app.last_painted["frame"] == 11 and app.errors == []
    # a path outside the allowed folders is refused with a message, nothing changes
    app.source.g_path.value = "/etc/passwd"
    app.source.g_open.on_click.call_args[0][0](SimpleNamespace(client=c))
    assert any("outside the folders" in b for _, b in c.notes)
    assert app.sess.inputs.source == str(up)


def test_readouts_of_a_family_without_its_own():
    """A later pipeline's result gets readouts from its scalar fields, no GUI code needed."""
    from dataclasses import dataclass, field

    from uavtune.families.base import scalar_fields as _scalar_fields
    from uavtune.gui.panels.readouts import _fmt_scalar

    @dataclass
    class R:
        frame: int = 3
        t_s: float = 0.1
        n_inliers: int = 40
        mse: float | None = None
        ok: bool = True
        H: np.ndarray | None = None
        boxes: list = field(default_factory=list)
        note: str = ""

    assert _scalar_fields(R()) == ["n_inliers", "mse", "ok"]
    assert [_fmt_scalar(v) for v in (None, True, 3, 2.34567)] == ["—", "yes", "3", "2.346"]


def test_3d_view_shows_both_velocities_in_compare_mode(bench):
    """In the 3D viewport with A/B compare, A's and B's velocity arrows are drawn at one time
    scale T: arrow = (vx T, -vy T) in metres for each set (the readouts' own estimates)."""
    c, app = _connect(bench, 4)
    app.compare.g_copy.on_click.call_args[0][0](SimpleNamespace(client=c))
    app.compare.g_editing.value = "B"
    _callback(app.compare.g_editing)(SimpleNamespace(client=c, target=SimpleNamespace(value="B")))
    _callback(app.parameters.g_param["max_corners"])(SimpleNamespace(client=c, target=SimpleNamespace(value=40)))
    _callback(app.playback.g_frame)(SimpleNamespace(client=c, target=SimpleNamespace(value=6)))
    assert app.worker.wait_idle(30) and app.errors == []
    c.scene.add_arrows.reset_mock()
    _callback(app.display.g_viewport)(SimpleNamespace(client=c, target=SimpleNamespace(value="3D scene")))
    assert app.worker.wait_idle(30) and app.errors == []
    arrows = {call.args[0]: np.asarray(call.args[1]) for call in c.scene.add_arrows.call_args_list}
    assert set(arrows) == {"/uav/velocity", "/uav/velocity_b"}
    # the same frame and parameters, computed independently of the GUI (after a seek the GUI runs
    # a fresh pipeline on the previous and the current frame)
    ps = pipelines.get_pipeline("groundspeed.corners").param_set()
    pa, pb = (ps.resolve(app.worker.read(lambda d, k=k: dict(getattr(d, k)))) for k in ("params", "params_b"))
    assert pb["max_corners"] == 40 and pa["max_corners"] != 40
    est = {}
    for key, p in (("/uav/velocity", pa), ("/uav/velocity_b", pb)):
        pipe = app.sess.make_pipeline(p)
        for i in (5, 6):
            r = pipe.step(app.cache(i))
        assert r.ok
        est[key] = (r.vx_mps, r.vy_mps)
    Ts = set()
    for key, (vx, vy) in est.items():
        a = arrows[key].reshape(2, 3)
        d = a[1] - a[0]
        T = min((1, 2, 5, 10, 20, 50), key=lambda t: abs(d[0] - vx * t))
        Ts.add(T)
        assert d[0] == pytest.approx(vx * T, rel=1e-5) and d[1] == pytest.approx(-vy * T, rel=1e-5, abs=1e-5)
    assert len(Ts) == 1  # one scale for both arrows


def test_typing_another_model_turns_the_default_models_verifier_off_and_back(tmp_path):
    """The shipped detector runs with its verifier on (app/session.DEFAULT_FILE_PARAMS: verify);
    typing another model into the GUI's model field brings the declared 0 (off) back, emptying it
    brings the model's own again, and a value the user set stays."""
    import shutil

    from uavtune.gui.server import Workbench
    from uavtune.session import DEFAULT_FILE_PARAMS, DEFAULT_FILES, Inputs, build_session

    own = DEFAULT_FILE_PARAMS[("neighbours", "model")]["verify"]
    from tests.helpers import ROOT as root

    inp = Inputs(source=str(root / "samples" / "formation" / "formation.mp4"), pipeline="neighbours")
    declared = pipelines.get_pipeline("neighbours").param_set().defaults()["verify"]
    other = tmp_path / "other.onnx"
    shutil.copy(DEFAULT_FILES[("neighbours", "model")], other)
    wb = Workbench(
        mock.MagicMock(name="server"), inp, build_session(inp), PathPolicy([tmp_path], cwd=tmp_path), tmp_path
    )
    try:
        c, app = _connect(wb, 9)
        assert own != pytest.approx(declared) and dict(app.last_painted["params"])["verify"] == pytest.approx(own)
        model_cb, conf = _callback(app.parameters.g_param["model"]), app.parameters.g_param["verify"]
        model_cb(SimpleNamespace(client=c, target=SimpleNamespace(value=str(other))))
        assert app.worker.wait_idle(30) and app.errors == []
        assert dict(app.last_painted["params"])["verify"] == pytest.approx(declared) == conf.value
        model_cb(SimpleNamespace(client=c, target=SimpleNamespace(value="")))
        assert app.worker.wait_idle(30)
        assert app.errors == [] and conf.value == pytest.approx(own), (app.errors, conf.value)
        lp = dict(app.last_painted["params"])  # an empty model field runs the shipped model again
        assert lp["verify"] == pytest.approx(own) and lp["model"] == str(DEFAULT_FILES[("neighbours", "model")])
        _callback(conf)(SimpleNamespace(client=c, target=SimpleNamespace(value=0.42)))
        model_cb(SimpleNamespace(client=c, target=SimpleNamespace(value=str(other))))
        assert app.worker.wait_idle(30) and app.errors == []
        lp = dict(app.last_painted["params"])
        assert lp["verify"] == pytest.approx(0.42) and lp["model"] == str(other)
    finally:
        wb.close()


@pytest.mark.parametrize(
    "css_w, ratio", [(1280, 1.0), (1280, 1.5), (1440, 2.0), (1536, 1.25), (900, 1.0), (1600, 1.35)]
)
def test_the_screen_ratio_is_measured_from_the_canvas_beside_the_control_panel(css_w, ratio):
    """The canvas reports the window at connect and, once the control panel has docked alone, the
    rest of the window, in device pixels; the ratio comes back from the two (the usual ones
    exactly, others to a thousandth), and the Frame panel's size follows in CSS px."""
    from uavtune.gui.picture import CONTROL_ALONE_PX, panel_size, screen_ratio

    window = round(css_w * ratio)
    strip = round((css_w - CONTROL_ALONE_PX) * ratio)
    assert screen_ratio(window, strip) == pytest.approx(ratio, abs=0.003)
    assert panel_size((window, round(700 * ratio)), ratio) == (css_w - 384 - 130, 700)
    # the control panel not docked yet (the canvas is the window), or no window reported
    assert screen_ratio(window, window) is None and screen_ratio(0, strip) is None
    assert screen_ratio(window, window - 40) is None  # a ratio far below any screen's


def test_panel_size_and_picture_html():
    """The Frame panel takes the window less viser's control panel (384 px) and the canvas strip
    (130 px); no camera report: a default.
    The picture travels as a JPEG data URL that decodes to the picture."""
    import base64
    import re

    import cv2

    from uavtune.gui.picture import _reported, panel_size, picture_html

    def client(w, h):
        return SimpleNamespace(camera=SimpleNamespace(image_width=w, image_height=h))

    assert panel_size(_reported(client(1280, 720))) == (1280 - 384 - 130, 720)
    assert panel_size(_reported(client(1080, 1800))) == (1080 - 384 - 130, 1800)  # a portrait window at 1x
    assert panel_size(_reported(SimpleNamespace())) == (900, 620)
    img = np.zeros((54, 96, 3), np.uint8)
    img[:, 48:] = (0, 0, 255)
    html = picture_html(img, 95)
    data = re.search(r'src="data:image/jpeg;base64,([^"]+)"', html).group(1)
    back = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)
    assert back.shape == img.shape and np.abs(back.astype(int) - img.astype(int)).mean() < 4
    assert "object-fit:contain" in html


@pytest.mark.parametrize(("sample", "pipeline"), [("approach", "runway"), ("formation", "neighbours")])
def test_3d_view_of_a_forward_camera(sample, pipeline, tmp_path):
    """A nose camera's 3D view: the frustum at the observer, and the UAVs of a neighbours result at
    their body-frame positions (X forward, Y left, Z up shown as scene X right, Y forward, Z up);
    a runway result places nothing and must not fail for it."""
    from tests.helpers import ROOT
    from uavtune.gui.server import Workbench
    from uavtune.session import Inputs, build_session

    inp = Inputs(source=f"sample:{sample}", pipeline=pipeline)
    wb = Workbench(
        mock.MagicMock(name="server"), inp, build_session(inp), PathPolicy([ROOT / "samples"], cwd=tmp_path), tmp_path
    )
    try:
        c, app = _connect(wb, 7)
        _callback(app.playback.g_frame)(SimpleNamespace(client=c, target=SimpleNamespace(value=4)))
        assert app.worker.wait_idle(60) and app.errors == []
        c.scene.add_point_cloud.reset_mock()
        _callback(app.display.g_viewport)(SimpleNamespace(client=c, target=SimpleNamespace(value="3D scene")))
        assert app.worker.wait_idle(60) and app.errors == []
        assert c.scene.add_camera_frustum.called
        clouds = [np.asarray(call.args[1]) for call in c.scene.add_point_cloud.call_args_list]
        if pipeline == "runway":
            assert clouds == []
            return
        # the same parameters and frames outside the GUI (after a seek: a fresh pipeline on the
        # previous and the current frame)
        ps = pipelines.get_pipeline(pipeline).param_set()
        pipe = app.sess.make_pipeline(ps.resolve(app.worker.read(lambda d: dict(d.params))))
        for i in (3, 4):
            res = pipe.step(app.cache(i))
        seen = [t for t in res.tracks if t.seen]
        assert seen and len(clouds) == 1
        expect = np.array([[-t.xyz_m[1], t.xyz_m[0], t.xyz_m[2]] for t in seen], np.float32)
        assert np.allclose(clouds[0], expect, atol=1e-4)
    finally:
        wb.close()


def test_a_dropdown_value_outside_its_options_is_put_back_before_any_callback():
    """A client can send any value for a dropdown (a file path as the Sample, an unknown
    pipeline): the check registered first puts it back to the last good value; a good value is
    kept and becomes the last good one; with new options the first is the fallback."""
    import asyncio

    from uavtune.gui.controls import checked_dropdown

    class Handle:
        def __init__(self, options, value):
            self.options, self.value, self.callbacks = tuple(options), value, []

        def on_update(self, fn):
            self.callbacks.append(fn)
            return fn

    class Gui:
        def add_dropdown(self, label, options, initial_value=None, **kw):
            return Handle(options, initial_value if initial_value is not None else options[0])

    h = checked_dropdown(Gui(), "Sample", ("sample:nadir", "sample:approach", "other..."))
    later = []
    h.on_update(lambda e: later.append(h.value))  # a panel's own callback, registered after
    guard = h.callbacks[0]
    h.value = "/home/user/secret.png"
    asyncio.run(guard(None))
    assert h.value == "sample:nadir"
    h.value = "sample:approach"
    asyncio.run(guard(None))
    assert h.value == "sample:approach"
    h.value = "../../etc/passwd"
    asyncio.run(guard(None))
    assert h.value == "sample:approach"
    h.options = ("a", "b")
    h.value = "zzz"
    asyncio.run(guard(None))
    assert h.value == "a" and len(h.callbacks) == 2 and later == []
