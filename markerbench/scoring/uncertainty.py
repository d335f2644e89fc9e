"""Bootstrap confidence intervals and paired comparisons, streamed from a run's predictions cache.

After a run, each detector's top candidate per test sample is in ``predictions/``. At
the row's threshold (chosen on the tune split, held fixed here) every sample is a true
positive, a false positive, a miss or a true negative, with an error for true positives.

Method: a Poisson bootstrap. Resample k gives every test sample s an independent
Poisson(1) weight w[k, s] (how many times s is drawn) and recomputes RMSE, per-axis RMSE,
median error, precision, recall and F1 from the weighted sums. The weights are streamed:
the caches are read in chunks and only per-resample sums are kept (true positives, false
positives, positives and squared errors per row; per pair of rows the weight of the
samples both matched and the squared errors of each over them; a weighted error
histogram per row for the median), so memory does not grow with the number of samples.

w[k, s] is a function of (seed, k, s) alone: resample k has its own counter-based
generator (Philox keyed by ``SeedSequence([seed, 7, k])``) and sample s takes the s-th
32-bit word of its stream, mapped to Poisson(1) by the inverse CDF (exact to 2^-32). So
the intervals do not depend on the chunk size, on how resamples are batched, or on how
many are asked for (the first 200 of 1,000 resamples are a 200-resample run).

The same weights serve every detector, so the difference between two detectors on one
resample is a *paired* bootstrap draw: its 2.5-97.5 % percentiles give the interval of
the difference, and a difference whose interval contains 0 is "inside the noise", never
a win. RMSE is compared on the samples both rows matched.

Unlike a class-stratified resample, the number of positives varies between resamples
(the split's 50/50 design holds in expectation only); this widens the intervals of
precision and F1 slightly and leaves those of the error metrics and recall about as
they were.

What the intervals cover: the sampling noise of the test set at fixed thresholds and
fixed options. They do not cover the noise of the threshold choice on the tune split,
of the option search, or of timing (throughput is reported as the median over repeats
with its IQR). No correction for multiple comparisons is applied.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from markerbench.running.predictions import cache_name
from markerbench.running.variants import display_name, row_key
from markerbench.scoring.metrics import HIST_BIN_PX

DEFAULT_RESAMPLES = 1000
DEFAULT_SEED = 0
LEVEL = 0.95
CHUNK = 16_384  # samples per step at most (a multiple of 8); the results do not depend on it
# Resamples weighted per vectorised step (memory: a few BLOCK x CHUNK arrays). The
# (BLOCK, chunk) @ (chunk, p) product runs with BLAS held to one thread (threadpoolctl): OpenBLAS
# threads it otherwise, which on a busy 2-core machine tripled its CPU time; single-threaded, 32
# resamples a step read the design once per 32 instead of per 8 (35 rows x 32,000 samples x 1,000
# resamples: 44 s -> 8 s for the products).
BLOCK = 32
STEP_BYTES = 16 * 2**20  # the per-chunk arrays of a step stay under this, whatever the number of rows
MAX_SAMPLES = 2_000_000  # for time, not memory: bootstrap at most this many samples per row (the first ones)
METRICS = ("rmse_px", "rmse_axis_px", "median_err_px", "precision", "recall", "f1")
COMPARED = (("rmse_px", "lower"), ("f1", "higher"))
METHOD = ("percentile Poisson bootstrap over test samples (every sample an independent Poisson(1) weight per "
          "resample, so the 50/50 class design holds in expectation rather than in every resample), thresholds "
          "and options held fixed; the same weights for every detector, so differences are paired")


# ----------------------------------------------------------------------------- reading the cache

class CacheReader:
    """Chunks of a predictions cache (a ``.npy`` of PATCH_DTYPE records, or such an array).

    Files are read with plain reads, not a memory map: every page a map touches stays in
    the process's resident set until it is unmapped, so streaming a 1,000,000-sample
    cache through one adds its ~50 MB to the peak.
    """

    def __init__(self, source: str | Path | np.ndarray, limit: int | None = None) -> None:
        self.array: np.ndarray | None = None
        self.path: Path | None = None
        if isinstance(source, np.ndarray):
            self.array = source
            self.dtype, total = source.dtype, len(source)
        else:
            self.path = Path(source)
            self.offset, self.dtype, total = _npy_layout(self.path)
        self.total = int(total)
        self.n = self.total if limit is None else min(self.total, int(limit))

    def read(self, start: int, stop: int) -> np.ndarray:
        """Records ``start .. stop-1`` (clipped to ``n``), a fresh (k,) array."""
        stop = min(stop, self.n)
        count = max(0, stop - start)
        if self.array is not None:
            return np.array(self.array[start : start + count])
        with open(self.path, "rb") as fh:  # type: ignore[arg-type]
            fh.seek(self.offset + start * self.dtype.itemsize)
            out = np.fromfile(fh, dtype=self.dtype, count=count)
        if len(out) != count:
            raise ValueError(f"{self.path}: truncated predictions cache ({start + len(out)} of {self.n} records)")
        return out

    def chunks(self, size: int = CHUNK) -> Iterator[tuple[int, np.ndarray]]:
        """(start, records) for consecutive chunks of at most ``size`` records."""
        for start in range(0, self.n, size):
            yield start, self.read(start, start + size)

    def digest(self, fields: Sequence[str]) -> str:
        """A hash of the given columns over the first ``n`` records (which samples, in which order)."""
        h = hashlib.blake2b(digest_size=16)
        for _, rec in self.chunks():
            for f in fields:
                h.update(np.ascontiguousarray(rec[f]).tobytes())
            del rec  # before the next chunk is read
        return h.hexdigest()


def _npy_layout(path: Path) -> tuple[int, np.dtype, int]:
    """(data offset in bytes, dtype, length) of a one-dimensional C-order ``.npy`` file."""
    fmt = np.lib.format
    with open(path, "rb") as fh:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        else:  # newer header versions: let numpy parse them
            arr = np.load(path, mmap_mode="r")
            return int(arr.offset), arr.dtype, len(arr)
        offset = fh.tell()
    if len(shape) != 1 or (fortran and shape[0] > 1):
        raise ValueError(f"{path}: expected a one-dimensional record array, got shape {shape}")
    return offset, dtype, int(shape[0])


def lockstep(readers: Sequence[CacheReader], size: int) -> Iterator[tuple[int, list[np.ndarray]]]:
    """(start, [records of each reader]) over the same samples of readers of equal ``n``."""
    n = readers[0].n
    for start in range(0, n, size):
        yield start, [r.read(start, start + size) for r in readers]


# ----------------------------------------------------------------------------- Poisson weights

def _poisson_thresholds() -> np.ndarray:
    """(K,) uint64: floor(P(X <= k) * 2^32) for X ~ Poisson(1), while it still grows below 2^32."""
    out: list[int] = []
    cdf, p = 0.0, math.exp(-1.0)
    for k in range(64):
        cdf += p
        p /= k + 1
        t = math.floor(cdf * 2**32)
        if t >= 2**32 or (out and t <= out[-1]):
            break
        out.append(t)
    return np.array(out, dtype=np.uint64)


_THRESHOLDS = _poisson_thresholds()  # weight(u) = #{k: T[k] <= u} for a uniform 32-bit word u


def _lookup() -> np.ndarray:
    # The weight of every 32-bit word from its top 16 bits, -1 for the 13 cells a threshold cuts
    # (those few words, 2e-4 of them, go through the full search).
    top = np.arange(1 << 16, dtype=np.uint64) << np.uint64(16)
    lo = np.searchsorted(_THRESHOLDS, top, side="right")
    hi = np.searchsorted(_THRESHOLDS, top | np.uint64(0xFFFF), side="right")
    return np.where(lo == hi, lo, -1).astype(np.float64)


_LOOKUP = _lookup()


def resample_keys(seed: int, resamples: int) -> np.ndarray:
    """(resamples, 2) uint64 Philox keys; resample k's key depends on (seed, k) alone."""
    keys = np.empty((resamples, 2), dtype=np.uint64)
    for k in range(resamples):
        keys[k] = np.random.SeedSequence([int(seed), 7, k]).generate_state(2, np.uint64)
    return keys


def poisson_weights(keys: np.ndarray, start: int, m: int) -> np.ndarray:
    """(len(keys), m) float64 Poisson(1) weights of samples ``start .. start+m-1``, a row per resample key.

    Sample s of resample k is the s-th 32-bit word of ``Philox(key=keys[k])`` (the low then
    the high half of each 64-bit output): a counter of c skips 4c outputs, i.e. 8c samples,
    so ``start`` must be a multiple of 8 and any chunking gives the same weights.
    """
    if start % 8:
        raise ValueError(f"chunks must start at a multiple of 8 samples, got {start}")
    words = (m + 1) // 2
    u = np.empty((len(keys), 2 * words), dtype=np.uint32)
    for b, key in enumerate(keys):
        raw = np.random.Philox(key=key, counter=start // 8).random_raw(words)
        u[b] = raw.astype("<u8", copy=False).view("<u4")
    if u.shape[1] != m:
        u = np.ascontiguousarray(u[:, :m])
    w = _LOOKUP[u >> np.uint32(16)]
    flat = np.flatnonzero(w.reshape(-1) < 0)  # the rare words in a cell a threshold cuts
    if flat.size:
        w.reshape(-1)[flat] = np.searchsorted(_THRESHOLDS, u.reshape(-1)[flat].astype(np.uint64), side="right")
    return w


# ----------------------------------------------------------------------------- one row's outcomes

def _n_bins(radius: float) -> int:
    return math.ceil(radius / HIST_BIN_PX) + 1  # as PatchScorer's histogram


class _Outcome:
    """One chunk of one row: (k,) float64 ``tp``, ``fp``, ``e2`` (0 off true positives), and the
    true positives' indices ``tp_idx`` (t,) with their 1e-4 px bins ``bins`` (t,)."""

    __slots__ = ("bins", "e2", "fp", "tp", "tp_idx")

    def __init__(self, tp: np.ndarray, fp: np.ndarray, e2: np.ndarray, tp_idx: np.ndarray, bins: np.ndarray):
        self.tp, self.fp, self.e2, self.tp_idx, self.bins = tp, fp, e2, tp_idx, bins


class _Row:
    """One results row at its threshold, read chunk by chunk from its predictions cache.

    ``source`` is the cache file or a (N,) PATCH_DTYPE array; at most ``max_samples`` (the
    first) samples are used. Construction reads them once for the grouping key (which
    samples, which classes) and the full-sample sums and median.
    """

    def __init__(self, row: Mapping[str, Any], source: str | Path | np.ndarray, radius: float,
                 max_samples: int | None = None) -> None:
        self.row = row
        self.reader = CacheReader(source, max_samples)
        self.n = self.reader.n
        self.truncated = self.reader.total > self.n
        self.radius = float(radius)
        self.position_only = bool(row.get("constant_score"))
        thr = row.get("threshold")
        self.threshold = -math.inf if thr is None or self.position_only else float(thr)
        self.n_bins = _n_bins(self.radius)
        h = hashlib.blake2b(digest_size=16)
        hist = np.zeros(self.n_bins, dtype=np.int64)
        tp = fp = pos = 0
        e2 = 0.0
        for _, rec in self.reader.chunks():
            h.update(np.ascontiguousarray(rec["index"]).tobytes())
            h.update(np.ascontiguousarray(rec["has_gt"]).astype(bool).tobytes())
            o = self.outcome(rec)
            tp += int(o.tp_idx.size)
            fp += int(o.fp.sum())
            pos += int(np.count_nonzero(rec["has_gt"]))
            e2 += float(o.e2.sum())
            hist += np.bincount(o.bins, minlength=self.n_bins)
            del rec, o  # before the next chunk is read
        self.digest = h.hexdigest()
        self.point_sums = (float(tp), float(fp), float(pos), e2)
        cdf = np.cumsum(hist)
        # PatchScorer's median: the first bin where the count reaches half the true positives
        self.median_bin = int(np.argmax(2 * cdf >= tp)) if tp else -1

    def outcome(self, rec: np.ndarray) -> _Outcome:
        """The chunk's outcomes at the row's threshold (same rules as PatchScorer)."""
        has_gt = np.asarray(rec["has_gt"], dtype=bool)
        has_pred = np.asarray(rec["has_pred"], dtype=bool)
        called = has_pred & (np.asarray(rec["score"]) >= self.threshold)
        dx, dy = rec["x"] - rec["gt_x"], rec["y"] - rec["gt_y"]
        e2 = np.where(has_gt & has_pred, dx * dx + dy * dy, np.inf)
        hit = called & (e2 <= self.radius * self.radius)
        fp = called & ~hit
        if self.position_only:
            fp &= has_gt
        tp_idx = np.flatnonzero(hit)
        bins = np.minimum((np.sqrt(e2[tp_idx]) / HIST_BIN_PX).astype(np.int64), self.n_bins - 1)
        return _Outcome(hit.astype(np.float64), fp.astype(np.float64), np.where(hit, e2, 0.0), tp_idx, bins)

    @property
    def key(self) -> tuple:
        """Rows with equal keys share their samples (and so their bootstrap weights)."""
        return (self.row.get("dataset"), self.row.get("split"), self.n, self.digest)


# ----------------------------------------------------------------------------- the median

class _MedianHist:
    """Per-resample weighted histogram of one row's true-positive errors on 1e-4 px bins, bounded.

    A full (resamples, 40,001) histogram would be 320 MB at 1,000 resamples, so two levels:
    ``coarse`` (R, n_coarse) over bins of ``per`` fine bins (per ~ sqrt(40,001)), and
    ``window`` (R, w, per): the fine bins of the ``w`` <= 3 coarse bins around the
    full-sample median, where nearly every resample's median falls. Resamples whose median
    falls elsewhere get their coarse bin's fine counts in a second pass (``refine``). The
    result equals the lower weighted median of the binned errors, as PatchScorer's.
    """

    def __init__(self, row: _Row, resamples: int) -> None:
        self.per = math.ceil(math.sqrt(row.n_bins))
        self.n_coarse = math.ceil(row.n_bins / self.per)
        c0 = max(row.median_bin, 0) // self.per
        self.lo, self.hi = max(c0 - 1, 0), min(c0 + 2, self.n_coarse)
        dtype = np.int32 if 16 * row.n < 2**31 else np.int64  # weights are at most 13 per sample
        self.coarse = np.zeros((resamples, self.n_coarse), dtype=dtype)
        self.window = np.zeros((resamples, self.hi - self.lo, self.per), dtype=dtype)
        self.dtype = dtype

    def prepare(self, o: _Outcome) -> tuple:
        """Sorted true positives of a chunk and the run boundaries ``np.add.reduceat`` needs."""
        order = np.argsort(o.bins, kind="stable")
        idx, bins = o.tp_idx[order], o.bins[order]
        coarse = bins // self.per
        starts = np.flatnonzero(np.r_[True, coarse[1:] != coarse[:-1]]) if idx.size else np.zeros(0, np.intp)
        a, b = np.searchsorted(bins, [self.lo * self.per, self.hi * self.per])
        win = bins[a:b] - self.lo * self.per
        wstarts = np.flatnonzero(np.r_[True, win[1:] != win[:-1]]) if win.size else np.zeros(0, np.intp)
        return idx, starts, coarse[starts], a, b, wstarts, win[wstarts]

    def add(self, k0: int, w: np.ndarray, prep: tuple) -> None:
        """Add the weights ``w`` (B, k) of resamples k0 .. k0+B-1 over one chunk."""
        idx, starts, ucoarse, a, b, wstarts, ufine = prep
        if idx.size == 0:
            return
        ws = w[:, idx]  # (B, t)
        k1 = k0 + w.shape[0]
        self.coarse[k0:k1][:, ucoarse] += np.add.reduceat(ws, starts, axis=1).astype(self.dtype)
        if b > a:
            sums = np.add.reduceat(ws[:, a:b], wstarts, axis=1).astype(self.dtype)
            view = self.window[k0:k1].reshape(k1 - k0, -1)
            view[:, ufine] += sums

    def locate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(total (R,), median coarse bin (R,), weight below that bin (R,)) from the coarse histogram."""
        cum = np.cumsum(self.coarse, axis=1, dtype=np.int64)
        total = cum[:, -1]
        cbin = np.argmax(2 * cum >= total[:, None], axis=1)
        below = np.where(cbin > 0, cum[np.arange(len(cum)), np.maximum(cbin - 1, 0)], 0)
        return total, cbin, below

    def unresolved(self) -> np.ndarray:
        """Resamples whose median's coarse bin is outside the window."""
        total, cbin, _ = self.locate()
        return np.flatnonzero((total > 0) & ((cbin < self.lo) | (cbin >= self.hi)))

    def medians(self, refined: Mapping[int, np.ndarray] | None = None) -> np.ndarray:
        """(R,) medians in px (NaN where a resample holds no true positive); ``refined``: fine
        counts (per,) of the median's coarse bin for the unresolved resamples."""
        total, cbin, below = self.locate()
        out = np.full(total.size, np.nan)
        inside = (cbin >= self.lo) & (cbin < self.hi)
        fine = np.zeros((total.size, self.per), dtype=np.int64)
        rows = np.flatnonzero(inside)
        fine[rows] = self.window[rows, cbin[rows] - self.lo]
        for k, counts in (refined or {}).items():
            fine[k] = counts
        cum = below[:, None] + np.cumsum(fine, axis=1)
        t = np.argmax(2 * cum >= total[:, None], axis=1)
        ok = total > 0
        out[ok] = (cbin[ok] * self.per + t[ok] + 0.5) * HIST_BIN_PX
        return out


def _refine(row: _Row, hist: _MedianHist, keys: np.ndarray, ks: np.ndarray, size: int) -> dict[int, np.ndarray]:
    """Second pass for resamples ``ks``: fine counts (per,) of each one's median coarse bin."""
    _, cbin, _ = hist.locate()
    counts = np.zeros((ks.size, hist.per), dtype=np.int64)
    for start, rec in row.reader.chunks(size):
        o = row.outcome(rec)
        if o.tp_idx.size == 0:
            continue
        coarse = o.bins // hist.per
        for b0 in range(0, ks.size, BLOCK):
            sel = ks[b0 : b0 + BLOCK]
            ws = poisson_weights(keys[sel], start, len(rec))[:, o.tp_idx]  # (B, t)
            target = cbin[sel]
            mine = coarse[None, :] == target[:, None]
            r, c = np.nonzero(mine)
            flat = r * hist.per + (o.bins[c] - target[r] * hist.per)
            counts[b0 : b0 + sel.size] += np.bincount(flat, weights=ws[r, c], minlength=sel.size * hist.per
                                                      ).reshape(sel.size, hist.per).astype(np.int64)
            del ws, mine, r, c, flat
        del rec, o  # before the next chunk is read
    return {int(k): counts[i] for i, k in enumerate(ks)}


# ----------------------------------------------------------------------------- the bootstrap

def _metrics(tp: np.ndarray, fp: np.ndarray, pos: np.ndarray, e2: np.ndarray) -> dict[str, np.ndarray]:
    with np.errstate(divide="ignore", invalid="ignore"):
        rmse = np.where(tp > 0, np.sqrt(e2 / np.maximum(tp, 1)), np.nan)
        fn = pos - tp
        return {
            "rmse_px": rmse,
            "rmse_axis_px": rmse / math.sqrt(2),
            "precision": np.where(tp + fp > 0, tp / (tp + fp), np.nan),
            "recall": np.where(pos > 0, tp / pos, np.nan),
            "f1": np.where(2 * tp + fp + fn > 0, 2 * tp / (2 * tp + fp + fn), np.nan),
        }


def _design(outs: Sequence[_Outcome], has_gt: np.ndarray) -> np.ndarray:
    """(k, 3d + 1 + 2d^2): per row tp, fp, e2; has_gt; per pair (i, j) tp_i*tp_j, then e2_i*tp_j."""
    d = len(outs)
    tp = np.stack([o.tp for o in outs], axis=1)  # (k, d)
    e2 = np.stack([o.e2 for o in outs], axis=1)
    cols = [np.stack([o.tp, o.fp, o.e2], axis=1) for o in outs]
    cols.append(has_gt.astype(np.float64)[:, None])
    cols.append((tp[:, :, None] * tp[:, None, :]).reshape(-1, d * d))
    cols.append((e2[:, :, None] * tp[:, None, :]).reshape(-1, d * d))  # e2_i is 0 where i missed
    return np.concatenate(cols, axis=1)


def _chunk_size(d: int) -> int:
    """Samples per step: CHUNK, fewer when many rows would make the step's arrays exceed STEP_BYTES."""
    per_sample = 8 * (3 * d + 1 + 2 * d * d) + 200 * d + 24 * BLOCK  # design row, records and outcomes, weights
    return max(8, min(CHUNK, STEP_BYTES // per_sample) // 8 * 8)


def bootstrap(rows: Sequence[_Row], resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED,
              chunk: int | None = None) -> dict[str, np.ndarray]:
    """Resampled metrics: {metric: (resamples, len(rows))}; rows must share their samples.

    Also ``"pair_rmse"`` (resamples, d, d): entry [:, i, j] is row i's rmse_px over the
    samples rows i and j both matched (the paired comparison's common subset), with its
    full-sample value ``"pair_rmse_point"`` (d, d) and ``"n_both"`` (d, d), the number of
    samples both matched. ``chunk`` (a multiple of 8) changes the memory, not the result.
    """
    d = len(rows)
    n = rows[0].n
    if any(r.n != n for r in rows):
        raise ValueError("bootstrap rows must share their samples")
    size = _chunk_size(d) if chunk is None else int(chunk)
    if size % 8:
        raise ValueError(f"chunk must be a multiple of 8, got {size}")
    keys = resample_keys(seed, resamples)
    width = 3 * d + 1 + 2 * d * d
    sums = np.zeros((resamples, width))
    unit = np.zeros(width)
    hists = [_MedianHist(r, resamples) for r in rows]
    with threadpool_limits(limits=1, user_api="blas"):
        _accumulate(rows, hists, keys, sums, unit, size, resamples)
    out = {m: np.empty((resamples, d)) for m in METRICS}
    pos = sums[:, 3 * d]
    for j, (r, h) in enumerate(zip(rows, hists)):
        m = _metrics(sums[:, 3 * j], sums[:, 3 * j + 1], pos, sums[:, 3 * j + 2])
        for key, value in m.items():
            out[key][:, j] = value
        ks = h.unresolved()
        out["median_err_px"][:, j] = h.medians(_refine(r, h, keys, ks, size) if ks.size else None)
    both = sums[:, 3 * d + 1 : 3 * d + 1 + d * d].reshape(resamples, d, d)
    err = sums[:, 3 * d + 1 + d * d :].reshape(resamples, d, d)
    out["pair_rmse"] = _pair_rmse(both, err)
    out["pair_rmse_point"] = _pair_rmse(unit[None, 3 * d + 1 : 3 * d + 1 + d * d].reshape(1, d, d),
                                        unit[None, 3 * d + 1 + d * d :].reshape(1, d, d))[0]
    out["n_both"] = np.rint(unit[3 * d + 1 : 3 * d + 1 + d * d].reshape(d, d)).astype(np.int64)
    return out


def _accumulate(rows: Sequence[_Row], hists: Sequence[_MedianHist], keys: np.ndarray, sums: np.ndarray,
                unit: np.ndarray, size: int, resamples: int) -> None:
    """Stream the rows' caches chunk by chunk into ``sums`` (resamples, width), ``unit`` (width,)
    and the median histograms (all in place)."""
    for start, recs in lockstep([r.reader for r in rows], size):
        outs = [r.outcome(rec) for r, rec in zip(rows, recs)]
        x = _design(outs, np.asarray(recs[0]["has_gt"], dtype=bool))
        unit += x.sum(axis=0)
        preps = [h.prepare(o) for h, o in zip(hists, outs)]
        del recs
        for k0 in range(0, resamples, BLOCK):
            w = poisson_weights(keys[k0 : k0 + BLOCK], start, len(x))
            sums[k0 : k0 + len(w)] += w @ x
            for h, p in zip(hists, preps):
                h.add(k0, w, p)
            del w
        del x, outs, preps  # before the next chunk is read, so two chunks never coexist


def _pair_rmse(both: np.ndarray, err: np.ndarray) -> np.ndarray:
    """(b, d, d): [k, i, j] = row i's rmse over the samples rows i and j both matched, from the
    weighted count ``both`` (b, d, d) of those samples and row i's squared errors ``err`` over them."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(both > 0, np.sqrt(err / np.maximum(both, 1e-300)), np.nan)


def point(r: _Row) -> dict[str, float | None]:
    """The full-sample metrics, computed the way the bootstrap computes them."""
    tp, fp, pos, e2 = r.point_sums
    m = _metrics(np.float64(tp), np.float64(fp), np.float64(pos), np.float64(e2))
    out = {k: _f(v) for k, v in m.items()}
    out["median_err_px"] = (r.median_bin + 0.5) * HIST_BIN_PX if r.median_bin >= 0 else None
    return out


def _f(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _interval(values: np.ndarray) -> list[float] | None:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None
    lo, hi = np.percentile(v, [100 * (1 - LEVEL) / 2, 100 * (1 + LEVEL) / 2])
    return [float(lo), float(hi)]


def _decision_metric(metric: str) -> bool:
    return metric in ("precision", "f1")


def compare(rows: Sequence[_Row], boot: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """Paired comparisons of every pair of ok, non-oracle rows on rmse_px and f1.

    RMSE is compared on the samples both rows matched (their count is ``n_both``), never
    over each row's own matches. A row flagged ``low_recall`` (scoring/coverage.py) is never
    called better on RMSE: it may be more precise on what it found, which is said instead.
    """
    return paired_comparisons([r.row for r in rows], [point(r) for r in rows], [r.position_only for r in rows], boot)


def paired_comparisons(rows: Sequence[Mapping[str, Any]], points: Sequence[Mapping[str, float | None]],
                       position_only: Sequence[bool], boot: Mapping[str, np.ndarray],
                       unit: str = "samples") -> list[dict[str, Any]]:
    """The comparison entries of :func:`compare`, for any resampling unit (shared with frame mode).

    ``rows``: the d results rows; ``points``: their full-sample metrics; ``boot``: as
    :func:`bootstrap` returns (``METRICS`` (R, d), ``pair_rmse`` (R, d, d),
    ``pair_rmse_point`` (d, d), ``n_both`` (d, d)); ``unit``: what ``n_both`` counts.
    """
    out = []
    pair_point = boot["pair_rmse_point"]
    n_both = boot["n_both"]
    for metric, better in COMPARED:
        for i in range(len(rows)):
            for j in range(i + 1, len(rows)):
                a, b = rows[i], rows[j]
                if a.get("oracle") or b.get("oracle"):
                    continue
                if _decision_metric(metric) and (position_only[i] or position_only[j]):
                    continue
                paired = metric == "rmse_px"
                if paired:
                    pa, pb = _f(pair_point[i, j]), _f(pair_point[j, i])
                    diff = boot["pair_rmse"][:, i, j] - boot["pair_rmse"][:, j, i]
                else:
                    pa, pb = points[i][metric], points[j][metric]
                    diff = boot[metric][:, i] - boot[metric][:, j]
                if pa is None or pb is None:
                    continue
                ci = _interval(diff)
                if ci is None:
                    continue
                a_wins = ci[1] < 0 if better == "lower" else ci[0] > 0
                b_wins = ci[0] > 0 if better == "lower" else ci[1] < 0
                finite = diff[np.isfinite(diff)]
                p_a = float(np.mean(finite < 0 if better == "lower" else finite > 0)) if finite.size else None
                name_a = display_name(str(a["detector"]), a.get("variant"))
                name_b = display_name(str(b["detector"]), b.get("variant"))
                verdict = "A better" if a_wins else "B better" if b_wins else "inside the noise"
                winner = name_a if a_wins else name_b if b_wins else None
                note = None
                if paired and winner is not None:
                    if (a if a_wins else b).get("low_recall"):
                        note = (f"{winner} is more precise on the {int(n_both[i, j]):,} {unit} both matched, but "
                                "its recall is far below the best, so it is not called better")
                        verdict, winner = "not called: low recall", None
                entry = {
                    "metric": metric, "better": better, "a": name_a, "b": name_b,
                    "a_key": row_key(a), "b_key": row_key(b), "dataset": a.get("dataset"),
                    "a_value": pa, "b_value": pb, "delta": pa - pb, "ci": ci,
                    "verdict": verdict, "winner": winner, "p_a_better": p_a,
                }
                if paired:
                    entry["n_both"] = int(n_both[i, j])
                    entry["on"] = f"{unit} both matched"
                if note:
                    entry["note"] = note
                out.append(entry)
    return out


def add_uncertainty(doc: dict[str, Any], pred_dir: str | Path, resamples: int = DEFAULT_RESAMPLES,
                    seed: int = DEFAULT_SEED, max_samples: int = MAX_SAMPLES) -> dict[str, Any]:
    """Add ``*_ci`` to every ok row, ``comparisons`` and ``bootstrap`` to ``doc`` (in place)."""
    pred_dir = Path(pred_dir)
    radius = float((doc.get("config") or {}).get("radius_px") or 4.0)
    info: dict[str, Any] = {"resamples": int(resamples), "seed": int(seed), "level": LEVEL, "method": METHOD,
                            "metrics": list(METRICS), "compared": [m for m, _ in COMPARED]}
    if resamples <= 0:
        info["skipped"] = "disabled (--bootstrap 0)"
        doc["bootstrap"] = info
        return doc
    groups: dict[tuple, list[_Row]] = {}
    truncated = False
    for row in doc.get("results") or []:
        if row.get("status") != "ok":
            continue
        path = pred_dir / cache_name(row_key(row), str(row["dataset"]), str(row["split"]))
        if not path.exists():
            continue
        r = _Row(row, path, radius, max_samples)
        truncated |= r.truncated
        groups.setdefault(r.key, []).append(r)
    comparisons: list[dict[str, Any]] = []
    for rows in groups.values():
        boot = bootstrap(rows, resamples, seed)
        for j, r in enumerate(rows):
            for m in METRICS:
                value = r.row.get(m)
                r.row[f"{m}_ci"] = None if value is None else _interval(boot[m][:, j])
        comparisons += compare(rows, boot)
    if truncated:
        info["note"] = f"bootstrapped on the first {max_samples:,} samples of each row"
    if not groups:
        info["skipped"] = "no predictions cache"
    doc["bootstrap"] = info
    doc["comparisons"] = comparisons
    return doc
