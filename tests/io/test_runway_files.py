"""The runway pipeline's files and command line: the reference and runway loaders, the CSV row,
single-image runs, and every bad input as a one-line error (exit 2)."""

import csv
import json

import cv2
import numpy as np
import pytest

from uavtune.cli import main
from uavtune.errors import UserError
from uavtune.families.runway import RUNWAY_COLUMNS, runway_rows
from uavtune.io.runway import load_reference, load_runway
from uavtune.pipelines.runway.homography import corner_error

W, H = 480, 320


def texture(seed=1):
    rng = np.random.default_rng(seed)
    acc = np.zeros((H, W), np.float32)
    for o in (4, 8, 16, 32):
        g = rng.random((H // o + 2, W // o + 2)).astype(np.float32)
        acc += cv2.resize(g, (W, H), interpolation=cv2.INTER_CUBIC) * o
    return cv2.cvtColor(cv2.normalize(acc, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8), cv2.COLOR_GRAY2BGR)


HT = np.array([[0.97, 0.05, 12.0], [-0.04, 1.02, -7.0], [5e-5, -3e-5, 1.0]])
RUNWAY = {
    "name": "test",
    "reference_size": [W, H],
    "corners": [[200, 300], [280, 300], [250, 120], [230, 120]],
    "touchdown": [240, 200],
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rw")
    ref = texture()
    frame = cv2.warpPerspective(ref, HT, (W, H), borderMode=cv2.BORDER_REFLECT)
    cv2.imwrite(str(d / "ref.png"), ref)
    cv2.imwrite(str(d / "frame.png"), frame)
    cv2.imwrite(str(d / "blank.png"), np.full((H, W, 3), 120, np.uint8))
    cv2.imwrite(str(d / "small.png"), cv2.resize(ref, (W // 2, H // 2)))
    (d / "runway.json").write_text(json.dumps(RUNWAY))
    return d


def write_json(path, obj):
    path.write_text(json.dumps(obj) if not isinstance(obj, str) else obj)
    return str(path)


def read_rows(p):
    with open(p) as f:
        return list(csv.DictReader(f))


def run(*args):
    return main(["run", *map(str, args), "--quiet"])


def one_line_error(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("uavtune: error:"), err
    for w in words:
        assert w in err, err
    return err


# -- loaders ------------------------------------------------------------------------------------
def test_runway_json_loads(files):
    rw = load_runway(str(files / "runway.json"))
    assert rw.reference_size == (W, H) and rw.corners.shape == (4, 2)
    assert np.allclose(rw.touchdown, [240, 200])
    assert np.allclose(rw.centre_line, [[240, 120], [240, 300]])  # default: far end, threshold
    assert np.allclose(rw.threshold_line, [[200, 300], [280, 300]])


@pytest.mark.parametrize(
    "change,words",
    [
        ({"corners": [[200, 300], [280, 300], [250, 120]]}, ["3 corner(s), expected 4"]),
        ({"corners": [[200, 300], [250, 120], [280, 300], [230, 120]]}, ["self-intersecting"]),
        ({"corners": [[200, 300], [280, 300], [250, 120], "x"]}, ["corners[3]"]),
        ({"touchdown": [1]}, ["touchdown"]),
        # a typo far outside the reference (1e308 overflowed the outline test before)
        ({"corners": [[1e308, 300], [280, 300], [250, 120], [230, 120]]}, ["corners[0]", "far outside the 480x320"]),
        ({"corners": [[True, 300], [280, 300], [250, 120], [230, 120]]}, ["corners[0] must be an [x, y] pixel pair"]),
        ({"corners": [[2000, 2000], [2100, 2000], [2100, 2100], [2000, 2100]]}, ["no corner of the runway lies in"]),
        ({"touchdown": [470, 20]}, ["touchdown [470, 20] lies", "off the runway outline"]),
        ({"runway_length_m": -5}, ["runway_length_m must be a length in metres > 0"]),
        ({"runway_width_m": "wide"}, ["runway_width_m must be a length"]),
        ({"name": 123}, ["name must be text"]),
        ({"reference_size": [480]}, ["reference_size"]),
        ({"bogus": 1}, ["unknown key 'bogus'"]),
    ],
)
def test_runway_json_problems(tmp_path, change, words):
    p = write_json(tmp_path / "rw.json", {**RUNWAY, **change})
    with pytest.raises(UserError) as e:
        load_runway(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(p)
    for w in words:
        assert w in msg


def test_runway_json_missing_key_and_bad_json(tmp_path):
    p = write_json(tmp_path / "a.json", {k: v for k, v in RUNWAY.items() if k != "touchdown"})
    with pytest.raises(UserError, match="missing key 'touchdown'"):
        load_runway(p)
    p = write_json(tmp_path / "b.json", "{not json")
    with pytest.raises(UserError, match="not valid JSON at line 1"):
        load_runway(p)
    with pytest.raises(UserError, match="not found"):
        load_runway(str(tmp_path / "none.json"))


def test_reference_loader(tmp_path, files):
    img = load_reference(str(files / "ref.png"))
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(UserError, match="cannot be decoded"):
        load_reference(str(tmp_path / "bad.png"))


# -- the command line -----------------------------------------------------------------------------
def test_single_image_with_reference_gives_one_row(files, tmp_path):
    out = tmp_path / "o.csv"
    assert run(files / "frame.png", "--pipeline", "runway", "--reference", files / "ref.png", "--csv", out) == 0
    rows = read_rows(out)
    assert list(rows[0]) == RUNWAY_COLUMNS and len(rows) == 1
    r = rows[0]
    assert r["ok"] == "1" and int(r["n_inliers"]) >= 15 and int(r["n_matches"]) >= int(r["n_inliers"])
    Hm = np.array([float(r[f"h{i}{j}"]) for i in range(3) for j in range(3)]).reshape(3, 3)
    c = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], float)
    assert corner_error(Hm, HT, c) < 0.5
    assert float(r["mse"]) < 100


def test_with_runway_json_and_options(files, tmp_path):
    out = tmp_path / "o.csv"
    assert (
        run(
            files / "frame.png",
            "--pipeline",
            "runway",
            "--reference",
            files / "ref.png",
            "--runway",
            files / "runway.json",
            "--set",
            "matcher=orb",
            "--set",
            "estimator=magsac",
            "--csv",
            out,
        )
        == 0
    )
    assert read_rows(out)[0]["ok"] == "1"


def test_too_few_matches_is_a_clean_no_estimate_row(files, tmp_path):
    out = tmp_path / "o.csv"
    assert run(files / "blank.png", "--pipeline", "runway", "--reference", files / "ref.png", "--csv", out) == 0
    [r] = read_rows(out)
    assert r["ok"] == "0" and r["h00"] == "" and r["h22"] == "" and r["mse"] == ""
    assert int(r["n_inliers"]) < 15


def test_bad_inputs_exit_2_with_one_line(files, tmp_path, capsys):
    ref, frame = files / "ref.png", files / "frame.png"
    assert run(frame, "--pipeline", "runway", "--reference", tmp_path / "missing.png") == 2
    one_line_error(capsys, "missing.png", "not found")
    assert (
        run(frame, "--pipeline", "runway", "--reference", files / "small.png", "--runway", files / "runway.json") == 2
    )
    one_line_error(capsys, "reference_size is 480x320 px but the reference image is 240x160 px")
    assert run(frame, "--pipeline", "runway", "--runway", files / "runway.json") == 2
    one_line_error(capsys, "--runway needs --reference")
    few = write_json(tmp_path / "few.json", {**RUNWAY, "corners": RUNWAY["corners"][:3]})
    assert run(frame, "--pipeline", "runway", "--reference", ref, "--runway", few) == 2
    one_line_error(capsys, "few.json", "expected 4")
    cross = write_json(tmp_path / "cross.json", {**RUNWAY, "corners": [[200, 300], [250, 120], [280, 300], [230, 120]]})
    assert run(frame, "--pipeline", "runway", "--reference", ref, "--runway", cross) == 2
    one_line_error(capsys, "cross.json", "self-intersecting")
    assert run(frame, "--pipeline", "runway", "--reference", ref, "--set", "matcher=foo") == 2
    one_line_error(capsys, "matcher", "ncc")
    # the key-frame and re-acquisition parameters are checked like every other
    assert run(frame, "--pipeline", "runway", "--reference", ref, "--set", "key_scale=9") == 2
    one_line_error(capsys, "key_scale", "[1.05, 4]")
    assert run(frame, "--pipeline", "runway", "--reference", ref, "--set", "predict=fast") == 2
    one_line_error(capsys, "predict", "constant-velocity")
    assert run(frame, "--pipeline", "runway", "--reference", ref, "--set", "reacquire_frames=0") == 2
    one_line_error(capsys, "reacquire_frames")
    (tmp_path / "ref.txt").write_text("x")
    assert run(frame, "--pipeline", "runway", "--reference", tmp_path / "ref.txt") == 2
    one_line_error(capsys, "reference")


def test_csv_row_of_a_result():
    from uavtune.pipelines.runway import RunwayResult

    r = RunwayResult(frame=3, t_s=0.1, H=np.diag([1.0, 2.0, 1.0]), n_matches=40, n_inliers=30, mse=12.5, ok=True)
    [row] = runway_rows(r)
    assert row == ["3", "0.1", "1", "0", "0", "0", "2", "0", "0", "0", "1", "40", "30", "12.5", "1"]
    [row] = runway_rows(RunwayResult(frame=4, t_s=0.2, n_matches=2))
    assert row[2:11] == [""] * 9 and row[-1] == "0" and row[-2] == ""
