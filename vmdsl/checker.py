"""Syntax tree -> checked mechanism (:mod:`vmdsl.ir`).

Resolves names (forward references are allowed) and imports, expands templates, types every
expression, checks dimensions and the robot binding, and reports *every* problem it finds.
``check(path)`` returns ``(mechanism or None, diagnostics)``; it never raises for bad input.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from . import ir
from . import nodes as n
from .components import CATEGORIES, REGISTRY, kinds_of
from .diagnostics import Diagnostic, Note, Reporter, did_you_mean
from .evaluate import ConstEnv, EvalError, compile_expr, evaluate_const
from .ir import (ANY, AXIS, BOOL, ERROR, FRAME, PLANE, POINT, SCALAR, T_AXIS, T_BOOL, T_ERROR, T_FRAME,
                 T_PLANE, T_POINT, T_TRANSFORM, TRANSFORM, VECTOR, Type, Var)
from .loader import ImportRoots, Loader
from .robots import ProfileError, available_profiles, frame_table
from .source import Source, Span
from .units import LENGTH, MASS, NONE, TIME, Dim, UnitError, describe, format_dim, parse_unit, UNITS

BUILTIN_FUNCTIONS = (
    "abs", "min", "max", "sqrt", "sin", "cos", "tan", "tanh", "exp", "log", "atan2", "clamp",
    "norm", "dot", "proj", "rate", "initial", "move", "rot_x", "rot_y", "rot_z", "rpy",
)
BUILTIN_NAMES = ("world", "pi", "time", "mode_time")
AXES = {"x": 0, "y": 1, "z": 2}
PLANES = {"yz": 0, "zy": 0, "xz": 1, "zx": 1, "xy": 2, "yx": 2}
# How an argument's dimension follows the coordinate's (the roles of vmdsl.components.ROLE_DIMS).
ROLE_RULES = {
    "stiffness": "[J] divided by the coordinate's unit squared (N*m per rad for an angle)",
    "damping": "[J*s] divided by the coordinate's unit squared (N*m*s per rad for an angle)",
    "force": "[J] divided by the coordinate's unit (a torque [N*m] for an angle)",
    "coordinate": "in the coordinate's own unit",
}
TEMPLATE_TYPES = ("point", "frame", "axis", "plane", "scalar", "vector", "bool")
IN_TEMPLATE = (n.PointDecl, n.MassDecl, n.ComponentDecl, n.LetDecl, n.UseDecl, n.FrameDecl)
# Template expansion is bounded (E606, docs/language.md "Templates"): nested uses multiply, so a
# small file could otherwise expand to millions of declarations. Counted over the whole check,
# unused templates' checks included.
MAX_TEMPLATE_DECLARATIONS = 2000  # statements expanded from template bodies
MAX_TEMPLATE_DEPTH = 16  # nested uses
# The control tick resolves a virtual mass's motion up to omega h = 2 (docs/semantics.md,
# "Stability"); the runtime refuses a step beyond it (vmdsl.runtime.UnstableError), and check
# warns (W102) where the springs on a mass exceed it with the parameters' defaults.
OMEGA_H_LIMIT = 2.0
DEFAULT_CONTROL_RATE = 1000.0  # [Hz] without a robot, as vmdsl.compile




def unit_suffix(dim) -> str:
    """`` N/m`` after a value in SI units, nothing for a dimensionless one."""
    return "" if not isinstance(dim, Dim) or dim == NONE else f" {format_dim(dim)}"


def quantity(value: float, dim) -> str:
    return f"{value:g}{unit_suffix(dim)}"


# ---------------------------------------------------------------- symbols and scopes


@dataclass(eq=False)
class Sym:
    kind: str  # param let frame point mass ref component template instance robot counter tparam
    name: str  # qualified name
    node: object
    scope: "Scope | None" = None
    bound: ir.E | None = None  # template parameters: the argument
    span: Span | None = None


@dataclass(eq=False)
class Scope:
    symbols: dict[str, Sym] = field(default_factory=dict)
    prefix: str = ""
    dry: bool = False  # checking a template definition with placeholders: record nothing
    template: n.TemplateDecl | None = None
    use_span: Span | None = None


@dataclass(eq=False)
class Instance:
    decl: n.UseDecl
    template: n.TemplateDecl
    scope: Scope  # the instance's scope (members)


class Checker:
    def __init__(self, loader: Loader, reporter: Reporter, robot_override: str | None = None):
        self.loader = loader
        self.rep = reporter
        self.robot_override = robot_override
        self.mech: ir.Mechanism | None = None
        self.globals = Scope()
        self.done: dict[int, object] = {}  # id(sym) -> checked value
        self.resolving: list[Sym] = []
        self.reported: set[tuple] = set()
        self.notes: list[Note] = []
        self.used: set[str] = set()
        self.robot: ir.RobotBinding | None = None
        self.modes: dict[str, n.ModeDecl] = {}
        self.switch_nodes: list[n.SwitchDecl] = []
        self.counter_spans: dict[str, Span] = {}
        self.templates: dict[str, tuple[n.TemplateDecl, Source]] = {}
        self.instances: dict[str, Instance] = {}
        self.use_stack: list[str] = []
        self.by_name: dict[str, tuple[str, object]] = {}  # qualified name -> (kind, checked decl)
        # id(template) -> the templates its own file defines or imports (for uses inside it)
        self.template_env: dict[int, dict[str, n.TemplateDecl]] = {}
        self.pending_warnings: list[tuple[str, str, Span]] = []  # reported when there is no error
        self.unresolved: set[str] = set()  # names of failed imports: their uses are not reported again
        self.expanded = 0  # statements expanded from template bodies so far (MAX_TEMPLATE_DECLARATIONS)
        self.expansion_stopped = False  # E606 was reported: no more expansions, no follow-up errors
        self.dry_template: str | None = None  # the unused template being checked, if any

    # ------------------------------------------------------------ reporting

    def error(self, code: str, message: str, span: Span | None, hint: str | None = None,
              notes: tuple[Note, ...] = ()) -> None:
        key = (code, message, id(span.source) if span else None, span.start if span else None)
        if key in self.reported:
            return
        self.reported.add(key)
        self.rep.error(code, message, span, hint=hint, notes=tuple(notes) + tuple(self.notes))

    # ------------------------------------------------------------ entry

    def check_module(self, module: n.Module, path: str) -> ir.Mechanism:
        self.mech = ir.Mechanism(path=path, robot=None)
        self.source = module.source
        if not module.items:
            self.error("E004", "the file declares nothing", module.source.span(0, len(module.source.text)),
                       hint="a mechanism starts with 'robot arm = fr3', then points, masses and components")
        self.collect(module.items, self.globals, module.source, chain=[(module.source.name, None)])
        for sym in list(self.globals.symbols.values()):
            self.check_sym(sym)
        for name, (tmpl, _src) in self.templates.items():
            if tmpl in (inst.template for inst in self.instances.values()):
                continue
            self.dry_check_template(tmpl)
        self.check_modes()
        self.check_switches()
        self.warn_unused()
        self.mech.robot = self.robot
        self.mech.counters = sorted(self.counter_spans)
        self.mech.templates = sorted(self.templates)
        return self.mech

    # ------------------------------------------------------------ pass 1: declarations

    def declare(self, scope: Scope, name: str, sym: Sym, span: Span) -> None:
        if name in scope.symbols:
            prev = scope.symbols[name]
            self.error("E201", f"'{name}' is already defined", span,
                       notes=(Note("first defined here", prev.span),) if prev.span else ())
            return
        if scope is self.globals and (name in BUILTIN_NAMES or name in BUILTIN_FUNCTIONS):
            self.error("E201", f"'{name}' is a builtin name and cannot be redefined", span)
            return
        sym.span = span
        scope.symbols[name] = sym

    def collect(self, items, scope: Scope, source: Source, chain) -> None:
        for item in items:
            if isinstance(item, n.Robot):
                self.collect_robot(item, scope, source)
            elif isinstance(item, n.Import):
                self.collect_import(item, scope, source, chain)
            elif isinstance(item, n.TemplateDecl):
                if item.name in self.templates:
                    prev = self.templates[item.name][0]
                    self.error("E201", f"template '{item.name}' is already defined", item.name_span,
                               notes=(Note("first defined here", prev.name_span),))
                    continue
                self.templates[item.name] = (item, source)
                self.declare(scope, item.name, Sym("template", item.name, item, scope), item.name_span)
            elif isinstance(item, n.ModeDecl):
                if item.name in self.modes:
                    self.error("E201", f"mode '{item.name}' is already defined", item.name_span,
                               notes=(Note("first defined here", self.modes[item.name].name_span),))
                else:
                    self.modes[item.name] = item
            elif isinstance(item, n.SwitchDecl):
                self.switch_nodes.append(item)
                for act in item.actions:
                    if isinstance(act, n.Count) and act.name not in self.counter_spans:
                        self.counter_spans[act.name] = act.name_span
            elif isinstance(item, n.ParamSet):
                self.declare(scope, item.name, Sym("paramset", item.name, item, scope), item.name_span)
            elif isinstance(item, n.NamedStmt):
                kind = {
                    n.FrameDecl: "frame", n.ParamDecl: "param", n.LetDecl: "let", n.PointDecl: "point",
                    n.RefDecl: "ref", n.MassDecl: "mass", n.ComponentDecl: "component", n.UseDecl: "instance",
                }[type(item)]
                self.declare(scope, item.name, Sym(kind, scope.prefix + item.name, item, scope), item.name_span)
        for cname, span in self.counter_spans.items():
            if cname in scope.symbols and scope.symbols[cname].kind != "counter":
                self.error("E201", f"counter '{cname}' has the name of a {scope.symbols[cname].kind}", span)
            elif cname not in scope.symbols:
                scope.symbols[cname] = Sym("counter", cname, None, scope, span=span)

    def collect_robot(self, item: n.Robot, scope: Scope, source: Source) -> None:
        if self.robot is not None:
            self.error("E403", "the robot is already declared", item.span,
                       notes=(Note("first declared here", self.robot.span),))
            return
        target = self.robot_override or item.target
        profile = None
        try:
            if item.is_path and not self.robot_override:
                base = source.path.parent if source.path else Path.cwd()
                target = str((base / item.target).resolve())
            profile = frame_table(target)
        except ProfileError as exc:
            known = available_profiles()
            hint = did_you_mean(target, known) or (f"available profiles: {', '.join(known)}" if known else None)
            shown = self.robot_override or item.target
            self.error("E400", f"cannot load robot '{shown}': {exc}", item.target_span, hint=hint)
        self.robot = ir.RobotBinding(item.binding, target, profile, item.span)
        self.declare(scope, item.binding, Sym("robot", item.binding, item, scope), item.binding_span)

    def collect_import(self, item: n.Import, scope: Scope, source: Source, chain) -> None:
        found = self.loader.resolve_import(source, item.path)
        if found.code is not None:  # outside the roots, or missing: nothing of the target is read
            self.error(found.code, found.message, item.path_span, hint=found.hint)
            self.unresolved.update(name for name, _ in item.names)
            return
        path, display = found.path, found.display
        names_in_chain = [c[0] for c in chain]
        top = source.path.resolve() if source.path is not None else None
        cycle = self.import_cycle(path, display, item.path_span, [(top, source.name, None)])
        if cycle is not None:
            notes = [Note(f"'{c[0]}' is imported here", c[1]) for c in chain if c[1] is not None]
            notes += [Note(f"which imports '{shown}'", span)
                      for _, shown, span in cycle[2:]]
            self.error("E601", f"cyclic import: {' -> '.join(names_in_chain[:-1] + [c[1] for c in cycle])}",
                       item.path_span, notes=tuple(notes))
            self.unresolved.update(name for name, _ in item.names)
            return
        module = self.loader.load(path, display, at=item.path_span)
        if module is None:
            self.unresolved.update(name for name, _ in item.names)
            return
        exports: dict[str, n.Stmt] = {}
        for sub in module.items:
            if isinstance(sub, (n.TemplateDecl, n.ParamDecl, n.LetDecl)):
                exports[sub.name] = sub
        self.file_templates(module, set())
        # imports of the imported file: only what its templates need is reachable (closed)
        for name, span in item.names:
            sub = exports.get(name)
            if sub is None:
                hint = did_you_mean(name, exports) or (f"'{item.path}' defines: {', '.join(sorted(exports))}"
                                                      if exports else f"'{item.path}' defines no templates or params")
                self.error("E602", f"'{item.path}' has no template or param '{name}'", span, hint=hint)
                self.unresolved.add(name)
                continue
            if isinstance(sub, n.LetDecl):
                self.error("E602", f"'{name}' is a let; only templates and params can be imported", span,
                           hint="import the params it is computed from and repeat the let")
                self.unresolved.add(name)
                continue
            if isinstance(sub, n.TemplateDecl):
                if name in self.templates:
                    self.error("E201", f"template '{name}' is already defined", span)
                    continue
                self.templates[name] = (sub, module.source)
                self.declare(scope, name, Sym("template", name, sub, scope), span)
            else:
                self.declare(scope, name, Sym("param", name, sub, scope), span)

    def file_templates(self, module: n.Module, seen: set) -> dict[str, n.TemplateDecl]:
        """The templates a file can use: its own and those it imports (recursively); each of its
        templates remembers them, so a library's template may use the templates it imports.
        Errors in those files are reported when they are checked on their own."""
        key = module.source.path.resolve() if module.source.path else id(module)
        if key in seen:
            return {}
        seen.add(key)
        visible = {sub.name: sub for sub in module.items if isinstance(sub, n.TemplateDecl)}
        quiet = self.loader.quiet()
        for sub in module.items:
            if not isinstance(sub, n.Import):
                continue
            found = quiet.resolve_import(module.source, sub.path)
            other = quiet.load(found.path, found.display) if found.path is not None else None
            if other is None:
                continue
            theirs = self.file_templates(other, seen)
            for name, _span in sub.names:
                if name in theirs:
                    visible.setdefault(name, theirs[name])
        for tmpl in visible.values():
            self.template_env.setdefault(id(tmpl), visible)
        return visible

    def import_cycle(self, path: Path, display: str, span: Span, stack: list) -> list | None:
        """The chain of imports from ``stack`` (``(resolved path, display, span)`` entries, the
        importing file last) through ``path`` that comes back to a file on the chain, or None.
        Files further down are parsed quietly: only their import statements are read here."""
        probe = self.loader.quiet()
        finished: set[Path] = set()

        def visit(path: Path, display: str, span: Span, stack: list) -> list | None:
            key = path.resolve()
            if any(entry[0] == key for entry in stack):
                return stack + [(key, display, span)]
            if key in finished or not path.is_file():
                return None
            module = probe.load(path, display)
            for sub in module.items if module is not None else ():
                if isinstance(sub, n.Import):
                    target = probe.resolve_import(module.source, sub.path)
                    if target.path is None:
                        continue
                    found = visit(target.path, target.display, sub.path_span, stack + [(key, display, span)])
                    if found is not None:
                        return found
            finished.add(key)
            return None

        return visit(path, display, span, stack)

    # ------------------------------------------------------------ lookup

    def lookup(self, name: str, scope: Scope) -> Sym | None:
        return scope.symbols.get(name)

    def visible(self, scope: Scope) -> list[str]:
        return list(scope.symbols) + list(BUILTIN_NAMES)

    def undefined(self, name: str, span: Span, scope: Scope, what: str = "name") -> None:
        if name in BUILTIN_NAMES:  # world, pi, time, mode_time where a declared name is needed
            self.error("E202", f"'{name}' is a builtin name, not a {what}", span)
            return
        if name in self.unresolved and scope.template is None:  # the import failed, and said so
            return
        hint = did_you_mean(name, [v for v in self.visible(scope) if v != name])
        if hint is None and name in UNITS:
            hint = "a unit goes right after a number without spaces: '30 N/m', not '30 N / m'"
        if hint is None and name in available_profiles() and self.robot is None:
            self.error("E402", f"'{name}' is a robot profile, but this file has no robot", span,
                       hint=f"declare it first: 'robot {name}'")
            return
        if hint is None and scope.template is not None and name in self.globals.symbols:
            hint = (f"templates only see their own parameters; pass '{name}' as an argument of "
                    f"template '{scope.template.name}'")
        self.error("E200", f"undefined {what} '{name}'", span, hint=hint)

    # ------------------------------------------------------------ pass 2: declarations

    def check_sym(self, sym: Sym):
        key = id(sym)
        if key in self.done:
            return self.done[key]
        if sym in self.resolving:
            cycle = self.resolving[self.resolving.index(sym):] + [sym]
            self.error("E207", "cyclic definition: " + " -> ".join(s.name for s in cycle), sym.span)
            return None
        self.resolving.append(sym)
        try:
            handler = getattr(self, f"decl_{sym.kind}", None)
            result = handler(sym) if handler else None
        finally:
            self.resolving.pop()
        self.done[key] = result
        self.by_name[sym.name] = (sym.kind, result)
        return result

    def record(self, scope: Scope, table: dict, name: str, value) -> None:
        if not scope.dry:
            table[name] = value

    def decl_robot(self, sym):
        return None

    def decl_template(self, sym):
        return None

    def decl_counter(self, sym):
        return None

    def decl_tparam(self, sym):
        return sym.bound

    def decl_param(self, sym: Sym):
        node: n.ParamDecl = sym.node
        value = self.expr(node.value, self.globals if sym.scope is None else sym.scope)
        if value.type.kind == ERROR:
            return value
        if value.var != Var.CONST or value.type.kind not in (SCALAR, VECTOR):
            if value.type.kind in (SCALAR, VECTOR):
                self.error("E303", f"the default of param '{node.name}' must be a constant", node.value.span,
                           hint=f"for a value computed from other params use 'let {node.name} = ...'")
            else:
                self.error("E302", f"param '{node.name}' must be a number or a vector, not a {value.type.kind}",
                           node.value.span, hint="points, frames and masses are declared with point, frame, mass")
            return ir.Const(T_ERROR, Var.CONST, node.span, 0.0)
        dim = value.type.dim if value.type.dim != ANY else NONE
        typ = Type(value.type.kind, dim)
        default = value.value if isinstance(value, ir.Const) else 0.0
        lower = upper = None
        if node.lower is not None and typ.kind != SCALAR:
            self.error("E701", f"only scalar params have bounds; '{node.name}' is a {typ.kind}",
                       node.lower.span.to(node.upper.span))
        elif node.lower is not None:
            lower = self.bound(node, node.lower, typ)
            upper = self.bound(node, node.upper, typ)
            if lower is not None and upper is not None:
                if lower > upper:
                    self.error("E701", f"bounds of '{node.name}' are reversed: {lower:g} > {upper:g} (SI units)",
                               node.lower.span.to(node.upper.span))
                    lower = upper = None
                elif not lower <= default <= upper:
                    self.error("E700", f"'{node.name}' = {quantity(default, dim)} is outside its bounds "
                               f"[{lower:g}, {upper:g}]{unit_suffix(dim)}", node.value.span)
            if lower is None or upper is None:  # a bad bound was reported: check no bounds at all
                lower = upper = None
        param = ir.Param(node.name, typ, default, lower, upper, node.span, origin=node.span.source.name)
        self.record(sym.scope or self.globals, self.mech.params, node.name, param)
        return param

    def bound(self, node, expr, typ) -> float | None:
        e = self.expr(expr, self.globals)
        if e.type.kind == ERROR:
            return None
        if not isinstance(e, ir.Const) or e.type.kind != SCALAR or typ.kind != SCALAR:
            self.error("E701", "bounds must be constant numbers", expr.span)
            return None
        if e.type.dim not in (ANY, typ.dim):
            self.error("E301", f"bound of '{node.name}' is {describe(e.type.dim)}, the param is "
                       f"{describe(typ.dim)}", expr.span)
            return None
        return float(e.value)

    def decl_let(self, sym: Sym):
        node: n.LetDecl = sym.node
        value = self.expr(node.value, sym.scope)
        self.record(sym.scope, self.mech.lets, sym.name, ir.Let(sym.name, value, node.span))
        return value

    def decl_paramset(self, sym: Sym):
        node: n.ParamSet = sym.node
        values: dict[str, object] = {}
        seen: set[str] = set()
        for a in node.items:
            if a.name in seen:
                self.error("E201", f"paramset '{node.name}' sets '{a.name}' twice", a.name_span)
            seen.add(a.name)
            target = self.lookup(a.name, self.globals)
            if target is None or target.kind != "param":
                if target is not None and target.kind == "let":
                    self.error("E704", f"'{a.name}' is a let, computed from other params; set those instead",
                               a.name_span)
                else:
                    params = [s for s, v in self.globals.symbols.items() if v.kind == "param"]
                    self.error("E702", f"paramset '{node.name}' sets '{a.name}', which is not a param",
                               a.name_span, hint=did_you_mean(a.name, params))
                self.expr(a.value, self.globals)
                continue
            param = self.check_sym(target)
            value = self.expr(a.value, self.globals)
            if not isinstance(param, ir.Param) or value.type.kind == ERROR:
                continue
            checked = self.param_value(param, value, a.value.span, f"paramset '{node.name}'")
            if checked is not None:
                values[a.name] = checked
        self.mech.paramsets[node.name] = values
        return values

    def param_value(self, param: ir.Param, value: ir.E, span: Span, where: str):
        """A constant value for ``param`` (from a paramset or --set), or None after an error."""
        if not isinstance(value, ir.Const):
            self.error("E303", f"{where}: the value of '{param.name}' must be a constant", span)
            return None
        if value.type.kind != param.type.kind:
            self.error("E302", f"{where}: '{param.name}' is a {param.type.kind}, got a {value.type.kind}", span)
            return None
        if value.type.dim not in (ANY, param.type.dim):
            self.error("E301", f"{where}: '{param.name}' is {describe(param.type.dim)}, got "
                       f"{describe(value.type.dim)}", span)
            return None
        v = value.value
        if param.type.kind == SCALAR and param.lower is not None and not param.lower <= v <= param.upper:
            self.error("E700", f"{where}: '{param.name}' = {quantity(v, param.type.dim)} is outside its "
                       f"bounds [{param.lower:g}, {param.upper:g}]{unit_suffix(param.type.dim)}", span)
            return None
        return v

    def typed_value(self, sym: Sym, want: str, hint) -> ir.E | None:
        """The checked value of a ``frame`` or ``point`` declaration, or None after an error;
        ``hint`` is a string, or a function of the wrong value's type kind."""
        node = sym.node
        value = self.expr(node.value, sym.scope)
        if value.type.kind == ERROR:
            return None
        if value.type.kind != want:
            self.error("E302", f"{want} '{node.name}' needs a {want}, got {self.tdesc(value)}", node.value.span,
                       hint=hint(value.type.kind) if callable(hint) else hint)
            return None
        self.guard_only(value, f"{want} '{node.name}'")
        return value

    def decl_frame(self, sym: Sym):
        node: n.FrameDecl = sym.node
        value = self.typed_value(sym, FRAME, "frames are built from world, a robot frame or another frame: "
                                 "'world * move(0.4 m, 0, 0)', 'arm.flange * rot_z(-45 deg)'")
        if value is None:
            return None
        frame = ir.FrameDef(sym.name, value, value.var == Var.STATE, node.span)
        self.record(sym.scope, self.mech.frames, sym.name, frame)
        return frame

    def decl_point(self, sym: Sym):
        node: n.PointDecl = sym.node
        value = self.typed_value(sym, POINT, lambda kind: "a vector becomes a point in a frame: world(0, 0.4, 0) m "
                                 "or task(...)" if kind == VECTOR else None)
        if value is None:
            return None
        point = ir.PointDef(sym.name, value, node.span)
        self.record(sym.scope, self.mech.points, sym.name, point)
        return point

    def decl_ref(self, sym: Sym):
        node: n.RefDecl = sym.node
        default = None
        if node.default is not None:
            default = self.point_expr(node.default, sym.scope, f"ref '{node.name}'")
        ref = ir.RefDef(sym.name, default, node.span)
        self.record(sym.scope, self.mech.refs, sym.name, ref)
        return ref

    def decl_mass(self, sym: Sym):
        node: n.MassDecl = sym.node
        scope = sym.scope
        mass = self.expr(node.mass, scope)
        ok = self.expect_quantity(mass, MASS, node.mass.span, f"mass of '{node.name}'", max_var=Var.PARAM)
        mass_value = self.default_value(mass) if ok else None
        if mass_value is not None and mass_value <= 0:
            self.error("E308", f"the mass of '{node.name}' must be positive, got {mass_value:g} kg"
                       + ("" if isinstance(mass, ir.Const) else " (with the params' defaults)"), node.mass.span)
        motion = node.motion
        target = self.expr(motion.target, scope)
        frame_name, free = None, ()
        want = {"free": FRAME, "along": AXIS, "within": PLANE}[motion.kind]
        words = {"free": "'free in <frame>'", "along": "'slides along <frame>.<axis>' (task.y)",
                 "within": "'slides in <frame>.<plane>' (task.yz)"}
        if target.type.kind != ERROR:
            if target.type.kind != want:
                self.error("E302", f"{words[motion.kind]} needs {'an' if want == AXIS else 'a'} {want}, "
                           f"got {self.tdesc(target)}",
                           motion.target.span)
            else:
                frame_expr = target if want == FRAME else target.args[0]
                frame_name = self.frame_name(frame_expr)
                if target.var == Var.STATE:
                    self.error("E302", f"virtual mass '{node.name}' must move in a fixed frame; "
                               f"'{motion.target.span.text}' moves with the robot", motion.target.span,
                               hint="declare a frame fixed in the world (frame task = world * move(...))")
                elif frame_name is None and not scope.dry:
                    self.error("E302", f"virtual mass '{node.name}' needs a named frame or world",
                               motion.target.span)
                if want == FRAME:
                    free = (0, 1, 2)
                elif want == AXIS:
                    free = (target.index,)
                else:
                    free = tuple(i for i in range(3) if i != target.index)
        fixed: list = [None, None, None]
        for i in range(3):
            if i not in free:
                fixed[i] = ir.Const(Type(SCALAR, ANY), Var.CONST, None, 0.0)
        if node.at is not None:
            fixed = self.mass_position(node, scope, free, fixed)
        near = None
        if node.near is not None:
            near = self.point_expr(node.near, scope, f"'near' of mass '{node.name}'")
            if near is not None and self.depends_on_mass(near):
                self.error("E302", f"'near' of mass '{node.name}' must not depend on a virtual mass",
                           node.near.span, hint="use a robot point or a fixed point")
                near = None
        if frame_name is None and not scope.dry:
            return None
        m = ir.MassDef(sym.name, mass, frame_name or "world", free, tuple(fixed), near, node.span)
        self.record(scope, self.mech.masses, sym.name, m)
        return m

    def mass_position(self, node: n.MassDecl, scope: Scope, free, fixed):
        at = node.at
        axes = "xyz"
        if not isinstance(at, n.Vector):
            self.error("E302", "'at' takes the mass's coordinates with '_' for the free ones, "
                       "e.g. at (0, _, -0.1) m", at.span)
            return fixed
        factor, udim = 1.0, NONE
        if at.unit:
            try:
                factor, udim = parse_unit(at.unit)
            except UnitError:
                self.error("E103", f"unknown unit '{at.unit}'", at.unit_span)
                return fixed
        out = list(fixed)
        for i, item in enumerate(at.items):
            if isinstance(item, n.Blank):
                if i not in free:
                    want = ", ".join("_" if j in free else "v" for j in range(3))
                    self.error("E306", f"'{node.name}' cannot move along {axes[i]}: it {self.motion_words(free)}; "
                               f"write a fixed value there", item.span, hint=f"the pattern is ({want})")
                continue
            if i in free:
                self.error("E306", f"'{node.name}' is free along {axes[i]}: write '_' there", item.span,
                           hint=f"{node.name} {self.motion_words(free)}")
                continue
            e = self.expr(item, scope)
            if e.type.kind == ERROR:
                continue
            if at.unit:
                e = self.scale_const(e, factor, udim)
            if self.expect_quantity(e, LENGTH, item.span, f"coordinate {axes[i]} of '{node.name}'",
                                    max_var=Var.PARAM):
                out[i] = e
        return tuple(out)

    @staticmethod
    def motion_words(free) -> str:
        if len(free) == 3:
            return "is free in 3D"
        if len(free) == 1:
            return f"slides along {'xyz'[free[0]]}"
        return f"slides in the {''.join('xyz'[i] for i in free)} plane"

    def decl_component(self, sym: Sym):
        node: n.ComponentDecl = sym.node
        scope = sym.scope
        if node.category not in CATEGORIES:
            self.error("E204", f"unknown component category '{node.category}'", node.category_span,
                       hint=did_you_mean(node.category, CATEGORIES) or
                       f"categories: {', '.join(sorted(CATEGORIES))}")
            return None
        spec = REGISTRY.get((node.category, node.kind))
        if spec is None:
            kinds = kinds_of(node.category)
            sigs = ", ".join(REGISTRY[(node.category, k)].signature for k in kinds)
            close = did_you_mean(node.kind, kinds)
            self.error("E204", f"unknown {node.category} kind '{node.kind}'", node.kind_span,
                       hint=(close + " " if close else "") + f"{node.category} kinds: {sigs}")
            return None
        # coordinate
        ends = None
        if node.attach.kind == "between":
            a_node, b_node = node.attach.exprs
            a = self.point_expr(a_node, scope, f"the first end of {node.category} '{node.name}'")
            b = self.point_expr(b_node, scope, f"the second end of {node.category} '{node.name}'")
            if a is None or b is None:
                return None
            if not scope.dry:
                if not isinstance(a, ir.PointRef):
                    a = self.synthetic_point(sym.name + ".from", a)
                if not isinstance(b, ir.PointRef):
                    b = self.synthetic_point(sym.name + ".to", b)
            coord = ir.Op(Type(VECTOR, LENGTH), max(a.var, b.var), node.attach.span, "pdiff", (b, a))
            if isinstance(a, ir.PointRef) and isinstance(b, ir.PointRef):
                ends = (a.name, b.name)
        else:
            coord = self.expr(node.attach.exprs[0], scope)
            if coord.type.kind == ERROR:
                return None
            if coord.type.kind == POINT:
                self.error("E304", f"{node.category} '{node.name}' acts on a point; a coordinate is a "
                           f"difference or a number", node.attach.exprs[0].span,
                           hint="write 'from A to B', or 'on (A - B).z'")
                return None
            if coord.type.kind not in (SCALAR, VECTOR):
                self.error("E304", f"{node.category} '{node.name}' needs a coordinate (a scalar or a vector), "
                           f"got {self.tdesc(coord)}", node.attach.exprs[0].span)
                return None
            if isinstance(coord, ir.Op) and coord.op == "pdiff" and all(
                    isinstance(x, ir.PointRef) for x in coord.args):
                ends = (coord.args[1].name, coord.args[0].name)
        span = node.attach.exprs[0].span.to(node.attach.exprs[-1].span)
        if coord.var != Var.STATE:
            what = (f"connects '{node.attach.exprs[0].span.text}' and '{node.attach.exprs[1].span.text}', "
                    f"which never move" if node.attach.kind == "between" else
                    f"acts on '{span.text}', which never moves")
            self.error("E304", f"{node.category} '{node.name}' {what}", span,
                       hint="at least one end must be a robot point or a virtual mass")
            return None
        if not self.guard_only(coord, f"the coordinate of {node.category} '{node.name}'"):
            return None
        if spec.coordinate == "vector" and coord.type.kind != VECTOR:
            self.error("E302", f"a {node.category} of kind '{node.kind}' acts between two points", span)
            return None
        if spec.coordinate == "scalar" and coord.type.kind != SCALAR:
            self.error("E302", f"a {node.category} of kind '{node.kind}' acts on a scalar coordinate", span)
            return None
        if spec.first_end_mass:  # the lowering reads the mass from the mechanism's masses
            kind, _ = self.by_name.get(ends[0], (None, None)) if ends else (None, None)
            if kind != "mass":
                self.error("E302", f"a {node.category} moves a virtual mass: its first end must be a mass",
                           node.attach.exprs[0].span)
                return None
        args = self.component_args(node, spec, coord, scope)
        if args is None:
            return None
        spec.check(args, coord, lambda msg, arg: self.error(
            "E301", f"{node.category} '{node.name}': {msg}", self.arg_span(node, spec, arg)))
        if ends is not None and ends[0] == ends[1] and not scope.dry:  # placeholders all look alike
            self.pending_warnings.append(("W101", f"{node.category} '{node.name}' connects '{ends[0]}' to itself: "
                                          f"its coordinate is always zero, so it has no effect", span))
        comp = ir.ComponentDef(sym.name, node.category, node.kind, spec, args, coord, ends, node.span)
        self.record(scope, self.mech.components, sym.name, comp)
        return comp

    def arg_span(self, node: n.ComponentDecl, spec, name: str) -> Span:
        names = [a.name for a in spec.args]
        for i, arg in enumerate(node.args):
            if arg.name == name or (arg.name is None and i < len(names) and names[i] == name):
                return arg.span
        return node.kind_span

    def component_args(self, node: n.ComponentDecl, spec, coord: ir.E, scope: Scope):
        specs = {a.name: a for a in spec.args}
        order = [a.name for a in spec.args]
        given: dict[str, tuple[n.Arg, ir.E]] = {}
        ok = True
        for i, arg in enumerate(node.args):
            if arg.name is None:
                if any(a.name for a in node.args[:i]):
                    self.error("E205", "a positional argument after a named one", arg.span)
                    ok = False
                    continue
                if i >= len(order):
                    self.error("E205", f"{node.kind}() takes at most {len(order)} arguments: {spec.signature}",
                               arg.span)
                    ok = False
                    continue
                key = order[i]
            else:
                key = arg.name
                if key not in specs:
                    self.error("E205", f"{node.kind}() has no argument '{key}'", arg.name_span,
                               hint=did_you_mean(key, order) or f"arguments: {spec.signature}")
                    ok = False
                    continue
            if key in given:
                self.error("E205", f"argument '{key}' given twice", arg.span)
                ok = False
                continue
            given[key] = (arg, self.expr(arg.value, scope))
        coord_dim = coord.type.dim
        out: dict[str, ir.E] = {}
        for a in spec.args:
            want = a.dim(coord_dim)
            if a.name not in given:
                if a.default is None:
                    self.error("E205", f"{node.category} '{node.name}' needs argument '{a.name}' "
                               f"({describe(want)}): {spec.signature}", node.kind_span)
                    ok = False
                    continue
                out[a.name] = ir.Const(Type(SCALAR, want), Var.CONST, None, float(a.default))
                continue
            arg, e = given[a.name]
            if e.type.kind == ERROR:
                ok = False
                continue
            kinds = (SCALAR, VECTOR) if (a.per_axis and coord.type.kind == VECTOR) else (SCALAR,)
            if e.type.kind not in kinds:
                what = "a number or a per-axis vector" if len(kinds) == 2 else "a number"
                self.error("E302", f"'{a.name}' of {node.category} '{node.name}' must be {what}, got "
                           f"{self.tdesc(e)}", arg.value.span)
                ok = False
                continue
            if e.type.dim not in (ANY, want):
                role = a.role
                if coord_dim != LENGTH and role in ROLE_RULES:
                    hint = (f"{a.name} is the {role}; on a coordinate in [{format_dim(coord_dim)}] it is "
                            f"{ROLE_RULES[role]}")
                else:
                    hint = f"{a.name} is the {role}: {a.doc}" if a.doc else None
                self.error("E301", f"'{a.name}' of {node.category} '{node.name}' must be {describe(want)} "
                           f"for a coordinate in [{format_dim(coord_dim)}], got {describe(e.type.dim)}",
                           arg.value.span, hint=hint)
                ok = False
                continue
            if e.var == Var.STATE:
                self.error("E303", f"'{a.name}' of {node.category} '{node.name}' must not depend on the "
                           f"robot state", arg.value.span)
                ok = False
                continue
            value = self.default_value(e) if a.minimum != "any" else None
            if value is not None:
                values = value if isinstance(value, tuple) else (value,)
                bad = any(v <= 0 for v in values) if a.minimum == "positive" else any(v < 0 for v in values)
                if bad:
                    word = "positive" if a.minimum == "positive" else "zero or positive"
                    if a.role in ("stiffness", "damping"):
                        hint = "negative stiffness or damping would inject energy (the mechanism must be passive)"
                    else:
                        hint = f"{a.name} is the {a.role}: {a.doc}" if a.doc else None
                    if not isinstance(e, ir.Const):
                        shown = ", ".join(f"{v:g}" for v in values)
                        shown = (f"({shown})" if len(values) > 1 else shown) + unit_suffix(e.type.dim)
                        hint = f"with the params' defaults it is {shown}; " + (hint or "")
                    self.error("E308", f"'{a.name}' of {node.category} '{node.name}' must be {word}", arg.value.span,
                               hint=hint)
                    ok = False
                    continue
            out[a.name] = e
        return out if ok else None

    def decl_instance(self, sym: Sym):
        node: n.UseDecl = sym.node
        scope = sym.scope
        tsym = None
        if scope.template is not None:  # inside a template: what its own file can see first
            inner = self.template_env.get(id(scope.template), {}).get(node.template)
            if inner is not None:
                tsym = Sym("template", node.template, inner, self.globals)
        if tsym is None:
            tsym = self.lookup(node.template, self.globals)
        if tsym is None and node.template in self.unresolved:  # the import failed, and said so
            return None
        if tsym is None or tsym.kind != "template":
            if tsym is not None:
                self.error("E202", f"'{node.template}' is a {tsym.kind}, not a template", node.template_span)
            else:
                self.error("E200", f"undefined template '{node.template}'", node.template_span,
                           hint=did_you_mean(node.template, self.templates))
            return None
        tmpl: n.TemplateDecl = tsym.node
        if tmpl.name in self.use_stack:
            self.error("E603", f"template '{tmpl.name}' uses itself: {' -> '.join(self.use_stack + [tmpl.name])}",
                       node.template_span)
            return None
        if not self.expansion_allowed(node, tmpl):
            return None
        bound = self.bind_template_args(node, tmpl, scope)
        if bound is None:
            return None
        inst_scope = Scope(prefix=sym.name + ".", dry=scope.dry, template=tmpl, use_span=node.span)
        for name, e in bound.items():
            if e.type.kind == POINT and not isinstance(e, ir.PointRef) and not scope.dry:
                e = self.synthetic_point(sym.name + "." + name, e)
            inst_scope.symbols[name] = Sym("tparam", name, None, inst_scope, bound=e,
                                           span=next(p.name_span for p in tmpl.params if p.name == name))
        self.use_stack.append(tmpl.name)
        self.notes.append(Note(f"in 'use {node.name} = {tmpl.name}(...)'", node.span))
        try:
            self.collect_template_body(tmpl, inst_scope)
            for s in list(inst_scope.symbols.values()):
                self.check_sym(s)
        finally:
            self.notes.pop()
            self.use_stack.pop()
        inst = Instance(node, tmpl, inst_scope)
        if not scope.dry:
            self.instances[sym.name] = inst
        return inst

    def expansion_allowed(self, node: n.UseDecl, tmpl: n.TemplateDecl) -> bool:
        """Count the statements ``use`` would expand; False (after one E606) past the limits."""
        if self.expansion_stopped:
            return False
        chain = [self.dry_template] * (self.dry_template is not None) + self.use_stack + [tmpl.name]
        self.expanded += len(tmpl.body)
        if len(self.use_stack) >= MAX_TEMPLATE_DEPTH:
            what = f"templates are nested more than {MAX_TEMPLATE_DEPTH} levels deep"
        elif self.expanded > MAX_TEMPLATE_DECLARATIONS:
            what = f"templates expand to more than {MAX_TEMPLATE_DECLARATIONS:,} declarations in all"
        else:
            return True
        self.expansion_stopped = True
        outermost = self.notes[0].span if self.notes else node.span
        shown = chain if len(chain) <= 8 else chain[:4] + ["..."] + chain[-3:]
        self.rep.error("E606", f"{what}: {' -> '.join(shown)}", outermost,
                       notes=(Note(f"the limit is reached at 'use {node.name} = {tmpl.name}(...)'", node.span),),
                       hint="each use expands its template's body once, and a body's uses expand theirs: "
                       "flatten the nesting or use fewer instances")
        return False

    def synthetic_point(self, name: str, e: ir.E) -> ir.E:
        """Name an inline point (a template argument, a component end) so it can be logged and drawn."""
        if name not in self.mech.points:
            self.mech.points[name] = ir.PointDef(name, e, e.span)
            self.by_name[name] = ("point", self.mech.points[name])
        return ir.PointRef(T_POINT, e.var, e.span, name)

    def collect_template_body(self, tmpl: n.TemplateDecl, scope: Scope) -> None:
        for item in tmpl.body:
            if not isinstance(item, IN_TEMPLATE):
                what = type(item).__name__.replace("Decl", "").replace("Stmt", "").lower()
                self.error("E604", f"a {what} statement is not allowed inside a template", item.span,
                           hint="templates hold point, frame, mass, let, component and use statements")
                if isinstance(item, n.NamedStmt) and item.name not in scope.symbols:
                    # reported: uses of the name see an error value, not an undefined name
                    scope.symbols[item.name] = Sym("tparam", item.name, None, scope, bound=self.err(item.name_span),
                                                   span=item.name_span)
                continue
            kind = {n.FrameDecl: "frame", n.LetDecl: "let", n.PointDecl: "point", n.MassDecl: "mass",
                    n.ComponentDecl: "component", n.UseDecl: "instance"}[type(item)]
            if item.name in scope.symbols and scope.symbols[item.name].kind == "tparam":
                self.error("E201", f"'{item.name}' is a parameter of template '{tmpl.name}'", item.name_span)
                continue
            self.declare(scope, item.name, Sym(kind, scope.prefix + item.name, item, scope), item.name_span)

    def template_param_type(self, p: n.TemplateParam, scope: Scope) -> tuple[Type | None, ir.E | None]:
        default = self.expr(p.default, scope) if p.default is not None else None
        if p.type is None:
            if default is None:
                self.error("E605", f"template parameter '{p.name}' needs a type or a default", p.name_span,
                           hint=f"e.g. '{p.name}: point' or '{p.name}: [N/m] = 100 N/m'")
                return None, None
            return default.type, default
        t = p.type
        if t.kind == "dim":
            if t.unit is None:
                typ = Type(SCALAR, NONE)
            elif t.unit.startswith("?"):
                self.error("E605", f"'[{t.unit[1:]}]' is not a dimension; write a unit like [N/m] or [1]", t.span)
                return None, None
            else:
                try:
                    typ = Type(SCALAR, parse_unit(t.unit)[1])
                except UnitError:
                    self.error("E103", f"unknown unit '{t.unit}'", t.span)
                    return None, None
        elif t.kind in TEMPLATE_TYPES:
            typ = {"point": T_POINT, "frame": T_FRAME, "axis": T_AXIS, "plane": T_PLANE, "bool": T_BOOL,
                   "scalar": Type(SCALAR, None), "vector": Type(VECTOR, None)}[t.kind]
        else:
            self.error("E605", f"unknown parameter type '{t.kind}'", t.span,
                       hint=did_you_mean(t.kind, TEMPLATE_TYPES) or
                       "types: point, frame, axis, plane, scalar, vector, bool, or a unit like [N/m]")
            return None, None
        if default is not None and default.type.kind != ERROR and not self.fits(default.type, typ):
            self.error("E605", f"default of '{p.name}' is {self.tdesc(default)}, the parameter is "
                       f"{self.type_words(typ)}", p.default.span)
            return None, None
        return typ, default

    @staticmethod
    def type_words(t: Type) -> str:
        """A declared type with its article: 'a point', 'an axis', 'a scalar [N/m]'."""
        text = str(t)
        return ("an " if text[0] in "aeiou" else "a ") + text

    @staticmethod
    def fits(have: Type, want: Type) -> bool:
        if have.kind != want.kind:
            return False
        if want.kind in (SCALAR, VECTOR) and want.dim is not None:
            return have.dim in (ANY, want.dim)
        return True

    def bind_template_args(self, node: n.UseDecl, tmpl: n.TemplateDecl, scope: Scope):
        names = [p.name for p in tmpl.params]
        empty = Scope(template=tmpl)
        types = {p.name: self.template_param_type(p, empty) for p in tmpl.params}
        given: dict[str, tuple[n.Arg, ir.E]] = {}
        ok = True
        sig = f"{tmpl.name}({', '.join(names)})"
        for i, arg in enumerate(node.args):
            if arg.name is None:
                if any(a.name for a in node.args[:i]):
                    self.error("E205", "a positional argument after a named one", arg.span)
                    ok = False
                    continue
                if i >= len(names):
                    self.error("E205", f"template '{tmpl.name}' takes {len(names)} arguments: {sig}", arg.span)
                    ok = False
                    continue
                key = names[i]
            else:
                key = arg.name
                if key not in names:
                    self.error("E205", f"template '{tmpl.name}' has no parameter '{key}'", arg.name_span,
                               hint=did_you_mean(key, names) or sig)
                    ok = False
                    continue
            if key in given:
                self.error("E205", f"argument '{key}' given twice", arg.span)
                ok = False
                continue
            given[key] = (arg, self.expr(arg.value, scope))
        bound: dict[str, ir.E] = {}
        for p in tmpl.params:
            typ, default = types[p.name]
            if p.name not in given:
                if default is None:
                    if typ is not None:
                        self.error("E205", f"'use {node.name}' needs argument '{p.name}' ({self.type_words(typ)}): "
                                   f"{sig}", node.template_span)
                    ok = False
                    continue
                bound[p.name] = default
                continue
            arg, e = given[p.name]
            if e.type.kind == ERROR or typ is None:
                ok = False
                continue
            if not self.fits(e.type, typ):
                code = "E301" if e.type.kind == typ.kind else "E302"
                self.error(code, f"argument '{p.name}' of '{tmpl.name}' must be {self.type_words(typ)}, "
                           f"got {self.tdesc(e)}",
                           arg.value.span, notes=(Note(f"parameter '{p.name}' is declared here", p.name_span),))
                ok = False
                continue
            bound[p.name] = e
        return bound if ok else None

    def dry_check_template(self, tmpl: n.TemplateDecl) -> None:
        """Check a template that is never used, with placeholder arguments of the declared types."""
        scope = Scope(prefix=f"<{tmpl.name}>.", dry=True, template=tmpl)
        self.dry_template = tmpl.name
        for p in tmpl.params:
            typ, default = self.template_param_type(p, Scope(template=tmpl))
            if typ is None:  # reported: the body sees an error value, not an undefined name
                scope.symbols[p.name] = Sym("tparam", p.name, None, scope, bound=self.err(p.name_span),
                                            span=p.name_span)
                continue
            e = default if default is not None else self.placeholder(typ, p.name_span)
            scope.symbols[p.name] = Sym("tparam", p.name, None, scope, bound=e, span=p.name_span)
        self.collect_template_body(tmpl, scope)
        for s in list(scope.symbols.values()):
            self.check_sym(s)
        self.dry_template = None

    @staticmethod
    def placeholder(typ: Type, span: Span) -> ir.E:
        if typ.kind == POINT:
            return ir.PointRef(T_POINT, Var.STATE, span, "<placeholder>")
        if typ.kind == FRAME:
            return ir.FrameRef(T_FRAME, Var.PARAM, span, "<placeholder>")
        if typ.kind in (AXIS, PLANE):
            frame = ir.FrameRef(T_FRAME, Var.PARAM, span, "<placeholder>")
            return ir.Op(typ, Var.PARAM, span, "axis" if typ.kind == AXIS else "plane", (frame,), 0)
        if typ.kind in (SCALAR, VECTOR):
            return ir.ParamRef(Type(typ.kind, typ.dim if typ.dim is not None else ANY), Var.PARAM, span,
                               "<placeholder>")
        return ir.Const(typ, Var.PARAM, span, 0.0)

    # ------------------------------------------------------------ modes and switches

    def check_modes(self) -> None:
        mech = self.mech
        refs = mech.refs
        modes = self.modes
        if not modes:
            for sw in self.switch_nodes:
                self.error("E505", "a switch rule needs modes to switch between", sw.span,
                           hint="declare them: 'initial mode cut { ... }' and 'mode raise { ... }'")
            for name, ref in refs.items():
                if ref.default is None:
                    self.error("E503", f"ref '{name}' is never bound: there are no modes and it has no default",
                               ref.span, hint=f"give it a default 'ref {name} = <point>' or bind it in modes")
            mech.modes = {"default": ir.ModeDef("default", True, {}, [], None)}
            mech.initial_mode = "default"
            return
        initial = [m for m in modes.values() if m.initial]
        if len(initial) > 1:
            for m in initial[1:]:
                self.error("E501", f"mode '{m.name}' is marked initial, but so is '{initial[0].name}'",
                           m.span, notes=(Note("the first initial mode", initial[0].span),))
        if not initial:
            if len(modes) == 1:
                initial = list(modes.values())
            else:
                first = next(iter(modes.values()))
                self.error("E501", "no initial mode", first.span,
                           hint=f"mark the one to start in: 'initial mode {first.name} {{ ... }}'")
                initial = [first]
        mech.initial_mode = initial[0].name
        for m in modes.values():
            bindings: dict[str, ir.E] = {}
            toggles: list[tuple[str, bool]] = []
            for item in m.body:
                if isinstance(item, n.Bind):
                    sym = self.lookup(item.name, self.globals)
                    if sym is None:
                        self.undefined(item.name, item.name_span, self.globals, "ref")
                        continue
                    if sym.kind != "ref":
                        self.error("E202", f"mode '{m.name}' binds '{item.name}', a {sym.kind}; only refs are "
                                   f"bound per mode", item.name_span,
                                   hint=f"declare it as 'ref {item.name}' and bind it in every mode")
                        continue
                    if item.name in bindings:
                        self.error("E201", f"mode '{m.name}' binds '{item.name}' twice", item.name_span)
                    value = self.point_expr(item.value, self.globals, f"binding of '{item.name}'")
                    if value is not None:
                        bindings[item.name] = value
                elif isinstance(item, n.Toggle):
                    if self.component_name(item.name, item.name_span) is not None:
                        toggles.append((item.name, item.on))
            for name, ref in refs.items():
                if name not in bindings and ref.default is None:
                    self.error("E503", f"ref '{name}' has no binding in mode '{m.name}' and no default",
                               m.name_span, hint=f"add '{name} = <point>' to mode '{m.name}'")
            mech.modes[m.name] = ir.ModeDef(m.name, m is initial[0], bindings, toggles, m.span)
        self.check_ref_cycles()

    def refs_in(self, e: ir.E, seen: set) -> set[str]:
        """The refs an expression depends on, through named points."""
        out = set()
        for sub in ir.walk(e):
            if isinstance(sub, ir.PointRef) and sub.name not in seen:
                seen.add(sub.name)
                if sub.name in self.mech.refs:
                    out.add(sub.name)
                elif sub.name in self.mech.points:
                    out |= self.refs_in(self.mech.points[sub.name].expr, seen)
        return out

    def check_ref_cycles(self) -> None:
        """E207 for refs bound, in any mode or by their default, to points that depend on
        themselves (``r = r``, or ``r = s`` in one mode and ``s = r`` in another): a ref's
        value is computed from every binding it can take."""
        edges: dict[str, list[tuple[str, ir.E]]] = {}
        for name, ref in self.mech.refs.items():
            values = [ref.default] if ref.default is not None else []
            values += [m.bindings[name] for m in self.mech.modes.values() if name in m.bindings]
            edges[name] = [(other, value) for value in values for other in sorted(self.refs_in(value, set()))]
        reported: set[frozenset] = set()
        for start in self.mech.refs:
            path = self.ref_path(start, start, edges, [])
            if path is None or frozenset(n for n, _ in path) in reported:
                continue
            reported.add(frozenset(n for n, _ in path))
            chain = " -> ".join([start] + [n for n, _ in path])
            self.error("E207", f"cyclic definition: {chain}", path[0][1].span,
                       hint="a ref is bound to a point; that point must not depend on the ref itself")

    def ref_path(self, start: str, here: str, edges, path: list) -> list | None:
        """The edges from ``here`` back to ``start``, or None."""
        for other, value in edges.get(here, ()):
            if other == start:
                return path + [(other, value)]
            if other not in (n for n, _ in path):
                found = self.ref_path(start, other, edges, path + [(other, value)])
                if found is not None:
                    return found
        return None

    def component_name(self, name: str, span: Span) -> str | None:
        sym = self.lookup(name.split(".")[0], self.globals)
        if "." in name:
            if name in self.mech.components:
                return name
            if self.expansion_stopped:  # the instance was not expanded after E606
                return None
            self.error("E200", f"undefined component '{name}'", span,
                       hint=did_you_mean(name, self.mech.components))
            return None
        if sym is None:
            self.error("E200", f"undefined component '{name}'", span, hint=did_you_mean(name, self.mech.components))
            return None
        if sym.kind != "component":
            self.error("E202", f"'{name}' is a {sym.kind}, not a component", span)
            return None
        return name

    def check_switches(self) -> None:
        mech = self.mech
        modes = self.modes
        for i, sw in enumerate(self.switch_nodes):
            ok = True
            for name, span in ((sw.source, sw.source_span), (sw.target, sw.target_span)):
                if modes and name not in modes:
                    self.error("E500", f"undefined mode '{name}'", span,
                               hint=did_you_mean(name, modes) or f"modes: {', '.join(modes)}")
                    ok = False
            guard = self.expr(sw.guard, self.globals)
            if guard.type.kind not in (BOOL, ERROR):
                self.error("E504", f"a guard must be a condition, got {self.tdesc(guard)}", sw.guard.span,
                           hint="compare values: 'abs(p1.z - p2.z) < delta1'")
                ok = False
            elif guard.type.kind == ERROR:
                ok = False
            priority = 0
            if sw.priority is not None:
                pe = self.expr(sw.priority, self.globals)
                if not (isinstance(pe, ir.Const) and pe.type.kind == SCALAR and pe.type.dim in (ANY, NONE)
                        and float(pe.value).is_integer()):
                    if pe.type.kind != ERROR:
                        self.error("E308", "a priority must be a constant integer", sw.priority.span)
                else:
                    priority = int(pe.value)
            dwell = None
            if sw.dwell is not None:
                de = self.expr(sw.dwell, self.globals)
                if self.expect_quantity(de, TIME, sw.dwell.span, "a dwell time", max_var=Var.PARAM):
                    if isinstance(de, ir.Const) and de.value < 0:
                        self.error("E308", "a dwell time must not be negative", sw.dwell.span)
                    dwell = de
            actions = [a for a in (self.action(act, sw) for act in sw.actions) if a is not None]
            if not ok:
                continue
            text = f"{sw.source} -> {sw.target}"
            probes: list[tuple[str, ir.E]] = []
            self.collect_probes(sw.guard, guard, probes)
            mech.switches.append(ir.SwitchDef(i, sw.source, sw.target, guard, priority, dwell, actions, sw.span,
                                              text, sw.guard.span.text, probes))
        # reachability from the initial mode
        if modes and mech.initial_mode in modes:
            reach = {mech.initial_mode}
            frontier = [mech.initial_mode]
            while frontier:
                cur = frontier.pop()
                for sw in self.switch_nodes:
                    if sw.source == cur and sw.target in modes and sw.target not in reach:
                        reach.add(sw.target)
                        frontier.append(sw.target)
            for m in modes.values():
                if m.name not in reach:
                    self.error("E502", f"mode '{m.name}' cannot be reached from the initial mode "
                               f"'{mech.initial_mode}'", m.name_span,
                               hint=f"add a switch into it ('switch <mode> -> {m.name} when ...') or remove it")
        mech.switches.sort(key=lambda s: (-s.priority, s.index))

    def collect_probes(self, node: n.Expr, e: ir.E, out: list) -> None:
        """Operands of the comparisons in a guard: what the event log shows."""
        if isinstance(node, n.BinOp) and isinstance(e, ir.Op) and len(e.args) == 2:
            if e.op in ("and", "or"):
                self.collect_probes(node.left, e.args[0], out)
                self.collect_probes(node.right, e.args[1], out)
            elif e.op in ("lt", "le", "gt", "ge", "eq", "ne"):
                for sub, se in ((node.left, e.args[0]), (node.right, e.args[1])):
                    if se.type.kind == SCALAR and not any(t == sub.span.text for t, _ in out):
                        out.append((sub.span.text, se))
        elif isinstance(node, n.UnaryOp) and isinstance(e, ir.Op) and e.op == "not":
            self.collect_probes(node.operand, e.args[0], out)

    def action(self, act: n.Stmt, sw: n.SwitchDecl) -> ir.Action | None:
        if isinstance(act, n.Shift):
            sym = self.lookup(act.frame, self.globals)
            if sym is None and act.frame == "world":
                self.error("E506", "the world frame cannot be shifted", act.frame_span,
                           hint="declare a frame fixed in the world and shift it: "
                           "'frame task = world * move(x0, 0, 0)', 'shift task by (thickness, 0, 0)'")
                return None
            if sym is None:
                self.undefined(act.frame, act.frame_span, self.globals, "frame")
                return None
            if sym.kind != "frame":
                self.error("E506", f"only frames can be shifted; '{act.frame}' is a {sym.kind}", act.frame_span,
                           hint="define the references in a frame ('point r = task(...)') and shift the frame")
                return None
            frame = self.check_sym(sym)
            by = self.expr(act.by, self.globals)
            if frame is None or by.type.kind == ERROR:
                return None
            if frame.moving:
                self.error("E404", f"frame '{act.frame}' moves with the robot and cannot be shifted", act.frame_span)
                return None
            if by.type.kind != VECTOR or by.type.dim not in (ANY, LENGTH):
                self.error("E301", f"a shift is a vector of lengths, got {self.tdesc(by)}", act.by.span,
                           hint="e.g. shift task by (thickness, 0, 0)")
                return None
            if by.var == Var.STATE:
                self.error("E303", "a shift must not depend on the robot state", act.by.span)
                return None
            if act.frame not in self.mech.shifted_frames:
                self.mech.shifted_frames.append(act.frame)
            return ir.Action("shift", act.frame, by, act.span)
        if isinstance(act, n.SetParam):
            sym = self.lookup(act.name, self.globals)
            if sym is None or sym.kind not in ("param",):
                if sym is not None and sym.kind == "let":
                    self.error("E704", f"'{act.name}' is a let; set the params it is computed from",
                               act.name_span)
                elif sym is not None:
                    self.error("E506", f"only params can be set; '{act.name}' is a {sym.kind}", act.name_span)
                else:
                    params = [k for k, v in self.globals.symbols.items() if v.kind == "param"]
                    self.error("E702", f"undefined param '{act.name}'", act.name_span,
                               hint=did_you_mean(act.name, params))
                return None
            param = self.check_sym(sym)
            value = self.expr(act.value, self.globals)
            if not isinstance(param, ir.Param) or value.type.kind == ERROR:
                return None
            if value.type.kind != param.type.kind or value.type.dim not in (ANY, param.type.dim):
                self.error("E301", f"'{act.name}' is {describe(param.type.dim)}, the new value is "
                           f"{self.tdesc(value)}", act.value.span)
                return None
            if value.var == Var.STATE:
                self.error("E303", "a value set by a switch must not depend on the robot state", act.value.span)
                return None
            return ir.Action("set", act.name, value, act.span)
        if isinstance(act, n.Toggle):
            name = self.component_name(act.name, act.name_span)
            return ir.Action("enable" if act.on else "disable", name, None, act.span) if name else None
        if isinstance(act, n.Count):
            return ir.Action("count", act.name, None, act.span)
        return None

    # ------------------------------------------------------------ warnings

    def warn_unused(self) -> None:
        """Warnings, only for files without errors (errors leave things unused)."""
        if self.rep.has_errors:
            return
        for code, message, span in self.pending_warnings:
            self.error(code, message, span)
        for name, sym in self.globals.symbols.items():
            if sym.kind == "param" and name not in self.used and isinstance(sym.node, n.ParamDecl) \
                    and sym.node.span.source is self.source:
                in_set = any(name in vals for vals in self.mech.paramsets.values())
                self.error("W100", f"param '{name}' is never used" + (" (only set by a paramset)" if in_set else ""),
                           sym.node.name_span)
        connected = set()
        for comp in self.mech.components.values():
            for e in ir.walk(comp.coord):
                if isinstance(e, ir.PointRef):
                    connected.add(e.name)
        for name, m in self.mech.masses.items():
            if name not in connected:
                self.error("W100", f"mass '{name}' is not connected to any component; it will not move", m.span)
        self.warn_stiffness()

    def warn_stiffness(self) -> None:
        self.mech.robot = self.robot
        for d in stiffness_warnings(self.mech, rate=control_rate(self.mech)):
            self.error(d.code, d.message, d.span, hint=d.hint)

    # ------------------------------------------------------------ expressions

    def tdesc(self, e: ir.E) -> str:
        t = e.type
        if t.kind in (SCALAR, VECTOR):
            if t.dim == ANY or t.dim is None:
                return f"a {t.kind}"
            return f"a {t.kind} " + ("" if t.kind == VECTOR else "") + f"[{format_dim(t.dim)}]"
        return {POINT: "a point", FRAME: "a frame", AXIS: "an axis", PLANE: "a plane",
                TRANSFORM: "a transform", BOOL: "a condition"}.get(t.kind, t.kind)

    def expect_quantity(self, e: ir.E, dim: Dim, span: Span, what: str, max_var: Var = Var.STATE) -> bool:
        if e.type.kind == ERROR:
            return False
        if e.type.kind != SCALAR:
            self.error("E302", f"{what} must be {describe(dim)}, got {self.tdesc(e)}", span)
            return False
        if e.type.dim not in (ANY, dim):
            self.error("E301", f"{what} must be {describe(dim)}, got {describe(e.type.dim)}", span)
            return False
        if e.var > max_var:
            self.error("E303", f"{what} must not depend on the robot state", span)
            return False
        return True

    def point_expr(self, node: n.Expr, scope: Scope, what: str) -> ir.E | None:
        e = self.expr(node, scope)
        if e.type.kind == ERROR:
            return None
        if e.type.kind != POINT:
            hint = "a vector becomes a point in a frame: world(...) m" if e.type.kind == VECTOR else None
            self.error("E302", f"{what} must be a point, got {self.tdesc(e)}", node.span, hint=hint)
            return None
        return e

    def guard_only(self, e: ir.E, what: str) -> bool:
        for sub in ir.walk(e):
            bad = None
            if isinstance(sub, ir.Op) and sub.op == "rate":
                bad = "rate()"
            elif isinstance(sub, ir.Builtin):
                bad = sub.name
            elif isinstance(sub, ir.CounterRef):
                bad = f"counter '{sub.name}'"
            if bad:
                self.error("E305", f"{bad} can only be used in a guard, not in {what}", sub.span)
                return False
        return True

    def depends_on_mass(self, e: ir.E) -> bool:
        """True when ``e`` depends on a virtual mass or a (mode-switched) ref."""
        for sub in ir.walk(e):
            if isinstance(sub, ir.PointRef):
                kind, decl = self.by_name.get(sub.name, (None, None))
                if kind in ("mass", "ref"):
                    return True
                if kind == "point" and decl is not None and self.depends_on_mass(decl.expr):
                    return True
        return False

    def frame_name(self, e: ir.E) -> str | None:
        if isinstance(e, ir.FrameRef):
            return e.name
        if isinstance(e, ir.World):
            return "world"
        return None

    def scale_const(self, e: ir.E, factor: float, dim: Dim) -> ir.E:
        new_dim = dim if e.type.dim == ANY else (e.type.dim * dim if isinstance(e.type.dim, Dim) else dim)
        if isinstance(e, ir.Const):
            value = tuple(v * factor for v in e.value) if isinstance(e.value, tuple) else e.value * factor
            if not all(math.isfinite(v) for v in (value if isinstance(value, tuple) else (value,))):
                self.error("E308", "this value is not finite: in SI units it overflows a 64-bit float", e.span)
                return self.err(e.span)
            if e.type.dim == ANY and value in (0.0, (0.0, 0.0, 0.0)):
                new_dim = dim
            return ir.Const(Type(e.type.kind, new_dim), e.var, e.span, value)
        k = ir.Const(Type(SCALAR, dim), Var.CONST, e.span, factor)
        op = "mul" if e.type.kind == SCALAR else "scale"
        return ir.Op(Type(e.type.kind, new_dim), e.var, e.span, op, (k, e))

    def default_value(self, e: ir.E):
        """The value of a constant, or of a parameter-level expression with every param at its
        default; None when it cannot be known when checking (frames, points, robot state)."""
        return param_value(self.mech, e)

    def fold(self, e: ir.Op) -> ir.E:
        if e.var != Var.CONST or e.type.kind not in (SCALAR, VECTOR, BOOL):
            return e
        try:
            value = evaluate_const(e)
        except (EvalError, ZeroDivisionError, OverflowError, ValueError) as exc:
            why = "it is too large" if isinstance(exc, OverflowError) else exc
            self.error("E308", f"cannot compute this value: {why}", e.span)
            return ir.Const(T_ERROR, Var.CONST, e.span, 0.0)
        if e.type.kind == VECTOR:
            value = tuple(float(v) for v in value)
        elif e.type.kind == SCALAR:
            value = float(value)
        if e.type.kind != BOOL and not all(math.isfinite(v) for v in (value if e.type.kind == VECTOR else (value,))):
            self.error("E308", "this value is not finite (it overflows a 64-bit float, or is undefined)", e.span)
            return ir.Const(T_ERROR, Var.CONST, e.span, 0.0)
        return ir.Const(e.type, Var.CONST, e.span, value)

    def expr(self, node: n.Expr, scope: Scope) -> ir.E:
        method = getattr(self, "x_" + type(node).__name__)
        return method(node, scope)

    def err(self, span) -> ir.E:
        return ir.Const(T_ERROR, Var.CONST, span, 0.0)

    def x_Number(self, node: n.Number, scope) -> ir.E:
        factor, dim = 1.0, (ANY if node.value == 0 else NONE)
        if node.unit:
            try:
                factor, dim = parse_unit(node.unit)
            except UnitError:
                self.error("E103", f"unknown unit '{node.unit}'", node.unit_span)
                return self.err(node.span)
        value = node.value * factor
        if not math.isfinite(value):
            self.error("E308", f"the number '{node.span.text}' is too large: it overflows a 64-bit float",
                       node.span, hint=f"values in SI units must stay below {sys.float_info.max:.4g}")
            return self.err(node.span)
        return ir.Const(Type(SCALAR, dim), Var.CONST, node.span, value)

    def x_Blank(self, node: n.Blank, scope) -> ir.E:
        self.error("E306", "'_' marks a free coordinate of a sliding mass ('at (0, _, -0.1) m') and "
                   "cannot be used here", node.span)
        return self.err(node.span)

    def x_Name(self, node: n.Name, scope: Scope) -> ir.E:
        name = node.id
        sym = self.lookup(name, scope)
        if sym is None:
            if name == "world":
                return ir.World(T_FRAME, Var.CONST, node.span)
            if name == "pi":
                return ir.Const(Type(SCALAR, NONE), Var.CONST, node.span, math.pi)
            if name in ("time", "mode_time"):
                return ir.Builtin(Type(SCALAR, TIME), Var.STATE, node.span, name)
            if name in BUILTIN_FUNCTIONS:
                self.error("E302", f"'{name}' is a function; call it: {name}(...)", node.span)
                return self.err(node.span)
            self.undefined(name, node.span, scope)
            return self.err(node.span)
        return self.sym_value(sym, node.span, name)

    def sym_value(self, sym: Sym, span: Span, shown: str) -> ir.E:
        kind = sym.kind
        self.used.add(sym.name)
        if kind == "tparam":
            return sym.bound
        if kind == "param":
            p = self.check_sym(sym)
            if not isinstance(p, ir.Param):
                return self.err(span)
            return ir.ParamRef(p.type, Var.PARAM, span, p.name)
        if kind == "let":
            value = self.check_sym(sym)
            return value if value is not None else self.err(span)
        if kind == "frame":
            f = self.check_sym(sym)
            if f is None:
                return self.err(span)
            return ir.FrameRef(T_FRAME, Var.STATE if f.moving else Var.PARAM, span, sym.name)
        if kind in ("point", "mass", "ref"):
            d = self.check_sym(sym)
            if d is None:
                return self.err(span)
            if kind == "point":
                var = d.expr.var
            else:
                var = Var.STATE
            return ir.PointRef(T_POINT, var, span, sym.name)
        if kind == "counter":
            return ir.CounterRef(Type(SCALAR, NONE), Var.STATE, span, sym.name)
        if kind == "robot":
            self.error("E302", f"'{shown}' is the robot; name one of its frames: {shown}.flange", span)
            return self.err(span)
        if kind == "instance" and self.expansion_stopped:  # not expanded after E606: said so
            return self.err(span)
        if kind == "instance":
            self.error("E302", f"'{shown}' is a template instance; name one of its members: {shown}.<name>", span)
            return self.err(span)
        words = {"component": "a component", "template": "a template", "paramset": "a parameter set"}
        self.error("E202", f"'{shown}' is {words.get(kind, kind)} and has no value here", span)
        return self.err(span)

    def x_Attr(self, node: n.Attr, scope: Scope) -> ir.E:
        # robot frames and template members first: they are names, not values
        if isinstance(node.value, n.Name):
            sym = self.lookup(node.value.id, scope)
            if sym is not None and sym.kind == "robot":
                return self.robot_frame(node, sym)
            profile = self.profile_with_frame(node.value.id, node.name, scope) if sym is None else None
            if profile is not None:
                self.error("E402", f"'{node.value.id}.{node.name}' is a robot frame, but this file has no robot",
                           node.value.span, hint=f"declare the robot first: 'robot {node.value.id} = {profile}'")
                return self.err(node.span)
        inst = self.instance_of(node.value, scope)
        if inst is not None:
            member = inst.scope.symbols.get(node.name)
            if member is None or member.kind == "tparam":
                names = [k for k, v in inst.scope.symbols.items() if v.kind != "tparam"]
                self.error("E206", f"'{node.value.span.text}' ({inst.template.name}) has no member '{node.name}'",
                           node.name_span, hint=did_you_mean(node.name, names) or f"members: {', '.join(names)}")
                return self.err(node.span)
            return self.sym_value(member, node.span, node.span.text)
        value = self.expr(node.value, scope)
        t = value.type.kind
        if t == ERROR:
            return value
        name = node.name
        if t in (POINT, VECTOR):
            if name in AXES:
                dim = LENGTH if t == POINT else value.type.dim
                return self.fold(ir.Op(Type(SCALAR, dim), value.var, node.span, "comp", (value,), AXES[name]))
            self.error("E206", f"{self.tdesc(value)} has components x, y, z, not '{name}'", node.name_span,
                       hint=did_you_mean(name, AXES))
            return self.err(node.span)
        if t == FRAME:
            if name in AXES:
                return ir.Op(T_AXIS, value.var, node.span, "axis", (value,), AXES[name])
            if name in PLANES:
                return ir.Op(T_PLANE, value.var, node.span, "plane", (value,), PLANES[name])
            if name == "origin":
                return ir.Op(T_POINT, value.var, node.span, "origin", (value,))
            self.error("E206", f"a frame has axes x, y, z, planes xy, yz, xz and 'origin', not '{name}'",
                       node.name_span, hint=did_you_mean(name, list(AXES) + list(PLANES) + ["origin"]))
            return self.err(node.span)
        self.error("E206", f"{self.tdesc(value)} has no field '{name}'", node.name_span)
        return self.err(node.span)

    def profile_with_frame(self, base: str, frame: str, scope: Scope) -> str | None:
        """The first robot profile with a frame ``frame``, when ``base.frame`` can only mean a robot
        frame in a file without a robot (``base`` undefined and not a misspelt name)."""
        if self.robot is not None or base in BUILTIN_NAMES or base in BUILTIN_FUNCTIONS:
            return None
        if did_you_mean(base, self.visible(scope)) is not None:
            return None
        for name in available_profiles():
            if name == base:
                return None  # 'fr3.flange' without 'robot fr3': undefined() says so
            try:
                if frame in frame_table(name).frame_names():
                    return name
            except ProfileError:
                continue
        return None

    def instance_of(self, node: n.Expr, scope: Scope) -> Instance | None:
        """The template instance a name (``p3``) or member chain (``a.b``) refers to, if any."""
        if isinstance(node, n.Name):
            sym = self.lookup(node.id, scope)
            if sym is not None and sym.kind == "instance":
                return self.check_sym(sym)
            return None
        if isinstance(node, n.Attr):
            outer = self.instance_of(node.value, scope)
            if outer is not None:
                member = outer.scope.symbols.get(node.name)
                if member is not None and member.kind == "instance":
                    return self.check_sym(member)
        return None

    def robot_frame(self, node: n.Attr, sym: Sym) -> ir.E:
        binding = self.robot
        profile = binding.profile if binding else None
        if profile is None:
            return self.err(node.span)
        spec = profile.frame_spec(node.name)
        if spec is None:
            names = profile.frame_names()
            shown = ", ".join(names[:24]) + (", ..." if len(names) > 24 else "")
            self.error("E401", f"robot '{sym.name}' ({profile.name}) has no frame '{node.name}'", node.name_span,
                       hint=did_you_mean(node.name, names),
                       notes=(Note(f"available frames: {shown}"),))
            return self.err(node.span)
        return ir.RobotFrame(T_FRAME, Var.STATE, node.span, node.name, spec.link, spec.xyz, spec.rpy)

    def x_Vector(self, node: n.Vector, scope) -> ir.E:
        items = [self.expr(i, scope) for i in node.items]
        if any(i.type.kind == ERROR for i in items):
            return self.err(node.span)
        dim = ANY
        for item, src in zip(items, node.items):
            if item.type.kind != SCALAR:
                self.error("E302", f"vector components must be numbers, got {self.tdesc(item)}", src.span)
                return self.err(node.span)
            if item.type.dim != ANY:
                if dim != ANY and item.type.dim != dim:
                    self.error("E300", f"vector components have different dimensions: [{format_dim(dim)}] and "
                               f"[{format_dim(item.type.dim)}]", src.span,
                               hint="a unit after the parentheses applies to all: (0, 0.2, 0.05) m")
                    return self.err(node.span)
                dim = item.type.dim
        var = max(i.var for i in items)
        e: ir.E = self.fold(ir.Op(Type(VECTOR, dim), var, node.span, "vector", tuple(items)))
        if node.unit:
            try:
                factor, udim = parse_unit(node.unit)
            except UnitError:
                self.error("E103", f"unknown unit '{node.unit}'", node.unit_span)
                return self.err(node.span)
            e = self.scale_const(e, factor, udim) if isinstance(e, ir.Const) else self.fold(
                ir.Op(Type(VECTOR, udim if dim == ANY else dim * udim), var, node.span, "scale",
                      (ir.Const(Type(SCALAR, udim), Var.CONST, node.unit_span, factor), e)))
        return e

    def x_UnaryOp(self, node: n.UnaryOp, scope) -> ir.E:
        a = self.expr(node.operand, scope)
        if a.type.kind == ERROR:
            return a
        if node.op == "not":
            if a.type.kind != BOOL:
                self.error("E302", f"'not' needs a condition, got {self.tdesc(a)}", node.operand.span)
                return self.err(node.span)
            return self.fold(ir.Op(T_BOOL, a.var, node.span, "not", (a,)))
        if a.type.kind not in (SCALAR, VECTOR):
            self.error("E302", f"cannot negate {self.tdesc(a)}", node.span)
            return self.err(node.span)
        if node.op == "+":
            return a
        return self.fold(ir.Op(a.type, a.var, node.span, "neg", (a,)))

    def x_BinOp(self, node: n.BinOp, scope) -> ir.E:
        a = self.expr(node.left, scope)
        b = self.expr(node.right, scope)
        if a.type.kind == ERROR or b.type.kind == ERROR:
            return self.err(node.span)
        op = node.op
        var = max(a.var, b.var)
        ta, tb = a.type.kind, b.type.kind
        if op in ("and", "or"):
            if ta != BOOL or tb != BOOL:
                bad = node.left if ta != BOOL else node.right
                self.error("E302", f"'{op}' joins conditions, got {self.tdesc(a if ta != BOOL else b)}", bad.span)
                return self.err(node.span)
            return self.fold(ir.Op(T_BOOL, var, node.span, op, (a, b)))
        if op in ("<", "<=", ">", ">=", "==", "!="):
            name = {"<": "lt", "<=": "le", ">": "gt", ">=": "ge", "==": "eq", "!=": "ne"}[op]
            if ta != SCALAR or tb != SCALAR:
                bad, be = (node.left, a) if ta != SCALAR else (node.right, b)
                hint = "compare one component: p1.z, or a length: norm(p1 - p2)" if be.type.kind in (
                    VECTOR, POINT) else None
                self.error("E302", f"'{op}' compares numbers, got {self.tdesc(be)}", bad.span, hint=hint)
                return self.err(node.span)
            if not self.same_dim(a, b):
                self.error("E300", f"cannot compare [{format_dim(a.type.dim)}] with [{format_dim(b.type.dim)}]",
                           node.span, hint=self.unit_hint(a, b))
                return self.err(node.span)
            return self.fold(ir.Op(T_BOOL, var, node.span, name, (a, b)))
        if op in ("+", "-"):
            if ta == POINT and tb == POINT:
                if op == "+":
                    self.error("E302", "cannot add two points; subtract them to get a vector", node.span)
                    return self.err(node.span)
                return ir.Op(Type(VECTOR, LENGTH), var, node.span, "pdiff", (a, b))
            if ta == POINT and tb == VECTOR:
                if b.type.dim not in (ANY, LENGTH):
                    self.error("E300", f"cannot move a point by [{format_dim(b.type.dim)}]; a displacement is [m]",
                               node.right.span)
                    return self.err(node.span)
                return ir.Op(T_POINT, var, node.span, "padd" if op == "+" else "psub", (a, b))
            if ta == VECTOR and tb == POINT and op == "+":
                if a.type.dim not in (ANY, LENGTH):
                    self.error("E300", f"cannot move a point by [{format_dim(a.type.dim)}]", node.left.span)
                    return self.err(node.span)
                return ir.Op(T_POINT, var, node.span, "padd", (b, a))
            if ta == tb and ta in (SCALAR, VECTOR):
                if not self.same_dim(a, b):
                    verb = "add" if op == "+" else "subtract"
                    self.error("E300", f"cannot {verb} [{format_dim(b.type.dim)}] {'to' if op == '+' else 'from'} "
                               f"[{format_dim(a.type.dim)}]", node.span, hint=self.unit_hint(a, b))
                    return self.err(node.span)
                dim = a.type.dim if a.type.dim != ANY else b.type.dim
                return self.fold(ir.Op(Type(ta, dim), var, node.span, "add" if op == "+" else "sub", (a, b)))
            self.error("E302", f"cannot {'add' if op == '+' else 'subtract'} {self.tdesc(b)} "
                       f"{'to' if op == '+' else 'from'} {self.tdesc(a)}", node.span)
            return self.err(node.span)
        if op == "*":
            if ta == FRAME and tb == TRANSFORM or ta == TRANSFORM and tb == TRANSFORM:
                return ir.Op(Type(ta), var, node.span, "compose", (a, b))
            if ta == SCALAR and tb == SCALAR:
                return self.fold(ir.Op(Type(SCALAR, self.mul_dim(a, b)), var, node.span, "mul", (a, b)))
            if {ta, tb} == {SCALAR, VECTOR}:
                s, v = (a, b) if ta == SCALAR else (b, a)
                return self.fold(ir.Op(Type(VECTOR, self.mul_dim(s, v)), var, node.span, "scale", (s, v)))
            hint = "use dot(a, b) for the scalar product" if ta == tb == VECTOR else (
                "frames are composed with transforms: frame * move(...) * rot_z(...)" if FRAME in (ta, tb) else None)
            self.error("E302", f"cannot multiply {self.tdesc(a)} by {self.tdesc(b)}", node.span, hint=hint)
            return self.err(node.span)
        if op == "/":
            if tb != SCALAR or ta not in (SCALAR, VECTOR):
                self.error("E302", f"cannot divide {self.tdesc(a)} by {self.tdesc(b)}", node.span)
                return self.err(node.span)
            if isinstance(b, ir.Const) and b.value == 0:
                self.error("E308", "division by zero", node.right.span)
                return self.err(node.span)
            dim = ANY if a.type.dim == ANY else (a.type.dim / b.type.dim if b.type.dim != ANY else a.type.dim)
            return self.fold(ir.Op(Type(ta, dim), var, node.span, "div" if ta == SCALAR else "vdiv", (a, b)))
        if op == "^":
            if ta != SCALAR:
                self.error("E302", f"cannot raise {self.tdesc(a)} to a power", node.left.span)
                return self.err(node.span)
            if not (isinstance(b, ir.Const) and b.type.kind == SCALAR and b.type.dim in (ANY, NONE)):
                self.error("E307", "an exponent must be a dimensionless constant", node.right.span)
                return self.err(node.span)
            k = float(b.value)
            if a.type.dim in (ANY, NONE):
                return self.fold(ir.Op(a.type, var, node.span, "pow", (a, b)))
            if not k.is_integer():
                self.error("E307", f"[{format_dim(a.type.dim)}] can only be raised to an integer power", node.right.span,
                           hint="use sqrt() for square roots")
                return self.err(node.span)
            return self.fold(ir.Op(Type(SCALAR, a.type.dim ** int(k)), var, node.span, "pow", (a, b)))
        raise AssertionError(op)

    @staticmethod
    def same_dim(a: ir.E, b: ir.E) -> bool:
        return a.type.dim == ANY or b.type.dim == ANY or a.type.dim == b.type.dim

    @staticmethod
    def mul_dim(a: ir.E, b: ir.E):
        if a.type.dim == ANY or b.type.dim == ANY:
            return ANY
        return a.type.dim * b.type.dim

    def unit_hint(self, a: ir.E, b: ir.E) -> str | None:
        for e in (a, b):
            if isinstance(e, ir.Const) and e.type.dim == NONE:
                other = b if e is a else a
                return f"give the number a unit: {e.value:g} {format_dim(other.type.dim)}"
        return None

    # calls ----------------------------------------------------------------

    def x_Call(self, node: n.Call, scope: Scope) -> ir.E:
        func = node.func
        if node.target is not None:
            frame = self.expr(node.target, scope)
            if frame.type.kind == FRAME:
                return self.point_in_frame(node, frame, scope)
            if frame.type.kind != ERROR:
                self.error("E302", f"'{func}' is {self.tdesc(frame)}; only frames and functions can be called",
                           node.func_span)
            return self.err(node.span)
        sym = self.lookup(func, scope)
        if sym is not None and sym.kind in ("frame", "tparam"):
            frame = self.sym_value(sym, node.func_span, func)
            if frame.type.kind == FRAME:
                return self.point_in_frame(node, frame, scope)
            if frame.type.kind != ERROR:
                self.error("E302", f"'{func}' is {self.tdesc(frame)}; only frames and functions can be called",
                           node.func_span)
            return self.err(node.span)
        if sym is None and func == "world":
            return self.point_in_frame(node, ir.World(T_FRAME, Var.CONST, node.func_span), scope)
        if sym is not None and func not in BUILTIN_FUNCTIONS:
            self.error("E302", f"'{func}' is a {sym.kind}, not a function or a frame", node.func_span)
            return self.err(node.span)
        if func not in BUILTIN_FUNCTIONS:
            frames = [k for k, v in scope.symbols.items() if v.kind == "frame"]
            self.error("E203", f"unknown function '{func}'", node.func_span,
                       hint=did_you_mean(func, list(BUILTIN_FUNCTIONS) + frames) or
                       "functions: " + ", ".join(BUILTIN_FUNCTIONS))
            return self.err(node.span)
        if node.unit:
            self.error("E104", f"a unit cannot follow {func}(...); put it on the numbers inside", node.unit_span)
            return self.err(node.span)
        for a in node.args:
            if a.name is not None:
                self.error("E205", f"{func}() takes no named arguments", a.name_span)
                return self.err(node.span)
        args = [self.expr(a.value, scope) for a in node.args]
        if any(a.type.kind == ERROR for a in args):
            return self.err(node.span)
        return getattr(self, "f_" + func)(node, args)

    def point_in_frame(self, node: n.Call, frame: ir.E, scope) -> ir.E:
        if any(a.name for a in node.args):
            self.error("E205", "a point in a frame takes coordinates, not named arguments", node.span)
            return self.err(node.span)
        if len(node.args) == 3:
            coords = self.x_Vector(n.Vector(node.span, tuple(a.value for a in node.args), node.unit, node.unit_span),
                                   scope)
        elif len(node.args) == 1:
            coords = self.expr(node.args[0].value, scope)
            if node.unit and coords.type.kind != ERROR:
                try:
                    factor, udim = parse_unit(node.unit)
                    coords = self.scale_const(coords, factor, udim)
                except UnitError:
                    self.error("E103", f"unknown unit '{node.unit}'", node.unit_span)
                    return self.err(node.span)
        else:
            self.error("E205", f"a point in frame '{node.func}' takes 3 coordinates: {node.func}(x, y, z) m",
                       node.span)
            return self.err(node.span)
        if coords.type.kind == ERROR:
            return coords
        if coords.type.kind != VECTOR or coords.type.dim not in (ANY, LENGTH):
            hint = "add a unit: knife(0, 0.2, 0.05) m" if coords.type.dim == NONE else None
            self.error("E301", f"coordinates of a point must be lengths [m], got {self.tdesc(coords)}", node.span,
                       hint=hint)
            return self.err(node.span)
        if coords.var == Var.STATE:
            self.error("E303", "the coordinates of a point in a frame must not depend on the robot state",
                       node.span)
            return self.err(node.span)
        return ir.Op(T_POINT, max(frame.var, coords.var), node.span, "point_in", (frame, coords))

    def _arity(self, node, args, lo, hi=None) -> bool:
        hi = lo if hi is None else hi
        if not lo <= len(args) <= hi:
            want = f"{lo}" if lo == hi else (f"at least {lo}" if hi > 99 else f"{lo} to {hi}")
            self.error("E205", f"{node.func}() takes {want} argument{'s' if hi != 1 else ''}, got {len(args)}",
                       node.span)
            return False
        return True

    def _scalar_args(self, node, args) -> bool:
        for a, src in zip(args, node.args):
            if a.type.kind != SCALAR:
                self.error("E302", f"{node.func}() takes numbers, got {self.tdesc(a)}", src.value.span)
                return False
        return True

    def f_abs(self, node, args):
        if not self._arity(node, args, 1) or not self._scalar_args(node, args):
            return self.err(node.span)
        return self.fold(ir.Op(args[0].type, args[0].var, node.span, "abs", tuple(args)))

    def _minmax(self, node, args):
        if not self._arity(node, args, 2, 999) or not self._scalar_args(node, args):
            return self.err(node.span)
        dim = ANY
        for a, src in zip(args, node.args):
            if a.type.dim != ANY:
                if dim != ANY and a.type.dim != dim:
                    self.error("E300", f"{node.func}() of [{format_dim(dim)}] and [{format_dim(a.type.dim)}]",
                               src.value.span)
                    return self.err(node.span)
                dim = a.type.dim
        e: ir.E = args[0]
        for a in args[1:]:
            e = ir.Op(Type(SCALAR, dim), max(e.var, a.var), node.span, node.func, (e, a))
        return self.fold(e) if isinstance(e, ir.Op) else e

    f_min = f_max = _minmax

    def f_clamp(self, node, args):
        if not self._arity(node, args, 3) or not self._scalar_args(node, args):
            return self.err(node.span)
        if not (self.same_dim(args[0], args[1]) and self.same_dim(args[0], args[2])):
            self.error("E300", "clamp() needs three values of one dimension", node.span)
            return self.err(node.span)
        lo = ir.Op(args[0].type, max(args[0].var, args[1].var), node.span, "max", (args[0], args[1]))
        return self.fold(ir.Op(args[0].type, max(lo.var, args[2].var), node.span, "min", (lo, args[2])))

    def f_sqrt(self, node, args):
        if not self._arity(node, args, 1) or not self._scalar_args(node, args):
            return self.err(node.span)
        a = args[0]
        dim = a.type.dim
        if dim != ANY:
            root = dim.root(2)
            if root is None:
                self.error("E301", f"sqrt() of [{format_dim(dim)}] has no dimension with integer powers",
                           node.args[0].value.span)
                return self.err(node.span)
            dim = root
        return self.fold(ir.Op(Type(SCALAR, dim), a.var, node.span, "sqrt", (a,)))

    def _dimensionless1(self, node, args):
        if not self._arity(node, args, 1) or not self._scalar_args(node, args):
            return self.err(node.span)
        a = args[0]
        if a.type.dim not in (ANY, NONE):
            what = "an angle or a number" if node.func in ("sin", "cos", "tan") else "a dimensionless number"
            self.error("E301", f"{node.func}() takes {what}, got [{format_dim(a.type.dim)}]", node.args[0].value.span)
            return self.err(node.span)
        return self.fold(ir.Op(Type(SCALAR, NONE), a.var, node.span, node.func, (a,)))

    f_sin = f_cos = f_tan = f_tanh = f_exp = f_log = _dimensionless1

    def f_atan2(self, node, args):
        if not self._arity(node, args, 2) or not self._scalar_args(node, args):
            return self.err(node.span)
        if not self.same_dim(*args):
            self.error("E300", f"atan2() of [{format_dim(args[0].type.dim)}] and [{format_dim(args[1].type.dim)}]",
                       node.span)
            return self.err(node.span)
        return self.fold(ir.Op(Type(SCALAR, NONE), max(a.var for a in args), node.span, "atan2", tuple(args)))

    def f_norm(self, node, args):
        if not self._arity(node, args, 1):
            return self.err(node.span)
        a = args[0]
        if a.type.kind != VECTOR:
            hint = "the distance between points is norm(p - q)" if a.type.kind == POINT else None
            self.error("E302", f"norm() takes a vector, got {self.tdesc(a)}", node.args[0].value.span, hint=hint)
            return self.err(node.span)
        return self.fold(ir.Op(Type(SCALAR, a.type.dim), a.var, node.span, "norm", (a,)))

    def f_dot(self, node, args):
        if not self._arity(node, args, 2):
            return self.err(node.span)
        a, b = args
        if a.type.kind != VECTOR:
            self.error("E302", f"dot() takes a vector first, got {self.tdesc(a)}", node.args[0].value.span)
            return self.err(node.span)
        if b.type.kind == AXIS:
            return ir.Op(Type(SCALAR, a.type.dim), max(a.var, b.var), node.span, "dot", (a, b))
        if b.type.kind != VECTOR:
            self.error("E302", f"dot() takes a vector or an axis second, got {self.tdesc(b)}", node.args[1].value.span)
            return self.err(node.span)
        return self.fold(ir.Op(Type(SCALAR, self.mul_dim(a, b)), max(a.var, b.var), node.span, "dot", (a, b)))

    def f_proj(self, node, args):
        if not self._arity(node, args, 2):
            return self.err(node.span)
        v, target = args
        if v.type.kind != VECTOR:
            self.error("E302", f"proj() takes a vector first, got {self.tdesc(v)}", node.args[0].value.span)
            return self.err(node.span)
        if target.type.kind not in (AXIS, PLANE):
            self.error("E302", f"proj() projects onto an axis (task.y) or a plane (task.yz), got {self.tdesc(target)}",
                       node.args[1].value.span)
            return self.err(node.span)
        op = "proj_axis" if target.type.kind == AXIS else "proj_plane"
        return ir.Op(v.type, max(v.var, target.var), node.span, op, (v, target))

    def f_rate(self, node, args):
        if not self._arity(node, args, 1):
            return self.err(node.span)
        a = args[0]
        if a.type.kind not in (SCALAR, VECTOR, POINT):
            self.error("E302", f"rate() takes a number, a vector or a point, got {self.tdesc(a)}",
                       node.args[0].value.span)
            return self.err(node.span)
        kind = VECTOR if a.type.kind in (VECTOR, POINT) else SCALAR
        dim = LENGTH if a.type.kind == POINT else a.type.dim
        dim = dim / TIME if isinstance(dim, Dim) else dim
        return ir.Op(Type(kind, dim), Var.STATE, node.span, "rate", (a,))

    def f_initial(self, node, args):
        if not self._arity(node, args, 1):
            return self.err(node.span)
        a = args[0]
        if a.type.kind != POINT:
            self.error("E302", f"initial() takes a point, got {self.tdesc(a)}", node.args[0].value.span)
            return self.err(node.span)
        if self.depends_on_mass(a):
            self.error("E302", "initial() needs a point that does not depend on virtual masses or refs",
                       node.args[0].value.span)
            return self.err(node.span)
        return ir.Op(T_POINT, Var.PARAM, node.span, "initial", (a,))

    def f_move(self, node, args):
        if len(args) == 3:
            vec = self._vector_of(node, args)
        elif len(args) == 1:
            vec = args[0]
        else:
            self.error("E205", f"move() takes 3 lengths or one vector, got {len(args)} arguments", node.span)
            return self.err(node.span)
        if vec.type.kind == ERROR:
            return vec
        if vec.type.kind != VECTOR or vec.type.dim not in (ANY, LENGTH):
            self.error("E301", f"move() takes lengths [m], got {self.tdesc(vec)}", node.span,
                       hint="e.g. move(0, 0, 0.1 m)")
            return self.err(node.span)
        if vec.var == Var.STATE:
            self.error("E303", "a frame offset must not depend on the robot state", node.span)
            return self.err(node.span)
        return ir.Op(T_TRANSFORM, vec.var, node.span, "move", (vec,))

    def _vector_of(self, node, args) -> ir.E:
        dim = ANY
        for a, src in zip(args, node.args):
            if a.type.kind != SCALAR:
                self.error("E302", f"{node.func}() takes numbers, got {self.tdesc(a)}", src.value.span)
                return self.err(node.span)
            if a.type.dim != ANY:
                if dim != ANY and a.type.dim != dim:
                    self.error("E300", f"{node.func}() arguments have different dimensions: "
                               f"[{format_dim(dim)}] and [{format_dim(a.type.dim)}]", src.value.span)
                    return self.err(node.span)
                dim = a.type.dim
        return self.fold(ir.Op(Type(VECTOR, dim), max(a.var for a in args), node.span, "vector", tuple(args)))

    def _rotation(self, node, args):
        if not self._arity(node, args, 1) or not self._scalar_args(node, args):
            return self.err(node.span)
        a = args[0]
        if a.type.dim not in (ANY, NONE):
            self.error("E301", f"{node.func}() takes an angle (deg or rad), got [{format_dim(a.type.dim)}]",
                       node.args[0].value.span)
            return self.err(node.span)
        if a.var == Var.STATE:
            self.error("E303", "a frame rotation must not depend on the robot state", node.span)
            return self.err(node.span)
        return ir.Op(T_TRANSFORM, a.var, node.span, node.func, (a,))

    f_rot_x = f_rot_y = f_rot_z = _rotation

    def f_rpy(self, node, args):
        if not self._arity(node, args, 3) or not self._scalar_args(node, args):
            return self.err(node.span)
        for a, src in zip(args, node.args):
            if a.type.dim not in (ANY, NONE):
                self.error("E301", f"rpy() takes angles, got [{format_dim(a.type.dim)}]", src.value.span)
                return self.err(node.span)
            if a.var == Var.STATE:
                self.error("E303", "a frame rotation must not depend on the robot state", src.value.span)
                return self.err(node.span)
        return ir.Op(T_TRANSFORM, max(a.var for a in args), node.span, "rpy", tuple(args))


# ---------------------------------------------------------------- values with parameters


def param_value(mech: ir.Mechanism, e: ir.E, values: dict | None = None):
    """The value of a constant or parameter-level expression, with the params at ``values``
    (SI, from vmdsl.overrides.resolve_params) or their defaults; None when it cannot be known
    when checking (frames, points, robot state) or cannot be computed."""
    if isinstance(e, ir.Const):
        return e.value
    if e.var > Var.PARAM or e.type.kind not in (SCALAR, VECTOR):
        return None
    params, chosen = mech.params, values or {}

    class Values(ConstEnv):
        def param(self, name):
            if name not in params:
                return super().param(name)
            return lambda: chosen.get(name, params[name].default)

    try:
        value = compile_expr(e, Values())()
    except (EvalError, ArithmeticError, ValueError, TypeError, KeyError):
        return None
    return tuple(float(v) for v in value) if e.type.kind == VECTOR else float(value)


def control_rate(mech: ir.Mechanism) -> float:
    """The control rate [Hz] of the mechanism's robot profile, or vmdsl.compile's default."""
    if mech.robot is None or mech.robot.profile is None:
        return DEFAULT_CONTROL_RATE
    from .robots import load_profile

    try:
        return load_profile(mech.robot.target).control_rate
    except ProfileError:
        return DEFAULT_CONTROL_RATE


def _masses_moved_by(mech: ir.Mechanism, e: ir.E, seen: set) -> set[str]:
    """The virtual masses whose position an expression depends on (through named points)."""
    out = set()
    for sub in ir.walk(e):
        if isinstance(sub, ir.PointRef) and sub.name not in seen:
            seen.add(sub.name)
            if sub.name in mech.masses:
                out.add(sub.name)
            elif sub.name in mech.points:
                out |= _masses_moved_by(mech, mech.points[sub.name].expr, seen)
    return out


def stiffness_warnings(mech: ir.Mechanism, values: dict | None = None,
                       rate: float = DEFAULT_CONTROL_RATE) -> list[Diagnostic]:
    """W102 where the springs on a virtual mass (their stiffness k summed: a tanh spring's
    tangent stiffness at zero extension, a follower's k or m/tau^2) give a stiffness/mass ratio
    above (OMEGA_H_LIMIT * rate)^2 [1/s^2], with the params at ``values`` or their defaults.
    Coordinates that are lengths only; the runtime test (vmdsl.runtime.UnstableError) covers
    every coordinate exactly. rate: the control rate [Hz]."""
    limit = (OMEGA_H_LIMIT * rate) ** 2
    held: dict[str, list[tuple[float, ir.ComponentDef]]] = {}
    for comp in mech.components.values():
        if comp.coord.type.dim != LENGTH:
            continue
        first = mech.masses.get(comp.ends[0]) if comp.spec.first_end_mass and comp.ends else None
        laws = comp.spec.lower(comp.args, comp.coord, first.mass if first else None)
        ks = [param_value(mech, law.params["k"], values) for law in laws if "k" in law.params]
        k = max((max(abs(x) for x in (v if isinstance(v, tuple) else (v,))) for v in ks if v is not None),
                default=0.0)
        if k > 0:
            for name in _masses_moved_by(mech, comp.coord, set()):
                held.setdefault(name, []).append((k, comp))
    out = []
    for name, springs in held.items():
        mass = param_value(mech, mech.masses[name].mass, values)
        total = sum(k for k, _ in springs)
        if not isinstance(mass, float) or mass <= 0 or total / mass <= limit:
            continue
        k, comp = max(springs, key=lambda item: item[0])
        others = f" (with {len(springs) - 1} more, {total:g} N/m in all)" if len(springs) > 1 else ""
        out.append(Diagnostic(
            "W102", f"{comp.category} '{comp.name}' holds mass '{name}' ({mass:g} kg) with {k:g} N/m{others}: "
            f"stiffness/mass {total / mass:.3g} 1/s^2 is above {limit:.3g} 1/s^2, what a {rate:g} Hz control "
            f"rate can integrate (omega h = {math.sqrt(total / mass) / rate:.3g} > {OMEGA_H_LIMIT:g})", comp.span,
            hint="simulate and run stop at the first tick with an 'unstable' fault: soften the spring, give the "
            "mass more inertia, or raise the control rate"))
    return out


# ---------------------------------------------------------------- entry points


@dataclass
class CheckResult:
    mechanism: ir.Mechanism | None
    diagnostics: list[Diagnostic]

    @property
    def ok(self) -> bool:
        return self.mechanism is not None and not any(d.severity == "error" for d in self.diagnostics)


def check(path: str | Path, *, robot: str | None = None, display: str | None = None,
          text: str | None = None, import_path: Iterable[str | Path] = ()) -> CheckResult:
    """Check one file (or ``text`` given as that file). Never raises for bad input.
    import_path: folders searched for imports before ``$VMDSL_IMPORT_PATH`` (docs/language.md)."""
    try:
        return _check(path, robot, display, text, import_path)
    except RecursionError:
        reporter = Reporter()
        reporter.error("E005", "expressions are nested too deeply to check (thousands of levels)",
                       None, file=display or str(path),
                       hint="split the expression with 'let' definitions")
        return CheckResult(None, reporter.diagnostics)


def _check(path, robot, display, text, import_path) -> CheckResult:
    reporter = Reporter()
    path = Path(path)
    loader = Loader(reporter, ImportRoots.for_file(path, import_path))
    shown = display or str(path)
    if text is not None:
        from .parser import parse
        from .diagnostics import DiagnosticError

        source = Source(shown, text, path)
        try:
            module = parse(source)
        except DiagnosticError as exc:
            return CheckResult(None, exc.diagnostics)
    else:
        module = loader.load(path, shown)
    if module is None:
        return CheckResult(None, reporter.diagnostics)
    checker = Checker(loader, reporter, robot_override=robot)
    mech = checker.check_module(module, shown)
    return CheckResult(mech, reporter.diagnostics)
