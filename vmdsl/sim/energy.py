"""The energy ledger of a simulated run, per cycle: what the switches inject, where it goes.

The virtual mechanism's energy balance (the paper's energy-based analysis) over any interval:

    injected = dissipated + port work + change in stored and virtual kinetic energy

- *injected* [J]: the jumps of elastic energy at the mode switches (the reference r2 moving
  and the slicing plane shifting), from the switch events;
- *dissipated* [J]: the dampers' work (the power F * rate of every component, minus the part
  that is the rate of its own stored energy);
- *port work* [J]: the work of the virtual torques on the arm, sum tau^T dq dt (positive:
  the mechanism drives the arm);
- *stored* [J]: the springs' energy, *virtual kinetic* [J]: the virtual masses'.

Components of category ``follower`` (rock_chop.vm's ``drive``, which moves the sliding mass
pb between r21 and r22) are bookkeeping of the reference transition, not a physical part the
arm feels: at each switch its reference moves 0.54 m and it books ~0.7 kJ that its own damper
dissipates again before it reaches the handle spring. The ledger shows them apart
(``follower_*``) from the springs and dampers that act on the robot (``robot_*``); what the
follower delivers to the rest of the mechanism is its net flow ``follower_delivered``.

The *paper's* switch energy (its Eq. for E(t+) - E(t-), the handle spring re-attached from
one reference to the other at the switch) is :func:`paper_switch_energy`.

    ledger = energy_ledger(log, mech)     # per cycle, plus the balance residual
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from vmdsl.periodic import cut_switches


@dataclass
class CycleEnergy:
    """One cycle [t_start, t_end) between consecutive cut -> raise switches; energies [J]."""

    index: int
    t_start: float
    t_end: float
    injected: float          # all switch jumps in the cycle
    follower_injected: float  # the part booked by follower components
    robot_injected: float    # the part in the springs that act on the robot
    dissipated_robot: float  # dampers acting on the robot (tip, handle, plane keepers, elbow)
    dissipated_follower: float
    follower_delivered: float  # net work of the followers on the rest of the mechanism
    port_work: float         # sum tau^T dq dt on the arm
    delta_stored: float      # change of all springs' energy (jumps included)
    delta_kinetic: float     # change of the virtual masses' kinetic energy
    residual: float          # injected - dissipated - port work - delta stored - delta kinetic
    board_work: float        # work of the board's contact force on the blade (negative: taken)

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


def _components(mech) -> tuple[list[str], list[str]]:
    """(follower component names, the other components' names); inertances are neither: their
    energy output is kinetic, already part of ``virtual_kinetic``, and they dissipate nothing."""
    elements = mech.describe()["elements"]
    followers = [name for name, cat, _ in elements if cat == "follower"]
    others = [name for name, cat, _ in elements if cat not in ("follower", "inertance")]
    return followers, others


def _column(log, name: str) -> np.ndarray:
    return np.asarray(log[name], dtype=float).reshape(len(log), -1)[:, 0]


def component_jumps(log, mech) -> dict[str, np.ndarray]:
    """Per component, the energy jump [J] at each switch row (one-tick change of its stored
    energy at the switch minus the continuous part, power * dt): (n_rows,) arrays, zero off
    the switch rows."""
    t = _column(log, "t")
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    mode = _column(log, "mode")
    rows = np.flatnonzero(np.diff(mode) != 0) + 1
    out = {}
    for name in [n for n, _, _ in mech.describe()["elements"]]:
        e = _column(log, f"element/{name}/energy")
        p = _column(log, f"element/{name}/power")
        jump = np.zeros(len(t))
        jump[rows] = e[rows] - e[rows - 1] - 0.5 * (p[rows] + p[rows - 1]) * dt
        out[name] = jump
    return out


def energy_ledger(log, mech, cut_mode: int = 0) -> list[CycleEnergy]:
    """The ledger of every cycle (cut -> raise switch to the next) of a plant run log.

    Integrals are trapezoidal over the 1 kHz rows; the switch jumps are the events' total
    (exact) split over components by their one-tick energy change. Reads one component's
    columns at a time (a long run's log is read back from its parts, :class:`vmdsl.runlog.RunLog`)."""
    n = len(log)
    t = _column(log, "t")
    dt = float(t[1] - t[0]) if n > 1 else 0.0
    followers, others = _components(mech)
    stored = _column(log, "energy/stored")
    kinetic = _column(log, "energy/virtual_kinetic")
    port = np.concatenate([np.einsum("ij,ij->i", b["tau"], b["dq"]) for b in log.blocks(["tau", "dq"])] or [np.zeros(0)])
    mode = _column(log, "mode")
    rows = np.flatnonzero(np.diff(mode) != 0) + 1
    event_t = np.array([e["t"] for e in log.events if e.get("kind") == "switch"])
    event_e = np.array([e["energy_jump"] for e in log.events if e.get("kind") == "switch"])
    board = _board_power(log)
    switches = cut_switches(mode, cut_mode)
    # rows a0..b0 of each cycle: from just before its first switch to just before the next
    spans = [(int(switches[j]) - 1, int(switches[j + 1]) - 1) for j in range(len(switches) - 1)]

    def integral(x, a, b):  # trapezoid over rows a..b
        return float(np.sum(0.5 * (x[a:b] + x[a + 1:b + 1])) * dt)

    def flows(names):
        """Per cycle (jumps, continuous energy change, dissipated) summed over components."""
        sums = [[0.0, 0.0, 0.0] for _ in spans]
        for c in names:
            e = _column(log, f"element/{c}/energy")
            p = _column(log, f"element/{c}/power")
            jump = _jumps(e, p, rows, dt)
            for (a0, b0), acc in zip(spans, sums):
                jc = float(jump[a0 + 1:b0 + 1].sum())
                cont = float(e[b0] - e[a0]) - jc
                acc[0] += jc
                acc[1] += cont
                acc[2] += integral(p, a0, b0) - cont
        return sums

    follower_flows, robot_flows = flows(followers), flows(others)
    out = []
    for j, (a0, b0) in enumerate(spans):
        injected = float(event_e[(event_t > t[a0]) & (event_t <= t[b0])].sum())
        f_jump, f_change, d_follow = follower_flows[j]
        d_robot = robot_flows[j][2]
        w_port = integral(port, a0, b0)
        d_stored = float(stored[b0] - stored[a0])
        d_kin = float(kinetic[b0] - kinetic[a0])
        out.append(CycleEnergy(
            index=j, t_start=float(t[a0 + 1]), t_end=float(t[b0 + 1]), injected=injected,
            follower_injected=f_jump, robot_injected=injected - f_jump, dissipated_robot=d_robot,
            dissipated_follower=d_follow, follower_delivered=-(f_change + d_follow),
            port_work=w_port, delta_stored=d_stored, delta_kinetic=d_kin,
            residual=injected - d_robot - d_follow - w_port - d_stored - d_kin,
            board_work=integral(board, a0, b0) if board is not None else math.nan,
        ))
    return out


def _jumps(e: np.ndarray, p: np.ndarray, rows: np.ndarray, dt: float) -> np.ndarray:
    """A component's energy jump [J] at the switch ``rows`` (zero elsewhere), from its energy
    ``e`` and power ``p`` per row (:func:`component_jumps`)."""
    jump = np.zeros(len(e))
    jump[rows] = e[rows] - e[rows - 1] - 0.5 * (p[rows] + p[rows - 1]) * dt
    return jump


#: The per-tick energy split that `vmdsl simulate` adds to its log as ``energy/<term>`` and the
#: recording plots (vmdsl.record.layout.energy_panel): the springs and dampers that act on the
#: robot (``acting_*``), the work of the virtual torques on the arm (``port_*``), and the
#: followers' bookkeeping of the reference transition (``follower_*``), apart. Cumulative
#: terms [J] start at 0 at the first row; ``*_power`` terms [W].
SPLIT_TERMS = ("acting_stored", "acting_dissipated", "port_work", "follower_stored", "follower_dissipated",
               "acting_dissipation_power", "port_power", "follower_dissipation_power")


def split_groups(with_robot: bool) -> dict[str, int]:
    """The RunLog column groups of :data:`SPLIT_TERMS` (no port terms without a robot)."""
    return {f"energy/{t}": 1 for t in SPLIT_TERMS if with_robot or not t.startswith("port_")}


def fill_split(log, mech) -> None:
    """Fill the :func:`split_groups` columns of the rows ``log`` holds (a log whose rows are
    all in memory) from its element and joint columns (:class:`SplitFiller`)."""
    from vmdsl.runlog import Chunk

    if log.n:
        SplitFiller(mech)(Chunk(log.data[: log.n], log.slices, 0, None))


class SplitFiller:
    """Fills the :func:`split_groups` columns of a run log, one group of rows (a
    :class:`vmdsl.runlog.Chunk`) after the other, in row order (a run log's ``fillers``).

    Per component c: dissipation power = power_c - (continuous) d energy_c / dt, where the
    continuous change leaves out the switch jumps (:func:`component_jumps`); the cumulative
    dissipation is its trapezoidal integral, so that over any interval
    injected = acting_dissipated + follower_dissipated + port work + change of stored and
    virtual kinetic energy (the ledger's balance, per tick). The running sums carried from one
    group to the next are added in row order, so the columns are the same bit for bit however
    the rows are grouped; dt is the first two rows' time step."""

    def __init__(self, mech):
        self.followers, self.others = _components(mech)
        self.dt: float | None = None
        self.sums = {"acting": 0.0, "follower": 0.0, "port": 0.0}  # running sums [W] (times dt: [J])

    def __call__(self, chunk) -> None:
        rows = chunk.with_prev()  # the row before comes along: differences and trapezoids
        lead = len(rows) - len(chunk)  # 1 with it, 0 for the run's first rows
        sl = chunk.slices
        m = len(rows)

        def col(name):
            return rows[:, sl[name].start]

        if self.dt is None and m > 1:
            t = col("t")
            self.dt = float(t[1] - t[0])
        dt = self.dt if self.dt is not None else 0.0  # the run's first row alone: every rate is 0
        switch = np.flatnonzero(np.diff(col("mode")) != 0) + 1
        terms = {}
        for prefix, names in (("acting", self.others), ("follower", self.followers)):
            stored, dissipation = np.zeros(m), np.zeros(m)
            for c in names:
                e, p = col(f"element/{c}/energy"), col(f"element/{c}/power")
                stored += e
                if m > 1:
                    continuous = np.diff(e) - _jumps(e, p, switch, dt)[1:]
                    # the rate over a tick is the trapezoid's: d_k = mean(p) - dE_cont/dt
                    dissipation[1:] += 0.5 * (p[1:] + p[:-1]) - continuous / dt
            terms[f"{prefix}_stored"] = stored
            terms[f"{prefix}_dissipation_power"] = dissipation
            terms[f"{prefix}_dissipated"] = self._cumulative(prefix, dissipation[lead:]) * dt
        if "tau" in chunk and "dq" in chunk:
            port = np.einsum("ij,ij->i", rows[:, sl["tau"]], rows[:, sl["dq"]])
            terms["port_power"] = port
            work = np.zeros(m)  # row 0 of the run: 0
            work[1:] = self._cumulative("port", 0.5 * (port[1:] + port[:-1])) * dt
            terms["port_work"] = work
        n = len(chunk)
        for term, values in terms.items():
            if f"energy/{term}" in chunk:
                chunk.data[:, sl[f"energy/{term}"].start] = values[len(values) - n:]

    def _cumulative(self, key: str, values: np.ndarray) -> np.ndarray:
        """The running sum of ``values`` continued from the earlier groups' (in row order)."""
        out = np.cumsum(np.concatenate([[self.sums[key]], values]))[1:]
        if len(out):
            self.sums[key] = float(out[-1])
        return out


def _board_power(log) -> np.ndarray | None:
    """Power [W] of the board's contact force on the blade: f . v of the contact point, here
    f . (v of the knife's wrist point + w x r) approximated by the contact point's finite
    difference while the contact persists (the rolling point itself moves along the edge, so
    the material velocity is what counts; None without contact columns)."""
    if "contact/force" not in log:
        return None
    # material velocity of the blade at the contact: the lowest edge point moves with the
    # knife's translation; use the wrist velocity as the translational part (rotation about
    # a point 0.1-0.2 m below the wrist adds < 10 % at the speeds of a rock chop)
    power = [np.where(b["contact/found"] > 0, np.einsum("ij,ij->i", b["contact/force"], b["wrist_vel"]), 0.0)
             for b in log.blocks(["contact/force", "contact/found", "wrist_vel"])]  # a row group at a time
    return np.concatenate(power) if power else np.zeros(0)


def tanh_spring_energy(k: float, sigma: float, length) -> np.ndarray:
    """Stored energy [J] of a saturating spring f = sigma tanh(k |z| / sigma) at extension
    ``length`` [m]: sigma^2 / k * ln cosh(k |z| / sigma)."""
    x = k * np.abs(np.asarray(length, dtype=float)) / sigma
    # ln cosh without overflow
    return sigma ** 2 / k * (x + np.log1p(np.exp(-2 * x)) - math.log(2.0))


def paper_switch_energy(log, k: float, sigma: float, point: str = "p2",
                        refs: tuple[str, str] = ("r21", "r22")) -> np.ndarray:
    """The paper's energy injected at each switch [J] (its E(t+) - E(t-)): the spring
    between ``point`` and the reference (k [N/m], sigma [N]) detached from one reference and
    attached to the other at the switch row, one value per mode change in the log."""
    mode = _column(log, "mode")
    rows = np.flatnonzero(np.diff(mode) != 0) + 1
    p = np.asarray(log[f"point/{point}"], dtype=float)
    ra, rb = (np.asarray(log[f"point/{r}"], dtype=float) for r in refs)
    out = []
    for r in rows:
        # leaving mode 0 (cut): from ra to rb; leaving mode 1 (raise): from rb to ra
        src, dst = (ra, rb) if np.rint(mode[r - 1]) == 0 else (rb, ra)
        before = tanh_spring_energy(k, sigma, np.linalg.norm(p[r - 1] - src[r - 1]))
        after = tanh_spring_energy(k, sigma, np.linalg.norm(p[r - 1] - dst[r - 1]))
        out.append(float(after - before))
    return np.array(out)
