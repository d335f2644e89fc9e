"""How every figure draws a detector: one colour and marker per name, panels of related detectors.

The same detector looks the same in every figure of a report (and, unless two names of a
run compete for one style, in every report): its style is picked from a hash of its name,
not from its position in a list. ``panel_groups`` splits a run's detectors into small,
related sets (by plugin, then by name family) so that a figure can draw one panel per set
instead of 35 lines on one axis.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

#: Distinct colours, none grey (grey is the context drawn behind each panel) and none black
#: (black is for reference lines).
PALETTE: tuple[str, ...] = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf",
    "#393b79", "#1b9e77", "#843c39", "#e6ab02", "#7b4173", "#006d2c", "#fb8072", "#6baed6", "#a6761d",
)
#: Markers that read both filled and hollow (filled = batched throughput in the throughput plot).
MARKERS: tuple[str, ...] = ("o", "s", "^", "v", "D", "P", "X", "<", ">", "p", "h", "*")
CONTEXT = "#cfcfcf"  # the other detectors, drawn faintly behind a panel's own
REFERENCE = "black"  # bounds and thresholds
#: At most this many detectors share a panel; above it a figure splits into panels.
PANEL_MAX = 8


@dataclass(frozen=True)
class Style:
    """How one detector is drawn."""

    colour: str
    marker: str
    linestyle: str = "-"


def _slot(name: str) -> int:
    # crc32, not hash(): Python salts str hashes per process, and the figures must not change.
    return zlib.crc32(name.encode("utf-8")) % (len(PALETTE) * len(MARKERS))


def style_map(names: Iterable[str], groups: Sequence[Sequence[str]] = ()) -> dict[str, Style]:
    """A style per name: its hashed (colour, marker), unless taken.

    Names are placed in sorted order; a name whose preferred slot is taken by an earlier
    name, or whose colour an earlier name of its panel group already has, moves to the
    next free slot. The result depends only on the set of names, never on their order.
    """
    group_of = {n: i for i, g in enumerate(groups) for n in g}
    k, m = len(PALETTE), len(MARKERS)
    taken: set[int] = set()
    colours_in_group: dict[int, set[int]] = {}
    out: dict[str, Style] = {}
    for name in sorted(set(names)):
        slot = _slot(name)
        used = colours_in_group.setdefault(group_of.get(name, -1), set())
        for step in range(k * m):
            s = (slot + step) % (k * m)
            colour = s % k
            # Colours repeat across groups (there are more detectors than distinguishable colours),
            # never within one panel while the panel has fewer members than colours.
            if s in taken or (colour in used and len(used) < k):
                continue
            slot = s
            break
        taken.add(slot)
        used.add(slot % k)
        out[name] = Style(PALETTE[slot % k], MARKERS[(slot // k) % m])
    return out


def _family(name: str) -> str:
    """The first two dash-separated words of a name: ``a-b-c`` -> ``a-b``."""
    return "-".join(name.split("-")[:2])


@dataclass(frozen=True)
class Group:
    """A panel's detectors and its title."""

    title: str
    names: tuple[str, ...]


def panel_groups(members: Sequence[tuple[str, str]], limit: int = PANEL_MAX) -> list[Group]:
    """Split ``(name, plugin)`` pairs into panels of at most ``limit`` related detectors.

    One panel when they all fit; else one per plugin, a plugin with more than ``limit``
    detectors split by name family (the first two words: ``x-s2-fp16`` joins ``x-s2``),
    families of one gathered into the plugin's "other" panel, adjacent small families
    packed together up to ``limit``.
    """
    seen: dict[str, str] = {}
    for name, plugin in members:
        seen.setdefault(name, plugin or "")
    names = sorted(seen)
    if len(names) <= limit:
        return [Group("", tuple(names))] if names else []
    by_plugin: dict[str, list[str]] = {}
    for n in names:
        by_plugin.setdefault(seen[n], []).append(n)
    out: list[Group] = []
    for plugin in sorted(by_plugin):
        dets = by_plugin[plugin]
        label = plugin or "other"
        if len(dets) <= limit:
            out.append(Group(label, tuple(dets)))
            continue
        families: dict[str, list[str]] = {}
        for n in dets:
            families.setdefault(_family(n), []).append(n)
        singles = [n for f in families.values() if len(f) == 1 for n in f]
        packed: list[tuple[list[str], list[str]]] = []  # (family keys, names)
        for key in sorted(k for k, f in families.items() if len(f) > 1):
            fam = families[key]
            if packed and len(packed[-1][1]) + len(fam) <= limit:
                packed[-1][0].append(key)
                packed[-1][1].extend(fam)
            else:
                packed.append(([key], list(fam)))
        for keys, fam in packed:
            for i, chunk in enumerate(_chunks(fam, limit)):
                out.append(Group(f"{label}: " + ", ".join(f"{k}…" for k in keys) + _part(i, len(fam), limit),
                                 tuple(chunk)))
        for i, chunk in enumerate(_chunks(singles, limit)):
            out.append(Group(f"{label}: other" + _part(i, len(singles), limit), tuple(chunk)))
    return out


def _chunks(items: Sequence[str], limit: int) -> list[list[str]]:
    if not items:
        return []
    n = math.ceil(len(items) / limit)
    size = math.ceil(len(items) / n)  # even chunks: 9 -> 5 + 4, not 8 + 1
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def _part(i: int, total: int, limit: int) -> str:
    return f" ({i + 1})" if total > limit else ""


def grid_shape(n: int, max_cols: int = 3) -> tuple[int, int]:
    """(rows, columns) of a panel grid for ``n`` panels."""
    cols = min(max_cols, max(1, n))
    return math.ceil(max(n, 1) / cols), cols


def row_name(row: Mapping[str, Any]) -> str:
    """The name a row is styled and grouped by: the detector, with its variant (``harris@tuned``)."""
    from markerbench.running.variants import row_key

    return row_key(row)
