"""Frame sources, camera files, telemetry CSV and presets (uavtune.io).

Expected values are computed here independently (by hand or from first principles), never by
calling the code under test a second way.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

import uavtune.pipelines as pipelines  # noqa: F401
from uavtune.errors import UserError  # noqa: E402
from uavtune.io import presets as presets_mod  # noqa: E402
from uavtune.io.camera import camera_for_source, load_camera, save_camera  # noqa: E402
from uavtune.io.presets import list_presets, load_preset, preset_to_json, save_preset  # noqa: E402
from uavtune.io.sources import CorruptFrame, natural_key, open_source  # noqa: E402
from uavtune.io.telemetry import load_telemetry  # noqa: E402
from uavtune.pipelines.base import Pipeline, register  # noqa: E402
from uavtune.pipelines.camera import CameraModel  # noqa: E402
from uavtune.pipelines.params import Param  # noqa: E402
from uavtune.resources import bundled_presets_dir  # noqa: E402


def one_line_error(excinfo, *needles: str) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for n in needles:
        assert n in msg, f"{n!r} not in {msg!r}"
    return msg


# -- helpers ---------------------------------------------------------------------------------------
W, H, N, FPS = 96, 64, 30, 10.0


def make_frame(i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    img = (rng.random((H, W, 3)) * 255).astype(np.uint8)
    cv2.putText(img, str(i), (5, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
    return img


def write_video(path: Path, fourcc: str = "mp4v", n: int = N) -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), FPS, (W, H))
    if not vw.isOpened():
        pytest.skip(f"this OpenCV build cannot write {fourcc}")
    for i in range(n):
        vw.write(make_frame(i))
    vw.release()
    return path


def corrupt_mjpeg_frames(path: Path, which) -> None:
    """Overwrite the JPEG data of the given frames of an MJPG AVI with garbage."""
    data = bytearray(path.read_bytes())
    soi = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
    assert len(soi) == N
    for k in which:
        start = soi[k]
        end = data.index(b"\xff\xd9", start)
        data[start : end - 8] = b"\xab" * (end - 8 - start)
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    return write_video(tmp_path_factory.mktemp("video") / "clip.mp4")


# -- sources ---------------------------------------------------------------------------------------
def test_natural_sort_key():
    names = ["img10.png", "img2.png", "IMG3.png", "img1.png", "img002b.png", "a.png"]
    assert sorted(names, key=natural_key) == ["a.png", "img1.png", "img2.png", "img002b.png", "IMG3.png", "img10.png"]


def test_folder_natural_order_ignores_other_files(tmp_path):
    for i in (10, 2, 1):
        cv2.imwrite(str(tmp_path / f"img{i}.png"), np.full((8, 12, 3), i, np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    (tmp_path / "fps.txt").write_text("5\n")
    src = open_source(tmp_path)
    assert src.kind == "folder" and len(src) == 3 and src.fps == 5.0
    assert src.frame_size == (12, 8)
    frames = list(src)
    assert [int(f.image[0, 0, 0]) for f in frames] == [1, 2, 10]
    assert [f.t for f in frames] == [0.0, 0.2, 0.4]
    assert src.skipped == 0


def test_folder_fps_from_source_json_and_override(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 4, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((4, 4, 3), np.uint8))
    (tmp_path / "source.json").write_text('{"fps": 4}')
    assert open_source(tmp_path).read(1).t == 0.25
    assert open_source(tmp_path, fps=2).read(1).t == 0.5


def test_folder_without_fps_is_an_error(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(UserError) as e:
        open_source(tmp_path)
    msg = one_line_error(e, str(tmp_path), "--fps", '{"fps": N}', "source.json")
    assert msg == (
        f'{tmp_path}: image folder needs a frame rate: pass --fps or put {{"fps": N}} in {tmp_path / "source.json"}'
    )


def test_corrupt_and_odd_sized_images_are_skipped_and_counted(tmp_path):
    for i in range(6):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), np.full((10, 16, 3), 10 * i, np.uint8))
    (tmp_path / "f2.png").write_bytes(b"\x89PNG this is not really a png" * 10)
    cv2.imwrite(str(tmp_path / "f4.png"), np.zeros((20, 16, 3), np.uint8))  # another size
    src = open_source(tmp_path, fps=10)
    frames = list(src)
    assert [f.index for f in frames] == [0, 1, 3, 5]
    assert [int(f.image[0, 0, 0]) for f in frames] == [0, 10, 30, 50]
    assert src.skipped == 2 and src.skipped_indices == [2, 4]
    assert frames[2].t == pytest.approx(0.3)
    with pytest.raises(CorruptFrame) as e:
        src.read(2)
    one_line_error(e, "f2.png")
    with pytest.raises(CorruptFrame) as e:
        src.read(4)
    one_line_error(e, "f4.png", "16x20", "16x10")
    list(src)
    assert src.skipped == 2  # counters restart with every iteration


def test_video_random_access_matches_sequential(video):
    src = open_source(video)
    assert src.kind == "video" and len(src) == N and src.frame_size == (W, H)
    assert src.fps == pytest.approx(FPS)
    seq = list(src)
    assert len(seq) == N and src.skipped == 0 and src.length_exact
    assert [f.index for f in seq] == list(range(N))
    for f in seq:  # container time stamps: frame i at i / 10 s
        assert f.t == pytest.approx(f.index / FPS, abs=1e-6)
    # mp4v is lossy, so compare against the decoded sequence, and check it is the right frame
    for i in (17, 3, 29, 0, 4, 5, 6, 12, 28, 1):
        fr = src.read(i)
        assert fr.index == i and fr.t == pytest.approx(i / FPS, abs=1e-6)
        assert np.array_equal(fr.image, seq[i].image), f"frame {i}"
    assert np.mean(np.abs(seq[7].image.astype(int) - make_frame(7).astype(int))) < np.mean(
        np.abs(seq[7].image.astype(int) - make_frame(8).astype(int))
    )
    with pytest.raises(IndexError):
        src.read(N)
    with pytest.raises(IndexError):
        src.read(-1)
    src.close()


def test_video_fps_override_changes_time(video):
    src = open_source(video, fps=25)
    assert src.fps == 25
    assert [f.t for f in list(src)[:3]] == [0.0, 0.04, 0.08]
    assert src.read(10).t == pytest.approx(0.4)


def test_corrupt_video_frame_is_skipped_and_counted(tmp_path):
    path = write_video(tmp_path / "clip.avi", "MJPG")
    good = {f.index: f.image for f in open_source(path)}
    corrupt_mjpeg_frames(path, [10])
    src = open_source(path)
    frames = list(src)
    if src.skipped == 0:
        pytest.skip("this FFmpeg conceals the corrupt JPEG instead of failing the read")
    assert src.skipped == 1 and src.skipped_indices == [10]
    assert [f.index for f in frames] == [i for i in range(N) if i != 10]
    for f in frames:
        assert f.t == pytest.approx(f.index / FPS, abs=1e-6)
        assert np.array_equal(f.image, good[f.index])
    with pytest.raises(CorruptFrame) as e:
        src.read(10)
    one_line_error(e, "clip.avi", "frame 10")
    # seeking past the corrupt frame still lands on the right frame
    for i in (20, 11, 9, 25, 12):
        assert np.array_equal(src.read(i).image, good[i]), f"frame {i}"


def test_single_image(tmp_path):
    img = np.random.default_rng(1).integers(0, 255, (7, 9, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "one.png"), img)
    src = open_source(tmp_path / "one.png")
    assert src.kind == "image" and len(src) == 1 and src.frame_size == (9, 7)
    (f,) = list(src)
    assert f.index == 0 and f.t == 0.0 and np.array_equal(f.image, img)
    assert np.array_equal(src.read(0).image, img)
    with pytest.raises(IndexError):
        src.read(1)


def test_sample_spec_resolves_through_sample_json(tmp_path, monkeypatch, video):
    folder = tmp_path / "demo"
    folder.mkdir()
    (folder / "clip.mp4").write_bytes(video.read_bytes())
    (folder / "sample.json").write_text(json.dumps({"source": "clip.mp4"}))

    def sample_path(name):
        if name != "demo":
            raise UserError(f"unknown sample {name!r}")
        return folder

    monkeypatch.setattr("uavtune.synth.samples.sample_path", sample_path)
    src = open_source("sample:demo")
    assert src.kind == "video" and len(src) == N and src.spec == "sample:demo"
    (folder / "sample.json").write_text("{}")
    with pytest.raises(UserError) as e:
        open_source("sample:demo")
    one_line_error(e, "sample.json", "source")


def test_source_errors_are_one_line_and_name_the_file(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "onlytext").mkdir()
    (tmp_path / "onlytext" / "readme.md").write_text("hi")
    (tmp_path / "garbage.mp4").write_bytes(os.urandom(4096))
    (tmp_path / "notes.dat").write_text("hello, I am not a video\n" * 50)
    (tmp_path / "bad.jpg").write_bytes(b"not a jpeg")
    allbad = write_video(tmp_path / "allbad.avi", "MJPG")
    corrupt_mjpeg_frames(allbad, range(N))
    bad_folder = tmp_path / "badimgs"
    bad_folder.mkdir()
    (bad_folder / "x.png").write_bytes(b"garbage")
    cases = {
        tmp_path / "missing.mp4": "no such file",
        tmp_path / "empty": "no images",
        tmp_path / "onlytext": "no images",
        tmp_path / "garbage.mp4": "cannot be opened",
        tmp_path / "notes.dat": "cannot be opened",
        tmp_path / "bad.jpg": "cannot be decoded",
        allbad: "no decodable frames",
        bad_folder: "can be decoded",
    }
    for path, what in cases.items():
        with pytest.raises(UserError) as e:
            open_source(path, fps=10)
        one_line_error(e, path.name, what)
    with pytest.raises(UserError) as e:
        open_source(tmp_path / "bad.jpg", fps=-1)
    one_line_error(e, "fps", "-1")


# -- camera files --------------------------------------------------------------------------------
def test_camera_json_full_and_padded(tmp_path):
    p = tmp_path / "cam.json"
    p.write_text(
        json.dumps(
            {
                "width": 640,
                "height": 480,
                "fx": 500,
                "fy": 510,
                "cx": 319.5,
                "cy": 239.5,
                "dist": [0.1, -0.2, 0.001, 0.002],
            }
        )
    )
    cam = load_camera(p)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (640, 480, 500.0, 510.0, 319.5, 239.5)
    assert cam.dist == (0.1, -0.2, 0.001, 0.002, 0.0)
    p.write_text(json.dumps({"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 320, "cy": 240}))
    assert load_camera(p).dist == (0.0,) * 5
    p.write_text(
        json.dumps(
            {
                "width": 640,
                "height": 480,
                "fx": 500,
                "fy": 500,
                "cx": 320,
                "cy": 240,
                "dist": [0.1, 0.2, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0],
            }
        )
    )
    assert load_camera(p).dist == (0.1, 0.2, 0.0, 0.0, 0.3)


def test_camera_json_hfov(tmp_path):
    p = tmp_path / "cam.json"
    p.write_text('{"width": 640, "height": 480, "hfov_deg": 60}')
    cam = load_camera(p)
    f = 320.0 * math.sqrt(3.0)  # (w/2) / tan(30 deg)
    assert cam.fx == pytest.approx(f) and cam.fy == pytest.approx(f)
    assert (cam.cx, cam.cy) == (319.5, 239.5)


def test_camera_save_load_round_trip(tmp_path):
    cam = CameraModel(1280, 720, 900.5, 901.25, 640.1, 359.9, (0.01, -0.02, 0.0, 0.001, 0.003))
    save_camera(cam, tmp_path / "c.json")
    assert load_camera(tmp_path / "c.json") == cam
    assert [p.name for p in tmp_path.iterdir()] == ["c.json"]


@pytest.mark.parametrize("ext", ["yaml", "xml"])
def test_camera_opencv_filestorage(tmp_path, ext):
    p = tmp_path / f"calib.{ext}"
    K = np.array([[800.0, 0, 330.0], [0, 805.0, 250.0], [0, 0, 1]])
    D = np.array([[-0.3, 0.1, 0.001, -0.002, 0.05]])
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", D)
    fs.release()
    cam = load_camera(p)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (640, 480, 800.0, 805.0, 330.0, 250.0)
    assert cam.dist == pytest.approx((-0.3, 0.1, 0.001, -0.002, 0.05))


ROS_YAML = """\
image_width: 752
image_height: 480
camera_name: cam0
camera_matrix:
  rows: 3
  cols: 3
  data: [461.6, 0.0, 363.0, 0.0, 460.3, 248.1, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.2917, 0.08228, 5.333e-05, -0.0001578, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [461.6, 0, 363.0, 0, 0, 460.3, 248.1, 0, 0, 0, 1, 0]
"""


def test_camera_ros_camera_info(tmp_path):
    p = tmp_path / "cam0.yaml"
    p.write_text(ROS_YAML)
    cam = load_camera(p)
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (752, 480, 461.6, 460.3, 363.0, 248.1)
    assert cam.dist == (-0.2917, 0.08228, 5.333e-05, -0.0001578, 0.0)


def test_camera_errors(tmp_path):
    p = tmp_path / "cam.json"
    p.write_text('{"width": 640, "height": 480, "fx": 500, "cx": 320, "cy": 240}')
    with pytest.raises(UserError) as e:
        load_camera(p)
    assert one_line_error(e) == (
        f"{p}: missing key 'fy' (expected width, height, fx, fy, cx, cy[, dist] or width, height, hfov_deg)"
    )
    bad = {
        '{"width": 640, "height": 480, "fx": 5': "line 1",
        '{"width": 640, "height": 480, "hfov_deg": 190}': "hfov_deg",
        '{"width": 640, "height": 480, "hfov": 60}': "'hfov'",
        '{"width": 640, "height": "480", "hfov_deg": 60}': "height",
        '{"width": 640, "height": 480, "fx": -5, "fy": 5, "cx": 1, "cy": 1}': "fx",
        '{"width": 64, "height": 48, "fx": 5, "fy": 5, "cx": 1, "cy": 1, '
        '"dist": [1, 2, 3, 4, 5, 6, 7, 8]}': "beyond k3",
        '{"width": 64, "height": 48, "fx": 5, "fy": 5, "cx": 1, "cy": 1, "dist": [1, 2, 3, 4, 5, 6]}': "6",
    }
    for text, needle in bad.items():
        p.write_text(text)
        with pytest.raises(UserError) as e:
            load_camera(p)
        one_line_error(e, "cam.json", needle)
    ros = tmp_path / "ros.yaml"
    ros.write_text(ROS_YAML.replace("image_height: 480\n", ""))
    with pytest.raises(UserError) as e:
        load_camera(ros)
    one_line_error(e, "ros.yaml", "'image_height'")
    ros.write_text(ROS_YAML.replace("0.0, 0.0, 1.0]", "0.0, 1.0]"))
    with pytest.raises(UserError) as e:
        load_camera(ros)
    one_line_error(e, "ros.yaml", "camera_matrix", "9")
    ros.write_text(ROS_YAML.replace("plumb_bob", "equidistant"))
    with pytest.raises(UserError) as e:
        load_camera(ros)
    one_line_error(e, "ros.yaml", "equidistant")
    ocv = tmp_path / "ocv.yaml"
    fs = cv2.FileStorage(str(ocv), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", np.eye(3))
    fs.release()
    with pytest.raises(UserError) as e:
        load_camera(ocv)
    one_line_error(e, "ocv.yaml", "'image_width'")
    ocv.write_text("%YAML:1.0\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: [\n")
    with pytest.raises(UserError) as e:
        load_camera(ocv)
    one_line_error(e, "ocv.yaml", "OpenCV", "line 4")
    with pytest.raises(UserError) as e:
        load_camera(tmp_path / "nope.json")
    one_line_error(e, "nope.json")


def test_camera_for_source():
    cam = CameraModel(1920, 1080, 1500.0, 1500.0, 959.5, 539.5)
    assert camera_for_source(cam, 1920, 1080) is cam
    half = camera_for_source(cam, 960, 540)
    assert (half.width, half.height, half.fx, half.fy) == (960, 540, 750.0, 750.0)
    assert (half.cx, half.cy) == (479.5, 269.5)  # pixel centres: (959.5 + 0.5) / 2 - 0.5
    with pytest.raises(UserError) as e:
        camera_for_source(cam, 640, 480, where="cam.json")
    one_line_error(e, "cam.json", "1920x1080", "640x480")


# -- telemetry -----------------------------------------------------------------------------------
def test_telemetry_interpolation(tmp_path):
    p = tmp_path / "tel.csv"
    p.write_text(
        "yaw_deg, t_s ,battery,altitude_m,roll_deg,pitch_deg\n"
        "350,0.0,12.1,10,0,-2\n"
        "10,1.0,12.0,20,4,2\n"
        "30,2.0,11.9,40,4,2\n"
    )
    tab = load_telemetry(p)
    a = tab.at(0.5)
    assert (a.altitude_m, a.roll_deg, a.pitch_deg) == (15.0, 2.0, 0.0)
    assert a.yaw_deg == pytest.approx(0.0, abs=1e-9) or a.yaw_deg == pytest.approx(360.0)
    assert tab.at(0.25).yaw_deg == pytest.approx(355.0)
    assert tab.at(0.75).yaw_deg == pytest.approx(5.0)
    assert tab.at(1.5).yaw_deg == pytest.approx(20.0)
    assert tab.at(1.25).altitude_m == pytest.approx(25.0)
    assert tab.at(-1.0).altitude_m == 10.0 and tab.at(9.0).altitude_m == 40.0  # held at the ends


def test_telemetry_optional_columns_and_signed_yaw(tmp_path):
    p = tmp_path / "tel.csv"
    p.write_text("t_s,altitude_m\n0,5\n2,7\n")
    a = load_telemetry(p).at(1.0)
    assert a.altitude_m == 6.0 and a.roll_deg is None and a.pitch_deg is None and a.yaw_deg is None
    p.write_text("t_s,altitude_m,yaw_deg\n0,5,-170\n1,5,170\n")
    tab = load_telemetry(p)
    assert abs(tab.at(0.5).yaw_deg) == pytest.approx(180.0)
    assert tab.at(0.25).yaw_deg == pytest.approx(-175.0)
    assert tab.at(0.75).yaw_deg == pytest.approx(175.0)


def test_telemetry_check_covers(tmp_path):
    p = tmp_path / "tel.csv"
    p.write_text("t_s,altitude_m\n" + "".join(f"{i / 10:.1f},10\n" for i in range(31)))
    tab = load_telemetry(p)
    tab.check_covers(0.0, 3.04)  # within half a sample interval (0.05 s)
    tab.check_covers(-0.04, 3.0)
    with pytest.raises(UserError) as e:
        tab.check_covers(0.0, 5.97, "tel.csv")
    assert one_line_error(e) == (
        "tel.csv: telemetry covers t = 0.00..3.00 s but the video runs to 5.97 s"
        "; set the telemetry offset (the log time of the video's first frame)"
    )
    with pytest.raises(UserError) as e:
        tab.check_covers(0.0, 3.06)
    one_line_error(e, "tel.csv", "3.06")
    with pytest.raises(UserError) as e:
        tab.check_covers(-0.5, 3.0)
    one_line_error(e, "tel.csv", "starts at -0.50", "e.g. 0.50 to start the video at the log's first sample")
    tab.offset_s = 0.5  # the offset the error suggests
    tab.check_covers(-0.5, 2.5)


def test_telemetry_bad_rows(tmp_path):
    p = tmp_path / "tel.csv"
    cases = {
        "t_s,altitude_m\n0,10\n1,ten\n": ("line 3", "altitude_m", "'ten'"),
        "t_s,altitude_m\n0,10\n1,11\n1,12\n": ("line 4", "t_s", "increase"),
        "t_s,altitude_m\n0,10\n\n2,11\n1.5,12\n": ("line 5", "t_s"),
        "t_s,alt\n0,10\n": ("'altitude_m'",),
        "t_s,altitude_m,roll_deg\n0,10,nan\n": ("line 2", "roll_deg"),
        "t_s,altitude_m\n0\n": ("line 2", "altitude_m"),
        "t_s,altitude_m\n": ("no data rows",),
        "": ("empty",),
    }
    for text, needles in cases.items():
        p.write_text(text)
        with pytest.raises(UserError) as e:
            load_telemetry(p)
        one_line_error(e, "tel.csv", *needles)
    with pytest.raises(UserError) as e:
        load_telemetry(tmp_path / "missing.csv")
    one_line_error(e, "missing.csv")


def test_telemetry_values_within_physical_ranges(tmp_path):
    p = tmp_path / "tel.csv"
    p.write_text("t_s,altitude_m,roll_deg,pitch_deg,yaw_deg\n0,99999,90,-90,720\n1,0.01,-90,90,-1e6\n")
    tab = load_telemetry(p)  # the ends of every range are accepted; yaw past 360 is an angle
    assert tab.at(0.0).roll_deg == 90.0 and tab.at(0.0).yaw_deg == pytest.approx(0.0, abs=1e-9)
    cases = {
        "t_s,altitude_m\n0,1e308\n": ("line 2", "altitude_m", "'1e308'", "(0, 100000) m"),
        "t_s,altitude_m\n0,100000\n": ("line 2", "altitude_m", "(0, 100000) m"),
        "t_s,altitude_m,roll_deg\n0,10,0\n1,10,95\n": ("line 3", "roll_deg", "'95'", "-90..90 deg"),
        "t_s,altitude_m,pitch_deg\n0,10,-91\n": ("line 2", "pitch_deg", "-90..90 deg"),
        "t_s,altitude_m,yaw_deg\n0,10,1e30\n": ("line 2", "yaw_deg", "'1e30'", "1000000 deg"),
    }
    for text, needles in cases.items():
        p.write_text(text)
        with pytest.raises(UserError) as e:
            load_telemetry(p)
        one_line_error(e, "tel.csv", *needles)


def test_telemetry_rows_match_the_header_and_other_columns_are_named(tmp_path):
    p = tmp_path / "tel.csv"
    for text, needles in {
        "t_s,altitude_m\n0,40,5\n1,40\n": ("line 2", "3 cells", "header 2"),
        "t_s,altitude_m,battery\n0,40,12\n1,40\n": ("line 3", "2 cells", "header 3"),
    }.items():
        p.write_text(text)
        with pytest.raises(UserError) as e:
            load_telemetry(p)
        one_line_error(e, "tel.csv", *needles)
    p.write_text("t_s,altitude_m,rol_deg\n0,40,1\n1,40,2\n")
    tab = load_telemetry(p)
    assert tab.at(0.5).roll_deg is None and tab.at(0.5).altitude_m == 40.0
    assert tab.notes == [
        "column(s) 'rol_deg' ignored (the columns read: t_s, altitude_m, roll_deg, pitch_deg, yaw_deg)"
    ]


@pytest.mark.parametrize(("sep", "said"), [(";", "';'"), ("\t", "tabs")])
def test_telemetry_with_another_separator_says_so(tmp_path, sep, said):
    p = tmp_path / "tel.csv"
    p.write_text(sep.join(["t_s", "altitude_m"]) + "\n" + sep.join(["0", "40"]) + "\n")
    with pytest.raises(UserError) as e:
        load_telemetry(p)
    one_line_error(e, "tel.csv", f"separated by {said}", "expected commas")


# -- presets ---------------------------------------------------------------------------------------
@register
class TinyPipeline(Pipeline):
    name = "test.tiny"
    PARAMS = [
        Param("gain", 1.0, min=0.0, max=10.0, help="a number"),
        Param("count", 5, kind="int", min=1, max=100),
        Param("flag", False, kind="bool"),
        Param("mode", "fast", kind="enum", choices=("fast", "slow")),
    ]

    def step(self, frame):
        return None


def test_preset_round_trip(tmp_path):
    p = tmp_path / "tiny.json"
    save_preset(p, "test.tiny", {"mode": "slow", "gain": 2, "count": "7"}, note="for the demo")
    data = json.loads(p.read_text())
    assert data == {
        "schema": 1,
        "pipeline": "test.tiny",
        "params": {"gain": 2.0, "count": 7, "mode": "slow"},
        "note": "for the demo",
    }
    pre = load_preset(p)
    assert pre.pipeline == "test.tiny" and pre.note == "for the demo" and pre.path == p
    assert pre.params == {"gain": 2.0, "count": 7, "mode": "slow"}
    assert isinstance(pre.params["gain"], float)
    assert preset_to_json("test.tiny", pre.params, pre.note) == p.read_text()


def test_preset_atomic_write_keeps_old_file(tmp_path, monkeypatch):
    p = tmp_path / "tiny.json"
    save_preset(p, "test.tiny", {"gain": 3.0})
    old = p.read_text()

    real_fdopen = os.fdopen

    class HalfWriter:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, text):
            self.f.write(text[: len(text) // 2])
            self.f.flush()
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(presets_mod.os, "fdopen", lambda *a, **k: HalfWriter(real_fdopen(*a, **k)))
    with pytest.raises(UserError) as e:
        save_preset(p, "test.tiny", {"gain": 4.0, "mode": "slow"}, note="x" * 1000)
    one_line_error(e, "tiny.json", "No space left")
    monkeypatch.setattr(presets_mod.os, "fdopen", real_fdopen)
    assert p.read_text() == old
    assert sorted(x.name for x in tmp_path.iterdir()) == ["tiny.json"]  # no temp file left

    def bad_replace(a, b):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(presets_mod.os, "replace", bad_replace)
    with pytest.raises(UserError):
        save_preset(p, "test.tiny", {"gain": 5.0})
    assert p.read_text() == old
    assert sorted(x.name for x in tmp_path.iterdir()) == ["tiny.json"]


def test_preset_validation_errors(tmp_path):
    p = tmp_path / "bad.json"
    cases = {
        '{"schema": 1, "pipeline": "test.tiny",\n "params": {"gain": 2,}}': ("not valid JSON", "line 2"),
        '{"pipeline": "test.tiny", "params": {}}': ("'schema'",),
        '{"schema": 2, "pipeline": "test.tiny", "params": {}}': ("schema = 2", "expected 1"),
        '{"schema": true, "pipeline": "test.tiny", "params": {}}': ("schema",),
        '{"schema": 1, "pipeline": "no.such", "params": {}}': ("unknown pipeline", "'no.such'", "test.tiny"),
        '{"schema": 1, "pipeline": "test.tiny", "params": {"gian": 2}}': ("unknown parameter", "'gian'", "gain"),
        '{"schema": 1, "pipeline": "test.tiny", "params": {"count": 2.5}}': ("count", "integer"),
        '{"schema": 1, "pipeline": "test.tiny", "params": {"flag": "maybe"}}': ("flag", "true or false"),
        '{"schema": 1, "pipeline": "test.tiny", "params": {"gain": 11}}': ("gain", "[0, 10]"),
        '{"schema": 1, "pipeline": "test.tiny", "params": {"mode": "medium"}}': ("mode", "fast, slow"),
        '{"schema": 1, "pipeline": "test.tiny", "params": [1]}': ("params",),
        '{"schema": 1, "pipeline": "test.tiny", "parms": {}}': ("unknown key", "'parms'"),
        '{"schema": 1, "pipeline": "test.tiny", "params": {"gain": 1, "gain": 2}}': ("'gain'", "twice"),
        "[1, 2]": ("JSON object",),
    }
    for text, needles in cases.items():
        p.write_text(text)
        with pytest.raises(UserError) as e:
            load_preset(p)
        one_line_error(e, "bad.json", *needles)
    with pytest.raises(UserError) as e:
        load_preset(tmp_path / "missing.json")
    one_line_error(e, "missing.json")
    with pytest.raises(UserError):
        save_preset(tmp_path / "new.json", "test.tiny", {"gain": -1})
    assert not (tmp_path / "new.json").exists()


def test_list_presets(tmp_path):
    for name in ("b.json", "A.json", "notes.txt", ".b.json.123.tmp", ".hidden.json"):
        (tmp_path / name).write_text("{}")
    assert [p.name for p in list_presets(tmp_path)] == ["A.json", "b.json"]
    with pytest.raises(UserError) as e:
        list_presets(tmp_path / "nope")
    one_line_error(e, "nope")


def test_shipped_presets_are_valid():
    for path in list_presets(bundled_presets_dir()):
        load_preset(path)


def test_a_found_srt_must_be_a_regular_file_and_folder_sidecars_are_size_checked(tmp_path, monkeypatch):
    import cv2
    import numpy as np

    from uavtune.errors import UserError
    from uavtune.io.flightlog import srt_beside
    from uavtune.io.sources import open_source

    video = tmp_path / "DJI_0001.MP4"
    video.write_bytes(b"")
    outside = tmp_path / "elsewhere.txt"
    outside.write_text("root:x:0:0:root:/root:/bin/bash\n")
    (tmp_path / "DJI_0001.SRT").symlink_to(outside)
    assert srt_beside(video) is None  # a link is not taken as the video's subtitles
    (tmp_path / "DJI_0001.SRT").unlink()
    (tmp_path / "DJI_0001.SRT").write_text("1\n")
    assert srt_beside(video) == str(tmp_path / "DJI_0001.SRT")
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((32, 32, 3), 100 * i, np.uint8))
    (folder / "fps.txt").write_text("10" + " " * 3_000_000)
    monkeypatch.setenv("UAVTUNE_MAX_TEXT_MB", "1")
    with pytest.raises(UserError, match="fps.txt: .* over the limit of 1 MB"):
        open_source(str(folder))


def test_an_image_that_becomes_a_link_after_the_folder_is_opened_is_not_followed(tmp_path):
    import cv2
    import numpy as np

    from uavtune.io.sources import CorruptFrame, open_source

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((32, 32, 3), 60 * i, np.uint8))
    (folder / "fps.txt").write_text("10")
    secret = tmp_path / "secret.png"
    cv2.imwrite(str(secret), np.full((32, 32, 3), 255, np.uint8))
    src = open_source(str(folder))
    assert src.read(2).image.mean() == 120
    (folder / "2.png").unlink()
    (folder / "2.png").symlink_to(secret)
    with pytest.raises(CorruptFrame, match="became a link after the folder was opened"):
        src.read(2)
    assert [f.index for f in src] == [0, 1] and src.skipped == 1


def test_camera_intrinsics_no_lens_has_are_refused(tmp_path):
    from uavtune.errors import UserError
    from uavtune.io.camera import load_camera

    base = {"width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0}
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps({**base, "dist": [-0.3, 0.1, 0.0, 0.0, -0.02]}))
    assert load_camera(ok).cx == 320.0
    for change, words in (
        ({"cx": 99999.0}, "principal point (99999, 240) lies far outside the 640x480 image"),
        ({"dist": [1e10, 0, 0, 0, 0]}, "distortion coefficient 1e+10 is not a lens's"),
    ):
        p = tmp_path / "bad.json"
        p.write_text(json.dumps({**base, **change}))
        with pytest.raises(UserError, match=re.escape(words)):
            load_camera(p)


def test_a_preset_saved_with_a_byte_order_mark_loads(tmp_path):
    from uavtune.io.presets import load_preset

    p = tmp_path / "notepad.json"
    text = '{"schema": 1, "pipeline": "groundspeed.corners", "params": {"max_corners": 300}}'
    p.write_bytes(b"\xef\xbb\xbf" + text.encode())
    pr = load_preset(p)
    assert pr.pipeline == "groundspeed.corners" and pr.params["max_corners"] == 300


def test_telemetry_times_out_of_any_clock_are_refused(tmp_path):
    p = tmp_path / "tel.csv"
    p.write_text("t_s,altitude_m\n0,40\n1e308,40\n")
    with pytest.raises(UserError) as e:
        load_telemetry(p)
    one_line_error(e, "tel.csv", "line 3", "t_s", "'1e308'", "1e9 s")
