"""Hostile or careless inputs and outputs beside the ones of test_faults.py: every refusal is one
line naming the file, key or value, exit 2, and nothing the user had is changed."""

from __future__ import annotations

import json
import shutil

import pytest

from tests.faults.test_faults import fault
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
