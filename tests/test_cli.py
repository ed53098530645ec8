"""End to end: `uavtune run` on generated flights against truth.csv, and every bad input."""

import csv
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from uavtune.cli import main
from uavtune.synth.nadir import FlightSpec, write_flight


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight") / "f"
    spec = FlightSpec(
        width=480,
        height=270,
        fps=30.0,
        n_frames=24,
        altitude_m=30.0,
        speed_mps=6.0,
        course_deg=40.0,
        yaw_rate_dps=6.0,
        noise_sigma=1.0,
        dist=(-0.05, 0, 0, 0, 0),
        seed=5,
    )
    write_flight(spec, d)
    return d


@pytest.fixture(scope="module")
def frames_folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("frames") / "f"
    spec = FlightSpec(width=320, height=180, fps=10.0, n_frames=8, altitude_m=30.0, speed_mps=3.0, seed=6)
    write_flight(spec, d, video=False)
    return d


def read_csv(p):
    with open(p) as f:
        return list(csv.DictReader(f))


def run_cli(*args):
    return main(list(args))


@pytest.mark.parametrize(
    "pipeline,med_tol,max_tol", [("groundspeed.corners", 1.0, 4.0), ("groundspeed.edges", 5.0, 25.0)]
)
def test_run_matches_truth(flight, tmp_path, pipeline, med_tol, max_tol):
    out = tmp_path / "out.csv"
    rc = run_cli(
        "run",
        str(flight / "flight.mp4"),
        "--pipeline",
        pipeline,
        "--camera",
        str(flight / "camera.json"),
        "--telemetry",
        str(flight / "telemetry.csv"),
        "--csv",
        str(out),
        "--quiet",
    )
    assert rc == 0
    rows = read_csv(out)
    truth = read_csv(flight / "truth.csv")
    assert list(rows[0]) == ["frame", "t_s", "vx_mps", "vy_mps", "speed_mps", "heading_deg", "quality", "n_points"]
    assert len(rows) == len(truth) == 24
    assert rows[0]["vx_mps"] == ""  # no estimate on the first frame
    errs = []
    for r, t in zip(rows[1:], truth[1:]):
        if r["speed_mps"] == "":
            continue
        assert 0 <= int(r["quality"]) <= 255
        ts = float(t["speed_mps"])
        errs.append(abs(float(r["speed_mps"]) - ts) / ts * 100)
        # heading convention: atan2(vx, -vy)
        assert float(r["heading_deg"]) == pytest.approx(
            math.degrees(math.atan2(float(r["vx_mps"]), -float(r["vy_mps"]))), abs=1e-3
        )
    assert len(errs) >= 20
    assert np.median(errs) < med_tol and max(errs) < max_tol


def test_fixed_altitude_and_image_folder(frames_folder, tmp_path):
    out = tmp_path / "o.csv"
    rc = run_cli(
        "run",
        str(frames_folder / "frames"),
        "--pipeline",
        "groundspeed.corners",
        "--fps",
        "10",
        "--camera",
        str(frames_folder / "camera.json"),
        "--altitude",
        "30",
        "--csv",
        str(out),
        "--quiet",
    )
    assert rc == 0
    rows = read_csv(out)
    assert len(rows) == 8
    assert float(rows[1]["t_s"]) == pytest.approx(0.1)
    truth = read_csv(frames_folder / "truth.csv")
    assert float(rows[4]["speed_mps"]) == pytest.approx(float(truth[4]["speed_mps"]), rel=0.02)


def test_set_override_changes_result(flight, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    common = [
        str(flight / "flight.mp4"),
        "--pipeline",
        "groundspeed.corners",
        "--camera",
        str(flight / "camera.json"),
        "--altitude",
        "30",
        "--quiet",
    ]
    assert run_cli("run", *common, "--csv", str(a)) == 0
    assert run_cli("run", *common, "--csv", str(b), "--set", "max_corners=20", "--set", "min_inliers=5") == 0
    na = [int(r["n_points"]) for r in read_csv(a)[1:]]
    nb = [int(r["n_points"]) for r in read_csv(b)[1:]]
    assert max(nb) <= 20 < max(na)


def test_preset_by_name_from_the_user_folder(flight, tmp_path, monkeypatch):
    """``--preset NAME`` (as ``uavtune presets list`` shows it, with or without .json) is the saved
    preset of that name: its max_corners caps the tracked points as --set does."""
    home = tmp_path / "home"
    monkeypatch.setenv("UAVTUNE_HOME", str(home))
    (home / "presets").mkdir(parents=True)
    preset = {"schema": 1, "pipeline": "groundspeed.corners", "params": {"max_corners": 20, "min_inliers": 5}}
    (home / "presets" / "few-corners.json").write_text(json.dumps(preset))
    common = [str(flight / "flight.mp4"), "--camera", str(flight / "camera.json"), "--altitude", "30", "--quiet"]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run_cli("run", *common, "--pipeline", "groundspeed.corners", "--csv", str(a)) == 0
    assert run_cli("run", *common, "--preset", "few-corners", "--csv", str(b)) == 0
    na = [int(r["n_points"]) for r in read_csv(a)[1:]]
    nb = [int(r["n_points"]) for r in read_csv(b)[1:]]
    assert max(nb) <= 20 < max(na)


def test_params_and_presets_commands(capsys, tmp_path):
    assert run_cli("params", "groundspeed.corners") == 0
    out = capsys.readouterr().out
    assert "max_corners" in out and "quality_level" in out and "[10, 3000]" in out
    assert run_cli("presets", "list") == 0
    assert "photo-pairs.json" in capsys.readouterr().out
    assert run_cli("presets", "validate", "presets/photo-pairs.json") == 0
    capsys.readouterr()
    assert run_cli("presets", "show", "photo-pairs") == 0  # a preset's name without .json
    assert '"pipeline": "groundspeed.corners"' in capsys.readouterr().out


def bad(capsys, *args, expect):
    rc = run_cli(*args)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for e in [expect] if isinstance(expect, str) else expect:
        assert e in err, err
    return err


def test_bad_inputs(capsys, tmp_path, flight):
    gs = ["--pipeline", "groundspeed.corners", "--altitude", "30", "--quiet"]
    out = tmp_path / "x.csv"
    bad(capsys, "run", str(tmp_path / "nope.mp4"), *gs, expect="nope.mp4")
    empty = tmp_path / "empty"
    empty.mkdir()
    bad(capsys, "run", str(empty), *gs, "--fps", "10", expect="empty")
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "a.txt").write_text("hello")
    (junk / "b.csv").write_text("1,2")
    bad(capsys, "run", str(junk), *gs, "--fps", "10", expect="junk")
    bad(capsys, "run", str(flight / "truth.csv"), *gs, expect="truth.csv")
    bad(
        capsys,
        "run",
        str(flight / "flight.mp4"),
        "--pipeline",
        "groundspeed.nope",
        "--altitude",
        "3",
        expect=["groundspeed.nope", "groundspeed.corners"],
    )
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"width": 480, "height": 270, "fx": 300, "cx": 240, "cy": 135}))
    bad(capsys, "run", str(flight / "flight.mp4"), *gs, "--camera", str(cam), expect=["cam.json", "fy"])
    tel = tmp_path / "tel.csv"
    tel.write_text("t_s,altitude_m\n0,30\n0.2,30\n")
    bad(
        capsys,
        "run",
        str(flight / "flight.mp4"),
        "--pipeline",
        "groundspeed.corners",
        "--telemetry",
        str(tel),
        "--csv",
        str(out),
        expect="tel.csv",
    )
    preset = tmp_path / "p.json"
    preset.write_text(json.dumps({"schema": 1, "pipeline": "groundspeed.corners", "params": {"maxCorners": 10}}))
    bad(capsys, "run", str(flight / "flight.mp4"), *gs, "--preset", str(preset), expect=["p.json", "maxCorners"])
    bad(capsys, "run", str(flight / "flight.mp4"), *gs, "--set", "max_corners=99999", expect=["max_corners", "3000"])
    bad(capsys, "run", str(flight / "flight.mp4"), "--pipeline", "groundspeed.corners", expect="--altitude")
    bad(
        capsys,
        "run",
        str(flight / "flight.mp4"),
        *gs,
        "--csv",
        str(tmp_path / "no" / "such" / "o.csv"),
        expect="does not exist",
    )
    assert not out.exists()  # nothing written half-way


def test_folder_without_fps(capsys, frames_folder):
    bad(
        capsys,
        "run",
        str(frames_folder / "frames"),
        "--pipeline",
        "groundspeed.corners",
        "--altitude",
        "30",
        expect=["--fps", "frames"],
    )


def test_corrupt_frame_in_the_middle_is_skipped(tmp_path, frames_folder, capsys):
    d = tmp_path / "frames"
    d.mkdir()
    files = sorted((frames_folder / "frames").iterdir())
    for i, f in enumerate(files):
        (d / f.name).write_bytes(f.read_bytes() if i != 4 else b"\x89PNG\r\n\x1a\n garbage")
    out = tmp_path / "o.csv"
    rc = run_cli(
        "run", str(d), "--pipeline", "groundspeed.corners", "--fps", "10", "--altitude", "30", "--csv", str(out)
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert "1 corrupt frame(s) skipped" in err
    rows = read_csv(out)
    assert [int(r["frame"]) for r in rows] == [0, 1, 2, 3, 5, 6, 7]


def test_console_script_exit_code_and_pipe_is_quiet(flight, tmp_path):
    exe = Path(sys.executable).parent / "uavtune"
    if not exe.exists():
        pytest.skip("console script not installed in this environment")
    p = subprocess.run(
        [
            str(exe),
            "run",
            str(flight / "flight.mp4"),
            "--pipeline",
            "groundspeed.corners",
            "--altitude",
            "30",
            "--csv",
            str(tmp_path / "o.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0
    assert "[" not in p.stderr and "fps" not in p.stderr  # no progress bar into a pipe
    p = subprocess.run(
        [str(exe), "run", "missing.mp4", "--pipeline", "groundspeed.corners", "--altitude", "3"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    # a truncated MP4 (its index cut off): uavtune's error last, OpenCV's own warnings gone (its
    # "[ WARN:...] ... can't be used to capture by name" said the same in its words); FFmpeg's own
    # word on the file ("moov atom not found") may stay above it
    cut = tmp_path / "cut.mp4"
    cut.write_bytes((flight / "flight.mp4").read_bytes()[:4000])
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_LOG_LEVEL"}
    p = subprocess.run(
        [str(exe), "run", str(cut), "--pipeline", "groundspeed.corners", "--altitude", "3"],
        capture_output=True,
        text=True,
        env=env,
    )
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and lines[-1].startswith("uavtune: error: ") and "cut.mp4" in lines[-1]
    assert not [ln for ln in lines if "WARN" in ln], p.stderr


def test_outputs_never_land_on_inputs_devices_or_each_other(flight, tmp_path, capsys):
    """An output that is the source, the telemetry or the other output, a FIFO or a device is
    refused in one line before anything is written; a symbolic link is written through."""
    import hashlib
    import os

    src = tmp_path / "clip.mp4"
    src.write_bytes((flight / "flight.mp4").read_bytes())
    tel = flight / "telemetry.csv"
    digest = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (src, tel)}
    base = ["run", str(src), "--pipeline", "groundspeed.corners", "--telemetry", str(tel), "--quiet"]
    link_to_src = tmp_path / "alias.csv"
    link_to_src.symlink_to(src)
    for args, needle in (
        (["--csv", str(src)], "is the source of this run"),
        (["--csv", str(link_to_src)], "is the source of this run"),
        (["--rrd", str(tel)], "is the telemetry of this run"),
        (["--csv", str(tmp_path / "x.out"), "--rrd", str(tmp_path / "x.out")], "is the output of --csv"),
        (["--csv", "/dev/null"], "is a device"),
    ):
        assert main([*base, *args]) == 2, args
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert main([*base, "--csv", str(fifo)]) == 2 and "is a FIFO" in capsys.readouterr().err
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (src, tel)} == digest
    assert not (tmp_path / "x.out").exists()
    real, link = tmp_path / "real.csv", tmp_path / "link.csv"
    link.symlink_to(real)
    assert main([*base, "--csv", str(link)]) == 0
    assert link.is_symlink() and real.read_text().startswith("frame,t_s,")


def test_bench_minutes_is_only_for_the_soak(capsys):
    from uavtune.cli import main

    assert main(["bench", "gui", "--minutes", "1"]) == 2
    err = capsys.readouterr().err
    assert "--minutes is for `uavtune bench soak`, not gui" in err and len(err.strip().splitlines()) == 1
    assert main(["bench", "soak", "--minutes", "0"]) == 2  # 0 is passed on (and refused), not dropped
    err = capsys.readouterr().err
    assert "--minutes and --window-minutes must be > 0" in err and len(err.strip().splitlines()) == 1


def test_a_cut_video_says_how_many_declared_frames_it_could_not_decode(tmp_path, capsys):
    rng = np.random.default_rng(3)
    base = (rng.random((120, 160)) * 255).astype(np.uint8)
    path = tmp_path / "clip.avi"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (160, 120))
    for i in range(30):
        wr.write(cv2.cvtColor(np.roll(base, 2 * i, axis=1), cv2.COLOR_GRAY2BGR))
    wr.release()
    args = ["--pipeline", "groundspeed.corners", "--altitude", "30", "--quiet"]
    assert run_cli("run", str(path), *args, "--csv", str(tmp_path / "full.csv")) == 0
    assert "container declares" not in capsys.readouterr().err  # a whole file: nothing to say
    cut = tmp_path / "cut.avi"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert run_cli("run", str(cut), *args, "--csv", str(tmp_path / "cut.csv")) == 0
    err = capsys.readouterr().err.strip().splitlines()
    n = len(read_csv(tmp_path / "cut.csv"))
    assert 5 < n < 30
    warning = [e for e in err if "container declares" in e]
    assert warning == [
        f"uavtune: warning: {cut}: the video ends after {n} frames but its container declares 30: "
        f"the last {30 - n} could not be decoded (a cut or damaged file?)"
    ], err


def test_empty_output_names_and_an_empty_sample_name_are_refused(capsys, tmp_path, flight):
    gs = ["--pipeline", "groundspeed.corners", "--altitude", "30", "--quiet"]
    for flag in ("--csv", "--rrd"):
        bad(capsys, "run", str(flight / "flight.mp4"), *gs, flag, "", expect=[f"{flag} ''", "empty", "file"])
    out = tmp_path / "o.csv"
    bad(capsys, "run", "sample:", "--csv", str(out), expect=["'sample:'", "expected sample:NAME", "sample:nadir"])
    assert not out.exists()


def test_a_camera_of_another_aspect_ratio_is_named_by_its_file(capsys, tmp_path, flight):
    cam = tmp_path / "wide.json"
    cam.write_text(json.dumps({"width": 800, "height": 600, "fx": 700, "fy": 700, "cx": 399.5, "cy": 299.5}))
    gs = ["--pipeline", "groundspeed.corners", "--altitude", "30", "--quiet"]
    err = bad(capsys, "run", str(flight / "flight.mp4"), *gs, "--camera", str(cam), expect=["800x600", "480x270"])
    assert err.startswith(f"uavtune: error: {cam}: "), err


def test_telemetry_out_of_range_or_ragged_is_refused_by_file_line_and_column(capsys, tmp_path, flight):
    base = ["run", str(flight / "flight.mp4"), "--pipeline", "groundspeed.corners", "--quiet"]
    out = tmp_path / "o.csv"
    for name, text, expect in (
        ("huge.csv", "t_s,altitude_m\n0,1e308\n1,30\n", ["line 2", "altitude_m", "(0, 100000) m"]),
        ("roll.csv", "t_s,altitude_m,roll_deg\n0,30,0\n1,30,95\n", ["line 3", "roll_deg", "-90..90 deg"]),
        ("yaw.csv", "t_s,altitude_m,yaw_deg\n0,30,1e30\n1,30,0\n", ["line 2", "yaw_deg", "1000000 deg"]),
        ("ragged.csv", "t_s,altitude_m\n0,30,5\n1,30\n", ["line 2", "3 cells", "header 2"]),
    ):
        tel = tmp_path / name
        tel.write_text(text)
        bad(capsys, *base, "--telemetry", str(tel), "--csv", str(out), expect=[f"{tel}: ", *expect])
    assert not out.exists()


def test_samples_out_must_be_a_folder_that_can_be_made(capsys, tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("mine")
    bad(capsys, "samples", "--regenerate", "--out", "/dev/null", expect=["--out /dev/null", "is a device", "folder"])
    bad(capsys, "samples", "--regenerate", "--out", str(f), expect=[str(f), "is a file", "folder to write the samples"])
    bad(capsys, "samples", "--regenerate", "--out", "/proc/uavtune-x", expect="cannot create the output folder")
    assert f.read_text() == "mine"


@pytest.mark.parametrize(
    "item, expected",
    [
        ("bogus=1", "unknown parameter 'bogus'"),
        ("verify_hold=2", "verify_hold = '2' is not valid"),
        ("verify", "key=value"),
        ("tile_scale=-1", "tile_scale = '-1' is not valid"),
    ],
)
def test_the_tracked_detector_benchmark_refuses_a_bad_set_before_it_reads_any_clip(capsys, item, expected):
    """--set over the app's settings is checked as uavtune run's is: one line, exit 2, before the
    data folder is looked at (so with or without the public clips)."""
    from uavtune.benchmarks import detector_tracks

    assert detector_tracks.main(["--set", item, "--split", "val"]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and "\n" not in err


def test_the_tracked_detector_benchmark_refuses_a_mosaic_out_of_range(capsys):
    from uavtune.benchmarks import detector_tracks

    assert detector_tracks.main(["--mosaic", "0", "--split", "val"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--mosaic 0" in err and "\n" not in err
    assert detector_tracks.main(["--far", "9", "--split", "val"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--far 9" in err and "\n" not in err
    assert detector_tracks.main(["--far", "2", "--mosaic", "2", "--split", "val"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--mosaic and --far" in err and "\n" not in err


def test_the_settings_pick_takes_the_fewest_false_uavs_then_the_soonest_and_names_the_statistic():
    from uavtune.benchmarks.detector_tracks import _verify_points, pick

    def row(mh, vf, st, recall, precision, worst):
        return {
            "confidence": 0.3, "min_hits": mh, "confirm_window": 0, "track_confidence": 0.0, "verify": vf,
            "verify_stat": st, "centre": {"recall": recall, "precision": precision},
            "false_per_frame": {"bird": 0.0, "airplane": worst, "helicopter": None},
        }  # fmt: skip

    rows = [
        row(2, 0.7, "mean", 0.96, 0.99, 0.021),
        row(2, 0.9, "mean", 0.85, 1.00, 0.000),  # fewest false, but under the recall floor
        row(5, 0.8, "median", 0.93, 0.99, 0.000),  # fewest false of those above the floor
        row(2, 0.8, "median", 0.94, 0.99, 0.005),  # within the tie of it and reporting sooner
        row(2, 0.75, "mean", 0.93, 0.99, 0.014),  # more than the tie above the fewest
    ]
    assert pick(rows) == {k: rows[3][k] for k in rows[3] if k not in ("centre", "false_per_frame")}
    assert pick(rows[:2]) == {k: rows[0][k] for k in rows[0] if k not in ("centre", "false_per_frame")}
    assert pick([rows[1]]) is None
    points = _verify_points(True)
    assert points[0] == (0.0, "mean") and (0.8, "median") in points and (0.8, "mean") in points
    assert len(points) == len(set(points)) and _verify_points(False) == [(0.0, "mean")]


def test_a_replay_of_a_clip_showing_several_lets_in_max_uavs_for_each():
    """Eight steady, well-apart boxes; max_uavs 2: a clip as filmed reports 2 of them, one showing
    four clips (a mosaic or a far view) 8, as the four clips alone would together."""
    from uavtune.benchmarks.detector_tracks import Clip, replay
    from uavtune.pipelines.neighbours import Detections

    boxes = np.array([[20.0 + 70 * i, 40.0, 36.0 + 70 * i, 52.0] for i in range(8)])
    dets = [Detections(boxes.copy(), np.full(8, 0.9), np.zeros(8, int)) for _ in range(4)]
    params = {"max_uavs": 2, "min_hits": 2}
    for views, want in ((1, 2), (4, 8)):
        clip = Clip("c", "bird", [np.zeros((0, 4))] * 4, dets, (240, 640), [boxes] * 4, views=views)
        assert [len(b) for b in replay(clip, params)][1:] == [want] * 3


def test_mosaic_groups_hold_one_class_each_and_fill_the_last():
    from uavtune.benchmarks.detector_tracks import mosaic_groups
    from uavtune.train import splits

    names = [f"V_DRONE_{i:03d}" for i in range(1, 11)] + ["V_BIRD_001", "V_BIRD_002"]
    groups = mosaic_groups(names, 2)
    assert groups[:3] == [names[0:4], names[4:8], names[8:10] + names[0:2]]
    assert groups[3] == ["V_BIRD_001", "V_BIRD_002", "V_BIRD_001", "V_BIRD_002"]
    assert all(len({splits.video_class(n) for n in g}) == 1 for g in groups)


def test_a_mosaic_keeps_each_label_on_its_clip_and_the_tiles_find_the_drones(public_data):
    """Four copies of a test-split drone clip side by side (1280x1024): each label moves with its
    copy, and the shipped detector in 640x512 tiles finds the drone in every copy."""
    import numpy as np

    from uavtune.benchmarks.detector_tracks import load_mosaic
    from uavtune.io.labels import read_drone_labels
    from uavtune.pipelines.neighbours.detector import Detector
    from uavtune.pipelines.neighbours.matching import centre_hits
    from uavtune.resources import default_model

    clip = "V_DRONE_012"
    public_data(f"drones/svanstrom/videos/{clip}.mp4")  # skips, naming it, without the public data
    lab = read_drone_labels(public_data(f"drones/svanstrom/labels/{clip}.csv"))
    m = load_mosaic([clip] * 4, Detector(default_model(), threads=2), None, 40, None, 2.0, 0.3)
    assert m.shape == (1024, 1280) and len(m.truth) == 40 and m.views == 4
    found = labelled = 0
    offsets = ([0, 0, 0, 0], [640, 0, 640, 0], [0, 512, 0, 512], [640, 512, 640, 512])
    for i in range(40):
        b = lab.get(i + 1)  # label i + 1 = decoded frame i
        want = np.asarray([np.add(b, off) - 0.5 for off in offsets]) if b is not None else np.zeros((0, 4))
        assert np.allclose(m.truth[i], want.reshape(-1, 4))
        d = m.dets[i]
        labelled += len(want)
        found += int(centre_hits(d.boxes, m.truth[i]).any(0).sum()) if len(d) and len(want) else 0
    assert labelled >= 80
    assert found >= 0.9 * labelled, (found, labelled)


def test_far_clips_hold_their_labels_shrunk_and_the_detector_finds_most_drones(public_data):
    """A test-split drone clip four times at half size in one 640x512 frame (the benchmark's
    ``--far 2``): each label is the clip's label halved and moved to its copy, and the shipped
    detector finds most of the shrunk drones."""
    import numpy as np

    from uavtune.benchmarks.detector_tracks import load_far
    from uavtune.io.labels import read_drone_labels
    from uavtune.pipelines.neighbours.detector import Detector
    from uavtune.pipelines.neighbours.matching import centre_hits
    from uavtune.resources import default_model

    clip = "V_DRONE_012"
    public_data(f"drones/svanstrom/videos/{clip}.mp4")  # skips, naming it, without the public data
    lab = read_drone_labels(public_data(f"drones/svanstrom/labels/{clip}.csv"))
    f = load_far([clip] * 4, Detector(default_model(), threads=2), None, 40)
    assert f.shape == (512, 640) and len(f.truth) == 40 and f.views == 4
    found = labelled = 0
    for i in range(40):
        b = lab.get(i + 1)
        offsets = ([0, 0, 0, 0], [320, 0, 320, 0], [0, 256, 0, 256], [320, 256, 320, 256])
        want = np.asarray([np.add(np.multiply(b, 0.5), off) - 0.5 for off in offsets]) if b is not None else []
        assert np.allclose(f.truth[i], np.reshape(want, (-1, 4)))
        d = f.dets[i]
        labelled += len(want)
        found += int(centre_hits(d.boxes, f.truth[i]).any(0).sum()) if len(d) and len(want) else 0
    assert labelled >= 80
    assert found >= 0.7 * labelled, (found, labelled)


def test_the_tracked_detector_replay_grows_max_uavs_by_the_views_within_its_range():
    """A mosaic of k clips may hold k times max_uavs UAVs a frame, up to the parameter's declared
    maximum (a larger --set max_uavs is not refused by the replay)."""
    from uavtune.benchmarks import detector_tracks
    from uavtune.pipelines.neighbours import Neighbours
    from uavtune.pipelines.neighbours.detector import Detections

    top = int(Neighbours.param_set().by_name["max_uavs"].max)
    n = top + 10  # more well-separated, confident boxes per frame than any setting lets in
    x = np.arange(n, dtype=float)[:, None] * 20.0
    boxes = np.hstack([x, np.full((n, 1), 10.0), x + 8.0, np.full((n, 1), 18.0)])
    dets = [Detections(boxes=boxes.copy(), scores=np.full(n, 0.9), classes=np.zeros(n, np.int64)) for _ in range(4)]
    params = {"max_uavs": 20, "min_hits": 2, "gate_px": 5}
    one = detector_tracks.Clip("a", "drone", [np.zeros((0, 4))] * 4, dets, (64, 2048))
    four = detector_tracks.Clip("a", "drone", [np.zeros((0, 4))] * 4, dets, (64, 2048), views=4)
    assert [len(b) for b in detector_tracks.replay(one, params)][1:] == [20, 20, 20]
    assert [len(b) for b in detector_tracks.replay(four, params)][1:] == [top, top, top]


def test_the_summary_of_a_neighbours_run_counts_the_frames_with_a_uav_in_view(tmp_path, capsys):
    """The summary line speaks of UAVs for the neighbours pipeline, and its count is the number of
    frames the CSV (one row per reported UAV) holds."""
    out = tmp_path / "n.csv"
    assert run_cli("run", "sample:formation", "--csv", str(out)) == 0
    line = [x for x in capsys.readouterr().err.splitlines() if "frames processed" in x][-1]
    m = re.search(r"(\d+) frames processed, (\d+) with a UAV in view", line)
    assert m, line
    frames = {r["frame"] for r in read_csv(out)}
    assert int(m.group(2)) == len(frames) > 0 and int(m.group(1)) >= len(frames)
