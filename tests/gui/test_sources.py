"""What the workbench asks for itself: a sample's own pipeline and parameters, the defaults a
video or an image folder opens with (and that nothing is written into the folder), the GUI's
words for command-line advice, and the A/B sets (B follows A or is frozen)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers import ROOT, data_file
from uavtune.errors import UserError
from uavtune.gui.panels.compare import diff_text
from uavtune.gui.server import open_first
from uavtune.gui.state import DEFAULT_ALTITUDE_M, DEFAULT_FOLDER_FPS, Desired, gui_words
from uavtune.session import Inputs, build_session, folder_needs_fps, sample_start

needs_samples = pytest.mark.skipif(
    not (ROOT / "samples" / "approach" / "sample.json").is_file(), reason="the bundled samples are missing"
)


@pytest.fixture
def read_only_folder(tmp_path):
    """Three small textured images in a folder nobody may write to (as a mounted data set)."""
    folder = tmp_path / "photos"
    folder.mkdir()
    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.integers(0, 255, (200, 300, 3), dtype=np.uint8), (5, 5), 0)
    for i in range(3):
        cv2.imwrite(str(folder / f"img{i}.png"), np.roll(base, 4 * i, axis=1))
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    yield folder
    folder.chmod(stat.S_IRWXU)


@needs_samples
def test_a_sample_brings_its_pipeline_parameters_and_files():
    name, params = sample_start("sample:approach")
    assert name == "runway"
    assert Path(params["reference"]).is_file() and Path(params["runway"]).is_file()
    name, params = sample_start("sample:formation")
    assert name == "neighbours"
    assert params["object_width_m"] == pytest.approx(0.704)  # the sample's own parameter
    # the shipped detector runs with its verifier, at the setting the app keeps for it
    from uavtune.session import DEFAULT_FILE_PARAMS

    own = DEFAULT_FILE_PARAMS[("neighbours", "model")]["verify"]
    assert own > 0 and params["verify"] == pytest.approx(own)
    assert sample_start("sample:nadir")[0] == "groundspeed.corners"
    assert sample_start("flight.mp4") is None
    # the same parameters the command line resolves for the sample
    for spec in ("sample:approach", "sample:formation"):
        sess = build_session(Inputs(source=spec))
        try:
            assert sess.params == sample_start(spec)[1]
        finally:
            sess.source.close()


def test_an_image_folder_without_a_frame_rate_opens_at_the_default(read_only_folder, tmp_path):
    assert folder_needs_fps(str(read_only_folder))
    with pytest.raises(UserError, match="frame rate"):
        build_session(Inputs(source=str(read_only_folder), pipeline="groundspeed.corners", altitude=30.0))
    sess = open_first(Inputs(source=str(read_only_folder), pipeline="groundspeed.corners"))
    try:
        assert sess.source.fps == DEFAULT_FOLDER_FPS and len(sess.source) == 3
        assert sess.altitude == DEFAULT_ALTITUDE_M  # no height given: the default, said in the GUI
        assert sess.camera_default
    finally:
        sess.source.close()
    assert sorted(os.listdir(read_only_folder)) == ["img0.png", "img1.png", "img2.png"]  # nothing written
    # a folder that names its frame rate keeps it; an explicit one wins
    named = tmp_path / "named"
    named.mkdir()
    for p in read_only_folder.iterdir():
        (named / p.name).write_bytes(p.read_bytes())
    (named / "fps.txt").write_text("5\n")
    assert not folder_needs_fps(str(named))
    sess = open_first(Inputs(source=str(named), pipeline="groundspeed.corners", fps=2.0, altitude=12.0))
    try:
        assert sess.source.fps == 2.0 and sess.altitude == 12.0
    finally:
        sess.source.close()


def test_a_real_video_without_options_opens_at_the_default_height():
    video = data_file("drones/svanstrom/videos/V_DRONE_001.mp4")
    with pytest.raises(UserError, match="height above ground"):
        build_session(Inputs(source=str(video), pipeline="groundspeed.corners"))
    sess = open_first(Inputs(source=str(video), pipeline="groundspeed.corners"))
    try:
        assert sess.altitude == DEFAULT_ALTITUDE_M and len(sess.source) > 100
    finally:
        sess.source.close()


def test_other_bad_inputs_still_fail_with_their_own_message(tmp_path):
    with pytest.raises(UserError, match="no-such.mp4"):
        open_first(Inputs(source=str(tmp_path / "no-such.mp4"), pipeline="groundspeed.corners"))
    with pytest.raises(UserError, match="altitude"):
        open_first(Inputs(source="sample:nadir", altitude=-3.0))


def test_command_line_advice_becomes_the_field_to_set():
    folder_msg = 'x: image folder needs a frame rate: pass --fps or put {"fps": N} in /a b/source.json'
    assert gui_words(folder_msg) == "x: image folder needs a frame rate: set the Frame rate (Source folder)"
    msg = gui_words("groundspeed.corners needs the height above ground: pass --altitude M or --telemetry F")
    assert msg.endswith("set the Altitude or a Telemetry file (Pipeline folder)")
    msg = gui_words("x.srt: no height above the ground in the log (GPS); pass --altitude M")
    assert "--" not in msg and "set the Altitude" in msg


def test_b_follows_a_except_where_it_has_its_own_value_or_is_frozen():
    d = Desired(source="sample:nadir", pipeline="groundspeed.corners")
    d.params = {"max_corners": 200, "win_size": 21}
    d.params_b = dict(d.params)
    d.update_edited({"max_corners": 300})
    assert d.params_b["max_corners"] == 300  # follows A
    d.editing = "B"
    d.update_edited({"win_size": 31})  # B's own value
    d.editing = "A"
    d.update_edited({"win_size": 15, "max_corners": 400})
    assert d.params_b == {"max_corners": 400, "win_size": 31}
    assert diff_text(d.params, d.params_b) == "B differs from A: win_size 31 (A 15)"
    d.b_mode = "frozen"
    d.update_edited({"max_corners": 500})
    assert d.params["max_corners"] == 500 and d.params_b["max_corners"] == 400
    assert diff_text({"a": 1}, {"a": 1}) == "B is the same as A"
