"""Parameters declared once.

Each pipeline declares its tunable parameters as a list of :class:`Param`. Everything else
(GUI controls, preset validation, ``--set key=value`` overrides, the ``uavtune params`` table)
is derived from these declarations; nothing about a parameter is written down twice.

A declaration is one line per parameter, written with the typed helpers and grouped by stage::

    PARAMS = [
        *stage(
            "detect",
            Int("max_corners", 200, 10, 3000, step=10, unit="points", help="the most corners kept"),
            Float("quality_level", 0.01, 0.0005, 0.5, step=0.0005, help="minimum relative score"),
            Enum("matcher", "ncc", choices=("ncc", "ssd"), help="patch similarity"),
        ),
        *stage("inputs", File("model", None, extensions=(".onnx",), help="the detector")),
    ]

Only ``name`` and ``default`` are positional (plus ``min`` and ``max`` for :func:`Int` and
:func:`Float`); everything else is a keyword.
"""

from __future__ import annotations

import difflib
import math
import reprlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import KW_ONLY, dataclass, field, replace
from typing import Any

KINDS = ("float", "int", "bool", "enum", "file", "str")


def _brief_repr():
    r = reprlib.Repr()
    r.maxstring = r.maxother = 60
    r.maxlong = 40
    r.maxlist = r.maxtuple = r.maxdict = r.maxset = 6
    r.maxlevel = 3
    return r


_BRIEF = _brief_repr()


def brief(value: Any) -> str:
    """``repr(value)`` cut short (long text, numbers of many digits, long or deep lists), so a
    message that names a value stays one readable line whatever a file holds."""
    return _BRIEF.repr(value)


class ParamError(ValueError):
    """A parameter value (from a preset, the command line or the GUI) is not acceptable.

    The message is one line that names the key and what was expected."""


@dataclass(frozen=True)
class Param:
    """One tunable parameter. ``name`` and ``default`` are positional, every other field is a keyword.

    Prefer the typed helpers (:func:`Int`, :func:`Float`, :func:`Bool`, :func:`Enum`, :func:`File`,
    :func:`Str`) and :func:`stage` for declarations."""

    name: str
    default: Any
    _: KW_ONLY
    kind: str = "float"
    min: float | None = None
    max: float | None = None
    step: float | None = None
    unit: str = ""
    help: str = ""
    stage: str = "general"
    choices: tuple[str, ...] = ()
    extensions: tuple[str, ...] = ()  # for kind == "file": accepted suffixes, e.g. (".onnx",)
    resets: bool = True  # a change invalidates the pipeline's state across frames
    log: bool = False  # a number best searched on a log scale (spans decades: a tuner samples it so)
    #: for kind == "str": ``check(text)`` raises ParamError (naming the parameter) for text the
    #: pipeline cannot use, so presets, ``--set`` and the GUI refuse it before a pipeline runs
    check: Callable[[str], Any] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise TypeError(f"param {self.name}: unknown kind {self.kind!r}")
        if self.kind == "enum" and self.default not in self.choices:
            raise TypeError(f"param {self.name}: default {self.default!r} not in choices")

    # -- description -------------------------------------------------------------------------
    def range_text(self) -> str:
        if self.kind == "enum":
            return "one of " + ", ".join(self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "file":
            return "a file path" + (f" ({', '.join(self.extensions)})" if self.extensions else "")
        if self.kind == "str":
            return "text"
        lo = "-inf" if self.min is None else _fmt(self.min)
        hi = "inf" if self.max is None else _fmt(self.max)
        what = "an integer" if self.kind == "int" else "a number"
        return f"{what} in [{lo}, {hi}]"

    # -- coercion ----------------------------------------------------------------------------
    def coerce(self, value: Any, *, where: str = "") -> Any:
        """Return ``value`` converted to this parameter's type, or raise ParamError.

        Strings are accepted for every kind (they come from ``--set`` and from text fields)."""
        prefix = f"{where}: " if where else ""
        bad = ParamError(f"{prefix}{self.name} = {brief(value)} is not valid: expected {self.range_text()}")
        k = self.kind
        if k == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.strip().lower() in ("1", "true", "yes", "on"):
                return True
            if isinstance(value, str) and value.strip().lower() in ("0", "false", "no", "off"):
                return False
            if isinstance(value, (int,)) and value in (0, 1):
                return bool(value)
            raise bad
        if k == "enum":
            if isinstance(value, str) and value.strip() in self.choices:
                return value.strip()
            raise bad
        if k in ("file", "str"):
            if value is None and k == "file":
                return None
            if isinstance(value, str):
                v = value.strip()
                if (
                    k == "file"
                    and v
                    and self.extensions
                    and not v.lower().endswith(tuple(e.lower() for e in self.extensions))
                ):
                    raise bad
                if k == "str" and self.check is not None:
                    try:
                        self.check(v)
                    except ParamError as e:
                        raise ParamError(f"{prefix}{e}") from None
                return (v or None) if k == "file" else v
            raise bad
        # numbers
        if isinstance(value, bool):
            raise bad
        if isinstance(value, str):
            s = value.strip()
            if len(s) > 64:  # no declared value needs more digits; int() of thousands is refused
                raise bad
            try:
                num = int(s) if k == "int" else float(s)
            except ValueError:
                if k == "int":
                    try:
                        f = float(s)
                    except ValueError:
                        raise bad from None
                    if not math.isfinite(f) or f != int(f):
                        raise bad from None
                    num = int(f)
                else:
                    raise bad from None
        elif isinstance(value, (int, float)):
            if k == "int":
                try:
                    if not math.isfinite(float(value)) or float(value) != int(value):
                        raise bad
                except OverflowError:
                    raise bad from None
                num = int(value)
            else:
                num = float(value)
        else:
            raise bad
        if num != num:  # NaN
            raise bad
        if (self.min is not None and num < self.min) or (self.max is not None and num > self.max):
            raise bad
        return num


def _fmt(x: float) -> str:
    return f"{x:g}"


# -- declaration helpers ------------------------------------------------------------------------
# Values are passed through unchanged (an int bound stays an int), so a declaration written with a
# helper is the same object as the equivalent ``Param(...)``.


def Float(
    name: str,
    default: float,
    min: float | None = None,
    max: float | None = None,
    *,
    step: float | None = None,
    unit: str = "",
    help: str = "",
    resets: bool = True,
    log: bool = False,
) -> Param:
    """A real number in [min, max] (None = unbounded); ``log``: it spans decades (searched on a log scale)."""
    return Param(name, default, kind="float", min=min, max=max, step=step, unit=unit, help=help, resets=resets, log=log)


def Int(
    name: str,
    default: int,
    min: int | None = None,
    max: int | None = None,
    *,
    step: int | None = None,
    unit: str = "",
    help: str = "",
    resets: bool = True,
) -> Param:
    """An integer in [min, max] (None = unbounded)."""
    return Param(name, default, kind="int", min=min, max=max, step=step, unit=unit, help=help, resets=resets)


def Bool(name: str, default: bool, *, help: str = "", resets: bool = True) -> Param:
    """An on/off switch."""
    return Param(name, default, kind="bool", help=help, resets=resets)


def Enum(name: str, default: str, *, choices: Sequence[str], help: str = "", resets: bool = True) -> Param:
    """One of ``choices`` (strings; ``default`` must be among them)."""
    return Param(name, default, kind="enum", choices=tuple(choices), help=help, resets=resets)


def File(
    name: str, default: str | None = None, *, extensions: Sequence[str] = (), help: str = "", resets: bool = True
) -> Param:
    """A file path (None = no file), optionally restricted to suffixes such as ``(".onnx",)``."""
    return Param(name, default, kind="file", extensions=tuple(extensions), help=help, resets=resets)


def Str(
    name: str, default: str = "", *, help: str = "", resets: bool = True, check: Callable[[str], Any] | None = None
) -> Param:
    """Text; ``check(text)`` raises ParamError for text the pipeline cannot use (e.g. a list of ids)."""
    return Param(name, default, kind="str", help=help, resets=resets, check=check)


def stage(name: str, *params: Param) -> list[Param]:
    """``params`` with their ``stage`` set to ``name``, in order: ``PARAMS = [*stage("detect", ...), ...]``."""
    return [replace(p, stage=name) for p in params]


class ParamSet:
    """The declared parameters of one pipeline, and validated values for them."""

    def __init__(self, params: Sequence[Param]):
        self.params = list(params)
        self.by_name = {p.name: p for p in self.params}
        if len(self.by_name) != len(self.params):
            raise TypeError("duplicate parameter names")

    def defaults(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.params}

    def stages(self) -> list[str]:
        out: list[str] = []
        for p in self.params:
            if p.stage not in out:
                out.append(p.stage)
        return out

    def validate(self, values: dict[str, Any], *, where: str = "", partial: bool = True) -> dict[str, Any]:
        """Validate ``values``; return them coerced. Unknown keys are an error, never ignored."""
        prefix = f"{where}: " if where else ""
        out: dict[str, Any] = {}
        for key, value in values.items():
            p = self.by_name.get(key)
            if p is None:
                known = ", ".join(sorted(self.by_name))
                near = difflib.get_close_matches(str(key), list(self.by_name), n=1) if isinstance(key, str) else []
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise ParamError(f"{prefix}unknown parameter {brief(key)} ({hint}known: {known})")
            out[key] = p.coerce(value, where=where)
        if not partial:
            missing = [p.name for p in self.params if p.name not in out]
            if missing:
                raise ParamError(f"{prefix}missing parameters: {', '.join(missing)}")
        return out

    def resolve(self, *layers: dict[str, Any], where: str = "") -> dict[str, Any]:
        """Defaults, then each layer on top (each validated)."""
        out = self.defaults()
        for layer in layers:
            out.update(self.validate(layer, where=where))
        return out

    def parse_overrides(self, items: Iterable[str]) -> dict[str, Any]:
        """``["key=value", ...]`` from ``--set`` into validated values."""
        out: dict[str, Any] = {}
        for item in items:
            if "=" not in item:
                raise ParamError(f"--set {brief(item)}: expected key=value")
            k, v = item.split("=", 1)
            out.update(self.validate({k.strip(): v}, where="--set"))
        return out

    def table(self) -> str:
        """A plain-text table of the declarations (``uavtune params NAME``)."""
        rows = [("stage", "name", "default", "range", "step", "unit", "help")]
        for p in self.params:
            rows.append(
                (
                    p.stage,
                    p.name,
                    _val(p.default),
                    p.range_text(),
                    "" if p.step is None else _fmt(p.step),
                    p.unit,
                    p.help,
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
        lines = []
        for j, r in enumerate(rows):
            lines.append("  ".join(c.ljust(w) for c, w in zip(r[:-1], widths)) + "  " + r[-1])
            if j == 0:
                lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 4)
        return "\n".join(lines)


def _val(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return _fmt(v)
    return "" if v is None else str(v)
