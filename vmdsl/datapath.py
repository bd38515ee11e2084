"""Where robot profiles, scenes and knives are found by name.

A name (``fr3``, ``rock_chop``, ``knife2``) is looked up, first found wins, in

1. each folder of ``$VMDSL_PATH`` (``os.pathsep``-separated, e.g. ``~/my_robots:/lab/vmdsl``),
2. the files bundled with vmdsl (``robots/`` of the source tree, installed as the package
   ``vmdsl.data``).

Every folder has the same layout: profiles as ``<name>.toml`` at its top, scenes in
``scenes/<name>.toml``, knives in ``knives/<name>.toml``. A path ending in ``.toml`` (or
containing a slash) is used as given and never searched.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from pathlib import Path

PATH_ENV = "VMDSL_PATH"
"""The environment variable listing the user's folders."""

KINDS = {"profile": ("", "robot profile", "profiles"), "scene": ("scenes", "scene", "scenes"),
         "knife": ("knives", "knife", "knives")}
"""kind -> (subfolder in a search folder, one of them and many of them in messages)."""


@functools.cache
def bundled_folder() -> Path:
    """The folder of the bundled files: the package ``vmdsl.data`` (``robots/`` mapped into
    the wheel; an editable install maps it to the source tree's ``robots/``), or ``robots/``
    beside the ``vmdsl`` folder when vmdsl is imported from a source tree without installing."""
    spec = importlib.util.find_spec("vmdsl.data")
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    return Path(__file__).resolve().parent.parent / "robots"


def user_folders() -> list[Path]:
    """The folders of ``$VMDSL_PATH``, in order (empty entries skipped)."""
    return [Path(p).expanduser() for p in os.environ.get(PATH_ENV, "").split(os.pathsep) if p]


def search_folders(kind: str) -> list[Path]:
    """Where files of ``kind`` (``profile``, ``scene``, ``knife``) are looked up, in order."""
    sub = KINDS[kind][0]
    return [folder / sub for folder in user_folders() + [bundled_folder()]]


def available(kind: str) -> list[str]:
    """Names of every ``kind`` found, the first folder's first, each once."""
    names: list[str] = []
    for folder in search_folders(kind):
        if folder.is_dir():
            names += [n for n in sorted(p.stem for p in folder.glob("*.toml")) if n not in names]
    return names


def find(kind: str, name: str) -> Path | None:
    """The first ``<name>.toml`` of ``kind`` on the search path, None if there is none."""
    for folder in search_folders(kind):
        candidate = folder / f"{name}.toml"
        if candidate.is_file():
            return candidate.resolve()
    return None


def not_found(kind: str, name: str) -> str:
    """``no scene 'x' (available: a, b); looked in ...``: what was asked for, what there is
    and where it was looked for (the user's folders by path, the bundled ones by name)."""
    _, what, plural = KINDS[kind]
    known = ", ".join(available(kind)) or "none"
    places = [f"{folder}" + ("" if folder.is_dir() else " (no such folder)")
              for folder in search_folders(kind)[:-1]]
    places.append(f"the bundled {plural}")
    where = ", ".join(places)
    if not user_folders():
        where += f" (add folders of your own with ${PATH_ENV})"
    return f"no {what} {name!r} (available: {known}); looked in {where}"
