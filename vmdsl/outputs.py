"""What every run leaves in its output folder: the time series (``timeseries.parquet``, with
the switch log and run metadata inside), ``metrics.json``, ``events.json`` and a rerun
recording (``recording.rrd``). Shared by `vmdsl simulate` and `vmdsl run`."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TextIO

from .runlog import RunLog, to_json

POINT_KIND = {"robot": "robot", "virtual": "virtual", "reference": "reference", "fixed": "reference"}


def layout_of(mech):
    """The recorder's view of a compiled mechanism (names, kinds, element ends, modes)."""
    from .record.layout import ElementSpec, MechanismLayout, PointSpec

    info = mech.describe()
    return MechanismLayout(
        points=tuple(PointSpec(n, POINT_KIND[k]) for n, k in info["points"]),
        elements=tuple(ElementSpec(n, cat, tuple(ends) if ends else None) for n, cat, ends in info["elements"]),
        modes=tuple(info["modes"]),
        robot=info["robot"] or "",
    )


def cycles_for_recording(metrics) -> list[dict] | None:
    if metrics is None:
        return None
    return [{"index": c.index, "t_start": c.t_start, "t_end": c.t_end, "period": c.period, "F_avg": c.f_avg,
             "F_peak": c.f_peak, "v_avg": c.v_avg, "v_peak": c.v_peak, "work": c.work} for c in metrics.cycles]


def write_outputs(out_dir, log: RunLog, mech, *, shapes=(), metrics=None, record: bool = True, result=None,
                  announce: TextIO | None = None, hidden_links=()) -> dict[str, Path]:
    """Write the run's files into ``out_dir``; returns name -> path. A failure to record is
    reported (``announce``) and skipped: the time series and metrics are written first."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    files["timeseries"] = log.save(out / "timeseries.parquet")
    events = out / "events.json"
    events.write_text(json.dumps(log.events, indent=1, default=_json_default))
    files["events"] = events
    summary = {
        "mechanism": str(mech.mech.path),
        "robot": mech.profile.name if mech.profile else None,
        "meta": log.meta,
        "status": getattr(result, "status", log.meta.get("status")),
        "reason": getattr(result, "reason", log.meta.get("reason")),
        "message": getattr(result, "message", None),
        "switches": sum(1 for e in log.events if e.get("kind") == "switch"),
    }
    if result is not None and getattr(result, "wall", 0):
        summary["realtime_factor"] = result.realtime_factor
        summary["timing_s"] = result.timing
    if metrics is not None:
        summary["metrics"] = metrics.to_dict()
    path = out / "metrics.json"
    path.write_text(json.dumps(summary, indent=1, default=_json_default))
    files["metrics"] = path
    if record:
        try:
            from .record import write_recording

            files["recording"] = write_recording(
                out / "recording.rrd", log, layout_of(mech), mech.profile,
                shapes=shapes, cycles=cycles_for_recording(metrics), hidden_links=hidden_links,
                poincare_angle=section_angle(log))
        except Exception as exc:  # the recording is a convenience; the data is already saved
            (announce or sys.stderr).write(f"warning: no recording written: {type(exc).__name__}: {exc}\n")
    return files


def section_angle(log: RunLog) -> float | None:
    """The Poincare section for the recording: joint 1 at its mean angle over the second half
    of the run (a periodic motion crosses it upwards once a cycle), as in the paper's
    Sigma = {q1 = qbar, dq1 > 0}."""
    if "q" not in log or len(log) < 4:
        return None
    import numpy as np

    q1 = log["q"][len(log) // 2:, 0]
    q1 = q1[np.isfinite(q1)]
    return float(q1.mean()) if q1.size else None


def _json_default(value):
    try:
        return to_json(value)
    except TypeError:
        return str(value)
