"""Hostile or careless inputs and outputs beside the ones of test_faults.py: every refusal is one
line naming the file, key or value, exit 2, and nothing the user had is changed."""

from __future__ import annotations

import json
import shutil

import pytest

from tests.faults.test_faults import RUN, fault, run_cli
from uavtune.errors import UserError


# -- an output is never a file the run reads --------------------------------------------------------
@pytest.mark.parametrize(
    "how",
    [
        ["--set", "reference=ref.png"],
        ["--preset", "runway.json"],
    ],
)
def test_an_output_is_never_the_reference_a_set_or_a_preset_names(at, capsys, how):
    shutil.copyfile(at / "img.png", at / "ref.png")
    preset = {"schema": 1, "pipeline": "runway", "params": {"reference": "ref.png"}}
    (at / "runway.json").write_text(json.dumps(preset))
    argv = ["run", "img.png", "--pipeline", "runway", *how, "--csv", "ref.png", "--quiet"]
    fault(argv, at, capsys, contains="--csv ref.png: is the reference of this run")


def test_an_output_is_never_a_frame_or_the_sidecar_of_an_image_folder(at, capsys):
    frames = at / "frames"
    frames.mkdir()
    for i in range(3):
        shutil.copyfile(at / "img.png", frames / f"{i:04d}.png")
    (frames / "source.json").write_text('{"fps": 10}')
    base = ["run", "frames", "--pipeline", "groundspeed.corners", "--altitude", "40", "--quiet"]
    fault([*base, "--csv", "frames/0001.png"], at, capsys, contains="is the frame 0001.png of the source")
    fault([*base, "--rrd", "frames/source.json"], at, capsys, contains="is the source.json of the source")


def test_the_files_a_sample_brings_are_inputs_of_its_run():
    from uavtune.session import Inputs, build_session
    from uavtune.synth.samples import SAMPLES_DIR

    sess = build_session(Inputs(source="sample:nadir"))
    try:
        files = sess.input_files()
    finally:
        sess.source.close()
    assert files["camera"] == str(SAMPLES_DIR / "nadir" / "camera.json")
    assert files["telemetry"] == str(SAMPLES_DIR / "nadir" / "telemetry.csv")


def test_tune_refuses_an_out_on_the_study_it_is_about_to_make(at, capsys):
    argv = ["tune", "img.png", "--pipeline", "groundspeed.corners", "--altitude", "40", "--quiet"]
    fault([*argv, "--study", "sqlite:///best.json", "--out", "best.json"], at, capsys, contains="is the study")
    assert not (at / "best.json").exists()


@pytest.mark.parametrize("seed", ["-1", "4294967295", "99999999999"])
def test_tune_refuses_a_seed_the_sampler_cannot_take(at, capsys, seed):
    argv = ["tune", "img.png", "--pipeline", "groundspeed.corners", "--altitude", "40", "--quiet"]
    fault([*argv, "--seed", seed, "--jobs", "1"], at, capsys, contains=f"--seed {seed}: expected an integer in [0, ")


# -- text that is not text ---------------------------------------------------------------------------
@pytest.mark.parametrize("action", ["show", "validate"])
def test_a_preset_with_half_a_surrogate_pair_is_refused_not_a_crash(at, capsys, action):
    (at / "p.json").write_text('{"schema": 1, "pipeline": "groundspeed.corners", "params": {}, "note": "\\ud800"}')
    fault(["presets", action, "p.json"], at, capsys, contains="p.json: the escape \\ud800 is half of a UTF-16")


def test_a_full_surrogate_pair_is_a_character():
    from uavtune.io.presets import parse_preset

    doc = '{"schema": 1, "pipeline": "groundspeed.corners", "params": {}, "note": "\\ud83d\\ude00"}'
    assert parse_preset(doc).note == "\U0001f600"


@pytest.mark.parametrize("params,note,key", [({}, "\ud800", "note"), ({"reference": "\udcff.png"}, "", "reference")])
def test_saving_a_preset_with_half_a_surrogate_pair_is_a_user_error(tmp_path, params, note, key):
    from uavtune.io.presets import save_preset

    pipeline = "runway" if params else "groundspeed.corners"
    with pytest.raises(UserError, match=f"{key} holds half of a UTF-16 surrogate pair"):
        save_preset(tmp_path / "p.json", pipeline, params, note)
    assert list(tmp_path.iterdir()) == []


# -- cameras no lens has ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "cam,contains",
    [
        ({"fx": 1e-300, "fy": 1e-300, "cx": 80, "cy": 60}, "fx = 1e-300 px gives a horizontal field of view"),
        ({"fx": 1e308, "fy": 1e308, "cx": 80, "cy": 60}, "fx = 1e+308 px gives a horizontal field of view"),
        ({"fx": 100, "fy": 1e-3, "cx": 80, "cy": 60}, "fy = 0.001 px gives a vertical field of view"),
        ({"fx": 100, "fy": 900, "cx": 80, "cy": 60}, "fx = 100 and fy = 900 px differ by more than 4 times"),
        ({"fx": 100, "fy": 1e308, "cx": 80, "cy": 60}, "fx = 100 and fy = 1e+308 px differ"),
        ({"hfov_deg": 1e-7}, "hfov_deg = 1e-07 is not valid: expected a number in [0.1, 175]"),
        ({"hfov_deg": 179.9999}, "hfov_deg = 179.9999 is not valid"),
        ({"width": 1e300, "height": 7.5e299, "hfov_deg": 60}, "the image size 1e+300x7.5e+299 px is not a camera's"),
        ({"width": 1_600_000, "height": 1_200_000, "hfov_deg": 60}, "the image size 1600000x1200000 px is not"),
    ],
)
def test_a_focal_length_or_size_no_camera_has_is_refused(at, capsys, cam, contains):
    """Before, these ran to exit 0 with speeds of 1e300 m/s, of 0, or none at all."""
    (at / "cam.json").write_text(json.dumps({"width": 160, "height": 120, **cam}))
    fault(RUN + ["--camera", "cam.json"], at, capsys, contains=f"cam.json: {contains}")


@pytest.mark.parametrize("hfov", [0.1, 60, 175])
def test_the_bounds_of_the_field_of_view_are_cameras(tmp_path, hfov):
    from uavtune.io.camera import load_camera

    (tmp_path / "cam.json").write_text(json.dumps({"width": 4000, "height": 3000, "hfov_deg": hfov}))
    assert load_camera(tmp_path / "cam.json").hfov_deg == pytest.approx(hfov)


# -- a key twice, aliases --------------------------------------------------------------------------------
def test_a_key_twice_in_a_camera_or_runway_json_is_refused(at, capsys):
    (at / "cam.json").write_text('{"width": 160, "height": 120, "hfov_deg": 60, "hfov_deg": 90}')
    fault(RUN + ["--camera", "cam.json"], at, capsys, contains="cam.json: key 'hfov_deg' appears twice")
    (at / "rw.json").write_text('{"reference_size": [160, 120], "corners": [], "corners": [], "touchdown": [1, 1]}')
    shutil.copyfile(at / "img.png", at / "ref.png")
    argv = ["run", "img.png", "--pipeline", "runway", "--reference", "ref.png", "--runway", "rw.json"]
    fault(argv, at, capsys, contains="rw.json: key 'corners' appears twice")


def test_a_key_twice_in_a_camera_yaml_is_refused(at, capsys):
    (at / "cam.yaml").write_text("width: 160\nheight: 120\nhfov_deg: 60\nwidth: 320\n")
    line = fault(RUN + ["--camera", "cam.yaml"], at, capsys, contains="cam.yaml: not valid YAML at line 4 column 1")
    assert "key 'width' appears twice" in line


def test_a_yaml_alias_bomb_is_refused_in_constant_memory(at, capsys):
    """Nine levels of nine aliases: 9**8 values from 700 bytes. Before, the camera error's message
    spelt them all out (23 s, 3.6 GB); one level more exhausts the memory of most machines."""
    rows = ['&a ["x","x","x","x","x","x","x","x","x"]']
    rows += [f"&{b} [{','.join([f'*{a}'] * 9)}]" for a, b in zip("abcdefg", "bcdefgh")]
    (at / "cam.yaml").write_text(f"note: [{', '.join(rows)}]\nwidth: 160\nheight: 120\nhfov_deg: *h\n")
    line = fault(RUN + ["--camera", "cam.yaml"], at, capsys, contains="cam.yaml: not valid YAML at line 1")
    assert "alias *a (anchors and aliases are not accepted)" in line and len(line) < 200


# -- a value is named, not spelt out -------------------------------------------------------------------
@pytest.mark.parametrize("where", ["key", "value", "pipeline"])
def test_a_long_key_or_value_is_named_in_a_short_line(at, capsys, where):
    long = "a" * 100_000
    doc = {"schema": 1, "pipeline": "groundspeed.corners", "params": {"fit_model": "rigid"}}
    if where == "key":
        doc["params"] = {long: 1}
    elif where == "value":
        doc["params"] = {"fit_model": long}
    else:
        doc["pipeline"] = long
    (at / "p.json").write_text(json.dumps(doc))
    line = fault(["presets", "validate", "p.json"], at, capsys, contains="p.json: ")
    assert "'aaaaaaaaaaaaaaaaaaaa" in line and "...aaaaa" in line and len(line) < 400, line[:400]


# -- batch inputs and presets list ---------------------------------------------------------------------
def _image_folder(folder):
    import cv2
    import numpy as np

    folder.mkdir(parents=True)
    rng = np.random.default_rng(5)
    for i in range(2):
        cv2.imwrite(str(folder / f"{i:04d}.png"), (rng.random((48, 64, 3)) * 255).astype(np.uint8))
    (folder / "source.json").write_text('{"fps": 10}')


def test_a_link_back_to_a_folder_above_adds_no_flight(tmp_path):
    """Before, the search followed the links until the path was too long: one link made 40 copies
    of the flight and a flight name of hundreds of characters; with the second one beside it the
    search did not end in minutes."""
    from uavtune.batch.flights import find_flights

    _image_folder(tmp_path / "flights" / "a" / "frames")
    (tmp_path / "flights" / "a" / "up").symlink_to("..")
    (tmp_path / "flights" / "again").symlink_to("a")
    flights = find_flights([str(tmp_path / "flights")])
    assert [f.name for f in flights] == ["a__frames"]


@pytest.mark.parametrize("alt", ["nan", "-5", "0", "1e400", "inf"])
def test_a_manifest_altitude_no_flight_has_is_refused_by_line(at, capsys, alt):
    _image_folder(at / "frames")
    (at / "m.csv").write_text(f"source,altitude\nframes,{alt}\n")
    argv = ["batch", "m.csv", "--pipeline", "groundspeed.corners", "--out", "out", "--quiet"]
    line = fault(argv, at, capsys, contains=f"m.csv, line 2: altitude '{alt}' is not valid")
    assert "expected a height above ground in (0, 100000) m" in line
    assert not (at / "out").exists()


def test_a_failed_flight_is_said_under_quiet_too(at, capsys):
    (at / "m.csv").write_text("source\nmissing.mp4\n")
    argv = ["batch", "m.csv", "--pipeline", "groundspeed.corners", "--altitude", "40", "--out", "out", "--quiet"]
    rc, err = run_cli(argv, capsys)
    assert rc == 2 and err.strip() == "batch: flight missing: missing.mp4: no such file or folder", err


def test_presets_list_lists_the_folder_it_is_given(at, capsys):
    """Before, the folder was ignored and the user's and shipped presets listed instead."""
    from uavtune.cli import main

    (at / "mine").mkdir()
    (at / "mine" / "slow.json").write_text('{"schema": 1, "pipeline": "runway", "params": {}, "note": "n"}')
    assert main(["presets", "list", "mine"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and lines[0].split() == ["slow.json", "runway", "n"], lines
    fault(["presets", "list", "nowhere"], at, capsys, contains="nowhere: no such presets folder")
    fault(["presets", "list", ""], at, capsys, contains="presets list '': empty, expected a folder")
