"""Declared, validated keyword options for detectors and datasets.

A plugin declares its options once (default, type, range, help); markerbench uses the
declaration to validate user values, coerce strings from the command line, show the
options in ``markerbench list`` and record them in every report.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from markerbench.errors import UsageError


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

    def coerce(self, owner: str, key: str, value: Any) -> Any:
        """Return ``value`` converted to this option's type, or raise UsageError."""
        where = f"{owner}: option {key}={value!r}"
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
        except (TypeError, ValueError):
            raise UsageError(f"{where} is not a valid {self.type.__name__}") from None
        if self.choices is not None and out not in self.choices:
            raise UsageError(f"{where} must be one of {list(self.choices)}")
        if self.low is not None and out < self.low:
            raise UsageError(f"{where} must be >= {self.low}")
        if self.high is not None and out > self.high:
            raise UsageError(f"{where} must be <= {self.high}")
        return out

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"default": self.default, "type": self.type.__name__, "help": self.help}
        if self.low is not None or self.high is not None:
            out["range"] = [self.low, self.high]
        if self.choices is not None:
            out["choices"] = list(self.choices)
        return out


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
