"""report.html as a reader uses it: contents links that land, tables that sort, long parts folded.

The markup checks run everywhere; the behaviour checks load the page in headless Chromium
(Debian's ``chromium``) with a probe script appended, and are skipped where it is absent.
"""

from __future__ import annotations

import itertools
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from markerbench.reporting import write_reports

DETECTORS = ("shi-tomasi", "corner-subpix", "harris", "sift", "hsmt4ft")
RMSE = {"shi-tomasi": 1.06, "corner-subpix": 0.099, "harris": 1.5, "sift": 0.16, "hsmt4ft": 0.116}
F1 = {"shi-tomasi": 0.874, "corner-subpix": 0.975, "harris": 0.861, "sift": 0.985, "hsmt4ft": 1.0}


def _row(det: str) -> dict:
    rmse = RMSE[det]
    return {"detector": det, "dataset": "synthetic-easy", "split": "test", "n_samples": 400, "n_positive": 200,
            "rmse_px": rmse, "rmse_axis_px": rmse / 2 ** 0.5, "median_err_px": rmse * 0.8, "p95_err_px": rmse * 2,
            "precision": F1[det], "recall": F1[det], "f1": F1[det], "accuracy": F1[det], "threshold": 0.5,
            "fps_single": 1000.0 * len(det), "fps_batch": 1500.0 * len(det), "fps_single_iqr": 50.0,
            "fps_batch_iqr": 80.0, "batch_size": 256, "status": "ok", "error": None, "oracle": False,
            "constant_score": False, "plugin": "markerbench-opencv", "plugin_version": "0.1.0",
            "description": f"{det} corners", "options": {}, "threads": 1,
            "rmse_px_ci": [rmse * 0.9, rmse * 1.1], "rmse_axis_px_ci": [rmse * 0.63, rmse * 0.78],
            "f1_ci": [F1[det] - 0.01, min(F1[det] + 0.01, 1.0)]}


def _comparison(metric: str, a: str, b: str) -> dict:
    values = RMSE if metric == "rmse_px" else F1
    delta = values[a] - values[b]
    ci = [delta - 0.01, delta + 0.01]
    lower = metric == "rmse_px"
    a_wins = ci[1] < 0 if lower else ci[0] > 0
    b_wins = ci[0] > 0 if lower else ci[1] < 0
    return {"metric": metric, "better": "lower" if lower else "higher", "a": a, "b": b, "a_key": a, "b_key": b,
            "dataset": "synthetic-easy", "a_value": values[a], "b_value": values[b], "delta": delta, "ci": ci,
            "verdict": "A better" if a_wins else "B better" if b_wins else "inside the noise",
            "p_a_better": 0.5}


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("html")
    results = {
        "markerbench_version": "0.1.0", "created": "2024-05-01T12:00:00+00:00",
        "environment": {"python": "3.11", "threads": 1,
                        "plugins": [{"name": "markerbench-opencv", "version": "0.1.0"}]},
        "config": {"command": "markerbench run --n 400", "detectors": list(DETECTORS), "dataset": "synthetic-easy",
                   "split": "test", "n": 400, "tune_n": 200, "threads": 1, "fps": True,
                   "baseline_detector": "corner-subpix"},
        "datasets": [{"name": "synthetic-easy", "version": "1", "seed": 0, "mode": "patch", "options": {}}],
        "protocol": {"matching_radius_px": 4.0},
        "results": [_row(d) for d in DETECTORS],
        "comparisons": [_comparison(m, a, b) for m in ("rmse_px", "f1")
                        for a, b in itertools.combinations(DETECTORS, 2)],
    }
    rng = np.random.default_rng(0)
    errors = {f"{d}|synthetic-easy": np.abs(rng.normal(0, RMSE[d], 190)) for d in DETECTORS}
    write_reports(out, results, errors)
    return out / "report.html"


class _Page(HTMLParser):
    """Ids, contents links, tables (with their classes and enclosing <details>) of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.ids: set[str] = set()
        self.toc_links: list[str] = []
        self.tables: list[dict] = []
        self.sections: list[str] = []
        self._nav = self._details = 0
        self._rows = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "nav":
            self._nav += 1
        elif tag == "details":
            self._details += 1
        elif tag == "a" and self._nav and a.get("href", "").startswith("#"):
            self.toc_links.append(a["href"][1:])
        elif tag == "section":
            self.sections.append(a.get("id", ""))
        elif tag == "table":
            self.tables.append({"class": a.get("class", ""), "folded": self._details > 0, "rows": 0})
        elif tag == "tr" and self.tables:
            self.tables[-1]["rows"] += 1

    def handle_endtag(self, tag: str) -> None:
        if tag == "nav":
            self._nav -= 1
        elif tag == "details":
            self._details -= 1


def _parse(path: Path) -> _Page:
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def test_contents_lists_every_section_and_each_link_lands(page):
    p = _parse(page)
    assert p.toc_links, "no table of contents"
    missing = [link for link in p.toc_links if link not in p.ids]
    assert not missing, f"contents links without a target: {missing}"
    assert set(p.sections) <= set(p.toc_links)  # every section is listed
    for name in ("table-i-layout", "pairwise-comparisons", "plots", "fig-accuracy-vs-throughput"):
        assert name in p.toc_links, name


def test_pairwise_comparisons_fold_to_best_and_baseline(page):
    text = page.read_text(encoding="utf-8")
    p = _parse(page)
    section = text[text.index('<section id="pairwise-comparisons">'):]
    section = section[:section.index("</section>")]
    summary, full = section.split("<details", 1)
    # One row per detector (header + 5), each against the best and against the baseline.
    assert summary.count("<tr") == 1 + len(DETECTORS)
    assert "Δ vs best [95 % CI]" in summary and "Δ vs corner-subpix [95 % CI]" in summary
    assert "Best RMSE px (Euclid.) (bold): corner-subpix." in summary and "Best F1 (bold): hsmt4ft." in summary
    # The full matrix, every pair for both metrics, only inside the collapsed block.
    assert full.count("<tr") == 1 + 2 * 10
    assert sum(t["folded"] for t in p.tables if t["rows"] == 1 + 2 * 10) == 1


def test_every_data_table_is_sortable(page):
    tables = _parse(page).tables
    data = [t for t in tables if t["rows"] > 1]
    assert data and all("sortable" in t["class"] for t in data if t["class"] != "")
    assert sum("sortable" in t["class"] for t in tables) >= 6


CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)

#: Appended to the page: clicks two headers and records what a reader would see.
PROBE = """<script>
window.addEventListener("load", function () {
  var out = {};
  function column(table, i) {
    return Array.prototype.map.call(table.tBodies[0].rows, function (r) { return r.cells[i].textContent.trim(); });
  }
  var table = document.querySelector("#all-metrics table.sortable");
  var heads = Array.prototype.map.call(table.tHead.rows[0].cells, function (h) { return h.textContent; });
  var rmse = heads.indexOf("RMSE px (Euclid.)"), det = heads.indexOf("Detector");
  out.before = column(table, det);
  table.tHead.rows[0].cells[rmse].click();
  out.ascending = column(table, rmse);
  out.ascending_detectors = column(table, det);
  out.aria = table.tHead.rows[0].cells[rmse].getAttribute("aria-sort");
  table.tHead.rows[0].cells[rmse].click();
  out.descending = column(table, rmse);
  table.tHead.rows[0].cells[det].click();
  out.by_name = column(table, det);
  out.dangling = Array.prototype.filter.call(document.querySelectorAll("nav.toc a"), function (a) {
    return !document.getElementById(a.getAttribute("href").slice(1));
  }).map(function (a) { return a.getAttribute("href"); });
  var pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install -y chromium)")
def test_sorting_in_a_browser_reorders_rows(page, tmp_path):
    probe = tmp_path / "probe.html"
    probe.write_text(page.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"), encoding="utf-8")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           "--virtual-time-budget=5000", "--dump-dom", probe.as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    found = re.search(r'<pre id="probe">(.*?)</pre>', done.stdout, re.S)
    assert found, f"the probe did not run: {done.stderr[-2000:]}"
    got = json.loads(found.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert got["dangling"] == []
    assert got["before"] == list(DETECTORS)  # the report's order until a click
    values = [float(v) for v in got["ascending"]]
    assert values == sorted(values) and got["aria"] == "ascending"
    assert got["ascending_detectors"][0] == "corner-subpix" and got["ascending_detectors"][-1] == "harris"
    assert [float(v) for v in got["descending"]] == sorted(values, reverse=True)
    assert got["by_name"] == sorted(DETECTORS)
