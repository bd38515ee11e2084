"""A compiled program as data: the tables of :mod:`vmdsl.lower`'s :class:`~vmdsl.lower.Program`
as named records (numpy structured arrays with the fields of :data:`vmdsl.table.RECORDS`), and
the ``.vmp`` file that holds them (``docs/program.md``).

A ``.vmp`` file is little-endian:

- a 24-byte header: ``b"VMDSLPRG"``, the format version (u32), the schema hash of
  :mod:`vmdsl.table` (u32), the number of sections (u32), 0 (u32);
- a directory of 32-byte entries: the section's name (16 bytes, NUL-padded), its record size
  (u32), its record count (u32), its offset in the file (u64, a multiple of 8);
- the sections: arrays of C structs (``vmdsl/kernel/vm_table.h``), and ``meta``, UTF-8 JSON
  with the names of everything.

The kernel (``vmdsl/kernel/vm.c``) reads exactly this, whether the Python runtime hands it the
bytes or a host reads the file.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

from .table import FORMAT_VERSION, RECORDS, schema_hash

MAGIC = b"VMDSLPRG"
_HEADER = struct.Struct("<8sIIII")
_ENTRY = struct.Struct("<16sIIQ")


class ProgramFileError(ValueError):
    """A file that is not a program this vmdsl can read; the message says why."""


def dtype(name: str) -> np.dtype:
    """The numpy record type of section ``name`` (the C struct's layout)."""
    fields = [(f, "<" + t, (n,)) if n > 1 else (f, "<" + t) for f, t, n in RECORDS[name]]
    return np.dtype(fields, align=True)


def records(name: str, rows) -> np.ndarray:
    """A record array of section ``name`` from objects (or mappings) with its fields as
    attributes (or keys)."""
    dt = dtype(name)
    get = (lambda row, f: row[f]) if rows and isinstance(rows[0], dict) else getattr
    return np.array([tuple(get(row, f) for f in dt.names) for row in rows], dtype=dt)


@dataclass
class ProgramFile:
    """The contents of a .vmp: layout (a dict of the layout record's fields), tables (section
    name -> record array) and meta (the JSON section)."""

    layout: dict
    tables: dict[str, np.ndarray]
    meta: dict

    def to_bytes(self) -> bytes:
        layout = records("layout", [self.layout])
        sections = [("layout", layout)] + [(name, self.tables[name]) for name in RECORDS if name != "layout"]
        meta = json.dumps(self.meta, sort_keys=True, separators=(",", ":")).encode("utf-8")
        blobs = [(name, arr.dtype.itemsize, len(arr), arr.tobytes()) for name, arr in sections]
        blobs.append(("meta", 1, len(meta), meta))
        offset = _pad(_HEADER.size + _ENTRY.size * len(blobs))
        directory, body = [], []
        for name, size, count, data in blobs:
            directory.append(_ENTRY.pack(name.encode(), size, count, offset))
            body.append(data + b"\0" * (_pad(len(data)) - len(data)))
            offset += _pad(len(data))
        head = _HEADER.pack(MAGIC, FORMAT_VERSION, schema_hash(), len(blobs), 0) + b"".join(directory)
        return head + b"\0" * (_pad(len(head)) - len(head)) + b"".join(body)

    @classmethod
    def from_bytes(cls, data: bytes) -> "ProgramFile":
        if len(data) < _HEADER.size or data[:8] != MAGIC:
            raise ProgramFileError("not a vmdsl program (no VMDSLPRG header)")
        _, version, hashed, count, _ = _HEADER.unpack_from(data)
        if version != FORMAT_VERSION:
            raise ProgramFileError(f"program format version {version}; this vmdsl reads version {FORMAT_VERSION}")
        if hashed != schema_hash():
            raise ProgramFileError(f"program made for another kernel table (schema 0x{hashed:08x}, this vmdsl "
                                   f"0x{schema_hash():08x}): compile it again")
        found = {}
        for k in range(count):
            raw, size, n, offset = _ENTRY.unpack_from(data, _HEADER.size + k * _ENTRY.size)
            name = raw.rstrip(b"\0").decode()
            if offset + size * n > len(data):
                raise ProgramFileError(f"section '{name}' lies outside the file")
            found[name] = (size, n, offset)
        missing = [name for name in list(RECORDS) + ["meta"] if name not in found]
        if missing:
            raise ProgramFileError(f"the program has no section '{missing[0]}'")
        tables = {}
        for name in RECORDS:
            size, n, offset = found[name]
            dt = dtype(name)
            if size != dt.itemsize:
                raise ProgramFileError(f"section '{name}' has {size}-byte records; expected {dt.itemsize}")
            tables[name] = np.frombuffer(data, dtype=dt, count=n, offset=offset).copy()
        size, n, offset = found["meta"]
        meta = json.loads(data[offset:offset + n].decode("utf-8"))
        layout = {f: tables["layout"][0][f].item() for f in dtype("layout").names}
        del tables["layout"]
        return cls(layout, tables, meta)


def _pad(n: int) -> int:
    return (n + 7) // 8 * 8


def read(path) -> ProgramFile:
    """The contents of a .vmp file, or :class:`ProgramFileError`."""
    from pathlib import Path

    return ProgramFile.from_bytes(Path(path).read_bytes())
