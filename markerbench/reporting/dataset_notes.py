"""Notes on the run's datasets for the reports: skipped samples, reference method, tune-on-test.

Each note is one line of prose; text between backticks is code (renderers keep it).
"""

from __future__ import annotations

from typing import Any, Mapping


def _residual(ref: Mapping[str, Any]) -> str | None:
    from markerbench.datasets.user import fit_residual_summary

    try:
        return fit_residual_summary(ref)
    except (TypeError, ValueError):
        return None


def dataset_notes(results: Mapping[str, Any]) -> list[str]:
    """One line per fact a reader must know about a dataset of the run (none for synthetic data)."""
    out: list[str] = []
    for d in results.get("datasets") or []:
        if not isinstance(d, Mapping):
            continue
        name = str(d.get("title") or d.get("name") or "dataset")
        if d.get("title") and d.get("name") and d["title"] != d["name"]:
            name = f"{d['title']} ({d['name']})"
        skipped = d.get("skipped_samples") or 0
        if isinstance(skipped, int) and skipped > 0:
            out.append(f"{name}: {skipped} sample{'s' if skipped != 1 else ''} skipped "
                       "(see results.json `datasets[].problems`)")
        if d.get("pixel_scaling"):  # 10-, 12- or 16-bit images scaled to the 8 bits detectors take
            out.append(f"{name}: {d['pixel_scaling']}")
        if d.get("tune_on_test"):
            out.append(f"{name}: tune_on_test: the decision threshold was tuned on the test images themselves "
                       "(too few images for a separate tune split), so precision, recall and F1 are optimistic")
        ref = d.get("reference")
        if isinstance(ref, Mapping) and ref:
            parts = [f"reference positions by {ref.get('method') or 'an unnamed method'}"]
            residual = _residual(ref)
            if residual:
                parts.append(f"fit residual {residual}")
            if ref.get("seeded_by"):
                parts.append(f"seeded by {ref['seeded_by']}")
            out.append(f"{name}: " + "; ".join(parts))
        src = [f"{k} {d[k]}" for k in ("source", "licence") if d.get(k)]
        if src:
            out.append(f"{name}: " + "; ".join(src))
    return out
