"""Parameter values a scene provides to a mechanism, as the scene declares them:

    [provides]
    x0 = "slice.x0"     # a mechanism parameter x0 [m] gets the scene's first slicing plane

Only a declared name is filled in, and only when the mechanism has a scalar parameter of that
name with the scene key's dimension; a parameter of another kind, or a ``--set`` of a provided
name (which would leave the scene's own use of the value, e.g. the start pose above the first
slice, elsewhere), is an error at the parameter's declaration (E703), never a silent
replacement.
"""

from __future__ import annotations

from vmdsl import ir
from vmdsl.diagnostics import Diagnostic, Note
from vmdsl.units import describe, parse_unit


def scene_parameters(scene, params: dict[str, ir.Param], user_sets: list[str]) -> tuple[list[str], list[Diagnostic]]:
    """The ``NAME=VALUE UNIT`` settings ``scene`` provides to a mechanism with parameters
    ``params`` (``--set`` syntax, to go before the user's ``user_sets``), and the errors
    (E703) for clashes. Emits: E703."""
    given = {s.split("=", 1)[0].strip() for s in user_sets if "=" in s}
    sets, errors = [], []
    for name, key in scene.provides.items():
        param = params.get(name)
        if param is None:
            continue
        unit = _unit_of(key)
        value = scene.values[key]
        _, dim = parse_unit(unit)
        provided = f"{key} = {value!r} {unit}"
        if name in given:
            errors.append(Diagnostic(
                "E703", f"the scene '{scene.name}' provides '{name}' ({provided}); a --set of it would leave "
                f"the scene's own use of {key} elsewhere", param.span,
                hint=f"set the scene's value instead (vmdsl simulate --scene-set {key}=VALUE)"))
        elif param.type.kind != ir.SCALAR or param.type.dim != dim:
            errors.append(Diagnostic(
                "E703", f"the scene '{scene.name}' provides '{name}' as {describe(dim)} "
                f"({provided}), but this param is {param.type}", param.span,
                notes=(Note(f"the scene's [provides] table names it: {scene.source}"),),
                hint=f"rename the param, or drop '{name}' from the scene's [provides]"))
        else:
            sets.append(f"{name}={value!r} {unit}")
    return sets, errors


def _unit_of(key: str) -> str:
    from vmdsl.sim.knife import KNIFE_SCHEMA
    from vmdsl.sim.scene import SCENE_SCHEMA

    field = KNIFE_SCHEMA[key[len("knife."):]] if key.startswith("knife.") else SCENE_SCHEMA[key]
    return field.si_unit
