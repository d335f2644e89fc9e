"""Reports of a stored run folder: report.md, report.html and plots/*.png.

Presentation only: nothing here runs a detector or computes a metric. ``write_report``
reads what :meth:`markerbench.results.Results.save` stored (results.json, errors.npz and,
if the run has one, analysis.npz); importing this package registers it as the presenter
``Results.write`` calls after storing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from markerbench import results as results_module
from markerbench.io import atomic_write_bytes, atomic_write_text
from markerbench.reporting import html, markdown
from markerbench.reporting.plots import make_plots
from markerbench.reporting.tables import results_frame, write_results_csv

__all__ = ["results_frame", "write_report", "write_reports"]


def write_report(out_dir: str | Path) -> list[Path]:
    """Present the run stored in ``out_dir``: report.md, report.html and plots/ (results.csv refreshed)."""
    from markerbench.results import Results

    stored = Results.load(out_dir)
    return write_reports(Path(out_dir), stored.doc, stored.errors)


def write_reports(out_dir: Path, results: dict, errors: Mapping[str, np.ndarray] | None = None) -> list[Path]:
    """Write results.csv, report.md, report.html and plots/*.png into ``out_dir``.

    Args:
        out_dir: the run's output folder (created if missing). results.json is not written here.
        results: the results dict (the content of results.json).
        errors: per row, a 1-D float array of the Euclidean errors (px) of its true positives,
            keyed ``f"{detector}|{dataset}"`` (``harris@tuned|...`` for a tuned variant); missing or
            empty for rows without any.

    Returns:
        The paths written, each replaced atomically.
    """
    out_dir = Path(out_dir)
    plots = make_plots(results, errors or {})
    from markerbench.reporting.fairness import analysis_plots

    extra = analysis_plots(out_dir, results)  # error analysis, from analysis.npz if the run has one
    written = [atomic_write_bytes(out_dir / p.filename, p.png) for p in [*plots, *extra]]
    written.append(write_results_csv(out_dir / "results.csv", results))
    written.append(atomic_write_text(out_dir / "report.md", markdown.render(results, plots, extra)))
    written.append(atomic_write_text(out_dir / "report.html", html.render(results, plots, extra)))
    return written


results_module.PRESENTERS.append(write_report)
