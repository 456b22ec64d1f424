"""Reading a diagnostics recording (.rrd) back: the one module that knows rerun's read API.

That API changes between rerun versions (``rerun.dataframe`` until 0.2x, gone in 0.41);
this module is written against rerun-sdk 0.41, where ``rerun.chunk.RrdReader(path)``
lists the stores of a file (``recordings()``, ``blueprints()``) and ``stream(store=...)``
yields its chunks, each convertible to a pyarrow ``RecordBatch``: a ``RowId`` column
(16-byte TUIDs, big-endian), one column per timeline (``time``: ``duration[ns]``,
``wall_time``: ``timestamp[ns]``, ``cmd_seq``: ``int64``) and one ``list<...>`` column per
component (``"Scalars:scalars"``, ``"TextLog:text"``, or the bare name of an ``AnyValues``
field such as ``"event"``). The rows of a chunk come sorted by ``time`` (not in the order
they were logged). The same reading works with rerun-sdk 0.46 (the version
constraints.txt pins).
The DataFrame query API (``ChunkStore.reader``) needs the ``[catalog]`` extra
(datafusion) and is not used. Everything above this module sees plain numpy arrays.

Times come back on the service clock, as the messages carry them: a recording's ``time``
timeline starts at 0 at the service's start, and its static ``clock`` entity holds the
service clock there (``origin_ns``), which :class:`Recording` adds back. A recording
without it (made before the timelines moved to 0) reads as it was written.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from service.diagnostics.schema import CLOCK_ENTITY, SEQ_TIMELINE, TIMELINE, WALL_TIMELINE

ROW_ID = "rerun.controls.RowId"


@dataclass(frozen=True)
class Series:
    """The rows of one component of one entity, in time order (ties: in log order).

    ``t_ns``: (N,) service-clock times [ns] (the ``time`` timeline plus the recording's
    origin); ``values``: (N, k) floats when every row holds k numbers, else a list of
    per-row Python values.
    """

    entity: str
    component: str
    t_ns: NDArray[np.int64]
    values: Any
    seq: NDArray[np.int64] | None = None  # the rows' ``cmd_seq``, where they have one
    wall_ns: NDArray[np.int64] | None = None  # the rows' ``wall_time`` [ns since 1970, UTC]

    @property
    def t(self) -> NDArray[np.float64]:
        """Times [s]."""
        return np.asarray(self.t_ns * 1e-9, dtype=np.float64)

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class View:
    """One view of the blueprint stored in the file."""

    kind: str  # rerun's class identifier, e.g. "3D", "TimeSeries", "TextLog"
    name: str | None
    origin: str | None


@dataclass
class _Parts:
    row_ids: list[NDArray[Any]] = field(default_factory=list)
    t_ns: list[NDArray[np.int64]] = field(default_factory=list)
    seq: list[NDArray[np.int64]] = field(default_factory=list)
    wall: list[NDArray[np.int64]] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)


class Recording:
    """A whole .rrd file read into memory: its first recording store and its blueprint."""

    def __init__(self, path: str | Path) -> None:
        from rerun.chunk import RrdReader  # rerun 0.41

        self.path = Path(path)
        with warnings.catch_warnings():
            # Our recordings are written without a footer (diagnostics.writer.open_recording):
            # rerun says so on every read; a whole-file read loses nothing by it.
            warnings.filterwarnings("ignore", message=".*footer.*")
            reader = RrdReader(str(self.path))
        stores = reader.recordings()
        if not stores:
            raise ValueError(f"{self.path}: no recording in the file")
        store = stores[0]
        self.application_id: str = store.application_id
        self.recording_id: str = store.recording_id
        self._temporal: dict[tuple[str, str], _Parts] = {}
        self._static: dict[tuple[str, str], Any] = {}
        #: The service clock at 0 on the ``time`` timeline [ns] (0: none recorded).
        self.origin_ns = 0
        #: Unix time [s] at the service clock's origin, from the wall-clock timeline
        #: (None without one).
        self.started_at: float | None = None
        for chunk in reader.stream(store=store):
            rb = chunk.to_record_batch()
            if chunk.entity_path.strip("/") == CLOCK_ENTITY and "origin_ns" in rb.schema.names:
                self.origin_ns = int(pc.list_flatten(rb.column("origin_ns"))[0].as_py())
            self._add(chunk.entity_path, chunk.is_static, rb)
        self.views: list[View] = []
        for bp in reader.blueprints():
            for chunk in reader.stream(store=bp):
                self.views.extend(_views(chunk.to_record_batch()))

    def _add(self, entity: str, is_static: bool, rb: pa.RecordBatch) -> None:
        entity = entity.lstrip("/")
        names = [n for n in rb.schema.names if n != ROW_ID]
        data = [n for n in names if rb.schema.field(n).metadata.get(b"rerun:kind") == b"data"]
        if is_static or TIMELINE not in names:
            for n in data:
                self._static[(entity, n)] = _values(rb.column(n))
            return
        rows = _row_ids(rb.column(ROW_ID))
        t = rb.column(TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False)
        wall = (
            rb.column(WALL_TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False)
            if WALL_TIMELINE in names
            else None
        )
        if wall is not None and len(t):  # the earliest row gives the origin's date
            i = int(np.argmin(t))
            at = float(wall[i] - t[i]) * 1e-9
            self.started_at = at if self.started_at is None else min(self.started_at, at)
        seq = (
            rb.column(SEQ_TIMELINE).cast(pa.int64()).to_numpy(zero_copy_only=False)
            if SEQ_TIMELINE in names
            else None
        )
        for n in data:
            col = rb.column(n)
            present = ~np.asarray(col.is_null().to_numpy(zero_copy_only=False), dtype=bool)
            if not present.any():
                continue
            if not present.all():
                col = col.filter(pa.array(present))
            parts = self._temporal.setdefault((entity, n), _Parts())
            parts.row_ids.append(rows[present])
            parts.t_ns.append(t[present])
            if seq is not None:
                parts.seq.append(seq[present])
            if wall is not None:
                parts.wall.append(wall[present])
            parts.values.append(_values(col))

    # ---- queries ---------------------------------------------------------------------

    @property
    def entities(self) -> list[str]:
        """Every entity path that holds data (without the leading slash), sorted."""
        return sorted({e for e, _ in self._temporal} | {e for e, _ in self._static})

    def components(self, entity: str) -> list[str]:
        entity = entity.strip("/")
        keys = set(self._temporal) | set(self._static)
        return sorted(c for e, c in keys if e == entity)

    def temporal_components(self, entity: str) -> list[str]:
        entity = entity.strip("/")
        return sorted(c for e, c in self._temporal if e == entity)

    def static(self, entity: str, component: str) -> Any:
        """The static value of a component (per row as read), or None."""
        return self._static.get((entity.strip("/"), component))

    def series(self, entity: str, component: str = "Scalars:scalars") -> Series:
        """All temporal rows of a component, by time.

        Parameters
        ----------
        entity : entity path, with or without the leading slash, e.g. ``"sliders/q_cmd"``
        component : column name, e.g. ``"Scalars:scalars"``, ``"Boxes3D:centers"``, or an
            ``AnyValues`` field such as ``"event"``

        Returns
        -------
        Series
            Sorted by time, ties by row id: the file keeps no other order (rerun sorts the
            rows of each chunk by time). ``seq`` holds the ``cmd_seq`` timeline where the
            rows have it.

        Raises
        ------
        KeyError
            When the entity has no temporal rows of that component.
        """
        entity = entity.strip("/")
        parts = self._temporal.get((entity, component))
        if parts is None:
            raise KeyError(f"{entity!r} has no temporal {component!r} in {self.path}")
        rows = np.concatenate(parts.row_ids)
        t = np.concatenate(parts.t_ns)
        order = np.lexsort((rows, t))
        t = t[order] + self.origin_ns
        seq = (
            np.concatenate(parts.seq)[order]
            if len(parts.seq) == len(parts.t_ns) and parts.seq
            else None
        )
        wall = (
            np.concatenate(parts.wall)[order]
            if len(parts.wall) == len(parts.t_ns) and parts.wall
            else None
        )
        if all(isinstance(v, np.ndarray) for v in parts.values) and (
            len({v.shape[1:] for v in parts.values}) == 1
        ):
            values: Any = np.concatenate(parts.values)[order]
        else:
            flat = [
                x for v in parts.values for x in (v.tolist() if isinstance(v, np.ndarray) else v)
            ]
            values = [flat[i] for i in order]
        return Series(entity, component, t, values, seq, wall)

    def texts(self, entity: str, component: str = "TextLog:text") -> Series:
        """A string component, one string per row."""
        s = self.series(entity, component)
        values = [v[0] if isinstance(v, list) and len(v) == 1 else v for v in s.values]
        return Series(s.entity, s.component, s.t_ns, values)


def in_batches(series: Series) -> Series:
    """The rows ordered as sent: by batch number (``cmd_seq``), then by time."""
    if series.seq is None:
        raise ValueError(f"{series.entity}: its rows carry no {SEQ_TIMELINE} timeline")
    order = np.lexsort((series.t_ns, series.seq))
    values = (
        series.values[order]
        if isinstance(series.values, np.ndarray)
        else [series.values[i] for i in order]
    )
    return Series(series.entity, series.component, series.t_ns[order], values, series.seq[order])


def played(series: Series, tolerance_ns: int = 1000) -> Series:
    """What a receiver that lets each batch supersede what it holds from the batch's first
    timestamp on ends up with (the drives' rule for setpoint batches).

    Parameters
    ----------
    series : rows in the order sent (:func:`in_batches`)
    tolerance_ns : [ns] a row at most this much later than a later batch's first sample
        counts as superseded (absorbs rounding of re-sent grid times; the grid is 1 ms)

    Returns
    -------
    Series
        The rows no later row has a time at or before (the stack rule: each batch pops
        what it holds from its first time on), in increasing time.
    """
    t = series.t_ns
    if len(t) == 0:
        return series
    later_min = np.minimum.accumulate(t[::-1])[::-1]
    keep = np.ones(len(t), dtype=bool)
    keep[:-1] = t[:-1] < later_min[1:] - tolerance_ns
    values = (
        series.values[keep]
        if isinstance(series.values, np.ndarray)
        else [v for v, k in zip(series.values, keep, strict=True) if k]
    )
    seq = None if series.seq is None else series.seq[keep]
    return Series(series.entity, series.component, t[keep], values, seq)


# ---- arrow helpers --------------------------------------------------------------------


def _row_ids(col: pa.Array) -> NDArray[Any]:
    """Row ids as 16-byte strings: numpy orders them like the TUIDs (big-endian)."""
    return np.asarray(col.cast(pa.binary()).to_numpy(zero_copy_only=False), dtype="S16")


def _values(col: pa.Array) -> Any:
    """A component column as an (N, k) float array when every row holds k numbers after
    flattening nested lists, otherwise as a list of Python values per row."""
    flat = col
    widths = [np.ones(len(col), dtype=np.int64)]
    while (
        pa.types.is_list(flat.type)
        or pa.types.is_fixed_size_list(flat.type)
        or (pa.types.is_large_list(flat.type))
    ):
        lengths = pc.list_value_length(flat).to_numpy(zero_copy_only=False)
        widths.append(np.asarray(lengths, dtype=np.int64))
        flat = pc.list_flatten(flat)
    numeric = pa.types.is_floating(flat.type) or pa.types.is_integer(flat.type)
    per_row = _per_row_counts(widths)
    if numeric and len(per_row) and (per_row == per_row[0]).all() and flat.null_count == 0:
        arr = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=float)
        return arr.reshape(len(col), int(per_row[0]))
    return col.to_pylist()


def _per_row_counts(widths: list[NDArray[np.int64]]) -> NDArray[np.int64]:
    """How many leaf values each top-level row holds, from the lengths at every level."""
    counts = widths[-1]
    for level in reversed(widths[1:-1]):
        ends = np.cumsum(level)
        starts = ends - level
        csum = np.concatenate([[0], np.cumsum(counts)])
        counts = csum[ends] - csum[starts]
    return counts


def _first(row: dict[str, Any], key: str) -> Any:
    v = row.get(key)
    return v[0] if isinstance(v, list) and v else v


def _views(rb: pa.RecordBatch) -> list[View]:
    names = rb.schema.names
    if "ViewBlueprint:class_identifier" not in names:
        return []
    rows = rb.select([n for n in names if n.startswith("ViewBlueprint:")]).to_pylist()
    return [
        View(
            _first(row, "ViewBlueprint:class_identifier"),
            _first(row, "ViewBlueprint:display_name"),
            _first(row, "ViewBlueprint:space_origin"),
        )
        for row in rows
    ]
