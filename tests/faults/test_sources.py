"""Unusual and damaged frame sources: odd file names, images over the pixel limit inside a folder,
links that lead nowhere, empty files. Each one either runs (with damaged frames skipped and
counted) or ends in one line naming the file, exit 2, and never a crash."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.faults.test_faults import expect_one_line, run_cli

PY = sys.executable
W, H, N = 96, 64, 12


def frame(i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    img = cv2.GaussianBlur((rng.random((H, W, 3)) * 255).astype(np.uint8), (3, 3), 0)
    cv2.putText(img, str(i), (5, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
    return img


def write_video(path: Path, n: int = N, fourcc: str = "MJPG") -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10.0, (W, H))
    if not vw.isOpened():
        pytest.skip(f"this OpenCV build cannot write {fourcc}")
    for i in range(n):
        vw.write(frame(i))
    vw.release()
    return path


def bomb_png(width: int = 100000, height: int = 100000) -> bytes:
    """A PNG of a few dozen bytes whose header declares ``width`` x ``height`` pixels."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


def csv_rows(path: Path) -> list[list[str]]:
    return [ln.split(",") for ln in path.read_text().splitlines()[1:]]


# -- file names that are not UTF-8 ------------------------------------------------------------------
def test_a_video_and_a_camera_file_whose_names_are_not_utf8_are_read(tmp_path):
    """OpenCV is handed such names as bytes: as text they crashed the process (a segmentation
    fault, no message). Run in a child process so that a crash fails this test only."""
    folder = os.fsencode(tmp_path)
    video = folder + b"/vol\xff\xfe.avi"
    os.rename(write_video(tmp_path / "clip.avi"), video)
    cam = folder + b"/cam\xe9.yaml"
    fs = cv2.FileStorage(str(tmp_path / "cam.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", W)
    fs.write("image_height", H)
    fs.write("camera_matrix", np.array([[80.0, 0, W / 2], [0, 80.0, H / 2], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.zeros((1, 5)))
    fs.release()
    os.rename(tmp_path / "cam.yaml", cam)
    argv = [PY, "-m", "uavtune.cli", "run", video, "--pipeline", "groundspeed.corners", "--altitude", "40"]
    argv += ["--camera", cam, "--csv", "out.csv", "--rrd", folder + b"/rec\xff.rrd", "--quiet"]
    proc = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert [int(r[0]) for r in csv_rows(tmp_path / "out.csv")] == list(range(N))
    assert os.path.getsize(folder + b"/rec\xff.rrd") > 0


def test_an_onnx_model_whose_name_is_not_utf8_is_loaded(tmp_path, capsys):
    """onnxruntime takes only UTF-8 names: such a model was refused as "not a usable ONNX model"."""
    from uavtune.resources import default_model

    model = default_model()
    if not model.is_file():
        pytest.skip(f"no bundled detector at {model}")
    odd = os.fsdecode(os.fsencode(tmp_path) + b"/det\xff.onnx")
    Path(odd).write_bytes(model.read_bytes())
    video = write_video(tmp_path / "clip.avi")
    outs = []
    for name, path in (("plain", model), ("odd", odd)):
        out = tmp_path / f"{name}.csv"
        rc, err = run_cli(["run", video, "--pipeline", "neighbours", "--model", path, "--csv", out, "--quiet"], capsys)
        assert rc == 0, err
        outs.append(out.read_text())
    assert outs[0] == outs[1]


# -- images over the pixel limit inside a folder ------------------------------------------------------
def image_folder(folder: Path, n: int, bombs: set[int]) -> Path:
    folder.mkdir()
    for i in range(n):
        if i in bombs:
            (folder / f"img{i}.png").write_bytes(bomb_png())
        else:
            cv2.imwrite(str(folder / f"img{i}.png"), frame(i))
    (folder / "fps.txt").write_text("10\n")
    return folder


@pytest.mark.parametrize("bombs", [{0}, {3}, {3, 7}])
def test_an_image_over_the_pixel_limit_in_a_folder_is_skipped_and_counted(tmp_path, capsys, bombs):
    folder = image_folder(tmp_path / "imgs", 10, bombs)
    argv = ["run", folder, "--pipeline", "groundspeed.corners", "--altitude", "40", "--csv", tmp_path / "out.csv"]
    rc, err = run_cli(argv, capsys)
    assert rc == 0, err
    assert f"{len(bombs)} corrupt frame(s) skipped" in err
    assert [int(r[0]) for r in csv_rows(tmp_path / "out.csv")] == [i for i in range(10) if i not in bombs]


def test_the_folder_and_the_gui_read_say_why_an_image_over_the_limit_is_skipped(tmp_path):
    from uavtune.io.sources import CorruptFrame, open_source

    src = open_source(image_folder(tmp_path / "imgs", 4, {2}))
    assert src.frame_size == (W, H) and len(src) == 4
    with pytest.raises(CorruptFrame, match=r"img2\.png: the image is 100000x100000 px"):
        src.read(2)
    assert np.array_equal(src.read(3).image, cv2.imread(str(tmp_path / "imgs" / "img3.png")))


def test_a_folder_of_images_all_over_the_limit_says_so_in_one_line(tmp_path, capsys):
    folder = image_folder(tmp_path / "imgs", 3, {0, 1, 2})
    rc, err = run_cli(["run", folder, "--pipeline", "groundspeed.corners", "--altitude", "40"], capsys)
    line = expect_one_line(rc, err, contains="none of the 3 images")
    assert "img0.png: the image is 100000x100000 px" in line and "UAVTUNE_MAX_PIXELS" in line


# -- links that lead nowhere, empty files -----------------------------------------------------------
def test_a_loop_of_links_a_dangling_link_and_an_empty_file_are_named_for_what_they_are(tmp_path, capsys):
    os.symlink("b.mp4", tmp_path / "a.mp4")
    os.symlink("a.mp4", tmp_path / "b.mp4")
    os.symlink("gone.mp4", tmp_path / "dangling.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    cases = {
        "a.mp4": "Too many levels of symbolic links",
        "dangling.mp4": "a link to gone.mp4, which does not exist",
        "empty.mp4": "the file is empty (0 bytes)",
    }
    for name, what in cases.items():
        rc, err = run_cli(["run", tmp_path / name, "--pipeline", "groundspeed.corners", "--altitude", "40"], capsys)
        line = expect_one_line(rc, err, contains=what)
        assert str(tmp_path / name) in line


# -- memory ---------------------------------------------------------------------------------------------
def test_the_workbench_frame_cache_keeps_few_8k_frames_and_many_small_ones():
    """24 cached 8K frames are 2.4 GB: the cache is bounded in bytes too (the last two frames stay,
    a re-run steps the previous frame and this one)."""
    from types import SimpleNamespace

    from uavtune.gui.runner import FrameCache

    for (h, w), kept in (((4320, 7680), 2), ((512, 640), 24)):
        calls: list[int] = []

        def read(i, h=h, w=w, calls=calls):
            calls.append(i)
            return SimpleNamespace(index=i, image=np.empty((h, w, 3), np.uint8))  # pages never touched

        cache = FrameCache(read)
        for i in range(40):
            cache(i)
        calls.clear()
        for i in range(39, 39 - kept - 1, -1):  # newest first: hits do not evict
            cache(i)
        assert calls == [39 - kept], (h, w, calls)  # only the frame before the last `kept` is read again


def test_mp4_cut_before_its_index_is_named_for_what_it_is(tmp_path, capsys):
    from uavtune.io.sources import mp4_without_index

    src = write_video(tmp_path / "whole.mp4", fourcc="mp4v")
    data = src.read_bytes()
    assert data[4:8] == b"ftyp" and b"moov" in data  # OpenCV writes the index at the end
    assert not mp4_without_index(str(src))
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    assert mp4_without_index(str(cut))
    assert not mp4_without_index(str(write_video(tmp_path / "v.avi")))  # not an MP4 at all
    rc, err = run_cli(["run", cut, "--pipeline", "groundspeed.corners", "--altitude", "40"], capsys)
    line = expect_one_line(rc, err, contains="without its index")
    assert "cut.mp4" in line
