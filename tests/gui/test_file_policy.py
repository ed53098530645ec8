"""What the browser may open and write: the path policy (symlinks resolved, FIFOs, devices and
folders given as files refused), preset names, upload caps, a preset's files; each refusal with
its message in a tab that keeps working afterwards."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from types import SimpleNamespace
from unittest import mock

import pytest

from tests.gui.test_workbench import FakeClient, _callback, tiny_flight  # noqa: F401  (tiny_flight: a fixture)
from uavtune.errors import UserError
from uavtune.gui.paths import MAX_NAME, PathPolicy, preset_name


# -- the policy ----------------------------------------------------------------------------------
def test_symlinks_are_resolved_before_the_check(tmp_path):
    allowed, other = tmp_path / "allowed", tmp_path / "other"
    allowed.mkdir()
    other.mkdir()
    (other / "secret.mp4").write_bytes(b"x")
    (allowed / "v.mp4").write_bytes(b"x")
    (allowed / "hop1").symlink_to(allowed / "hop2")
    (allowed / "hop2").symlink_to(other / "secret.mp4")  # a chain that ends outside
    (allowed / "inside").symlink_to(allowed / "v.mp4")
    (allowed / "dirlink").symlink_to(other, target_is_directory=True)
    (allowed / "loop").symlink_to(allowed / "loop")
    pol = PathPolicy([allowed], cwd=allowed)
    assert pol.check("inside") == (allowed / "v.mp4").resolve()
    for bad in ("hop1", "dirlink/secret.mp4", str(allowed / "dirlink" / ".." / "other" / "secret.mp4")):
        with pytest.raises(UserError, match="outside the folders this server may open"):
            pol.check(bad)
    with pytest.raises(UserError, match="loop"):
        pol.check("loop")


def test_a_folder_with_a_link_out_is_refused(tmp_path):
    allowed, other = tmp_path / "allowed", tmp_path / "other"
    (allowed / "frames").mkdir(parents=True)
    other.mkdir()
    (other / "secret.png").write_bytes(b"x")
    (allowed / "frames" / "0001.png").write_bytes(b"x")
    (allowed / "frames" / "0002.png").symlink_to(allowed / "frames" / "0001.png")  # inside: fine
    pol = PathPolicy([allowed], cwd=allowed)
    assert pol.check("frames", folder_ok=True) == (allowed / "frames").resolve()
    (allowed / "frames" / "0003.png").symlink_to(other / "secret.png")
    with pytest.raises(UserError, match="frames: 0003.png links outside the folders this server may open"):
        pol.check("frames", folder_ok=True)


def test_fifos_devices_sockets_and_folders_given_as_files_are_refused(tmp_path):
    os.mkfifo(tmp_path / "pipe.mp4")
    (tmp_path / "folder.mp4").mkdir()
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(tmp_path / "s.sock"))
    (tmp_path / "link-to-pipe").symlink_to(tmp_path / "pipe.mp4")
    try:
        pol = PathPolicy([tmp_path, "/dev"], cwd=tmp_path)
        with pytest.raises(UserError, match=r"pipe.mp4: is a FIFO \(named pipe\), expected a video"):
            pol.check("pipe.mp4", what="video", folder_ok=True)
        with pytest.raises(UserError, match="is a FIFO"):
            pol.check("link-to-pipe")
        with pytest.raises(UserError, match="/dev/zero: is a device, expected a file"):
            pol.check("/dev/zero")
        with pytest.raises(UserError, match="is a socket"):
            pol.check("s.sock")
        with pytest.raises(UserError, match="folder.mp4: is a folder, expected a camera file"):
            pol.check("folder.mp4", what="camera file")
        assert pol.check("folder.mp4", folder_ok=True) == (tmp_path / "folder.mp4").resolve()
        with pytest.raises(UserError, match="NUL"):
            pol.check("a\0b")
    finally:
        sock.close()


# -- preset names --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, message",
    [
        ("", "empty"),
        ("   ", "empty"),
        ("../x", "without folders"),
        ("a/b", "without folders"),
        ("a\\b", "without folders"),
        ("/tmp/x", "without folders"),
        (".hidden", "expected letters, digits"),
        ("..", "expected letters, digits"),
        ("my preset", "expected letters, digits"),
        ("x;rm", "expected letters, digits"),
        ("a.", "expected letters, digits"),
        ("con", "reserved"),
        ("NUL.json", "reserved"),
        ("lpt1.old", "reserved"),
        ("x" * (MAX_NAME + 1), f"at most {MAX_NAME}"),
    ],
)
def test_bad_preset_names_are_refused_with_a_message(name, message):
    with pytest.raises(UserError, match="preset name") as e:
        preset_name(name)
    assert message in str(e.value)


@pytest.mark.parametrize(
    "name, file", [("my-preset", "my-preset.json"), ("v1.2_fast.json", "v1.2_fast.json"), ("x" * MAX_NAME, None)]
)
def test_plain_preset_names_are_kept(name, file):
    assert preset_name(name) == (file or name + ".json")


# -- in a tab ------------------------------------------------------------------------------------
@pytest.fixture
def tab(tiny_flight, tmp_path):  # noqa: F811
    from uavtune.gui.server import Workbench
    from uavtune.session import Inputs, build_session

    inp = Inputs(
        source=str(tiny_flight / "flight.mp4"),
        pipeline="groundspeed.corners",
        camera=str(tiny_flight / "camera.json"),
        telemetry=str(tiny_flight / "telemetry.csv"),
    )
    up = tmp_path / "uploads"
    up.mkdir()
    wb = Workbench(
        mock.MagicMock(name="server"),
        inp,
        build_session(inp),
        PathPolicy([tiny_flight, tmp_path / "allowed", up], cwd=tmp_path / "allowed"),
        up,
        max_upload=50_000,
    )
    c = FakeClient(1)
    wb._connect(c)
    app = wb.apps[1]
    app.errors = []
    app._on_error = lambda e: app.errors.append(e)
    app.worker._on_error = app._on_error
    assert app.worker.wait_idle(30)
    yield wb, c, app
    wb.close()


@pytest.fixture
def allowed(tmp_path):
    d = tmp_path / "allowed"
    d.mkdir(exist_ok=True)
    return d


def _still_serving(app, c, value):
    """A slider change repaints: the tab works after the refusal."""
    n = len(c.images)
    _callback(app.parameters.g_param["max_corners"])(SimpleNamespace(client=c, target=SimpleNamespace(value=value)))
    assert app.worker.wait_idle(30) and app.errors == []
    assert len(c.images) > n and dict(app.last_painted["params"])["max_corners"] == value


def _open(app, c, path: str) -> None:
    app.source.g_path.value = path
    app.source.g_open.on_click.call_args[0][0](SimpleNamespace(client=c))


def _upload(handle, c, name, content):
    handle.on_upload.call_args[0][0](
        SimpleNamespace(client=c, target=SimpleNamespace(value=SimpleNamespace(name=name, content=content)))
    )


def test_a_fifo_and_a_symlink_out_are_refused_in_the_tab(allowed, tab, tmp_path):
    wb, c, app = tab
    source = app.sess.inputs.source
    os.mkfifo(allowed / "feed.mp4")
    (tmp_path / "outside.mp4").write_bytes(b"x")
    (allowed / "nice.mp4").symlink_to(tmp_path / "outside.mp4")
    _open(app, c, "feed.mp4")
    assert any("feed.mp4: is a FIFO (named pipe)" in b for _, b in c.notes)
    _open(app, c, "nice.mp4")
    assert any("nice.mp4: outside the folders this server may open" in b for _, b in c.notes)
    assert app.worker.wait_idle(30) and app.sess.inputs.source == source
    _still_serving(app, c, 120)


def test_bad_preset_names_save_nothing_and_the_tab_keeps_working(allowed, tab, tmp_path):
    from uavtune.resources import user_presets_dir

    wb, c, app = tab
    before = set(tmp_path.rglob("*"))
    for name in ("../escape", "/tmp/abs", "", "CON", "x" * 300):
        app.presets.g_name.value = name
        app.presets.save()
        assert "preset name" in c.notes[-1][1]
        app.presets.download(c)
        assert "preset name" in c.notes[-1][1]
    assert c.downloads == [] and not (tmp_path / "escape.json").exists()
    saved = list(user_presets_dir().glob("*")) if user_presets_dir().is_dir() else []
    assert not [p for p in saved if p.stem in ("escape", "abs", "CON", "preset") or len(p.stem) > 100]
    assert set(tmp_path.rglob("*")) == before
    app.presets.g_name.value = "good-one"
    app.presets.save()
    assert (user_presets_dir() / "good-one.json").is_file()
    _still_serving(app, c, 140)


def test_an_over_size_upload_is_refused_and_lands_nowhere(tab):
    wb, c, app = tab
    source = app.sess.inputs.source
    _upload(app.source.g_upload, c, "big.mp4", b"\0" * 50_001)
    assert any("big.mp4: 0.1 MB is over the upload limit of 0.05 MB" in b for _, b in c.notes)
    assert list(Path(wb.upload_dir).rglob("*")) == []
    _upload(app.presets.g_preset_upload, c, "big.json", b" " * 50_001)
    assert any("big.json: 50.0 kB is over the upload limit for a preset (50.0 kB)" in b for _, b in c.notes)
    assert app.worker.wait_idle(30) and app.sess.inputs.source == source
    _still_serving(app, c, 160)


def test_a_preset_naming_a_file_outside_is_refused(tab, tmp_path):
    from uavtune.io.presets import preset_to_json

    wb, c, app = tab
    (tmp_path / "other.onnx").write_bytes(b"x")
    text = preset_to_json("neighbours", {"model": str(tmp_path / "other.onnx")}, "")
    _upload(app.presets.g_preset_upload, c, "evil.json", text.encode())
    assert any("evil.json:" in b and "outside the folders this server may open" in b for _, b in c.notes)
    assert app.worker.wait_idle(30) and app.sess.pipeline_name == "groundspeed.corners"
    _still_serving(app, c, 180)


# -- messages: the field, the value (cut short) and what was expected -----------------------------
def _apply(app, c) -> None:
    app.pipeline.g_apply.on_click.call_args[0][0](SimpleNamespace(client=c))


@pytest.mark.parametrize(
    "field, value, expected",
    [
        ("Path", "x" * 5000, "too long, expected a video, image or image folder path of at most 4096 bytes"),
        ("Path", "clip\0.mp4", "a path cannot hold a NUL character (expected a video, image or image folder path)"),
        ("Path", "a/" + "b" * 300 + "/c.mp4", "with names of at most 255"),
        ("Camera file", "y" * 5000, "too long, expected a camera file path"),
        ("Telemetry file", "t\0.csv", "a path cannot hold a NUL character (expected a telemetry file path)"),
    ],
)
def test_a_hostile_path_is_named_by_its_field_in_one_short_line(tab, field, value, expected):
    wb, c, app = tab
    source = app.sess.inputs.source
    if field == "Path":
        _open(app, c, value)
    else:
        (app.pipeline.g_cam if field == "Camera file" else app.pipeline.g_tel).value = value
        _apply(app, c)
    title, body = c.notes[-1]
    assert body.startswith(f"{field}: ") and expected in body, body
    assert len(body) < 300 and "\n" not in body and "\0" not in body
    assert app.worker.wait_idle(30) and app.sess.inputs.source == source
    _still_serving(app, c, 200)


@pytest.mark.parametrize(
    "content, expected",
    [
        (b"{nope", "bad.json: not valid JSON at line 1 column 2"),
        (b"\xff\xfe\x00", "bad.json: not a text file (expected a JSON preset)"),
        (b'{"schema": 1, "pipeline": "groundspeed.corners", "params": {"nope": 1}}', "unknown parameter 'nope'"),
        (b'{"schema": 1, "pipeline": "groundspeed.corners", "params": {"max_corners": 1}}', "max_corners = 1"),
        (b'{"schema": 1, "pipeline": "neighbours", "params": {"classes": "abc"}}', "classes = 'abc' is not valid"),
        (b"[]", "bad.json: expected a JSON object"),
    ],
)
def test_an_uploaded_preset_that_is_not_valid_says_why_and_changes_nothing(tab, content, expected):
    wb, c, app = tab
    before = (app.sess.pipeline_name, dict(app.ctx.read(lambda d: d.params)))
    _upload(app.presets.g_preset_upload, c, "bad.json", content)
    title, body = c.notes[-1]
    assert title == "preset" and expected in body, body
    assert app.presets.g_preset_info.content.startswith("**error:**")
    assert app.worker.wait_idle(30)
    assert (app.sess.pipeline_name, dict(app.ctx.read(lambda d: d.params))) == before
    _still_serving(app, c, 220)


def test_neighbours_bad_classes_and_a_bad_model_are_user_messages_not_internal_errors(allowed, tab, tmp_path):
    wb, c, app = tab
    app.pipeline.switch("neighbours")
    assert app.worker.wait_idle(60) and app.sess.pipeline_name == "neighbours" and app.errors == []
    n = len(c.notes)
    for typed in ("a", "ab", "abc"):  # a text field sends every key stroke: one notification
        _callback(app.parameters.g_param["classes"])(SimpleNamespace(client=c, target=SimpleNamespace(value=typed)))
    assert app.worker.wait_idle(60)
    assert c.notes[n:] == [
        ("classes: not applied", "classes = 'a' is not valid: expected comma-separated class ids, e.g. 4 or 0,4")
    ]
    assert "classes = 'abc' is not valid" in app.parameters.g_param_info.content
    assert app.ctx.read(lambda d: d.params.get("classes")) == ""
    _callback(app.parameters.g_param["classes"])(SimpleNamespace(client=c, target=SimpleNamespace(value="0")))
    assert app.worker.wait_idle(60) and app.ctx.read(lambda d: d.params.get("classes")) == "0"
    for name, data in (("garbage.onnx", b"not a model"), ("empty.onnx", b"")):
        (tmp_path / "allowed" / name).write_bytes(data)
        n = len(c.notes)
        _callback(app.parameters.g_param["model"])(
            SimpleNamespace(client=c, target=SimpleNamespace(value=str(tmp_path / "allowed" / name)))
        )
        assert app.worker.wait_idle(60)
        notes = c.notes[n:]
        assert notes and all(t != "internal error" for t, _ in notes), notes
        assert f"{name}: not a usable ONNX model" in notes[-1][1] and "\n" not in notes[-1][1]
    assert app.errors == []  # nothing reached the internal-error path


# -- a preset name of any length or characters ---------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_NAMES = st.one_of(
    st.text(max_size=400),
    st.text(alphabet="abcXYZ019._-", min_size=1, max_size=400),
    st.integers(90, 300).map(lambda n: "p" * n),
    st.integers(90, 300).map(lambda n: "p" * n + ".json"),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=_NAMES)
def test_a_preset_name_is_refused_or_saved_where_presets_list_shows_it(tmp_path, monkeypatch, name):
    """The independent expectation is `presets list` itself: whatever preset_name accepts is saved
    under a name that list_presets returns, with .json; whatever it refuses is one line."""
    from uavtune.io.presets import list_presets, save_preset

    home = tmp_path / "home"
    monkeypatch.setenv("UAVTUNE_HOME", str(home))
    try:
        file = preset_name(name)
    except UserError as e:
        assert "\n" not in str(e) and len(str(e)) < 300
        assert str(e).startswith("preset name")
        return
    assert file.endswith(".json") and len(file) <= MAX_NAME + len(".json")
    folder = home / "presets"
    folder.mkdir(parents=True, exist_ok=True)
    save_preset(folder / file, "groundspeed.corners", {}, "")
    assert [p.name for p in list_presets(folder)] == [file]
    for p in folder.iterdir():
        p.unlink()


@pytest.mark.parametrize(
    "name, expected",
    [
        ("clip.mp4", "clip.mp4"),
        ("v" * 300 + ".mp4", "v" * 116 + ".mp4"),
        ("p" * 200 + ".json", "p" * 115 + ".json"),
        ("../../etc/passwd", "passwd"),
        ("a b;c.png", "a_b_c.png"),
        ("...", "file"),
    ],
)
def test_an_upload_name_keeps_its_extension_when_cut_short(name, expected):
    from uavtune.gui.paths import safe_name

    got = safe_name(name)
    assert got == expected and len(got) <= 120
