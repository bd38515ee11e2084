"""Task analyses: what a run is measured by beyond its time series, as plug-ins a scene (its
``analyses = [...]`` list) or a command selects by name.

    findings = run_analyses(("cutting", "poincare"), log, mech, duration=20.0)
    findings.metrics     # CuttingMetrics -> metrics.json and the recording's cycles
    findings.section     # the Poincare section q1 [rad] the recording marks

An analysis is a function ``(log, mech, options, findings) -> None`` that reads the finished
run's :class:`~vmdsl.runlog.RunLog` and fills in :class:`Findings`; adding one is a function
and a line of :data:`ANALYSES` (and a scene naming it). The numbers themselves come from
:mod:`vmdsl.sim.metrics` and :mod:`vmdsl.sim.energy`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass
class Findings:
    """What the analyses of one run found.

    metrics: the cutting metrics (:class:`vmdsl.sim.metrics.CuttingMetrics`, ``metrics.json``'s
    ``metrics``, the recording's cycles) or None; section: the joint-1 angle [rad] of the
    Poincare section the recording marks, or None; outcome: (status, reason, message) replacing
    a completed run's (``no_cycles``), or None."""

    metrics: object | None = None
    section: float | None = None
    outcome: tuple[str, str, str] | None = None


@dataclass(frozen=True)
class Options:
    """What a command tells the analyses: duration: the requested run length [s]; ok: the run
    completed; cut_mode: the mode that cuts (None: one called ``cut``, if any)."""

    duration: float
    ok: bool = True
    cut_mode: str | None = None


Analysis = Callable[[object, object, Options, Findings], None]


def cutting(log, mech, options: Options, findings: Findings) -> None:
    """The paper's cutting metrics and the energy ledger per cycle, for a mechanism on a robot
    with a cutting mode; a completed run without a complete cycle ends as ``no_cycles``."""
    cut = options.cut_mode or ("cut" if "cut" in mech.mode_names else None)
    if cut is None or mech.profile is None:
        return
    from .sim.energy import energy_ledger
    from .sim.metrics import cutting_metrics

    cut_index = mech.mode_names.index(cut)
    raise_mode = next((i for i, m in enumerate(mech.mode_names) if m != cut), None)
    metrics = cutting_metrics(log, cut_index, raise_mode=raise_mode)
    metrics.energy = [c.to_dict() for c in energy_ledger(log, mech, cut_index)]
    findings.metrics = metrics
    if options.ok and metrics.n_cycles == 0:
        findings.outcome = ("no_cycles", "no_cycles",
                            f"no complete cycle in {options.duration:g} s ({metrics.n_switch} "
                            f"'{cut}' -> raise switch{'es' * (metrics.n_switch != 1)})")


def poincare(log, mech, options: Options, findings: Findings) -> None:
    """The Poincare section the recording marks: joint 1 at its mean angle over the second half
    of the run (a periodic motion crosses it upwards once a cycle), as in the paper's
    Sigma = {q1 = qbar, dq1 > 0}."""
    findings.section = section_angle(log)


def section_angle(log) -> float | None:
    """Joint 1's mean angle [rad] over the second half of ``log`` (None without joints)."""
    if "q" not in log or len(log) < 4:
        return None
    from .periodic import section_level

    return section_level(log.column("q", 0))


#: The analyses by name (a scene's ``analyses``; ``vmdsl run`` uses ``poincare``).
ANALYSES: dict[str, Analysis] = {"cutting": cutting, "poincare": poincare}

#: What a scene without an ``analyses`` list gets.
DEFAULT_ANALYSES = ("cutting", "poincare")


def run_analyses(names, log, mech, options: Options) -> Findings:
    """Run the analyses ``names`` (keys of :data:`ANALYSES`, in order) on a finished run."""
    findings = Findings()
    for name in names:
        ANALYSES[name](log, mech, options, findings)
    return findings


__all__ = ["ANALYSES", "DEFAULT_ANALYSES", "Findings", "Options", "cutting", "poincare", "run_analyses",
           "section_angle"]
