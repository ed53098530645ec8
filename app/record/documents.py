"""The session documents of a recording (preset, camera, settings as markdown with a JSON block)
and reading them back from an ``.rrd`` file."""

from __future__ import annotations

import json
import os
from typing import Any

from uavtune.record.entities import (
    E_PRESET,
)


def printable(text: str) -> str:
    """``text`` as Rerun can store it: the odd bytes of a file name that is not valid UTF-8 (held
    as surrogates) written as escapes (``\\udcff``), as the command line prints them."""
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _json_block(obj: Any) -> str:
    return (
        "```json\n" + (obj if isinstance(obj, str) else json.dumps(obj, indent=2, default=str)).rstrip("\n") + "\n```\n"
    )


def extract_json_block(markdown: str) -> Any:
    """The first ```json block of a markdown text, parsed."""
    start = markdown.find("```json")
    if start < 0:
        raise ValueError("no ```json block")
    start = markdown.index("\n", start) + 1
    end = markdown.index("```", start)
    return json.loads(markdown[start:end])


# -- reading back --------------------------------------------------------------------------------
def read_text_document(rrd: str | os.PathLike, entity: str) -> str:
    from rerun.chunk import RrdReader

    want = "/" + entity.strip("/")
    for ch in RrdReader(str(rrd)).stream():
        if ch.entity_path == want:
            rb = ch.to_record_batch()
            if "TextDocument:text" in rb.schema.names:
                return rb.column("TextDocument:text").to_pylist()[-1][0]
    raise KeyError(f"{rrd}: no TextDocument at {entity}")


def read_preset(rrd: str | os.PathLike):
    """The preset a recording was made with (an :class:`uavtune.io.presets.Preset`)."""
    from uavtune.io.presets import parse_preset

    text = read_text_document(rrd, E_PRESET)
    start = text.index("```json")
    start = text.index("\n", start) + 1
    return parse_preset(text[start : text.index("```", start)], where=f"{rrd}:{E_PRESET}")
