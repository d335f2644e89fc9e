"""Declared, validated keyword options for detectors and datasets.

A plugin declares its options once (default, type, range, help); markerbench uses the
declaration to validate user values, coerce strings from the command line, show the
options in ``markerbench list`` and record them in every report.
"""

from __future__ import annotations

import difflib
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from markerbench.errors import UsageError

#: What an option key may look like: it is given as ``-O DETECTOR.KEY=VALUE`` and as a
#: Python keyword argument.
KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: For the built-in types, what a declared default must already be (int counts as float).
_DEFAULT_TYPES: dict[type, tuple[type, ...]] = {bool: (bool,), int: (int,), float: (int, float), str: (str,)}


class OptionDeclarationError(TypeError):
    """A declared Option that cannot work (its default fails its own type, range or choices, ...)."""


@dataclass(frozen=True)
class Option:
    """One keyword option: its default, type, allowed range or choices, and help text."""

    default: Any
    help: str
    type: type = float
    low: float | None = None
    high: float | None = None
    choices: Sequence[Any] | None = None
    #: Range worth searching when tuning (``markerbench tune``); informational for now.
    search: Sequence[Any] | None = field(default=None, compare=False)

    @property
    def type_name(self) -> str:
        return str(getattr(self.type, "__name__", self.type))

    def coerce(self, owner: str, key: str, value: Any) -> Any:
        """Return ``value`` converted to this option's type, or raise UsageError.

        NaN and infinity are refused for every option: no range check can hold for NaN
        (every comparison is false), and no option means "infinitely large".
        """
        out, problem = self._convert(value)
        if problem:
            raise UsageError(f"{owner}: option {key}={_short(value)} {problem}")
        return out

    def _convert(self, value: Any) -> tuple[Any, str | None]:
        """(converted value, None), or (None, what is wrong: "must be >= 0", ...)."""
        try:
            if self.type is bool and isinstance(value, str):
                lowered = value.strip().lower()
                if lowered not in {"1", "0", "true", "false", "yes", "no"}:
                    raise ValueError(value)
                out: Any = lowered in {"1", "true", "yes"}
            elif self.type is int and isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            else:
                out = self.type(value)
        except Exception:  # int(inf) is an OverflowError; a plugin's own type may raise anything
            return None, f"is not a valid {self.type_name}"
        if isinstance(out, (float, np.floating)) and not math.isfinite(out):
            return None, "must be a finite number (NaN and infinity are not option values)"
        try:
            if self.choices is not None and out not in self.choices:
                return None, f"must be one of {list(self.choices)}"
            if self.low is not None and out < self.low:
                return None, f"must be >= {self.low}"
            if self.high is not None and out > self.high:
                return None, f"must be <= {self.high}"
        except TypeError:  # a value its type makes but that cannot be compared with the range
            return None, f"cannot be compared with the range [{self.low}, {self.high}]"
        return out, None

    def check_declaration(self, owner: str, key: str) -> None:
        """Raise OptionDeclarationError saying what is wrong with this declaration, if anything.

        Run once when a plugin loads: the default must satisfy the option's own type,
        range and choices, and everything ``markerbench list`` and reports show must be
        plain JSON, so one bad declaration cannot break a listing or a run later.
        """
        where = f"{owner}: option {key!r}"
        if not callable(self.type):
            raise OptionDeclarationError(f"{where}: type={self.type!r} is not a type or a conversion function")
        if not isinstance(self.help, str):
            raise OptionDeclarationError(f"{where}: help must be a string, got {type(self.help).__name__}")
        for label, bound in (("low", self.low), ("high", self.high)):
            if bound is not None and not (isinstance(bound, (int, float)) and not isinstance(bound, bool)
                                          and math.isfinite(bound)):
                raise OptionDeclarationError(f"{where}: {label}={bound!r} must be a finite number or None")
        if self.low is not None and self.high is not None and self.low > self.high:
            raise OptionDeclarationError(f"{where}: low={self.low} is above high={self.high}")
        for label, values in (("choices", self.choices), ("search", self.search)):
            if values is not None and (isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Sequence)
                                       or (label == "choices" and not values)):
                raise OptionDeclarationError(f"{where}: {label} must be a non-empty list or tuple, got "
                                             f"{_short(values)}")
        allowed = _DEFAULT_TYPES.get(self.type)
        if allowed is not None and (not isinstance(self.default, allowed)
                                    or (bool not in allowed and isinstance(self.default, bool))):
            raise OptionDeclarationError(f"{where}: default {_short(self.default)} is of type "
                                         f"{type(self.default).__name__}, but the option's type is {self.type_name}")
        _, problem = self._convert(self.default)
        if problem:
            raise OptionDeclarationError(f"{where}: default {_short(self.default)} {problem}")
        for value in self.search or ():
            _, problem = self._convert(value)
            if problem:
                raise OptionDeclarationError(f"{where}: search value {_short(value)} {problem}")
        try:
            json.dumps({**self.describe(), "search": list(self.search or ())}, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise OptionDeclarationError(f"{where}: the declaration is not plain JSON data ({exc})") from None

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"default": self.default, "type": self.type_name, "help": self.help}
        if self.low is not None or self.high is not None:
            out["range"] = [self.low, self.high]
        if self.choices is not None:
            out["choices"] = list(self.choices)
        return out


def check_spec(owner: str, spec: Any) -> None:
    """Raise OptionDeclarationError naming the first bad option of a declared ``{key: Option}`` table."""
    if not isinstance(spec, Mapping):
        raise OptionDeclarationError(f"{owner}: options must be a dict {{key: Option}}, got {type(spec).__name__}")
    for key, opt in spec.items():
        if not isinstance(key, str) or not KEY_RE.match(key):
            raise OptionDeclarationError(f"{owner}: option key {key!r} must be a name of letters, digits and "
                                         "underscores")
        if not isinstance(opt, Option):
            raise OptionDeclarationError(f"{owner}: option {key!r} is a {type(opt).__name__}, not an Option")
        opt.check_declaration(owner, key)


def _short(value: Any, limit: int = 60) -> str:
    """repr() cut to ``limit`` characters, so one absurd value cannot flood a message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def resolve_options(owner: str, spec: Mapping[str, Option], given: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``given`` over the declared defaults; unknown keys are an error naming the owner."""
    unknown = [k for k in given if k not in spec]
    if unknown:
        key = unknown[0]
        hint = difflib.get_close_matches(key, list(spec), n=1)
        known = ", ".join(sorted(spec)) or "none"
        extra = f" (did you mean {hint[0]!r}?)" if hint else ""
        raise UsageError(f"{owner}: unknown option {key!r}{extra}; known options: {known}")
    resolved = {k: opt.default for k, opt in spec.items()}
    for key, value in given.items():
        resolved[key] = spec[key].coerce(owner, key, value)
    return resolved
