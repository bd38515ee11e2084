"""Checked mechanism + robot -> evaluation program (the tables the C kernel runs).

Lowering splits every expression by variability: maximal PARAM-level sub-expressions become
*slots* (values in the context's parameter block, recomputed in Python by closures whenever a
parameter is set or a frame shifted); STATE-level operations become kernel nodes in
topological order. Robot points become (host joint, offset in the joint frame); virtual masses
become (frame origin, rotation, fixed coordinates, free axes) over the virtual DoF vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import evaluate as ev
from . import ir
from .components import Law

# kernel op codes (must match _kernel.c)
OPS = [
    "const", "robot_point", "robot_axis", "vpoint", "select",
    "add", "sub", "neg", "scale", "mul", "div", "vdiv", "comp",
    "norm", "dot", "abs", "min", "max", "sqrt", "sin", "cos", "tan",
    "exp", "log", "tanh", "atan2", "pow", "proj_axis", "proj_plane", "rate",
    "lt", "le", "gt", "ge", "eq", "ne", "and", "or", "not",
    "time", "mode_time", "counter",
]
OP_CODE = {name: i + 1 for i, name in enumerate(OPS)}
BINARY = {"add", "sub", "scale", "mul", "div", "vdiv", "dot", "min", "max", "atan2", "proj_axis", "proj_plane",
          "lt", "le", "gt", "ge", "eq", "ne", "and", "or"}
LAW_CODE = {"linear_spring": 1, "tanh_spring": 2, "linear_damper": 3}
LAYOUT = ["nq", "nv", "nnode", "nlaw", "nmass", "nsw", "ncomp", "nhost", "nmode",
          "t", "tlast", "mode", "mode_t0", "started",
          "x", "v", "enabled", "counters", "energy", "params", "tau", "out", "val", "jac", "A", "b", "size"]
OUT_FIELDS = ("extension", "rate", "force", "power", "energy")
OUTW = 8
ENERGY_FIELDS = ("stored", "virtual_kinetic", "dissipated", "injected", "dissipation_power")
IR_TO_OP = {"pdiff": "sub", "padd": "add", "psub": "sub"}


class LoweringError(Exception):
    """Something a checked mechanism asks for that this robot cannot give (a frame missing from
    the pinocchio model); the message says what."""


@dataclass
class Node:
    op: str
    dim: int
    a: int = 0
    b: int = 0
    c: int = 0
    label: str = ""
    val: int = 0
    jac: int = -1
    needs_jac: bool = False
    cols: tuple[int, int, int, int] = (0, 0, 0, 0)  # nonzero Jacobian columns: robot [r0, r1), virtual [v0, v1)


@dataclass
class Slot:
    offset: int
    size: int
    compute: object  # closure -> float | 3-tuple | 9-tuple
    label: str
    span: object = None  # vmdsl.source.Span of the expression or declaration it comes from


@dataclass
class Host:
    joint: int  # pinocchio joint id
    name: str


@dataclass
class Program:
    mech: ir.Mechanism
    profile: object | None  # robots.RobotProfile
    nq: int
    nv: int
    nodes: list[Node]
    laws: list[tuple]  # (law code, component, node, dim, kdim, p0, p1, p2)
    masses: list[tuple]  # (dof, ndof, ax0, ax1, ax2, mass, origin, R, fixed)
    mass_names: list[str]
    switches: list[ir.SwitchDef]
    switch_rows: list[tuple]  # (source, target, guard node, dwell slot)
    components: list[ir.ComponentDef]
    comp_rows: list[tuple]  # (enabled index, out offset, first law, law count)
    select: list[int]
    hosts: list[Host]
    support: np.ndarray  # (hosts, nq) int32
    slots: list[Slot]
    nparams: int
    mode_names: list[str]
    initial_mode: int
    points: dict[str, int]  # point name -> node
    probes: list[list[tuple[str, int]]]  # per switch: (text, node)
    initials: list[tuple[int, int]]  # (key, node) frozen at context creation
    nears: list[tuple[int, int]]  # (mass index, node of its near point)
    env: "ParamEnv"
    layout: dict[str, int] = field(default_factory=dict)


class ParamEnv:
    """Closures over the context being refreshed: ``cur`` is set before each refresh."""

    def __init__(self, mech: ir.Mechanism):
        self.mech = mech
        self.cur = None  # the runtime Context
        self._frames: dict[str, object] = {}
        self._points: dict[str, object] = {}

    def param(self, name):
        return lambda: self.cur.params[name]

    def frame(self, name):
        if name in self._frames:
            return self._frames[name]
        fdef = self.mech.frames[name]
        base = ev.compile_expr(fdef.expr, self)
        if name in self.mech.shifted_frames:
            def shifted():
                R, p = base()
                s = self.cur.shifts[name]
                return R, (p[0] + s[0], p[1] + s[1], p[2] + s[2])

            f = shifted
        else:
            f = base
        self._frames[name] = f
        return f

    def point(self, name):
        if name not in self._points:
            self._points[name] = ev.compile_expr(self.mech.points[name].expr, self)
        return self._points[name]

    def robot_frame(self, e):
        raise ev.EvalError(f"robot frame '{e.frame}' is not fixed")

    def initial(self, e):
        key = id(e)
        return lambda: self.cur.initial[key]


def lower(mech: ir.Mechanism, profile=None) -> Program:
    return _Lowering(mech, profile).run()


class _Lowering:
    def __init__(self, mech: ir.Mechanism, profile):
        self.mech = mech
        self.profile = profile
        self.env = ParamEnv(mech)
        self.nodes: list[Node] = []
        self.memo: dict[int, int] = {}
        self.point_nodes: dict[str, int] = {}
        self.slots: list[Slot] = []
        self.nparams = 0
        self.hosts: list[Host] = []
        self.host_of_joint: dict[int, int] = {}
        self.select: list[int] = []
        self.initials: list[tuple[int, int]] = []
        self.where = None  # the span of the declaration being lowered: where its slots come from
        if profile is not None:
            self.model = profile.pin_model()
            self.nq = self.model.nv
        else:
            self.model = None
            self.nq = 0
        self.mode_names = list(mech.modes)
        # virtual DoFs
        self.mass_names = list(mech.masses)
        self.mass_index = {n: i for i, n in enumerate(self.mass_names)}
        self.dof_of: list[int] = []
        dof = 0
        for name in self.mass_names:
            self.dof_of.append(dof)
            dof += len(mech.masses[name].free)
        self.nv = dof

    # ------------------------------------------------------------ slots

    def slot(self, size: int, compute, label: str, span=None) -> int:
        off = self.nparams
        self.slots.append(Slot(off, size, compute, label, span or self.where))
        self.nparams += size
        return off

    def const_slot(self, value, label: str) -> int:
        v = value
        size = 1 if not isinstance(value, tuple) else len(value)
        return self.slot(size, lambda: v, label)

    def expr_slot(self, e: ir.E, size: int, label: str) -> int:
        return self.slot(size, ev.compile_expr(e, self.env), label, e.span)

    # ------------------------------------------------------------ nodes

    def add(self, node: Node) -> int:
        self.nodes.append(node)
        return len(self.nodes) - 1

    @staticmethod
    def dim_of(e: ir.E) -> int:
        return 1 if e.type.kind in (ir.SCALAR, ir.BOOL) else 3

    def label(self, e: ir.E) -> str:
        return e.span.text if e.span is not None else ""

    def node(self, e: ir.E) -> int:
        """The node computing ``e``; structurally equal expressions share one node."""
        key = structural_key(e)
        if key in self.memo:
            return self.memo[key]
        idx = self._node(e)
        self.memo[key] = idx
        return idx

    def _node(self, e: ir.E) -> int:
        dim = self.dim_of(e)
        if isinstance(e, ir.PointRef):
            return self.named_point(e.name)
        if e.var <= ir.Var.PARAM and e.type.kind in (ir.SCALAR, ir.VECTOR, ir.POINT, ir.AXIS, ir.PLANE, ir.BOOL):
            off = self.expr_slot(e, dim, f"'{self.label(e)}'")
            return self.add(Node("const", dim, off, label=self.label(e)))
        if isinstance(e, ir.Builtin):
            return self.add(Node(e.name, 1, label=e.name))
        if isinstance(e, ir.CounterRef):
            return self.add(Node("counter", 1, self.mech.counters.index(e.name), label=e.name))
        if not isinstance(e, ir.Op):
            raise LoweringError(f"cannot lower {type(e).__name__}")
        op = e.op
        if op == "point_in":
            frame, coords = e.args
            host, local = self.moving_frame(frame)
            coords_f = ev.compile_expr(coords, self.env)

            def offset(local=local, coords_f=coords_f):
                R, p = local()
                q = ev.matvec(R, coords_f())
                return (q[0] + p[0], q[1] + p[1], q[2] + p[2])

            off = self.slot(3, offset, f"'{self.label(e)}'")
            return self.add(Node("robot_point", 3, host, off, label=self.label(e)))
        if op == "origin":
            host, local = self.moving_frame(e.args[0])
            off = self.slot(3, lambda local=local: local()[1], f"'{self.label(e)}'")
            return self.add(Node("robot_point", 3, host, off, label=self.label(e)))
        if op in ("axis", "plane"):
            host, local = self.moving_frame(e.args[0])
            i = e.index
            off = self.slot(3, lambda local=local: ev.column(local()[0], i), f"'{self.label(e)}'")
            return self.add(Node("robot_axis", 3, host, off, label=self.label(e)))
        if op == "comp":
            a = self.node(e.args[0])
            return self.add(Node("comp", 1, a, e.index, label=self.label(e)))
        if op == "pow":
            a = self.node(e.args[0])
            off = self.expr_slot(e.args[1], 1, f"the exponent of '{self.label(e)}'")
            return self.add(Node("pow", 1, a, off, label=self.label(e)))
        if op == "scale":
            s, v = e.args
            if s.type.kind != ir.SCALAR:
                s, v = v, s
            return self.add(Node("scale", 3, self.node(s), self.node(v), label=self.label(e)))
        if op == "initial":
            raise LoweringError("initial() of a moving point is a slot, not a node")
        name = IR_TO_OP.get(op, op)
        if name not in OP_CODE:
            raise LoweringError(f"'{op}' is not available while the robot moves")
        args = [self.node(a) for a in e.args]
        if len(args) == 1:
            return self.add(Node(name, dim, args[0], label=self.label(e)))
        return self.add(Node(name, dim, args[0], args[1], label=self.label(e)))

    def named_point(self, name: str) -> int:
        if name in self.point_nodes:
            return self.point_nodes[name]
        mech = self.mech
        if name in mech.masses:
            idx = self.add(Node("vpoint", 3, self.mass_index[name], label=name))
        elif name in mech.refs:
            ref = mech.refs[name]
            cands = []
            for mode in mech.modes.values():
                target = mode.bindings.get(name, ref.default)
                cands.append(self.node(target))
            table = len(self.select)
            self.select += cands
            idx = self.add(Node("select", 3, table, label=name))
        else:
            idx = self.node(mech.points[name].expr)
            self.nodes[idx].label = name
        self.point_nodes[name] = idx
        return idx

    def moving_frame(self, e: ir.E):
        """(host index, closure of the placement relative to the host joint) of a moving frame."""
        if isinstance(e, ir.FrameRef):
            return self.moving_frame(self.mech.frames[e.name].expr)
        if isinstance(e, ir.RobotFrame):
            if self.model is None:
                raise LoweringError(f"robot frame '{e.frame}' needs a robot")
            if not self.model.existFrame(e.link):
                raise LoweringError(f"the robot model has no frame '{e.link}'")
            frame = self.model.frames[self.model.getFrameId(e.link)]
            joint = int(frame.parentJoint)
            M = frame.placement
            R0 = tuple(float(v) for v in np.asarray(M.rotation).reshape(-1))
            p0 = tuple(float(v) for v in np.asarray(M.translation))
            base = ev.compose((R0, p0), (ev.rpy(*e.rpy), tuple(e.xyz)))
            if joint not in self.host_of_joint:
                self.host_of_joint[joint] = len(self.hosts)
                self.hosts.append(Host(joint, self.model.names[joint]))
            return self.host_of_joint[joint], (lambda base=base: base)
        if isinstance(e, ir.Op) and e.op == "compose":
            host, inner = self.moving_frame(e.args[0])
            tf = ev.compile_expr(e.args[1], self.env)
            return host, (lambda inner=inner, tf=tf: ev.compose(inner(), tf()))
        raise LoweringError("this frame cannot move with the robot")

    # ------------------------------------------------------------ the program

    def run(self) -> Program:
        mech = self.mech
        # masses
        masses = []
        for i, name in enumerate(self.mass_names):
            m = mech.masses[name]
            self.where = m.span
            frame = ev.IDENTITY if m.frame == "world" else None
            ff = (lambda: ev.IDENTITY) if frame else self.env.frame(m.frame)
            mass_off = self.expr_slot(m.mass, 1, f"the mass of '{name}'")
            origin_off = self.slot(3, lambda ff=ff: ff()[1], f"the origin of the frame of mass '{name}'")
            rot_off = self.slot(9, lambda ff=ff: ff()[0], f"the rotation of the frame of mass '{name}'")
            fixed_f = [ev.compile_expr(c, self.env) if c is not None else (lambda: 0.0) for c in m.fixed]
            fixed_off = self.slot(3, lambda fixed_f=fixed_f: tuple(float(f()) for f in fixed_f),
                                  f"the fixed coordinates of mass '{name}'")
            axes = list(m.free) + [0] * (3 - len(m.free))
            masses.append((self.dof_of[i], len(m.free), *axes, mass_off, origin_off, rot_off, fixed_off))
        # every named point gets a node (for logging and drawing)
        for name in list(mech.points) + list(mech.masses) + list(mech.refs):
            decl = mech.points.get(name) or mech.masses.get(name) or mech.refs.get(name)
            self.where = decl.span
            self.named_point(name)
        # components and their laws
        comps, comp_rows, laws = [], [], []
        roots = []
        for ci, comp in enumerate(mech.components.values()):
            self.where = comp.span
            coord = self.node(comp.coord)
            roots.append(coord)
            mass = mech.masses[comp.ends[0]].mass if comp.spec.first_end_mass and comp.ends else None
            spec_laws: list[Law] = comp.spec.lower(comp.args, comp.coord, mass)
            first = len(laws)
            for law in spec_laws:
                laws.append(self.law_row(law, ci, coord, comp))
            comps.append(comp)
            comp_rows.append((ci, OUTW * ci, first, len(spec_laws)))
        # switches
        sw_rows, probes = [], []
        for sw in mech.switches:
            self.where = sw.span
            guard = self.node(sw.guard)
            dwell = self.expr_slot(sw.dwell, 1, f"the dwell of switch '{sw.text}'") if sw.dwell is not None else -1
            sw_rows.append((self.mode_names.index(sw.source), self.mode_names.index(sw.target), guard, dwell))
            probes.append([(text, self.node(e)) for text, e in sw.probes])
        self.where = None
        # initial() points: slots frozen at context creation from the value of their argument
        initials = []
        for e in list(self.memo_initials()):
            initials.append((id(e), self.node(e.args[0])))
        nears = [(self.mass_index[name], self.node(m.near)) for name, m in mech.masses.items() if m.near is not None]
        # Jacobians: needed by component coordinates and rate() arguments, and by what they use
        for i, nd in enumerate(self.nodes):
            if nd.op == "rate":
                roots.append(nd.a)
        self.mark_jacobians(roots)
        program = Program(
            mech=mech, profile=self.profile, nq=self.nq, nv=self.nv, nodes=self.nodes, laws=laws,
            masses=masses, mass_names=self.mass_names, switches=list(mech.switches), switch_rows=sw_rows,
            components=comps, comp_rows=comp_rows, select=self.select, hosts=self.hosts,
            support=self.support(), slots=self.slots, nparams=self.nparams, mode_names=self.mode_names,
            initial_mode=self.mode_names.index(mech.initial_mode), points=dict(self.point_nodes),
            probes=probes, initials=initials, nears=nears, env=self.env,
        )
        self.column_ranges(program)
        program.layout = self.layout(program)
        return program

    def column_ranges(self, prog: Program) -> None:
        """The Jacobian columns each node can depend on (the kernel skips the others)."""
        nq = prog.nq
        empty = (0, 0, nq, nq)

        def union(a, b):
            r = (min(a[0], b[0]), max(a[1], b[1])) if a[1] > a[0] and b[1] > b[0] else (a[:2] if a[1] > a[0] else b[:2])
            v = (min(a[2], b[2]), max(a[3], b[3])) if a[3] > a[2] and b[3] > b[2] else (a[2:] if a[3] > a[2] else b[2:])
            if r[1] <= r[0]:
                r = (0, 0)
            if v[1] <= v[0]:
                v = (nq, nq)
            return r + v

        for i, nd in enumerate(prog.nodes):
            if nd.op in ("robot_point", "robot_axis"):
                cols = [k for k in range(nq) if prog.support[nd.a, k]]
                nd.cols = (min(cols), max(cols) + 1, nq, nq) if cols else empty
            elif nd.op == "vpoint":
                dof, ndof = prog.masses[nd.a][0], prog.masses[nd.a][1]
                nd.cols = (0, 0, nq + dof, nq + dof + ndof)
            elif nd.op == "select":
                c = empty
                for cand in prog.select[nd.a:nd.a + len(prog.mode_names)]:
                    c = union(c, prog.nodes[cand].cols)
                nd.cols = c
            elif nd.op in ("const", "time", "mode_time", "counter", "rate") or nd.op in (
                    "lt", "le", "gt", "ge", "eq", "ne", "and", "or", "not"):
                nd.cols = empty
            else:
                c = prog.nodes[nd.a].cols
                if nd.op in BINARY:
                    c = union(c, prog.nodes[nd.b].cols)
                nd.cols = c

    def memo_initials(self):
        seen = set()
        for comp in self.mech.components.values():
            yield from self._initials(comp.coord, seen)
        for p in self.mech.points.values():
            yield from self._initials(p.expr, seen)

    def _initials(self, e, seen):
        for sub in ir.walk(e):
            if isinstance(sub, ir.Op) and sub.op == "initial" and id(sub) not in seen:
                seen.add(id(sub))
                yield sub
            if isinstance(sub, ir.PointRef) and sub.name in self.mech.points and sub.name not in seen:
                seen.add(sub.name)
                yield from self._initials(self.mech.points[sub.name].expr, seen)

    def law_row(self, law: Law, ci: int, coord: int, comp: ir.ComponentDef) -> tuple:
        code = LAW_CODE[law.law]
        dim = self.nodes[coord].dim
        p = law.params
        label = f"{comp.category} '{comp.name}': the {law.law.replace('_', ' ')}'s".replace("'s'", "'")
        if law.law == "linear_damper":
            kdim = 3 if _is_vector(p["c"]) else 1
            return (code, ci, coord, dim, kdim, self.value_slot(p["c"], kdim, label + " c"), 0, 0)
        if law.law == "linear_spring":
            kdim = 3 if _is_vector(p["k"]) else 1
            return (code, ci, coord, dim, kdim, self.value_slot(p["k"], kdim, label + " k"),
                    self.value_slot(p["rest"], 1, label + " rest"), self.value_slot(p["deadband"], 1, label + " deadband"))
        return (code, ci, coord, dim, 1, self.value_slot(p["k"], 1, label + " k"),
                self.value_slot(p["sigma"], 1, label + " sigma"), 0)

    def value_slot(self, e: ir.E, size: int, label: str) -> int:
        f = ev.compile_expr(e, self.env)
        if size == 3:
            def vec(f=f):
                v = f()
                return tuple(v) if isinstance(v, tuple) else (v, v, v)

            return self.slot(3, vec, label, e.span)
        return self.slot(1, f, label, e.span)

    def mark_jacobians(self, roots) -> None:
        need = set(roots)
        for i in range(len(self.nodes) - 1, -1, -1):
            nd = self.nodes[i]
            if i not in need or nd.op == "const":  # operands come first: one reverse pass suffices
                continue
            nd.needs_jac = True
            if nd.op == "select":
                modes = len(self.mode_names)
                need.update(self.select[nd.a:nd.a + modes])
            elif nd.op in ("robot_point", "robot_axis", "vpoint", "time", "mode_time", "counter", "rate"):
                pass
            else:
                need.add(nd.a)
                if nd.op in BINARY:
                    need.add(nd.b)

    def support(self) -> np.ndarray:
        sup = np.zeros((len(self.hosts), self.nq), dtype=np.int32)
        for h, host in enumerate(self.hosts):
            for j in self.model.supports[host.joint]:
                j = int(j)
                if j == 0:
                    continue
                idx = self.model.joints[j].idx_v
                for k in range(self.model.joints[j].nv):
                    sup[h, idx + k] = 1
        return sup

    def layout(self, prog: Program) -> dict[str, int]:
        N = prog.nq + prog.nv
        val = jac = 0
        for nd in prog.nodes:
            nd.val = val
            val += nd.dim
            if nd.needs_jac:
                nd.jac = jac
                jac += nd.dim * N
            else:
                nd.jac = -1
        lay = {
            "nq": prog.nq, "nv": prog.nv, "nnode": len(prog.nodes), "nlaw": len(prog.laws),
            "nmass": len(prog.masses), "nsw": len(prog.switch_rows), "ncomp": len(prog.components),
            "nhost": len(prog.hosts), "nmode": len(prog.mode_names),
        }
        off = 0

        def take(name, size):
            nonlocal off
            lay[name] = off
            off += size

        for name in ("t", "tlast", "mode", "mode_t0", "started"):
            take(name, 1)
        take("x", prog.nv)
        take("v", prog.nv)
        take("enabled", len(prog.components))
        take("counters", len(self.mech.counters))
        take("energy", len(ENERGY_FIELDS))
        take("params", prog.nparams)
        take("out", OUTW * len(prog.components))
        take("tau", prog.nq)
        take("val", val)
        take("jac", jac)
        take("A", prog.nv * prog.nv)
        take("b", prog.nv)
        lay["size"] = off
        return lay


def structural_key(e: ir.E):
    """A hashable key equal for expressions that compute the same value."""
    if isinstance(e, ir.Const):
        return ("const", e.type.kind, e.value)
    if isinstance(e, (ir.ParamRef, ir.PointRef, ir.FrameRef, ir.CounterRef, ir.Builtin)):
        return (type(e).__name__, e.name)
    if isinstance(e, ir.World):
        return ("world",)
    if isinstance(e, ir.RobotFrame):
        return ("robot_frame", e.link, e.xyz, e.rpy)
    if isinstance(e, ir.Op):
        if e.op == "initial":
            return ("initial", id(e))  # frozen per occurrence
        return (e.op, e.index, e.type.kind) + tuple(structural_key(a) for a in e.args)
    return ("object", id(e))


def _is_vector(e: ir.E) -> bool:
    if isinstance(e, ir.Const):
        return isinstance(e.value, tuple)
    if e.type.kind == ir.VECTOR:
        return True
    if isinstance(e, ir.Op):
        return any(_is_vector(a) for a in e.args)
    return False
