"""Imports as the checker sees them: the names an ``import`` brings into a file's scope, and the
templates each file can use. Where an import leads (the roots, cycles) is
:class:`vmdsl.loader.Loader`'s."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import nodes as n
from ..diagnostics import Note, did_you_mean
from ..source import Source
from .scope import Scope, Sym

if TYPE_CHECKING:
    from .core import Checker


def collect_import(ck: "Checker", item: n.Import, scope: Scope, source: Source, chain) -> None:
    """``import keeper, gain from "lib/plane.vm"``: each name declared in ``scope``; after an
    error the names are marked unresolved, so their uses say nothing more. Emits: E601, E602,
    E201 (and the loader's E600, E607)."""
    unresolved = ck.report.unresolved
    found = ck.loader.resolve_import(source, item.path)
    if found.code is not None:  # outside the roots, or missing: nothing of the target is read
        ck.error(found.code, found.message, item.path_span, hint=found.hint)
        unresolved.update(name for name, _ in item.names)
        return
    path, display = found.path, found.display
    names_in_chain = [c[0] for c in chain]
    top = source.path.resolve() if source.path is not None else None
    cycle = ck.loader.import_cycle(path, display, item.path_span, [(top, source.name, None)])
    if cycle is not None:
        notes = [Note(f"'{c[0]}' is imported here", c[1]) for c in chain if c[1] is not None]
        notes += [Note(f"which imports '{shown}'", span) for _, shown, span in cycle[2:]]
        ck.error("E601", f"cyclic import: {' -> '.join(names_in_chain[:-1] + [c[1] for c in cycle])}",
                 item.path_span, notes=tuple(notes))
        unresolved.update(name for name, _ in item.names)
        return
    module = ck.loader.load(path, display, at=item.path_span)
    if module is None:
        unresolved.update(name for name, _ in item.names)
        return
    exports: dict[str, n.Stmt] = {}
    for sub in module.items:
        if isinstance(sub, (n.TemplateDecl, n.ParamDecl, n.LetDecl)):
            exports[sub.name] = sub
    file_templates(ck, module, set())
    # imports of the imported file: only what its templates need is reachable (closed)
    for name, span in item.names:
        sub = exports.get(name)
        if sub is None:
            hint = did_you_mean(name, exports) or (f"'{item.path}' defines: {', '.join(sorted(exports))}"
                                                  if exports else f"'{item.path}' defines no templates or params")
            ck.error("E602", f"'{item.path}' has no template or param '{name}'", span, hint=hint)
            unresolved.add(name)
            continue
        if isinstance(sub, n.LetDecl):
            ck.error("E602", f"'{name}' is a let; only templates and params can be imported", span,
                     hint="import the params it is computed from and repeat the let")
            unresolved.add(name)
            continue
        if isinstance(sub, n.TemplateDecl):
            if name in ck.templates:
                ck.error("E201", f"template '{name}' is already defined", span)
                continue
            ck.templates[name] = (sub, module.source)
            ck.declare(scope, name, Sym("template", name, sub, scope), span)
        else:
            ck.declare(scope, name, Sym("param", name, sub, scope), span)


def file_templates(ck: "Checker", module: n.Module, seen: set) -> dict[str, n.TemplateDecl]:
    """The templates a file can use: its own and those it imports (recursively); each of its
    templates remembers them, so a library's template may use the templates it imports.
    Errors in those files are reported when they are checked on their own."""
    key = module.source.path.resolve() if module.source.path else id(module)
    if key in seen:
        return {}
    seen.add(key)
    visible = {sub.name: sub for sub in module.items if isinstance(sub, n.TemplateDecl)}
    quiet = ck.loader.quiet()
    for sub, found in quiet.imports_of(module):
        other = quiet.load(found.path, found.display) if found.path is not None else None
        if other is None:
            continue
        theirs = file_templates(ck, other, seen)
        for name, _span in sub.names:
            if name in theirs:
                visible.setdefault(name, theirs[name])
    for tmpl in visible.values():
        ck.template_env.setdefault(id(tmpl), visible)
    return visible
