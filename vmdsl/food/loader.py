"""The ``[food]`` table of a scene file, read for the cutting model (format: docs/food.md).

    [food]
    center = [0.465, 0.21]      # x, y on the board [m]
    size = [0.10, 0.03, 0.010]  # extent x (slicing direction), y, height [m]
    kind = "spring_onion"       # a bundled vegetable: the food resists and separates
    [food.model]                # optional: any FoodItem parameter, e.g.
    toughness = 250.0           # [J/m^2]

Without ``kind`` the food is drawn only (no cutting model). ``size`` sets the item's length,
width and height. :func:`food_from_table` turns the table into a :class:`PlacedFood`.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

from vmdsl.food.items import VEGETABLES, FoodError, FoodItem, parameter_names, vegetable
from vmdsl.food.model import FoodState

TABLE_KEYS = ("center", "size", "kind", "model")


@dataclass(frozen=True)
class PlacedFood:
    """A food item at ``center`` (x, y) [m] on a board whose top is at ``board_z`` [m]."""

    item: FoodItem
    center: tuple[float, float]
    board_z: float

    def state(self, **grid) -> FoodState:
        """A fresh :class:`FoodState` (``grid``: dx, dy, capture, edge_local, kernel)."""
        return FoodState(self.item, self.center, self.board_z, **grid)


def _numbers(where: str, key: str, value, n: int) -> tuple[float, ...]:
    if (not isinstance(value, (list, tuple)) or len(value) != n
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in value)):
        raise FoodError(f"{where}: food.{key} = {value!r} must be a list of {n} finite numbers [m]")
    return tuple(float(x) for x in value)


def food_from_table(table: dict, board_z: float, where: str = "scene") -> PlacedFood | None:
    """The cutting model's food from a scene's ``[food]`` table (a dict as read by tomllib);
    None when the table names no ``kind``. Errors name the key, the value and what fits."""
    for key in table:
        if key not in TABLE_KEYS:
            close = difflib.get_close_matches(key, TABLE_KEYS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise FoodError(f"{where}: unknown key food.{key}{hint}; valid keys: {', '.join(TABLE_KEYS)}")
    if "kind" not in table:
        return None
    kind = table["kind"]
    if not isinstance(kind, str):
        raise FoodError(f"{where}: food.kind = {kind!r} must be a string, one of {', '.join(VEGETABLES)}")
    values: dict[str, object] = {}
    if "size" in table:
        values.update(zip(("length", "width", "height"), _numbers(where, "size", table["size"], 3)))
    model = table.get("model", {})
    if not isinstance(model, dict):
        raise FoodError(f"{where}: food.model must be a table of parameters ({', '.join(parameter_names())})")
    values.update(model)
    center = _numbers(where, "center", table.get("center", (0.0, 0.0)), 2)
    try:
        item = vegetable(kind, **values)
    except FoodError as exc:
        raise FoodError(f"{where}: {exc}") from None
    except TypeError as exc:  # a non-numeric value reaching a comparison
        raise FoodError(f"{where}: food.model: {exc}") from None
    return PlacedFood(item, center, float(board_z))
