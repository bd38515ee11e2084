"""Regenerate the ```text outputs of docs/errors.md in place: `python tests/regen_errors_doc.py`.

Every ```text block of docs/errors.md starts with a command line (``$ vmdsl check example.vm``);
the rest of the block is what that command prints now. The command runs in a fresh directory
holding ``example.vm`` (the last ```vm block above it in the same section), ``lib/plane.vm``,
``reach.vm`` and ``rock_chop.vm`` (copies of the bundled mechanisms) and the unusable inputs of
:data:`GENERATED` (binary, not UTF-8, huge, nested too deeply). ``tests/test_docs.py`` fails
when an output in the doc differs from what the tool prints, so a changed message shows up.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
ERRORS_MD = DOCS / "errors.md"
LANGUAGE_MD = DOCS / "language.md"

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Inputs that cannot be shown as text, written into the work directory by name.
GENERATED: dict[str, bytes] = {
    "photo.vm": bytes(range(256)),
    "latin1.vm": "param caf\xe9 = 1 m\n".encode("latin-1"),
    "huge.vm": b"param a = 1 m\n" * 150_000,
    "deep.vm": b"param a = " + b"-" * 5000 + b"1\n",
    "no_time.csv": b"x [m], y [m]\n0.4, 0.1\n0.5, 0.2\n",
    "recorded.csv": b"t [s], x [m]\n0, 0.4\n1, 0.5\n2, 0.45\n",
    "far.vm": b"robot arm = fr3\npoint tip = arm.flange(0, 0, 0.1) m\npoint far = world(0.3, 0.5, 0.9) m\n"
              b"spring pull = linear(1000 N/m) from tip to far\n",
}
COPIED = {"lib/plane.vm": "vmdsl/library/lib/plane.vm", "reach.vm": "mechanisms/reach.vm",
          "rock_chop.vm": "mechanisms/rock_chop.vm"}

FENCE = re.compile(r"^```([A-Za-z0-9_-]*)[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)
SECTION = re.compile(r"^## ([EW]\d{3}) ([a-z0-9-]+)[ \t]*$", re.M)


@dataclass
class Block:
    lang: str
    text: str
    start: int  # offset of the body in the markdown
    end: int
    line: int  # 1-based line of the opening fence

    @property
    def command(self) -> str | None:
        first = self.text.split("\n", 1)[0]
        return first[2:] if self.lang == "text" and first.startswith("$ vmdsl ") else None


def blocks(markdown: str, start: int = 0, end: int | None = None) -> list[Block]:
    end = len(markdown) if end is None else end
    return [Block(m.group(1), m.group(2), m.start(2), m.end(2), markdown.count("\n", 0, m.start()) + 1)
            for m in FENCE.finditer(markdown, start, end)]


@dataclass
class Section:
    code: str
    name: str
    start: int
    end: int
    blocks: list[Block]

    def vm_blocks(self) -> list[Block]:
        return [b for b in self.blocks if b.lang == "vm"]


def sections(markdown: str) -> list[Section]:
    heads = list(SECTION.finditer(markdown))
    out = []
    for i, m in enumerate(heads):
        end = heads[i + 1].start() if i + 1 < len(heads) else len(markdown)
        out.append(Section(m.group(1), m.group(2), m.start(), end, blocks(markdown, m.end(), end)))
    return out


@contextlib.contextmanager
def workspace():
    """A fresh directory with the helper files, made the current directory while it is used."""
    old = Path.cwd()
    with tempfile.TemporaryDirectory(prefix="vmdsl-doc-") as tmp:
        work = Path(tmp)
        for rel, src in COPIED.items():
            (work / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ROOT / src, work / rel)
        for name, data in GENERATED.items():
            (work / name).write_bytes(data)
        os.chdir(work)
        import_path = os.environ.pop("VMDSL_IMPORT_PATH", None)  # the hints show it
        try:
            yield work
        finally:
            os.chdir(old)
            if import_path is not None:
                os.environ["VMDSL_IMPORT_PATH"] = import_path


def run(command: str, work: Path, example: str | None) -> str:
    """What ``vmdsl ...`` prints (stdout then stderr) in ``work``, with ``example.vm`` set."""
    from vmdsl.cli import main

    target = work / "example.vm"
    if example is None:
        target.unlink(missing_ok=True)
    else:
        target.write_text(example, encoding="utf-8")
    argv = shlex.split(command)
    assert argv[0] == "vmdsl", command
    out, err = io.StringIO(), io.StringIO()
    env_color = os.environ.pop("NO_COLOR", None)
    os.environ["NO_COLOR"] = "1"
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv[1:])
            except SystemExit as exc:  # usage errors
                code = exc.code
    finally:
        if env_color is None:
            os.environ.pop("NO_COLOR", None)
        else:
            os.environ["NO_COLOR"] = env_color
    text = out.getvalue() + err.getvalue()
    return text.rstrip("\n") + f"\n(exit status {code})\n"


def expected_outputs(markdown: str) -> list[tuple[Block, str]]:
    """(text block, what its command prints now) for every command block of errors.md."""
    pairs = []
    with workspace() as work:
        for sec in sections(markdown):
            example = None
            for b in sec.blocks:
                if b.lang == "vm":
                    example = b.text
                elif b.command is not None:
                    pairs.append((b, f"$ {b.command}\n" + run(b.command, work, example)))
    return pairs


def regenerate(markdown: str) -> str:
    out, pos = [], 0
    for block, text in expected_outputs(markdown):
        out.append(markdown[pos:block.start])
        out.append(text)
        pos = block.end
    out.append(markdown[pos:])
    return "".join(out)


def main() -> int:
    text = ERRORS_MD.read_text(encoding="utf-8")
    new = regenerate(text)
    if new != text:
        ERRORS_MD.write_text(new, encoding="utf-8")
        print(f"updated {ERRORS_MD.relative_to(ROOT)}")
    else:
        print(f"{ERRORS_MD.relative_to(ROOT)} is up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
