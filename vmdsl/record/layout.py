"""What the recorder needs to know about a compiled mechanism, as plain data.

The lead's compiler produces a :class:`MechanismLayout` from the compiled mechanism; the
recorder and the live stream read a :class:`~vmdsl.runlog.RunLog` through it. Names are the
``.vm`` names; template instances contain dots (``p3.spring``).

Entity paths: every dot in a name becomes a path separator, so ``p3.spring`` is drawn at
``/mechanism/elements/p3/spring`` and plotted at ``/series/force/p3/spring``. Each part is
escaped with :func:`rerun.escape_entity_path_part`, so any character is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass

POINT_KINDS = ("robot", "virtual", "reference")
"""``robot``: fixed on a robot link; ``virtual``: a virtual mass; ``reference``: a fixed or
mode-switched reference point."""

ELEMENT_QUANTITIES = ("extension", "rate", "force", "power", "energy")
"""Scalar quantities a RunLog may hold per element (``element/<name>/<quantity>``)."""


ENERGY_PANELS = (
    ("J", "", "/series/energy", "energy [J]"),
    ("W", "", "/series/power", "power [W]"),
    ("J", "follower_", "/series/follower/energy", "reference transition (followers) energy [J]"),
    ("W", "follower_", "/series/follower/power", "reference transition (followers) power [W]"),
)
"""(unit, group, entity, panel title) of the run's energy terms, one panel per unit and group, in
this order. Group ``follower_``: the followers' bookkeeping of the reference transition
(vmdsl.sim.energy.SPLIT_TERMS), kept apart from what acts on the robot."""

TOTAL_TERMS = ("stored", "dissipated", "injected", "dissipation_power")
"""The mechanism's totals (followers included); not plotted when the run log holds the split
(``acting_stored`` and the rest), which says the same without the followers' kilojoules."""


def energy_term_unit(term: str) -> str:
    """The unit of the RunLog column ``energy/<term>``, read from its name: a term ending in
    ``_power`` (``dissipation_power``) is a power [W], every other term an energy [J]. A term
    added later lands in its unit's panel by this rule (see :func:`energy_panels`)."""
    return "W" if term.endswith("_power") else "J"


def energy_term_group(term: str) -> str:
    """``follower_`` for the followers' terms, else "" (the panels of what acts on the robot)."""
    return "follower_" if term.startswith("follower_") else ""


AFTER_RUN_PREFIXES = ("acting_", "port_", "follower_")
"""Energy terms computed after a run (the split of vmdsl.sim.energy): a live stream, which sends
rows as they are logged, leaves them out."""


def energy_terms(columns, *, after_run: bool = True) -> list[str]:
    """The terms of a RunLog's ``energy/<term>`` column groups (``columns``: group names);
    ``after_run=False`` leaves out the terms filled after the run (:data:`AFTER_RUN_PREFIXES`)."""
    terms = [c.split("/", 1)[1] for c in columns if c.startswith("energy/")]
    return terms if after_run else [t for t in terms if not t.startswith(AFTER_RUN_PREFIXES)]


def energy_panels(terms) -> list[tuple[str, str, list[str]]]:
    """(entity, panel title, terms) for each unit of :data:`ENERGY_PANELS` that ``terms``
    (names after ``energy/``, in log order) use; units without a term are left out."""
    terms = list(terms)
    if "acting_stored" in terms:
        terms = [t for t in terms if t not in TOTAL_TERMS]
    panels = []
    for unit, prefix, entity, title in ENERGY_PANELS:
        group = [t for t in terms if energy_term_unit(t) == unit and energy_term_group(t) == prefix]
        if group:
            panels.append((entity, title, group))
    return panels


class LayoutError(ValueError):
    """A mechanism layout is inconsistent; the message names the offending entry."""


@dataclass(frozen=True)
class PointSpec:
    """One mechanism point. kind: one of :data:`POINT_KINDS`."""

    name: str
    kind: str


@dataclass(frozen=True)
class ElementSpec:
    """One mechanism element.

    category: ``spring`` | ``damper`` | ``follower`` | any other word (drawn like a spring);
    ends: (first, second) point names for elements between two points, else None. The
    RunLog's ``element/<name>/force_vec`` is the force on the *first* end [N].
    """

    name: str
    category: str
    ends: tuple[str, str] | None = None


@dataclass(frozen=True)
class MechanismLayout:
    """Points, elements and modes of a compiled mechanism, plus the robot profile name.

    modes: mode names in index order (the RunLog's ``mode`` column holds these indices).
    """

    points: tuple[PointSpec, ...]
    elements: tuple[ElementSpec, ...]
    modes: tuple[str, ...] = ()
    robot: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", tuple(self.points))
        object.__setattr__(self, "elements", tuple(self.elements))
        object.__setattr__(self, "modes", tuple(self.modes))
        self.validate()

    def validate(self) -> None:
        """Raise :class:`LayoutError` listing every problem at once."""
        problems: list[str] = []
        seen: set[str] = set()
        for p in self.points:
            if p.kind not in POINT_KINDS:
                problems.append(
                    f"point {p.name!r} has kind {p.kind!r}; expected one of {list(POINT_KINDS)}"
                )
            if p.name in seen:
                problems.append(f"point {p.name!r} is declared twice")
            seen.add(p.name)
        names = {p.name for p in self.points}
        seen_el: set[str] = set()
        for e in self.elements:
            if e.name in seen_el:
                problems.append(f"element {e.name!r} is declared twice")
            seen_el.add(e.name)
            if e.ends is not None:
                if len(e.ends) != 2:
                    problems.append(f"element {e.name!r} needs 2 ends, got {len(e.ends)}")
                for end in e.ends:
                    if end not in names:
                        problems.append(
                            f"element {e.name!r} ends at unknown point {end!r} "
                            f"(points: {sorted(names)})"
                        )
        if problems:
            raise LayoutError("invalid mechanism layout:\n  " + "\n  ".join(problems))

    def point(self, name: str) -> PointSpec:
        for p in self.points:
            if p.name == name:
                return p
        raise LayoutError(f"no point {name!r}; points: {[p.name for p in self.points]}")

    def element(self, name: str) -> ElementSpec:
        for e in self.elements:
            if e.name == name:
                return e
        raise LayoutError(f"no element {name!r}; elements: {[e.name for e in self.elements]}")


def entity_parts(name: str) -> list[str]:
    """Entity path parts of a ``.vm`` name: ``"p3.spring"`` -> ``["p3", "spring"]``."""
    import rerun as rr

    parts = [part for part in str(name).split(".") if part]
    if not parts:
        raise LayoutError(f"cannot map the empty name {name!r} to an entity path")
    return [rr.escape_entity_path_part(part) for part in parts]


def entity_path(prefix: str, name: str) -> str:
    """``entity_path("/mechanism/elements", "p3.spring")`` -> ``/mechanism/elements/p3/spring``."""
    return prefix.rstrip("/") + "/" + "/".join(entity_parts(name))
