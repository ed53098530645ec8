"""``uavtune batch`` on tiny generated flights with exact truth, one of them damaged on purpose."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import pytest

from tests.batch.conftest import SPEEDS
from uavtune.cli import main


def _summary(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as f:
        return {r["flight"]: r for r in csv.DictReader(f)}


def test_local_batch_summary_and_outputs_equal_run(flights, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["batch", str(flights), "--pipeline", "groundspeed.corners", "--out", str(out), "--quiet"])
    assert code == 2  # one flight failed
    rows = _summary(out)
    assert set(rows) == {*SPEEDS, "damaged"}
    assert rows["damaged"]["status"] == "failed" and "damaged/flight.mp4" in rows["damaged"]["reason"]
    for name, v in SPEEDS.items():
        r = rows[name]
        assert r["status"] == "ok" and int(r["decoded"]) == 16 and float(r["coverage"]) > 0.9
        assert abs(float(r["median"]) - v) < 0.05 * v  # the flights' true speed
        assert float(r["truth_error_median_pct"]) < 5.0
        # what `uavtune run` writes for the same flight, byte for byte
        ref = tmp_path / f"{name}.csv"
        d = flights / name
        args = ["run", str(d / "flight.mp4"), "--pipeline", "groundspeed.corners", "--camera", str(d / "camera.json")]
        assert main([*args, "--telemetry", str(d / "telemetry.csv"), "--csv", str(ref), "--quiet"]) == 0
        assert (out / name / "result.csv").read_bytes() == ref.read_bytes()
    page = (out / "report.html").read_text()
    assert page.count("<tr class=") == 4 and page.count("<svg") == 3 and "http" not in page.replace("http-equiv", "")


def test_resume_skips_complete_flights_and_redoes_changed_ones(flights, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["batch", str(flights), "--pipeline", "groundspeed.corners", "--out", str(out)]
    assert main(args) == 2
    stamps = {n: (out / n / "flight.json").stat().st_mtime_ns for n in SPEEDS}
    capsys.readouterr()
    assert main(args) == 2
    assert "0 ok, 1 failed, 3 skipped (up to date)" in capsys.readouterr().err
    assert {n: (out / n / "flight.json").stat().st_mtime_ns for n in SPEEDS} == stamps
    # an input that changed is run again, the others are not
    tel = flights / "fast" / "telemetry.csv"
    st = tel.stat()
    os.utime(tel, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert main(args) == 2
    assert "1 ok, 1 failed, 2 skipped" in capsys.readouterr().err
    assert (out / "fast" / "flight.json").stat().st_mtime_ns != stamps["fast"]
    assert (out / "calm" / "flight.json").stat().st_mtime_ns == stamps["calm"]
    # a flight whose output went missing is run again
    (out / "calm" / "result.csv").unlink()
    assert main(args) == 2
    assert (out / "calm" / "result.csv").is_file()


def test_two_workers_give_the_same_summary(flights, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    base = ["batch", str(flights), "--pipeline", "groundspeed.corners", "--quiet"]
    assert main([*base, "--out", str(one)]) == 2
    assert main([*base, "--out", str(two), "--jobs", "2"]) == 2
    a, b = _summary(one), _summary(two)
    for r in (*a.values(), *b.values()):
        r.pop("wall_s")
    assert list(a) == list(b) and a == b  # same rows, in the order of the inputs
    for name in SPEEDS:
        assert (one / name / "result.csv").read_bytes() == (two / name / "result.csv").read_bytes()


@pytest.mark.parametrize("jobs", [1, 2])
def test_frame_progress_counts_every_decoded_frame(flights, tmp_path, jobs):
    import io

    from uavtune.batch.engines import run_local
    from uavtune.batch.flights import find_flights
    from uavtune.batch.work import Job
    from uavtune.progress import Progress

    found = find_flights([str(flights)])
    ticks: list[int] = []
    docs = list(run_local(found, Job("groundspeed.corners", None), str(tmp_path), jobs, on_frames=ticks.append))
    decoded = sum(d["row"].get("decoded", 0) for d in docs)
    assert decoded == 16 * len(SPEEDS) and sum(ticks) == decoded  # the damaged flight decodes none
    stream = io.StringIO()
    bar = Progress(4, label="batch", enabled=True, stream=stream, unit="flights", frames_total=decoded)
    for n in ticks:
        bar.frames(n)
    bar.update(4)
    bar.close()
    assert f"4/4 flights [{'#' * 20}] {decoded}/{decoded} frames" in stream.getvalue().splitlines()[-1]


def test_a_flight_log_beside_the_video_gives_the_truth_columns_run_writes(tmp_path):
    import numpy as np

    from uavtune.io.flightlog import from_srt
    from uavtune.synth.nadir import FlightSpec, write_flight
    from uavtune.synth.srtlog import srt_text

    fps, seconds = 15.0, 2.0
    tl = np.arange(0.0, seconds + 1.0, 1 / 30)
    north, east = 6.0 * tl, 2.0 * tl
    txt = srt_text(tl, east, north, 30 + 0 * tl, decimals=7)
    (tmp_path / "log.SRT").write_text(txt)
    tab = from_srt(tmp_path / "log.SRT")
    tv = np.arange(-1 / fps, seconds + 1e-9, 1 / (4 * fps))
    pn, pe = tab.track.position(np.clip(tv, 0, None))
    h = np.interp(tv, tab.t, tab.columns["altitude_m"])
    track = tuple(zip(tv.tolist(), pe.tolist(), (-pn).tolist(), h.tolist(), [10.0] * len(tv), strict=True))
    d = tmp_path / "flights" / "srt"
    spec = FlightSpec(width=320, height=180, fps=fps, n_frames=int(seconds * fps), track=track, seed=3)
    write_flight(spec, d, extra={"flight.SRT": txt})
    out, ref = tmp_path / "out", tmp_path / "ref.csv"
    assert main(["batch", str(d.parent), "--pipeline", "groundspeed.corners", "--out", str(out), "--quiet"]) == 0
    run = ["run", str(d / "flight.mp4"), "--pipeline", "groundspeed.corners", "--camera", str(d / "camera.json")]
    assert main([*run, "--csv", str(ref), "--quiet"]) == 0
    text = ref.read_text()
    assert "truth_speed_mps" in text.splitlines()[0]  # the run found the log beside the video
    assert (out / "srt" / "result.csv").read_text() == text


def test_manifest_rows_and_bad_inputs(flights, tmp_path, capsys):
    man = tmp_path / "flights.csv"
    d = flights / "calm"
    shutil.copy(d / "flight.mp4", tmp_path / "clip.mp4")
    man.write_text(f"source,camera,altitude\nclip.mp4,{d / 'camera.json'},40\nsample:nadir,,\n")
    out = tmp_path / "out"
    assert main(["batch", str(man), "--out", str(out), "--pipeline", "groundspeed.corners", "--quiet"]) == 0
    rows = _summary(out)
    assert list(rows) == ["clip", "nadir"] and all(r["status"] == "ok" for r in rows.values())
    doc = json.loads((out / "nadir" / "flight.json").read_text())
    assert doc["series"]["truth"] and doc["row"]["truth_error_median_pct"] < 2.0  # the sample's truth
    bad = tmp_path / "bad.csv"
    bad.write_text("source,altitude\nclip.mp4,high\n")
    assert main(["batch", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv, line 2: altitude 'high' is not a number" in err and "Traceback" not in err
    assert main(["batch", str(tmp_path / "nothing"), "--out", str(tmp_path / "o3")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray", reason="Ray is in the 'ray' extra (pip install 'uavtune[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_ray_engine_gives_the_local_summary(flights, tmp_path, ray_cluster):
    local, remote = tmp_path / "local", tmp_path / "ray"
    base = ["batch", str(flights), "--pipeline", "groundspeed.corners", "--quiet"]
    assert main([*base, "--out", str(local)]) == 2
    assert main([*base, "--out", str(remote), "--engine", "ray"]) == 2
    a, b = _summary(local), _summary(remote)
    for r in (*a.values(), *b.values()):
        r.pop("wall_s")
    assert a == b
    assert ray_cluster.is_initialized()  # the batch used the running cluster and left it running


def test_batch_wide_settings_are_refused_once_before_any_flight(flights, tmp_path, capsys, monkeypatch):
    base = ["batch", str(flights / "calm"), "--pipeline", "groundspeed.corners", "--quiet"]
    for extra, expect in (
        (["--set", "foo=1"], "--set: unknown parameter 'foo'"),
        (["--set", "max_corners"], "expected key=value"),
        (["--set", "max_corners=5"], "max_corners = '5' is not valid"),
    ):
        out = tmp_path / f"out{len(extra[1])}"
        assert main([*base, "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expect in err and "Traceback" not in err, err
        assert not out.exists()  # refused before the output folder is made
    preset = tmp_path / "nan.json"
    preset.write_text('{"schema": 1, "pipeline": "groundspeed.corners", "params": {"quality_level": NaN}}')
    assert main([*base, "--out", str(tmp_path / "o"), "--preset", str(preset)]) == 2
    err = capsys.readouterr().err.strip()
    assert "quality_level = nan is not valid" in err and len(err.splitlines()) == 1
    # a preset saved in the user folder, given by its name: read (and refused for its value) as the file is
    monkeypatch.setenv("UAVTUNE_HOME", str(tmp_path / "home"))
    (tmp_path / "home" / "presets").mkdir(parents=True)
    shutil.copy(preset, tmp_path / "home" / "presets" / "nan.json")
    assert main([*base, "--out", str(tmp_path / "o"), "--preset", "nan"]) == 2
    err = capsys.readouterr().err.strip()
    assert "quality_level = nan is not valid" in err and len(err.splitlines()) == 1


def test_a_manifest_truth_that_is_missing_or_holds_none_fails_its_flight(flights, tmp_path, capsys):
    d = flights / "calm"
    shutil.copy(d / "flight.mp4", tmp_path / "clip.mp4")
    (tmp_path / "garbage.csv").write_text("no,frame,numbers\nx,y,z\n")
    for truth, expect in (("nope.csv", "file not found"), ("garbage.csv", "no rows with a frame number")):
        man = tmp_path / f"m_{truth}"
        man.write_text(f"source,truth,altitude\nclip.mp4,{truth},40\n")
        out = tmp_path / f"out_{truth}"
        assert main(["batch", str(man), "--out", str(out), "--pipeline", "groundspeed.corners", "--quiet"]) == 2
        row = _summary(out)["clip"]
        assert row["status"] == "failed" and expect in row["reason"] and truth in row["reason"], row


def _one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


def test_the_output_folder_is_a_folder_apart_from_the_inputs(flights, tmp_path, capsys):
    base = ["batch", "--pipeline", "groundspeed.corners", "--altitude", "40", "--quiet"]
    calm = flights / "calm"
    before = sorted(p.name for p in calm.iterdir())
    assert main([*base, str(calm), "--out", str(calm)]) == 2
    _one_line_error(capsys, f"--out {calm}: is the input folder", "apart from the inputs")
    assert sorted(p.name for p in calm.iterdir()) == before  # nothing written into it
    f = tmp_path / "file.txt"
    f.write_text("mine")
    assert main([*base, str(calm), "--out", str(f)]) == 2
    _one_line_error(capsys, f"--out {f}: is a file", "expected a folder")
    assert f.read_text() == "mine"
    assert main([*base, str(calm), "--out", "/proc/uavtune-x"]) == 2
    _one_line_error(capsys, "--out /proc/uavtune-x: cannot create the output folder (")
    assert main([*base, str(calm), "--out", ""]) == 2
    _one_line_error(capsys, "--out '': empty, expected a folder")
    man = tmp_path / "m" / "summary.csv"
    man.parent.mkdir()
    man.write_text(f"source,altitude\n{calm / 'flight.mp4'},40\n")
    assert main([*base, str(man), "--out", str(man.parent)]) == 2
    _one_line_error(capsys, "summary.csv would replace the manifest")
    assert man.read_text().startswith("source,altitude\n")


def test_a_manifest_row_matches_its_header_of_known_columns(flights, tmp_path, capsys):
    shutil.copy(flights / "calm" / "flight.mp4", tmp_path / "clip.mp4")
    base = ["batch", "--pipeline", "groundspeed.corners", "--quiet"]
    for name, text, needles in (
        ("ragged.csv", "source,altitude\nclip.mp4,40,extra\n", ["line 2", "3 cells", "header 2"]),
        ("short.csv", "source,altitude,camera\n\nclip.mp4,40\n", ["line 3", "2 cells", "header 3"]),
        ("unknown.csv", "source,altitud\nclip.mp4,40\n", ["line 1", "unknown column 'altitud'", "altitude, preset"]),
        ("twice.csv", "source,altitude,altitude\nclip.mp4,40,40\n", ["line 1", "'altitude' appears twice"]),
        ("nosample.csv", "source\nsample:\n", ["line 2", "expected sample:NAME"]),
    ):
        (tmp_path / name).write_text(text)
        out = tmp_path / f"out_{name}"
        assert main([*base, str(tmp_path / name), "--out", str(out)]) == 2
        _one_line_error(capsys, f"{tmp_path / name}, ", *needles)
        assert not out.exists()


def test_an_output_folder_inside_the_input_folder_is_skipped_by_the_search(flights, tmp_path):
    inp = tmp_path / "in"
    shutil.copytree(flights / "calm", inp / "calm")
    out = inp / "out"
    base = ["batch", str(inp), "--pipeline", "groundspeed.corners", "--quiet", "--out", str(out)]
    assert main(base) == 0
    assert list(_summary(out)) == ["calm"]
    assert main(base) == 0 and list(_summary(out)) == ["calm"]  # its own outputs are not flights
