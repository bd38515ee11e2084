"""The compiled mechanism: joint torques from joint positions and velocities, once per tick.

All mutable state lives in a :class:`Context` (one float64 buffer plus parameter values,
frame shifts and the switch log), so a context can be reset, copied (for Poincare
perturbations) and logged; the :class:`Mechanism` itself is immutable after compilation.

Sign convention (docs/semantics.md): a component acting on a coordinate z with force F
(the force *resisting* extension) applies the generalised force -J_z^T F, so
tau = -sum_i J_i^T F_i over the robot columns; the virtual masses feel the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import ir
from .lower import ENERGY_FIELDS, LAYOUT, OP_CODE, OUT_FIELDS, OUTW, Program


class ParameterError(ValueError):
    """A parameter value the mechanism cannot run with (a negative stiffness, a NaN, ...);
    ``span`` is the declaration or expression of the .vm file that cannot be computed."""

    def __init__(self, message: str, span=None):
        super().__init__(message)
        self.span = span


class StateError(ValueError):
    """An input of :meth:`Mechanism.step` (or ``new_context``) that cannot be used: not a
    number array, the wrong shape, or a non-finite value. ``argument`` names it (``q``, ``dq``,
    ``t``), ``expected`` says what it must be, ``got`` what it was. The context is unchanged."""

    def __init__(self, argument: str, expected: str, got: str):
        self.argument, self.expected, self.got = argument, expected, got
        super().__init__(f"{argument} must be {expected}; got {got}")


class UnstableError(FloatingPointError):
    """The virtual masses cannot be integrated at the control rate (docs/semantics.md,
    "Stability"): a stiffness/mass ratio above 4/h^2 (omega h > 2), a damping/mass ratio above
    2/h where the step is explicit, or a state that would not be finite. The masses were not
    advanced. mass: its name; ratio [1/s^2 or 1/s] and limit: the bound that failed; kind:
    "stiffness", "damping" or "non_finite"; t [s]."""

    reason = "unstable"

    def __init__(self, message: str, *, mass: str, kind: str, ratio: float, limit: float, t: float):
        super().__init__(message)
        self.mass, self.kind, self.ratio, self.limit, self.t = mass, kind, ratio, limit, t


def _shown(x) -> str:
    """What an input was, in words: 'an int64 array of shape (9,)', 'a list of 6 values'."""
    if isinstance(x, np.ndarray):
        return f"a{'n' * (x.dtype.name[0] in 'aeiou')} {x.dtype.name} array of shape {x.shape}"
    if isinstance(x, (list, tuple)):
        return f"a {type(x).__name__} of {len(x)} value{'s' * (len(x) != 1)}"
    return f"{type(x).__name__} {x!r}"[:80]


def joint_vector(name: str, x, n: int, what: str) -> np.ndarray:
    """``x`` as a C-contiguous float64 array of ``n`` finite values (from any array-like of
    integers or floats), or :class:`StateError`. what: 'joint positions [rad]'."""
    expected = f"{n} finite {what}: an array-like of shape ({n},)"
    try:
        a = np.asarray(x)
    except (TypeError, ValueError):
        raise StateError(name, expected, _shown(x)) from None
    if a.dtype.kind not in "iuf" or a.shape != (n,):
        kind = "" if a.dtype.kind in "iuf" else " (numbers are needed)"
        raise StateError(name, expected, _shown(x) + kind)
    a = np.ascontiguousarray(a, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise StateError(name, expected, f"{name}[{bad[0]}] = {a[bad[0]]}")
    return a


def finite_time(t) -> float:
    """``t`` [s] as a finite float, or :class:`StateError`."""
    try:
        value = float(t)
    except (TypeError, ValueError):
        raise StateError("t", "a finite time [s]", _shown(t)) from None
    if not math.isfinite(value):
        raise StateError("t", "a finite time [s]", repr(value))
    return value


@dataclass
class SwitchEvent:
    """One mode switch: when, which rule, the guard's operands and the energy it injected."""

    t: float  # [s]
    rule: str  # "cut -> raise"
    source: str
    target: str
    guards: dict[str, float]  # operand text -> value [SI]
    energy_jump: float  # [J] elastic energy after minus before (positive: injected)
    index: int  # position of the rule in priority order

    def to_dict(self) -> dict:
        return {"t": self.t, "kind": "switch", "rule": self.rule, "from": self.source, "to": self.target,
                "guards": dict(self.guards), "energy_jump": self.energy_jump}


@dataclass
class Context:
    """Everything that changes while a mechanism runs."""

    buf: np.ndarray
    params: dict[str, object]
    shifts: dict[str, tuple]
    initial: dict[int, tuple] = field(default_factory=dict)
    events: list[SwitchEvent] = field(default_factory=list)
    mechanism: "Mechanism | None" = field(default=None, repr=False)

    def copy(self) -> "Context":
        return Context(self.buf.copy(), dict(self.params), dict(self.shifts), dict(self.initial),
                       list(self.events), self.mechanism)

    # convenient read-only views
    @property
    def mode(self) -> str:
        return self.mechanism.program.mode_names[int(self.buf[self.mechanism.lay["mode"]])]

    @property
    def time(self) -> float:
        return float(self.buf[self.mechanism.lay["t"]])

    @property
    def tau(self) -> np.ndarray:
        return self.mechanism._tau_view(self)

    @property
    def x_virtual(self) -> np.ndarray:
        lay = self.mechanism.lay
        return self.buf[lay["x"]:lay["x"] + lay["nv"]]

    @property
    def v_virtual(self) -> np.ndarray:
        lay = self.mechanism.lay
        return self.buf[lay["v"]:lay["v"] + lay["nv"]]

    @property
    def counters(self) -> dict[str, int]:
        lay = self.mechanism.lay
        names = self.mechanism.program.mech.counters
        return {n: int(self.buf[lay["counters"] + i]) for i, n in enumerate(names)}


class Mechanism:
    """A .vm file compiled against a robot. Build one with :func:`vmdsl.compile`."""

    def __init__(self, program: Program, params: dict[str, object], control_rate: float | None = None):
        from . import _kernel

        self.program = program
        self.mech = program.mech
        self.profile = program.profile
        self.lay = program.layout
        self.defaults = dict(params)
        rate = control_rate or (self.profile.control_rate if self.profile else 1000.0)
        self.control_period = 1.0 / rate  # [s] the virtual masses advance by this each tick
        if program.nq:
            import pinocchio as pin

            self.model = self.profile.pin_model()
            self.data = self.model.createData()
            self._cjj = pin.computeJointJacobians
            J = self.data.J
            host_R = [self.data.oMi[h.joint].rotation for h in program.hosts]
            host_t = [self.data.oMi[h.joint].translation for h in program.hosts]
        else:
            self.model = self.data = self._cjj = None
            J, host_R, host_t = np.zeros((6, 1)), [], []
        tables = self._tables()
        self.kernel = _kernel.Kernel(*tables, self.control_period, J, host_R, host_t)
        self._kstep = self.kernel.step
        self._no_dq = np.zeros(max(program.nq, 1))
        lay = self.lay
        self._val = lay["val"]
        self._tau = slice(lay["tau"], lay["tau"] + program.nq)
        self.point_names = list(program.points)
        self.component_names = [c.name for c in program.components]
        self.mode_names = list(program.mode_names)
        self._checks = self._argument_checks()
        self._actions = self._compile_actions()
        self._log_plans: dict[int, tuple] = {}

    # ------------------------------------------------------------ construction

    def _tables(self):
        p = self.program
        lay = np.array([self.lay[k] for k in LAYOUT], dtype=np.int32)
        nodes = np.array([[OP_CODE[n.op], n.dim, n.a, n.b, n.c, n.val, n.jac, 0, *n.cols] for n in p.nodes],
                         dtype=np.int32).reshape(-1)
        laws = np.array(p.laws, dtype=np.int32).reshape(-1)
        masses = np.array(p.masses, dtype=np.int32).reshape(-1)
        sw = np.array(p.switch_rows, dtype=np.int32).reshape(-1)
        comps = np.array(p.comp_rows, dtype=np.int32).reshape(-1)
        select = np.array(p.select, dtype=np.int32)
        support = np.ascontiguousarray(p.support, dtype=np.int32).reshape(-1)
        return lay, nodes, laws, masses, sw, comps, select, support

    def _compile_actions(self):
        """Per switch rule: its actions as (kind, target, value closure or None)."""
        from .evaluate import compile_expr

        return [[(a.kind, a.target, compile_expr(a.value, self.program.env) if a.value is not None else None)
                 for a in sw.actions] for sw in self.program.switches]

    def _argument_checks(self):
        """Closures validating component arguments and masses whenever parameters change."""
        from .evaluate import compile_expr

        checks = []
        for comp in self.program.components:
            for spec in comp.spec.args:
                if spec.minimum == "any" or spec.name not in comp.args:
                    continue
                arg = comp.args[spec.name]
                checks.append((f"{comp.category} '{comp.name}': {spec.name}", spec.minimum,
                               compile_expr(arg, self.program.env), arg.span or comp.span))
        for name, m in self.mech.masses.items():
            checks.append((f"mass of '{name}'", "positive", compile_expr(m.mass, self.program.env), m.mass.span or m.span))
        return checks

    # ------------------------------------------------------------ contexts

    def new_context(self, q0=None, t0: float = 0.0, params: dict[str, object] | None = None) -> Context:
        """A fresh context at configuration ``q0`` [rad] and time ``t0`` [s]: initial mode,
        ``initial()`` points frozen at q0, virtual masses at the projections of their
        ``near`` points and at rest."""
        p = self.program
        lay = self.lay
        ctx = Context(np.zeros(lay["size"]), dict(self.defaults), {f: (0.0, 0.0, 0.0) for f in self.mech.shifted_frames},
                      mechanism=self)
        if params:
            self.set_params(ctx, params, refresh=False)
        buf = ctx.buf
        buf[lay["t"]] = buf[lay["tlast"]] = buf[lay["mode_t0"]] = t0
        buf[lay["mode"]] = p.initial_mode
        buf[lay["enabled"]:lay["enabled"] + len(p.components)] = 1.0
        self._enter_mode(ctx, p.initial_mode)
        q0 = self._q(q0)
        dq0 = self._no_dq
        if p.nq:
            self._cjj(self.model, self.data, q0)
        ctx.initial = {key: (0.0, 0.0, 0.0) for key, _ in p.initials}
        self.refresh(ctx)
        self.kernel.evaluate(buf, dq0)
        if p.initials:
            for key, node in p.initials:
                ctx.initial[key] = tuple(self._node_value(ctx, node))
            self.refresh(ctx)
            self.kernel.evaluate(buf, dq0)
        if p.nears:
            P = buf[lay["params"]:]
            for mi, node in p.nears:
                dof, ndof, a0, a1, a2, _m, o_off, r_off, _f = p.masses[mi]
                R = P[r_off:r_off + 9].reshape(3, 3)
                local = R.T @ (self._node_value(ctx, node) - P[o_off:o_off + 3])
                for k, ax in enumerate((a0, a1, a2)[:ndof]):
                    buf[lay["x"] + dof + k] = local[ax]
            self.kernel.evaluate(buf, dq0)
        buf[lay["energy"]] = self.kernel.stored_energy(buf)
        return ctx

    def reset(self, ctx: Context, q0=None, t0: float = 0.0) -> Context:
        """Reset ``ctx`` in place to a fresh context, keeping its parameter values."""
        fresh = self.new_context(q0, t0, params=ctx.params)
        ctx.buf[:] = fresh.buf
        ctx.params, ctx.shifts, ctx.initial, ctx.events = fresh.params, fresh.shifts, fresh.initial, []
        return ctx

    def _q(self, q0) -> np.ndarray:
        if self.program.nq == 0:
            return self._no_dq
        if q0 is None:
            return np.array(self.profile.q_start, dtype=float)
        return joint_vector("q0", q0, self.program.nq, "joint positions [rad]")

    def refresh(self, ctx: Context) -> None:
        """Recompute every parameter-level slot (gains, fixed points, frames) for ``ctx``."""
        p = self.program
        p.env.cur = ctx
        P = ctx.buf[self.lay["params"]:self.lay["params"] + p.nparams]
        span = None
        try:
            for slot in p.slots:
                span = slot.span
                value = slot.compute()
                if slot.size == 1:
                    P[slot.offset] = value
                else:
                    P[slot.offset:slot.offset + slot.size] = value
            for label, minimum, f, span in self._checks:
                v = f()
                values = v if isinstance(v, tuple) else (v,)
                if any(not math.isfinite(x) for x in values):
                    raise ParameterError(f"{label} is not finite ({v})", span)
                if minimum == "positive" and any(x <= 0 for x in values):
                    raise ParameterError(f"{label} must be positive, got {v}", span)
                if minimum == "nonnegative" and any(x < 0 for x in values):
                    raise ParameterError(f"{label} must not be negative, got {v}", span)
        except (ArithmeticError, ValueError) as exc:
            if isinstance(exc, ParameterError):
                raise
            raise ParameterError(f"cannot compute {slot.label}: {exc}", span) from None
        finally:
            p.env.cur = None
        if not np.all(np.isfinite(P)):
            bad = next(s for s in p.slots if not np.all(np.isfinite(P[s.offset:s.offset + s.size])))
            raise ParameterError(f"{bad.label} is not finite with these parameters", bad.span)

    def set_params(self, ctx: Context, values: dict[str, object], refresh: bool = True) -> None:
        """Set parameters of a context: numbers in SI units or strings with units (``"150 N/m"``)."""
        from .diagnostics import render_all
        from .overrides import resolve_params

        resolved, diags = resolve_params(self.mech, None, values)
        errors = [d for d in diags if d.severity == "error"]
        if errors:
            raise ParameterError(render_all(errors))
        for name in values:
            ctx.params[name] = resolved[name]
        if refresh:
            self.refresh(ctx)

    # ------------------------------------------------------------ the tick

    def step(self, ctx: Context, t: float, q, dq) -> np.ndarray:
        """Joint torques [N*m] at time t [s] for joint positions q [rad] and velocities dq
        [rad/s] (array-likes of nq numbers; float64 arrays are used as they are). Evaluates
        the switch rules first, then the forces, then advances the virtual masses by one
        control period. Returns a view into the context, overwritten by the next step (copy
        it to keep it). An input that is not nq finite numbers raises :class:`StateError`
        and leaves the context as it was. Without a robot, q and dq are ignored."""
        if self._cjj is not None:
            try:
                self._cjj(self.model, self.data, q)
            except Exception:  # not a q pinocchio takes (a list, another length): say why
                return self._step_checked(ctx, t, q, dq)
        else:
            dq = self._no_dq
        k = self._kstep(ctx.buf, t, dq)  # checks t, dq and the kinematics of q before any change
        if k == -1:
            return ctx.buf[self._tau]
        if k == -2:  # an input the kernel cannot use as it is: convert it, or say why not
            return self._step_checked(ctx, t, q, dq)
        if k == -3:
            raise self._unstable(ctx, t)
        self._switch(ctx, k, t, dq)
        return ctx.buf[self._tau]

    def _step_checked(self, ctx: Context, t, q, dq) -> np.ndarray:
        """The step on converted inputs (lists, integer or float32 arrays, non-contiguous
        views), or :class:`StateError` for inputs that are not nq finite numbers."""
        t = finite_time(t)
        if self._cjj is not None:
            q = joint_vector("q", q, self.program.nq, "joint positions [rad]")
            dq = joint_vector("dq", dq, self.program.nq, "joint velocities [rad/s]")
            self._cjj(self.model, self.data, q)
        else:
            dq = self._no_dq
        k = self._kstep(ctx.buf, t, dq)
        if k == -2:  # finite inputs, and still non-finite kinematics
            raise StateError("q", "joint positions with finite kinematics", f"non-finite Jacobians at q = {q}")
        if k == -3:
            raise self._unstable(ctx, t)
        if k >= 0:
            self._switch(ctx, k, t, dq)
        return ctx.buf[self._tau]

    def _switch(self, ctx: Context, k: int, t: float, dq) -> None:
        p = self.program
        lay = self.lay
        buf = ctx.buf
        sw = p.switches[k]
        guards = {text: float(self._node_value(ctx, node)[0]) for text, node in p.probes[k]}
        before = self.kernel.stored_energy(buf)
        target = p.mode_names.index(sw.target)
        buf[lay["mode"]] = target
        buf[lay["mode_t0"]] = t
        self._enter_mode(ctx, target)
        changed = False
        p.env.cur = ctx
        for kind, target, value in self._actions[k]:
            if kind == "shift":
                d = value()
                s = ctx.shifts[target]
                ctx.shifts[target] = (s[0] + d[0], s[1] + d[1], s[2] + d[2])
                changed = True
            elif kind == "set":
                v = value()
                param = self.mech.params[target]
                if param.lower is not None:
                    v = min(max(v, param.lower), param.upper)
                ctx.params[target] = v
                changed = True
            elif kind in ("enable", "disable"):
                buf[lay["enabled"] + self.component_names.index(target)] = 1.0 if kind == "enable" else 0.0
            elif kind == "count":
                buf[lay["counters"] + self.mech.counters.index(target)] += 1
        p.env.cur = None
        if changed:
            self.refresh(ctx)
        self.kernel.evaluate(buf, dq)
        after = self.kernel.stored_energy(buf)
        buf[lay["energy"] + ENERGY_FIELDS.index("injected")] += after - before
        ctx.events.append(SwitchEvent(t, sw.text, sw.source, sw.target, guards, after - before, k))
        if self.kernel.finish(buf, dq):
            raise self._unstable(ctx, t)

    def _unstable(self, ctx: Context, t: float) -> UnstableError:
        """The fault of a refused virtual step, from the bounds the kernel left in the context:
        per virtual DoF i, g_i = sum_j |K_ij| / m_i (a bound of the squared angular frequencies
        [1/s^2]) in the rhs block and d_i = sum_j |D_ij| / m_i (of the damping rates [1/s]) in
        the first row of the matrix block; an infinite g_i marks a state that would not be
        finite."""
        lay, h, nv = self.lay, self.control_period, self.program.nv
        g = ctx.buf[lay["b"]:lay["b"] + nv]
        d = ctx.buf[lay["A"]:lay["A"] + nv]
        names = list(self.mech.masses)
        owner = [names[i] for i, row in enumerate(self.program.masses) for _ in range(row[1])]
        rate = 1.0 / h
        if not np.all(np.isfinite(g)):
            i = int(np.flatnonzero(~np.isfinite(g))[0])
            return UnstableError(f"unstable: the state of virtual mass '{owner[i]}' would not be finite at "
                                 f"t = {t:.3f} s", mass=owner[i], kind="non_finite", ratio=math.inf,
                                 limit=0.0, t=t)
        i = int(np.argmax(g * h * h))
        if g[i] * h * h > 4.0:
            limit = 4.0 / (h * h)
            return UnstableError(
                f"unstable: virtual mass '{owner[i]}' at t = {t:.3f} s: stiffness/mass {g[i]:.3g} 1/s^2 "
                f"(omega h = {math.sqrt(g[i]) * h:.3g}) is above {limit:.3g} 1/s^2 (omega h = 2), what the "
                f"{rate:g} Hz control rate can integrate; soften the springs on it, give it more mass, or "
                f"raise the control rate", mass=owner[i], kind="stiffness", ratio=float(g[i]), limit=limit, t=t)
        i = int(np.argmax(d))
        limit = 2.0 / h
        return UnstableError(
            f"unstable: virtual mass '{owner[i]}' at t = {t:.3f} s: damping/mass {d[i]:.3g} 1/s is above "
            f"{limit:.3g} 1/s, what the {rate:g} Hz control rate can integrate explicitly (a negative tangent "
            f"stiffness made the implicit step unsolvable)", mass=owner[i], kind="damping", ratio=float(d[i]),
            limit=limit, t=t)

    def _enter_mode(self, ctx: Context, mode: int) -> None:
        mdef = self.mech.modes[self.program.mode_names[mode]]
        for name, on in mdef.toggles:
            ctx.buf[self.lay["enabled"] + self.component_names.index(name)] = 1.0 if on else 0.0

    # ------------------------------------------------------------ reading a context

    def _node_value(self, ctx: Context, node: int) -> np.ndarray:
        nd = self.program.nodes[node]
        start = self._val + nd.val
        return ctx.buf[start:start + nd.dim]

    def _tau_view(self, ctx: Context) -> np.ndarray:
        return ctx.buf[self._tau]

    def point(self, ctx: Context, name: str) -> np.ndarray:
        """World position [m] of a named point, mass or ref at the last evaluation."""
        if name not in self.program.points:
            raise KeyError(f"no point '{name}'; points: {', '.join(self.point_names)}")
        return self._node_value(ctx, self.program.points[name]).copy()

    def points(self, ctx: Context) -> np.ndarray:
        return np.array([self._node_value(ctx, i) for i in self.program.points.values()])

    def element(self, ctx: Context, name: str) -> dict[str, float | np.ndarray]:
        """extension [m], rate [m/s], force [N], power [W] and stored energy [J] of a component
        (SI units of its coordinate), and force_vec: the force on its first end [N]."""
        if name not in self.component_names:
            raise KeyError(f"no component '{name}'; components: {', '.join(self.component_names)}")
        i = self.component_names.index(name)
        base = self.lay["out"] + OUTW * i
        out = ctx.buf[base:base + OUTW]
        values: dict = {f: float(out[j]) for j, f in enumerate(OUT_FIELDS)}
        values["force_vec"] = out[5:8].copy()
        values["enabled"] = bool(ctx.buf[self.lay["enabled"] + i])
        return values

    def energy(self, ctx: Context) -> dict[str, float]:
        """stored [J] (springs), virtual_kinetic [J], dissipated [J] (virtual dampers, cumulative),
        injected [J] (elastic energy added by switches, cumulative), dissipation_power [W]."""
        base = self.lay["energy"]
        return {f: float(ctx.buf[base + i]) for i, f in enumerate(ENERGY_FIELDS)}

    def stored_energy(self, ctx: Context) -> float:
        """Potential energy stored in the enabled springs now [J]."""
        return float(self.kernel.stored_energy(ctx.buf))

    def robot_energy(self, ctx: Context) -> float:
        """The stored energy that can do work on the robot [J]: every enabled spring's but the
        followers' (a follower moves a virtual mass towards a reference; its spring only
        books the reference transition, ~0.7 kJ per switch in rock_chop.vm, and its damper
        dissipates it before the robot feels any). Evaluated at the last tick."""
        followers = self._follower_slots
        total = self.stored_energy(ctx)
        for i in followers:
            if ctx.buf[self.lay["enabled"] + i]:
                total -= float(ctx.buf[self.lay["out"] + OUTW * i + OUT_FIELDS.index("energy")])
        return total

    @property
    def _follower_slots(self) -> list[int]:
        return [i for i, c in enumerate(self.program.components) if c.category == "follower"]

    # ------------------------------------------------------------ logging (RunLog columns)

    def log_groups(self) -> dict[str, int]:
        groups = {"mode": 1}
        for name in self.point_names:
            groups[f"point/{name}"] = 3
        for comp in self.program.components:
            for f in OUT_FIELDS:
                groups[f"element/{comp.name}/{f}"] = 1
            if comp.coord.type.kind == ir.VECTOR:
                groups[f"element/{comp.name}/force_vec"] = 3
        for f in ENERGY_FIELDS:
            groups[f"energy/{f}"] = 1
        return groups

    def log_index(self) -> np.ndarray:
        """Indices into a context buffer, in the order of :meth:`log_groups` columns."""
        idx = [self.lay["mode"]]
        for name in self.point_names:
            nd = self.program.nodes[self.program.points[name]]
            idx += [self._val + nd.val + r for r in range(3)]
        for i, comp in enumerate(self.program.components):
            base = self.lay["out"] + OUTW * i
            idx += [base + j for j in range(len(OUT_FIELDS))]
            if comp.coord.type.kind == ir.VECTOR:
                idx += [base + 5, base + 6, base + 7]
        idx += [self.lay["energy"] + i for i in range(len(ENERGY_FIELDS))]
        return np.array(idx, dtype=np.intp)

    def write_log(self, ctx: Context, row: np.ndarray, slices: dict[str, slice]) -> None:
        """Fill this mechanism's groups of a RunLog row: one gather when the groups are
        contiguous in the log (as when added with ``log_groups()`` in one block)."""
        plan = self._log_plans.get(id(slices))
        if plan is None:
            idx = self.log_index()
            names = list(self.log_groups())
            start, stop = slices[names[0]].start, slices[names[-1]].stop
            if stop - start == len(idx):
                plan = (slice(start, stop), idx)
            else:
                dest = np.concatenate([np.arange(slices[n].start, slices[n].stop) for n in names])
                plan = (dest, idx)
            self._log_plans[id(slices)] = plan
        dest, idx = plan
        row[dest] = ctx.buf[idx]

    def describe(self) -> dict:
        """Names and kinds of points and elements, for recorders and viewers."""
        return {
            "points": [(n, self.mech.point_kind(n)) for n in self.point_names],
            "elements": [(c.name, c.category, c.ends) for c in self.program.components],
            "modes": list(self.mode_names),
            "robot": self.profile.name if self.profile else None,
        }

    def __repr__(self) -> str:
        p = self.program
        robot = self.profile.name if self.profile else "no robot"
        return (f"<Mechanism {self.mech.path}: {robot}, {len(p.nodes)} nodes, {len(p.components)} components, "
                f"{p.nv} virtual DoFs, modes {', '.join(p.mode_names)}>")

