"""Regenerate the parse goldens: ``python tests/regen_goldens.py`` (then review the diff)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from vmdsl.nodes import dump  # noqa: E402
from vmdsl.parser import parse  # noqa: E402
from vmdsl.source import Source  # noqa: E402

PARSE = HERE / "fixtures" / "parse"


def golden_text(path: Path) -> str:
    return dump(parse(Source(path.name, path.read_text(), path)))


def main() -> None:
    for vm in sorted(PARSE.glob("*.vm")):
        out = vm.with_suffix(".golden")
        out.write_text(golden_text(vm))
        print(f"wrote {out.relative_to(HERE.parent)}")


if __name__ == "__main__":
    main()
