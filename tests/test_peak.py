"""The measured fp32 peak behind the report's GFLOP/s shares."""

import numpy as np

from markerbench import Detections, Detector
from markerbench.running import peak
from markerbench.reporting.tables import gflops_note
from markerbench.running.runner import effective_gflops


class _Net(Detector):
    name = "net"
    macs_per_image = 1_000_000

    def detect(self, image: np.ndarray) -> Detections:
        return Detections.empty()


def test_single_thread_peak_is_measured_and_plausible():
    g = peak.gflops_per_thread()
    # any CPU of the last decade does more than 1 and no core does 10 TFLOP/s of fp32
    assert g is not None and 1.0 < g < 10_000.0
    assert peak.gflops_per_thread() == g  # measured once per process


def test_peak_scales_with_the_threads_a_row_used_up_to_the_usable_cpus():
    one = peak.peak_gflops(1)
    cpus = peak.usable_cpus()
    assert peak.peak_gflops(None) == one * cpus
    assert peak.peak_gflops(cpus + 7) == one * cpus  # more threads than CPUs add no arithmetic


def test_effective_gflops_share_is_of_the_rows_threads():
    row = {"fps_single": 1000.0, "fps_batch": 4000.0, "threads": 1}
    out = effective_gflops(_Net(), row)
    assert out["gflops_effective"] == 2.0 * 1_000_000 * 4000.0 / 1e9  # the better of the two rates
    assert out["peak_gflops"] == peak.peak_gflops(1)
    assert out["peak_fraction"] == out["gflops_effective"] / out["peak_gflops"]
    assert "single-thread" in out["peak_how"]
    assert effective_gflops(_Net(), {"fps_single": None, "fps_batch": None}) == {}


def test_report_note_names_the_measured_peak_or_the_old_assumption():
    rows = [{"gflops_effective": 8.0, "peak_gflops": 150.2, "peak_how": peak.peak_how()},
            {"gflops_effective": 9.0, "peak_gflops": 300.4, "peak_how": peak.peak_how()}]
    note = gflops_note(rows)
    assert "150 / 300 GFLOP/s" in note and "single-thread float32 numpy matmul" in note
    old = gflops_note([{"gflops_effective": 8.0, "peak_gflops_assumed": 224.0}])
    assert "assumed fp32 peak of 224" in old
    assert "could not be measured" in gflops_note([{"gflops_effective": 8.0}])
