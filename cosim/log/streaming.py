"""A run's ticks read batch by batch, and exact order statistics of streamed values in bounded memory.

What ``cosim run`` prints after a run (the summary table, the story) must not hold a long run's tick log in
memory (issue 16: the process's peak RSS for a 600 s run within 10 % of a 60 s run's). :class:`TickSource`
yields the few columns a statistic needs in batches of at most :data:`BATCH_ROWS` rows, from ticks.parquet
(``ParquetFile.iter_batches``), from the raw parts of a run killed hard, or from a DataFrame already in memory
(the report's). Sums, counts and extremes merge across batches; medians and percentiles come from
:func:`order_statistics`, which is *exact* (the value ``np.sort(x)[k]`` gives) at bounded memory: it narrows the
interval holding each wanted rank with a histogram per pass (in an order-preserving integer image of the
floats, so at most six passes narrow any interval to one float) and keeps the values themselves only once
that interval holds at most :data:`KEEP_MAX` of them. Each pass re-reads the columns (cheap: a 600 s run's
story columns read in tens of ms). What stays: the Parquet footer (~15 kB per 10 000-row group).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

BATCH_ROWS = 10_000  # one row group of ticks.parquet (cosim.log.parts.ROWS_PER_GROUP)
BINS = 4096  # histogram bins per wanted rank and pass
KEEP_MAX = 16_384  # values kept per wanted rank (128 kB) once its interval is this narrow


@dataclass
class Batch:
    """Some consecutive ticks: ``start`` is the first one's row number in the whole log."""

    start: int
    cols: dict[str, np.ndarray]
    cache: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(next(iter(self.cols.values()))) if self.cols else 0

    def rows(self) -> np.ndarray:
        """Row numbers of this batch in the whole log."""
        return np.arange(self.start, self.start + len(self))


class TickSource:
    """The ticks of one run, read on demand; ``columns`` and ``len()`` come from the footer or the parts'
    schema. Built from a run directory, or from a DataFrame (then batches are slices of it)."""

    def __init__(self, run_dir: Path | None = None, frame: Any = None, columns: list[str] | None = None) -> None:
        from cosim.log import column_names, parts

        if frame is None and run_dir is not None and not (run_dir / "ticks.parquet").exists() \
                and not any((run_dir / parts.PARTS_DIR).glob("part-*.rows")):
            raise FileNotFoundError(f"{run_dir}: no ticks.parquet and no parts: not a run directory?")
        self.run_dir, self.frame = run_dir, frame
        names = list(frame.columns) if frame is not None else column_names(run_dir) if run_dir else []
        self.columns = [c for c in names if columns is None or c in columns]
        self._rows: int | None = len(frame) if frame is not None else None
        if frame is None and run_dir is not None and (run_dir / "ticks.parquet").exists():
            self._rows = _open(run_dir / "ticks.parquet").metadata.num_rows  # reads the footer: corrupt?

    def __len__(self) -> int:
        if self._rows is None:
            self._rows = sum(len(b) for b in self.batches(self.columns[:1]))
        return self._rows

    def batches(self, columns: Sequence[str]) -> Iterator[Batch]:
        """The log in order, as numpy arrays of ``columns`` (those it has); strings as object arrays."""
        names = [c for c in dict.fromkeys(columns) if c in self.columns]
        start = 0
        for table in self._tables(names):
            if table.num_rows:
                yield Batch(start, {c: _numpy(table.column(c)) for c in names})
                start += table.num_rows

    def _tables(self, names: list[str]) -> Iterator[Any]:
        if self.frame is not None:
            for k in range(0, len(self.frame), BATCH_ROWS):
                yield _FrameSlice(self.frame.iloc[k:k + BATCH_ROWS])
            return
        assert self.run_dir is not None
        merged = self.run_dir / "ticks.parquet"
        if merged.exists():
            yield from _open(merged).iter_batches(batch_size=BATCH_ROWS, columns=names, use_threads=False)
            return
        from cosim.log import parts

        for table in parts.tables(self.run_dir / parts.PARTS_DIR):  # a run killed hard: one part at a time
            yield table.select(names)


def _open(path: Path) -> pq.ParquetFile:
    """Without pre-buffering or reader threads: with them, reading a 600 s log's batches left ~45 MB more
    resident than a 60 s log's (~32 MB); without, ~19 MB for both. ``active`` as a dictionary: a handful of
    names per batch instead of a Python string per row."""
    plain = pq.ParquetFile(path, pre_buffer=False)
    if "active" not in plain.schema_arrow.names:
        return plain
    return pq.ParquetFile(path, pre_buffer=False, read_dictionary=["active"], metadata=plain.metadata)


class _FrameSlice:
    """A DataFrame slice with the two methods of an Arrow batch that :meth:`TickSource.batches` uses."""

    def __init__(self, frame: Any) -> None:
        self.frame, self.num_rows = frame, len(frame)

    def column(self, name: str) -> Any:
        return self.frame[name]


def _numpy(col: Any) -> np.ndarray:
    if isinstance(col, pa.ChunkedArray | pa.Array):
        if pa.types.is_dictionary(col.type):  # a few names, not a str object per row
            if isinstance(col, pa.ChunkedArray):
                col = col.combine_chunks()
            names = np.asarray([*col.dictionary.to_pylist(), None], dtype=object)
            return names[col.indices.fill_null(len(names) - 1).to_numpy(zero_copy_only=False)]
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            return np.asarray(col.to_pylist(), dtype=object)
        return np.asarray(col.to_numpy(zero_copy_only=False))
    values = col.to_numpy()
    return values.astype(str).astype(object) if values.dtype.kind in "OSU" else values


def as_source(ticks: Any) -> TickSource:
    """A TickSource as it is, a DataFrame wrapped in one."""
    return ticks if isinstance(ticks, TickSource) else TickSource(frame=ticks)


#: The values of one stream in a batch (already restricted to the stream's rows).
Values = Callable[[Batch], np.ndarray]


_MAGNITUDE = np.int64(0x7FFF_FFFF_FFFF_FFFF)


def float_keys(v: np.ndarray) -> np.ndarray:
    """An int64 per float64 in the same order (−0.0 and +0.0 alike): bins of equal width in these keys narrow any
    finite interval to a single float within ⌈64 / log2(BINS)⌉ passes, whatever the values' range."""
    bits = np.ascontiguousarray(v, dtype=np.float64).view(np.int64)
    return np.where(bits >= 0, bits, -(bits & _MAGNITUDE))


def _float_of(key: int) -> float:
    bits = key if key >= 0 else (-key) | -(1 << 63)
    return float(np.array([bits], dtype=np.int64).view(np.float64)[0])


@dataclass
class _Target:
    """One wanted rank of one stream: the rank-th smallest finite value has its key in [lo, hi) (see
    :func:`float_keys`), above ``below`` values; ``inside`` values lie in that interval."""

    rank: int
    lo: int
    hi: int
    below: int
    inside: int
    result: float | None = None
    hist: np.ndarray | None = None
    edges: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    seen: tuple[int, int] = (0, 0)  # the smallest and largest key inside [lo, hi) this pass
    kept: list[np.ndarray] = field(default_factory=list)

    def take(self, v: np.ndarray, keys: np.ndarray) -> None:
        inside = (keys >= self.lo) & (keys < self.hi)
        if self.hist is None:
            self.kept.append(v[inside])
        elif inside.any():
            k = keys[inside]
            self.seen = (min(self.seen[0], int(k.min())), max(self.seen[1], int(k.max())))
            bins = np.searchsorted(self.edges, k, "right") - 1
            self.hist += np.bincount(np.clip(bins, 0, BINS - 1), minlength=BINS)

    def settle(self) -> None:
        """After a pass: the exact value, or the one bin that holds it for the next pass."""
        r = self.rank - self.below
        if self.hist is None:
            self.result, self.kept = float(np.sort(np.concatenate(self.kept))[r]), []
            return
        cum = np.cumsum(self.hist)
        j = int(np.searchsorted(cum, r, "right"))
        self.below += int(cum[j - 1]) if j else 0
        self.inside = int(self.hist[j])  # the bin, narrowed to the keys seen (all of a tie: one float wide)
        self.lo, self.hi = max(int(self.edges[j]), self.seen[0]), min(int(self.edges[j + 1]), self.seen[1] + 1)
        if self.hi - self.lo == 1:  # one float wide
            self.result = _float_of(self.lo)

    def start_pass(self) -> None:
        self.kept = []
        self.hist = None if self.inside <= KEEP_MAX else np.zeros(BINS, dtype=np.int64)
        self.seen = (self.hi, self.lo)
        if self.hist is not None:  # Python ints: hi − lo may exceed int64
            self.edges = np.array([self.lo + j * (self.hi - self.lo) // BINS for j in range(BINS + 1)], np.int64)


@dataclass
class StreamStats:
    """What one pass learns of a stream: count, NaNs, infinities, the finite extremes, Σv² and max |v|
    (NaN-propagating, as ``np.mean(v**2)`` and ``np.max(np.abs(v))`` are)."""

    n: int = 0
    sumsq: float = 0.0
    absmax: float = -np.inf
    nan: int = 0
    neg_inf: int = 0
    pos_inf: int = 0
    lo: float = np.inf
    hi: float = -np.inf

    def add(self, v: np.ndarray) -> None:
        self.n += v.size
        if v.size:
            with np.errstate(over="ignore"):  # inf, as np.mean(v**2) gives
                self.sumsq += float(np.sum(v**2))
            self.absmax = float(np.maximum(self.absmax, np.max(np.abs(v))))
        self.nan += int(np.isnan(v).sum())
        self.neg_inf += int(np.isneginf(v).sum())
        self.pos_inf += int(np.isposinf(v).sum())
        finite = v[np.isfinite(v)]
        if finite.size:
            self.lo, self.hi = min(self.lo, float(finite.min())), max(self.hi, float(finite.max()))


@dataclass
class Passes:
    """How :func:`order_statistics` went: passes over the log and the most values held at once."""

    count: int = 0
    peak_kept: int = 0


def _key(x: float) -> int:
    return int(float_keys(np.array([x]))[0]) if np.isfinite(x) else 0


def stream_stats(source: TickSource, columns: Sequence[str], streams: Sequence[Values]) -> list[StreamStats]:
    """One pass: :class:`StreamStats` of each stream."""
    stats = [StreamStats() for _ in streams]
    for batch in source.batches(columns):
        for st, values in zip(stats, streams, strict=True):
            st.add(values(batch))
    return stats


def order_statistics(source: TickSource, columns: Sequence[str], streams: Sequence[Values],
                     ranks: Callable[[int], Sequence[int]],
                     passes: Passes | None = None) -> tuple[list[list[float]], list[StreamStats]]:
    """``np.sort(x)[r]`` for each rank ``r in ranks(len(x))`` of each stream's values ``x`` (NaN if ``x`` has a
    NaN, like ``np.median``), without holding ``x``: a pass for the counts, then histogram passes (see the
    module); also each stream's :class:`StreamStats`."""
    passes = passes if passes is not None else Passes()
    stats = stream_stats(source, columns, streams)
    passes.count += 1
    targets: list[list[_Target]] = []
    for st in stats:
        wanted = ranks(st.n)
        finite = st.n - st.nan - st.neg_inf - st.pos_inf
        row = []
        for r in wanted:
            t = _Target(r - st.neg_inf, _key(st.lo), _key(st.hi) + 1, 0, finite)
            if st.nan or not 0 <= r < st.n:
                t.result = np.nan
            elif r < st.neg_inf or r >= st.n - st.pos_inf:
                t.result = -np.inf if r < st.neg_inf else np.inf
            row.append(t)
        targets.append(row)
    open_ = [t for row in targets for t in row if t.result is None]
    while open_:
        for t in open_:
            t.start_pass()
        for batch in source.batches(columns):
            for values, row in zip(streams, targets, strict=True):
                if any(t.result is None for t in row):
                    v = values(batch)
                    keys = float_keys(v)
                    for t in row:
                        if t.result is None:
                            t.take(v, keys)
        passes.count += 1
        passes.peak_kept = max(passes.peak_kept, sum(sum(k.size for k in t.kept) for t in open_))
        for t in open_:
            t.settle()
        open_ = [t for t in open_ if t.result is None]
    return [[float(t.result) for t in row] for row in targets], stats  # type: ignore[arg-type]


def median_ranks(n: int) -> list[int]:
    """The ranks ``np.median`` averages (one for odd n)."""
    return [(n - 1) // 2, n // 2]


def median_of(values: list[float]) -> float:
    """``np.median`` from the values at :func:`median_ranks` (the same float: the mean of the middle pair)."""
    return float(np.median(np.asarray(values))) if values[0] != values[1] else float(values[0])


def percentile_ranks(n: int, q: float) -> tuple[list[int], float]:
    """The two ranks and the weight ``np.percentile(x, q)`` (linear) interpolates between."""
    virtual = float(np.true_divide(q, 100)) * (n - 1)
    below = int(np.floor(virtual))
    return [below, min(below + 1, n - 1)], virtual - below


def percentile_of(values: list[float], gamma: float) -> float:
    """``np.percentile`` from its two neighbours: numpy's own interpolation, on them alone."""
    return float(np.quantile(np.asarray(values), gamma))
