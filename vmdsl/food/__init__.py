"""Food that resists the blade and separates into slices: a cutting model for the physics step.

- :mod:`vmdsl.food.items`: food items and the five vegetables' parameters with their sources;
- :mod:`vmdsl.food.geometry`: the footprint grid and the material over each cell;
- :mod:`vmdsl.food.model`: :class:`FoodState`, the per-step call returning the wrench on the
  knife (C kernel ``vmdsl._food``; Python reference :mod:`vmdsl.food.reference`);
- :mod:`vmdsl.food.metrics`: cut planes, slices, separation, the paper's accuracy metrics;
- :mod:`vmdsl.food.loader`: the ``[food]`` table of a scene file.

docs/food.md describes the model, its equations, parameters and limits.
"""

from vmdsl.food.items import SHAPES, VEGETABLES, FoodError, FoodItem, source_of, vegetable
from vmdsl.food.metrics import accuracy, cut_planes, slices
from vmdsl.food.model import EnergyBalance, FoodState, KnifeEdge, SeparationEvent

__all__ = ["SHAPES", "VEGETABLES", "EnergyBalance", "FoodError", "FoodItem", "FoodState", "KnifeEdge",
           "SeparationEvent", "accuracy", "cut_planes", "slices", "source_of", "vegetable"]
