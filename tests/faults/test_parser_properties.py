"""Property-based: the parsers of user files either return a value or raise the one-line UserError
(ParamError for a parameter), whatever text they are given; never another exception."""

from __future__ import annotations

import json
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uavtune.errors import UserError
from uavtune.io.limits import MAX_DEPTH, check_depth, image_header_size, parse_json
from uavtune.pipelines.params import ParamError

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=30,
)


def _depth(v) -> int:
    if isinstance(v, list):
        return 1 + max((_depth(x) for x in v), default=0)
    if isinstance(v, dict):
        return 1 + max((_depth(x) for x in v.values()), default=0)
    return 0


def _one_line(e: Exception) -> None:
    assert str(e) and "\n" not in str(e).strip()


@SETTINGS
@given(json_values)
def test_parse_json_round_trips_what_it_accepts(value):
    text = json.dumps(value)
    assert parse_json(text, "f.json") == value


@SETTINGS
@given(st.integers(min_value=1, max_value=400), st.sampled_from(["[", '{"a":']))
def test_nesting_over_the_limit_is_a_user_error_under_it_parses(depth, opener):
    closer = "]" if opener == "[" else "}"
    text = opener * depth + "1" + closer * depth
    if depth > MAX_DEPTH:
        with pytest.raises(UserError, match="nested more than"):
            parse_json(text, "f.json")
    else:
        assert _depth(parse_json(text, "f.json")) == depth


@SETTINGS
@given(st.text(max_size=200))
def test_brackets_inside_strings_do_not_count_as_nesting(s):
    check_depth(json.dumps({"note": s * 3}), "f.json")


@SETTINGS
@given(st.text(max_size=300) | json_values.map(json.dumps))
def test_parse_preset_returns_a_preset_or_a_one_line_user_error(text):
    from uavtune.io.presets import parse_preset

    try:
        parse_preset(text, "p.json")
    except UserError as e:
        _one_line(e)


@SETTINGS
@given(
    st.fixed_dictionaries(
        {"schema": st.just(1), "pipeline": st.just("groundspeed.corners")},
        optional={"params": st.dictionaries(st.sampled_from(["max_corners", "quality_level", "x"]), json_values)},
    )
)
def test_parse_preset_on_near_valid_presets(doc):
    from uavtune.io.presets import parse_preset

    try:
        pr = parse_preset(json.dumps(doc), "p.json")
    except UserError as e:
        _one_line(e)
    else:
        assert pr.pipeline == "groundspeed.corners"


@SETTINGS
@given(st.text(max_size=80))
def test_set_overrides_return_a_value_or_a_param_error(value):
    import uavtune.pipelines as pipelines

    ps = pipelines.get_pipeline("groundspeed.corners").param_set()
    for key in ("max_corners", "quality_level", "derotate"):
        try:
            ps.parse_overrides([f"{key}={value}"])
        except ParamError as e:
            _one_line(e)


@SETTINGS
@given(json_values)
def test_a_camera_json_of_any_shape_is_a_camera_or_a_user_error(tmp_path, value):
    from uavtune.io.camera import load_camera

    p = tmp_path / "cam.json"
    p.write_text(json.dumps(value))
    try:
        load_camera(p)
    except UserError as e:
        _one_line(e)


@SETTINGS
@given(st.text(alphabet="t_saltiudem,0123456789.-e\n infa", max_size=200))
def test_a_telemetry_csv_of_any_text_is_a_table_or_a_user_error(tmp_path, text):
    from uavtune.io.telemetry import load_telemetry

    p = tmp_path / "tel.csv"
    p.write_text(text)
    try:
        tab = load_telemetry(p)
    except UserError as e:
        _one_line(e)
    else:
        if "altitude_m" in tab.columns:
            assert (tab.columns["altitude_m"] > 0).all()


@SETTINGS
@given(st.binary(max_size=200))
def test_image_headers_of_random_bytes_never_raise(data):
    size = image_header_size(data)
    assert size is None or (len(size) == 2 and all(isinstance(v, int) for v in size))


@SETTINGS
@given(st.integers(1, 2**31 - 1), st.integers(1, 2**31 - 1))
def test_png_and_bmp_headers_give_the_declared_size(w, h):
    png = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    assert image_header_size(png) == (w, h)
    bmp = b"BM" + b"\x00" * 16 + struct.pack("<ii", w, -h)
    assert image_header_size(bmp) == (w, h)


#: headers of the binary logs, so that random bytes also reach their readers
_LOG_HEADS = st.sampled_from(
    [b"", b"ULog\x01\x12\x35\x01", b"\xa3\x95\x80\x80", struct.pack(">Q", 1_600_000_000_000_000) + b"\xfe"]
)


@SETTINGS
@given(
    st.sampled_from(["f.ulg", "f.bin", "f.tlog", "f.SRT", "f.log", "f.csv"]),
    _LOG_HEADS,
    st.binary(max_size=300),
)
def test_a_flight_log_of_any_bytes_under_any_log_name_is_a_table_or_a_user_error(tmp_path, name, head, body):
    from uavtune.io.flightlog import load_any

    p = tmp_path / name
    p.write_bytes(head + body)
    try:
        load_any(p)
    except UserError as e:
        _one_line(e)
        assert name in str(e)
