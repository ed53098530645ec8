"""Preset files: the parameters of one pipeline, saved for reuse.

One format, JSON::

    {"schema": 1, "pipeline": "groundspeed.corners", "params": {"max_corners": 200}, "note": "..."}

Why JSON: the browser GUI downloads a preset exactly as this module writes it, and every tool
(Python, a browser, jq, a text editor) reads it without an extra dependency. JSON has no
comments, so the human explanation goes in ``"note"``.

``params`` may be partial: keys that are absent take the pipeline's defaults when the preset is
applied (:meth:`uavtune.pipelines.params.ParamSet.resolve`). Every key that *is* present is
validated against the pipeline's declared parameters: an unknown key, a wrong type or a value out
of range is an error naming the file, the key and the allowed range, never silently ignored.
Unknown top-level keys and duplicate keys are errors for the same reason (a hand-edited typo).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import uavtune.pipelines as pipelines
from uavtune.errors import UserError, forget_temp, temp_beside
from uavtune.io.limits import parse_json, read_text
from uavtune.pipelines.base import UnknownPipeline
from uavtune.pipelines.params import ParamError, brief
from uavtune.resources import bundled_presets_dir, user_presets_dir

SCHEMA = 1
_TOP_KEYS = ("schema", "pipeline", "params", "note")


@dataclass
class Preset:
    pipeline: str
    params: dict[str, Any] = field(default_factory=dict)  # validated and coerced; may be partial
    note: str = ""
    path: Path | None = None


def _param_set(name: Any, where: str):
    if not isinstance(name, str):
        raise UserError(f"{where}: pipeline = {brief(name)} is not valid: expected a pipeline name")
    try:
        return pipelines.get_pipeline(name).param_set()
    except UnknownPipeline as e:
        raise UserError(f"{where}: {e}") from None


def _validate(pipeline: Any, params: Any, where: str) -> dict[str, Any]:
    pset = _param_set(pipeline, where)
    if not isinstance(params, dict):
        raise UserError(f"{where}: params = {brief(params)} is not valid: expected an object of parameter values")
    try:
        values = pset.validate(params, where=where)
    except ParamError as e:
        raise UserError(str(e)) from None
    order = {p.name: i for i, p in enumerate(pset.params)}
    return dict(sorted(values.items(), key=lambda kv: order[kv[0]]))


def parse_preset(text: str, where: str = "preset") -> Preset:
    """A preset from JSON text (what the browser uploads); ``where`` names it in errors."""
    data = parse_json(text, where)  # a key twice is refused there
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a JSON object with schema, pipeline, params, note")
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise UserError(f"{where}: unknown key {brief(unknown[0])} (expected {', '.join(_TOP_KEYS)})")
    if "schema" not in data:
        raise UserError(f"{where}: missing key 'schema' (expected \"schema\": {SCHEMA})")
    schema = data["schema"]
    if isinstance(schema, bool) or schema != SCHEMA:
        raise UserError(f"{where}: schema = {brief(schema)} is not supported (expected {SCHEMA})")
    if "pipeline" not in data:
        raise UserError(f"{where}: missing key 'pipeline' (expected the pipeline name, e.g. \"groundspeed.corners\")")
    note = data.get("note", "")
    if note is None:
        note = ""
    if not isinstance(note, str):
        raise UserError(f"{where}: note = {brief(note)} is not valid: expected text")
    params = _validate(data["pipeline"], data.get("params", {}), where)
    return Preset(pipeline=data["pipeline"], params=params, note=note)


def load_preset(path: str | os.PathLike) -> Preset:
    where = os.fspath(path)
    try:
        text = read_text(where, where)
    except FileNotFoundError:
        raise UserError(f"{where}: no such preset file") from None
    except IsADirectoryError:
        raise UserError(f"{where}: is a folder, expected a preset file (.json)") from None
    except UnicodeDecodeError:
        raise UserError(f"{where}: not a text file (expected a JSON preset)") from None
    except OSError as e:
        raise UserError(f"{where}: cannot be read ({e.strerror or e})") from None
    preset = parse_preset(text, where)
    preset.path = Path(where)
    return preset


def preset_to_json(pipeline: str, params: dict[str, Any], note: str = "") -> str:
    """The preset file's text (validated first: an invalid preset is never written)."""
    where = f"preset for {pipeline}"
    values = _validate(pipeline, params, where)
    if not isinstance(note, str):
        raise UserError(f"{where}: note = {brief(note)} is not valid: expected text")
    for key, value in (("note", note), *values.items()):
        if isinstance(value, str) and not _is_text(value):
            raise UserError(
                f"{where}: {key} holds half of a UTF-16 surrogate pair, which is not a character (expected text)"
            )
    doc = {"schema": SCHEMA, "pipeline": pipeline, "params": values, "note": note}
    try:
        return json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    except ValueError as e:
        raise UserError(f"{where}: {e}") from None


def _is_text(value: str) -> bool:
    """Whether ``value`` can be written as UTF-8 (a lone surrogate cannot)."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def save_preset(path: str | os.PathLike, pipeline: str, params: dict[str, Any], note: str = "") -> Path:
    """Write a preset atomically: a temp file in the same folder, fsync, then ``os.replace``.

    A crash or an error at any point leaves either the old file or the new one, never a part."""
    text = preset_to_json(pipeline, params, note)
    target = Path(path)
    atomic_write_text(target, text, what="preset")
    return target


def atomic_write_text(target: Path, text: str, *, what: str = "file") -> None:
    atomic_write_bytes(target, text.encode("utf-8"), what=what)


def atomic_write_bytes(target: Path, data: bytes, *, what: str = "file") -> None:
    """``data`` written beside ``target`` first, synced, then renamed onto it (its mode kept);
    UserError (one line) when it cannot be written."""
    where = os.fspath(target)
    folder = os.path.dirname(os.path.abspath(where))
    tmp = None
    try:
        try:
            mode = os.stat(where).st_mode & 0o777
        except FileNotFoundError:
            mask = os.umask(0)
            os.umask(mask)
            mode = 0o666 & ~mask
        fd, tmp = temp_beside(Path(folder) / os.path.basename(where))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, where)
        forget_temp(tmp)
        tmp = None
        try:  # make the rename itself durable
            dfd = os.open(folder, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(dfd)
        except OSError:
            pass
        finally:
            os.close(dfd)
    except OSError as e:
        raise UserError(f"{where}: cannot write the {what} ({e.strerror or e})") from None
    finally:
        if tmp is not None:
            try:
                forget_temp(tmp, remove=True)
            except OSError:
                pass


def preset_folders() -> list[Path]:
    """Where presets are looked up by name: the user's saved presets first, then the shipped ones."""
    return [user_presets_dir(), bundled_presets_dir()]


def list_presets(folder: str | os.PathLike | None = None) -> list[Path]:
    """The preset files (``*.json``) in ``folder``, sorted by name. Without a folder: the user's
    saved presets and the shipped ones, a saved preset hiding a shipped one of the same name."""
    if folder is None:
        seen: dict[str, Path] = {}
        for base in preset_folders():
            if base.is_dir():
                for p in _json_files(base):
                    seen.setdefault(p.name, p)
        return sorted(seen.values(), key=lambda p: p.name.casefold())
    base = Path(folder)
    if not base.is_dir():
        raise UserError(f"{base}: no such presets folder")
    return sorted(_json_files(base), key=lambda p: p.name.casefold())


def _json_files(base: Path) -> list[Path]:
    return [p for p in base.iterdir() if p.suffix.lower() == ".json" and p.is_file() and not p.name.startswith(".")]


def preset_arg(value: str | None) -> str | None:
    """A ``--preset`` value as a path: the file itself when it exists, else the preset of that name
    (``uavtune presets list``: yours, then the shipped ones), else the value unchanged (its reader
    then says it is missing)."""
    if not value or Path(value).exists():
        return value
    found = find_preset(value)
    return str(found) if found is not None else value


def find_preset(name: str) -> Path | None:
    """The preset called ``name`` (a file name, not a path; ``.json`` may be left out) in
    :func:`preset_folders`, or None."""
    if not name or Path(name).name != name:
        return None
    names = [name] if name.lower().endswith(".json") else [name, f"{name}.json"]
    for n in names:
        for base in preset_folders():
            if (base / n).is_file():
                return base / n
    return None
