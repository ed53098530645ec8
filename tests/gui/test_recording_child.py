"""The GUI's "Record to Rerun" leaves the server's native thread count as it was: rerun-sdk keeps
a recording stream's threads for the life of the process, so the recording runs in a child."""

from __future__ import annotations

import os
import time

from tests.gui.test_workbench import _connect, bench, tiny_flight  # noqa: F401  (fixtures)


def native_threads() -> int:
    return len(os.listdir("/proc/self/task"))


def _record(app, c) -> tuple[str, bytes]:
    n = len(c.downloads)
    app.recording.start(c)
    deadline = time.monotonic() + 120
    while app.recording._recording and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not app.recording._recording, "the recording did not finish"
    assert len(c.downloads) == n + 1, app.recording.g_rec_info.content
    return c.downloads[-1]


def test_recordings_from_the_tab_leave_no_threads_behind(bench, tmp_path):  # noqa: F811
    from uavtune.record.documents import read_preset

    c, app = _connect(bench, 1)
    want = dict(app.ctx.read(lambda d: d.params))
    counts = []
    for _ in range(3):
        name, data = _record(app, c)
        rrd = tmp_path / "downloads" / name
        rrd.parent.mkdir(exist_ok=True)
        rrd.write_bytes(data)
        pr = read_preset(rrd)  # a whole recording, with the parameters of the set being edited (reading
        assert pr.pipeline == "groundspeed.corners" and pr.params["max_corners"] == want["max_corners"]
        time.sleep(0.3)  # it starts Rerun's reader threads once); the watcher thread has returned
        counts.append(native_threads())
    assert counts[0] == counts[1] == counts[2], counts
    assert not list(bench.upload_dir.glob("*.rrd")) and not list(bench.upload_dir.glob(".*.tmp"))  # sent, removed


def test_a_recording_that_cannot_be_made_says_why_in_one_line(bench, tiny_flight, tmp_path):  # noqa: F811
    import shutil

    c, app = _connect(bench, 1)
    gone = tmp_path / "gone.mp4"
    shutil.copyfile(tiny_flight / "flight.mp4", gone)
    app.ctx.request(lambda d: setattr(d, "source", str(gone)))
    assert app.worker.wait_idle(30) and app.sess.inputs.source == str(gone)
    gone.unlink()  # the child opens its own session: the file is no longer there
    app.recording.start(c)
    deadline = time.monotonic() + 120
    while app.recording._recording and time.monotonic() < deadline:
        time.sleep(0.05)
    title, body = c.notes[-1]
    assert title == "cannot record" and "gone.mp4" in body and "\n" not in body, (title, body)
    assert c.downloads == []
