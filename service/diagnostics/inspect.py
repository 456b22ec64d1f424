"""``prrs inspect FILE.rrd``: what a diagnostics recording says happened.

The summary (motions with their durations, peak feedforward force per slider, maximum
following error, faults, stops, loop timing) is computed from the recording alone, read
back by :mod:`service.diagnostics.recording`. ``--csv ENTITY`` writes one series as
``t, values...``; for the commanded series (:data:`service.diagnostics.schema.COMMANDED`)
that is what the drives played, the superseded samples left out.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from control.errors import InvalidRequestError
from service.diagnostics.recording import Recording, Series, in_batches, played
from service.diagnostics.schema import COMMANDED


def open_recording(path: str | Path) -> Recording:
    """The recording at ``path``, or an :class:`InvalidRequestError` saying why not."""
    if not Path(path).is_file():
        raise InvalidRequestError(f"{path}: no such file")
    try:
        return Recording(path)
    except Exception as exc:  # rerun's reader raises its own types
        raise InvalidRequestError(f"{path}: not a readable rerun recording ({exc})") from None


def commanded(rec: Recording, entity: str) -> Series:
    """A commanded series as the drives played it (each batch superseding from its first
    timestamp on)."""
    return played(in_batches(rec.series(entity)))


def _events(rec: Recording) -> list[dict[str, Any]]:
    if "event" not in rec.components("events"):
        return []
    return [json.loads(e) for e in rec.texts("events", "event").values]


def motions_from_events(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per motion started: its request, plan and how it ended.

    ``duration`` is how long it ran: the planned duration when it finished, the time from
    its start to the replacement when something replaced it, None while still running.
    """
    motions: dict[str, dict[str, Any]] = {}
    for e in events:
        d, mid = e.get("detail") or {}, str(e.get("motion_id"))
        if e["event"] == "motion_started":
            motions[mid] = {
                "motion_id": mid,
                "kind": d.get("kind"),
                "request": d.get("request"),
                "starts_at": d.get("starts_at"),
                "planned_duration": d.get("duration"),
                "binding_limit": d.get("binding_limit"),
                "outcome": "running",
                "duration": None,
            }
        elif mid in motions and e["event"] == "motion_finished":
            motions[mid].update(outcome="finished", duration=d.get("duration"))
        elif mid in motions and e["event"] == "motion_replaced":
            m = motions[mid]
            ran = None if d.get("at") is None else max(0.0, d["at"] - m["starts_at"])
            m.update(outcome=f"replaced by {d.get('by')}", duration=ran)
    return list(motions.values())


def summarize(rec: Recording) -> dict[str, Any]:
    """The figures ``prrs inspect`` prints, as plain JSON values (SI units)."""
    events = _events(rec)
    out: dict[str, Any] = {
        "file": str(rec.path),
        "application_id": rec.application_id,
        "recording_id": rec.recording_id,
        "motions": motions_from_events(events),
        "faults": [
            {"t": e["t"], "code": e["detail"].get("code"), "message": e["detail"].get("message")}
            for e in events
            if e["event"] == "fault"
        ],
        "stops": [
            {"t": e["t"], **(e.get("detail") or {})} for e in events if e["event"] == "stopped"
        ],
        "views": [v.kind for v in rec.views],
        # The service clock at 0 on the recording's time axis [s], and when that was (UTC).
        "origin": rec.origin_ns * 1e-9,
        "started_at": _utc(rec.started_at),
    }
    # Entities with rows (each series entity has its static plot style from the start).
    entities = {e for e in rec.entities if "Scalars:scalars" in rec.temporal_components(e)}
    if "forces/tau_ff" in entities:
        tau = commanded(rec, "forces/tau_ff")
        out["peak_tau_ff"] = np.abs(tau.values).max(axis=0).tolist()
        out["time_span"] = [float(tau.t[0]), float(tau.t[-1])]
        out["samples_played"] = len(tau)
        out["samples_sent"] = len(rec.series("forces/tau_ff"))
    if "errors/following" in entities:
        err = rec.series("errors/following").values
        out["max_following_error"] = np.abs(err).max(axis=0).tolist()
    if "timing/lead" in entities:
        lead = rec.series("timing/lead").values[:, 0]
        out["min_lead"] = float(lead.min())
        out["late_batches"] = int((lead < 0).sum())
    if "timing/period" in entities:
        period = rec.series("timing/period").values[:, 0]
        p50, p99 = np.percentile(period, [50, 99])
        out["period"] = {"p50": float(p50), "p99": float(p99), "max": float(period.max())}
    if "timing/late_samples" in entities:
        out["drives_late_samples"] = int(rec.series("timing/late_samples").values[-1, 0])
    if "timing/diagnostics" in entities:  # what recording this cost, as shares of a core
        cost = rec.series("timing/diagnostics")
        # Shares of wall time (on the simulated clock the service's seconds are not).
        t = cost.t if cost.wall_ns is None else cost.wall_ns * 1e-9
        span = max(float(t[-1] - t[0]), 1e-9)
        rows = cost.values[1:]  # the first batch carries start-up (the writer's import)
        out["diagnostics_cpu"] = {
            "service": float(rows[:, 1].sum() / span) if len(rows) else None,
            "writer": float(rows[:, 2].sum() / span) if len(rows) else None,
        }
    return out


def _utc(unix: float | None) -> str | None:
    """A Unix time as ISO 8601 in UTC, to the millisecond."""
    if unix is None:
        return None
    return datetime.fromtimestamp(unix, timezone.utc).isoformat(timespec="milliseconds")


def _fmt_s(v: float | None) -> str:
    return "   n/a  " if v is None else f"{v:7.3f} s"


def format_summary(s: dict[str, Any]) -> str:
    """The summary for people (forces in N, errors in µm, times in s and ms)."""
    lines = [f"recording {s['application_id']}/{s['recording_id']} ({s['file']})"]
    if s.get("started_at"):
        lines.append(f"service started {s['started_at'].replace('T', ' ')[:23]} UTC")
    if "time_span" in s:
        t0, t1 = (t - s.get("origin", 0.0) for t in s["time_span"])
        lines.append(
            f"setpoints from {t0:.3f} to {t1:.3f} s after the start ({t1 - t0:.3f} s): "
            f"{s['samples_sent']} sent, {s['samples_played']} played"
        )
    lines.append(f"motions ({len(s['motions'])}):")
    for m in s["motions"]:
        lines.append(
            f"  {m['motion_id']}  {m['kind'] or '?':<4} ran {_fmt_s(m['duration'])} "
            f"(planned {_fmt_s(m['planned_duration'])}, {m['binding_limit']})  {m['outcome']}"
        )
    if "peak_tau_ff" in s:
        lines.append(
            "peak |tau_ff| [N]:        " + "  ".join(f"{v:9.3f}" for v in s["peak_tau_ff"])
        )
    if "max_following_error" in s:
        lines.append(
            "max |following err| [µm]: "
            + "  ".join(f"{v * 1e6:9.1f}" for v in s["max_following_error"])
        )
    faults = s["faults"]
    lines.append(f"faults: {len(faults) or 'none'}")
    origin = s.get("origin", 0.0)
    lines.extend(f"  t={f['t'] - origin:.3f} s {f['code']}: {f['message']}" for f in faults)
    lines.append(f"stops: {len(s['stops']) or 'none'}")
    timing = []
    if "min_lead" in s:
        timing.append(
            f"lead of a batch's first sample min {s['min_lead'] * 1e3:.1f} ms, "
            f"{s['late_batches']} batches late"
        )
    if "period" in s:
        p = s["period"]
        timing.append(
            f"period p50 {p['p50'] * 1e3:.1f} / p99 {p['p99'] * 1e3:.1f} / max "
            f"{p['max'] * 1e3:.1f} ms"
        )
    if "drives_late_samples" in s:
        timing.append(f"drives counted {s['drives_late_samples']} late samples")
    if timing:
        lines.append("loop timing: " + "; ".join(timing))
    cpu = s.get("diagnostics_cpu") or {}
    if cpu.get("service") is not None:
        lines.append(
            f"recording cost: {100 * cpu['service']:.2f} % of a core in the service, "
            f"{100 * cpu['writer']:.2f} % in the writer process"
        )
    return "\n".join(lines)


def _column_names(rec: Recording, entity: str, component: str, width: int) -> list[str]:
    names = rec.static(entity, "SeriesLines:names") if component == "Scalars:scalars" else None
    if names and len(names[0]) == width:
        return [str(n) for n in names[0]]
    short = component.split(":")[-1]
    return [short] if width == 1 else [f"{short}[{i}]" for i in range(width)]


def _as_columns(series: Series) -> list[list[Any]]:
    """Per row, the cells of one component: its numbers, or one text cell."""
    if isinstance(series.values, np.ndarray):
        cells: list[list[Any]] = series.values.tolist()
        return cells
    return [[v[0] if isinstance(v, list) and len(v) == 1 else v] for v in series.values]


def export_series(rec: Recording, entity: str) -> tuple[list[str], Series, list[list[Any]]]:
    """Column names (after ``t``), the series (its times) and the cells of every row.

    Scalars when the entity has them (the commanded ones as played); otherwise every
    temporal component that shares the same rows (e.g. a transform's translation and
    quaternion, a text log's level and text).
    """
    entity = entity.strip("/")
    if entity not in rec.entities:
        raise InvalidRequestError(
            f"no entity {entity!r}; the recording has: {', '.join(rec.entities)}"
        )
    temporal = rec.temporal_components(entity)
    if not temporal:
        raise InvalidRequestError(f"{entity!r} holds only static data")
    if "Scalars:scalars" in temporal:
        first = commanded(rec, entity) if entity in COMMANDED else rec.series(entity)
        parts = [first]
    else:
        first = rec.series(entity, temporal[0])
        parts = [first]
        for c in temporal[1:]:
            other = rec.series(entity, c)
            if np.array_equal(other.t_ns, first.t_ns):
                parts.append(other)
    names: list[str] = []
    rows: list[list[Any]] = [[] for _ in range(len(first))]
    for part in parts:
        cells = _as_columns(part)
        width = len(cells[0]) if cells else 0
        names += _column_names(rec, entity, part.component, width)
        for row, cell in zip(rows, cells, strict=True):
            row.extend(cell)
    return names, first, rows


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)  # the shortest text that reads back to the same double
    if isinstance(v, str):
        return v
    return json.dumps(v)


def write_csv(names: list[str], series: Series, rows: list[list[Any]], out: TextIO) -> None:
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["t", *names])
    for t, row in zip(series.t.tolist(), rows, strict=True):
        w.writerow([repr(t), *(_cell(v) for v in row)])


def cmd_inspect(args: argparse.Namespace) -> int:
    rec = open_recording(args.file)
    if args.csv:
        names, series, rows = export_series(rec, args.csv)
        try:
            if args.json:
                print(json.dumps({"entity": series.entity, "columns": ["t", *names],
                                  "t": series.t.tolist(), "rows": rows}))  # fmt: skip
            else:
                write_csv(names, series, rows, sys.stdout)
        except BrokenPipeError:  # `| head`: the reader has all it wanted
            sys.stderr.close()
        return 0
    summary = summarize(rec)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0
