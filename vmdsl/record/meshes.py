"""Robot meshes for a recording: read, simplified, cached.

A mesh file (``.stl``, ``.obj``, ``.dae``: the formats robot descriptions use; no mesh
library is a dependency, so the small readers are here) becomes one :class:`MeshPart` per
colour, simplified by vertex clustering on a
:data:`MESH_CELL` grid (the FR3's visual meshes: ~230k -> ~43k triangles). Reading and
simplifying the FR3's meshes takes about a second, so a robot's parts are kept in one cache
file (:class:`MeshBundle`, under :func:`mesh_cache_dir`) and in memory: later recordings
read one file, or nothing.
"""

from __future__ import annotations

import hashlib
import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from vmdsl.record.columns import pack_rgba

MESH_CELL = 0.004
"""Vertex-clustering grid for robot meshes [m]; 4 mm keeps the FR3 recognisable with ~43k
triangles instead of ~230k."""

MESH_CACHE_VERSION = 2
"""Bumped whenever the cached parts of a file would change."""

NO_COLOUR = (180, 180, 180, 255)
"""The colour of a part whose file names none (STL, OBJ without materials); the URDF's
material then colours it."""


@dataclass
class MeshPart:
    """One single-colour triangle mesh in its link frame.

    positions: (v, 3) float32 [m]; triangles: (f, 3) uint32; normals: (v, 3) float32;
    rgba: colour, 0..255.
    """

    positions: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    rgba: tuple[int, int, int, int]


def mesh_cache_dir() -> Path:
    """Where simplified meshes are cached: ``$VMDSL_CACHE_DIR/meshes``, else
    ``$XDG_CACHE_HOME/vmdsl/meshes`` (default ``~/.cache/vmdsl/meshes``)."""
    base = os.environ.get("VMDSL_CACHE_DIR")
    if base:
        return Path(base) / "meshes"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "vmdsl" / "meshes"


def floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    """The whitespace-separated numbers of an XML attribute or text (``default`` if empty)."""
    if not text:
        return np.array(default, dtype=float)
    return np.array([float(v) for v in text.split()], dtype=float)


def rgba255(rgba: np.ndarray) -> tuple[int, int, int, int]:
    """An RGB(A) colour in [0, 1] as 0..255 integers (alpha 255 if not given)."""
    rgba = np.clip(np.asarray(rgba, dtype=float).ravel(), 0, 1)
    if rgba.size == 3:
        rgba = np.append(rgba, 1.0)
    return tuple(int(round(v * 255)) for v in rgba[:4])


def file_key(path: Path) -> tuple[str, int, int]:
    """(resolved path, size [bytes], mtime [ns]) of a file; size -1 if it cannot be read."""
    try:
        st = path.stat()
    except OSError:
        return str(path), -1, -1
    return str(path.resolve()), st.st_size, st.st_mtime_ns


_MESH_MEMO: dict[tuple, list[MeshPart] | None] = {}


def load_mesh(path: str | os.PathLike, cell: float = MESH_CELL) -> list[MeshPart] | None:
    """The triangles of a mesh file, one part per colour, simplified on a ``cell`` [m] grid
    (0 keeps every triangle); None if the file cannot be read. Kept in memory per file,
    size, mtime and cell."""
    path = Path(path)
    key = (*file_key(path), float(cell), MESH_CACHE_VERSION)
    if key not in _MESH_MEMO:
        _MESH_MEMO[key] = None if key[1] < 0 else _read_parts(path, cell)
    return _MESH_MEMO[key]


def _read_parts(path: Path, cell: float) -> list[MeshPart] | None:
    try:
        raw = read_mesh_file(path)
    except (OSError, ValueError, ET.ParseError, IndexError, KeyError):
        return None
    if raw is None:
        return None
    parts = []
    for pos, tri, rgba in raw:
        if cell > 0:
            pos, tri = simplify_mesh(pos, tri, cell)
        if len(tri):
            parts.append(MeshPart(pos.astype(np.float32), tri.astype(np.uint32),
                                  vertex_normals(pos, tri).astype(np.float32), rgba))
    return parts


def read_mesh_file(path: Path) -> list[tuple[np.ndarray, np.ndarray, tuple]] | None:
    """(positions (v, 3) [m], triangles (f, 3), rgba) per colour of an ``.stl``, ``.obj`` or
    ``.dae`` file, in the file's frame; None for another format. STL and OBJ have one part
    of :data:`NO_COLOUR`."""
    suffix = path.suffix.lower()
    if suffix == ".stl":
        return [(*_read_stl(path), NO_COLOUR)]
    if suffix == ".obj":
        return [(*_read_obj(path), NO_COLOUR)]
    if suffix == ".dae":
        return _read_dae(path)
    return None


def _read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = path.read_bytes()
    if len(data) >= 84:
        n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        if 84 + 50 * n == len(data):
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            v = np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].reshape(-1, 3)
            return _weld(v.astype(np.float64))
    text = data.decode("ascii", errors="replace")
    v = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    return _weld(np.array(v, dtype=float).reshape(-1, 3))


def _weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (3k, 3) -> shared vertices and (k, 3) indices (corners equal to 1e-7 m
    are merged)."""
    if len(corners) == 0:
        return corners.reshape(0, 3), np.zeros((0, 3), dtype=np.int64)
    keys = np.round(corners * 1e7).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 9e18:
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, first, inv = np.unique(flat, return_index=True, return_inverse=True)
        return corners[first], inv.reshape(-1, 3)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    return uniq / 1e7, inv.reshape(-1, 3)


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    with open(path, errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append(line.split()[1:4])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                for k in range(1, len(idx) - 1):
                    faces.append((idx[0], idx[k], idx[k + 1]))
    pos = np.array(verts, dtype=float).reshape(-1, 3)
    tri = np.array(faces, dtype=np.int64).reshape(-1, 3)
    tri = np.where(tri > 0, tri - 1, tri + len(pos))
    return pos, tri


def _read_dae(path: Path) -> list[tuple[np.ndarray, np.ndarray, tuple]]:
    """The triangles of a COLLADA file, grouped by diffuse colour, in metres, z up.

    Reads ``<triangles>``/``<polylist>``/``<polygons>`` of every geometry instanced in the
    visual scene, node ``<matrix>``/``<translate>``/``<rotate>``/``<scale>`` transforms, the
    ``<unit meter>`` and ``<up_axis>`` of the asset, and phong/lambert diffuse colours.
    """
    tree = ET.parse(path)
    root = tree.getroot()
    ns = root.tag[: root.tag.index("}") + 1] if root.tag.startswith("{") else ""

    def q(tag: str) -> str:
        return "/".join(ns + t for t in tag.split("/"))

    unit = root.find(q("asset/unit"))
    meter = float(unit.get("meter", 1.0)) if unit is not None else 1.0
    up = root.find(q("asset/up_axis"))
    up_axis = (up.text or "Z_UP").strip() if up is not None else "Z_UP"

    effects: dict[str, tuple] = {}
    for eff in root.iter(ns + "effect"):
        color = None
        for diffuse in eff.iter(ns + "diffuse"):
            c = diffuse.find(ns + "color")
            if c is not None and c.text:
                color = rgba255(floats(c.text, (0.7, 0.7, 0.7, 1)))
        effects[eff.get("id")] = color or NO_COLOUR
    materials: dict[str, tuple] = {}
    for mat in root.iter(ns + "material"):
        inst = mat.find(ns + "instance_effect")
        if inst is not None:
            materials[mat.get("id")] = effects.get(inst.get("url", "#")[1:], NO_COLOUR)

    geometries: dict[str, list[tuple[np.ndarray, np.ndarray, str]]] = {}
    for geo in root.iter(ns + "geometry"):
        mesh = geo.find(ns + "mesh")
        if mesh is None:
            continue
        sources = {}
        for src in mesh.findall(ns + "source"):
            arr = src.find(ns + "float_array")
            acc = src.find(q("technique_common/accessor"))
            if arr is None or not arr.text:
                continue
            stride = int(acc.get("stride", 3)) if acc is not None else 3
            sources[src.get("id")] = _numbers(arr.text, float).reshape(-1, stride)
        vert_src = {}
        for v in mesh.findall(ns + "vertices"):
            for inp in v.findall(ns + "input"):
                if inp.get("semantic") == "POSITION":
                    vert_src[v.get("id")] = inp.get("source", "#")[1:]
        out = []
        for prim in list(mesh):
            tag = prim.tag[len(ns):]
            if tag not in ("triangles", "polylist", "polygons"):
                continue
            inputs = prim.findall(ns + "input")
            n_off = max(int(i.get("offset", 0)) for i in inputs) + 1
            vin = next((i for i in inputs if i.get("semantic") == "VERTEX"), None)
            if vin is None:
                continue
            pos = sources[vert_src.get(vin.get("source", "#")[1:], vin.get("source", "#")[1:])]
            voff = int(vin.get("offset", 0))
            ps = prim.findall(ns + "p")
            idx_all = [_numbers(p.text, np.int64) for p in ps if p.text]
            if not idx_all:
                continue
            if tag == "triangles":
                idx = np.concatenate(idx_all).reshape(-1, n_off)[:, voff]
                tri = idx.reshape(-1, 3)
            else:
                if tag == "polylist":
                    vc = prim.find(ns + "vcount")
                    counts = np.array(vc.text.split(), dtype=np.int64)
                    polys = np.split(np.concatenate(idx_all).reshape(-1, n_off)[:, voff],
                                     np.cumsum(counts)[:-1])
                else:
                    polys = [a.reshape(-1, n_off)[:, voff] for a in idx_all]
                tri = np.array([(pl[0], pl[k], pl[k + 1]) for pl in polys
                                for k in range(1, len(pl) - 1)], dtype=np.int64).reshape(-1, 3)
            out.append((pos[:, :3], tri, prim.get("material", "")))
        geometries[geo.get("id")] = out

    by_color: dict[tuple, list[tuple[np.ndarray, np.ndarray]]] = {}

    def visit(node, parent: np.ndarray) -> None:
        m = parent @ _node_matrix(node, ns)
        for inst in node.findall(ns + "instance_geometry"):
            binding = {
                im.get("symbol"): im.get("target", "#")[1:]
                for im in inst.iter(ns + "instance_material")
            }
            for pos, tri, symbol in geometries.get(inst.get("url", "#")[1:], []):
                color = materials.get(binding.get(symbol, symbol), NO_COLOUR)
                p = pos @ m[:3, :3].T + m[:3, 3]
                by_color.setdefault(color, []).append((p, tri))
        for child in node.findall(ns + "node"):
            visit(child, m)

    base = np.eye(4) * meter
    base[3, 3] = 1.0
    if up_axis == "Y_UP":
        base = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]]) @ base
    elif up_axis == "X_UP":
        base = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ base
    for scene in root.iter(ns + "visual_scene"):
        for node in scene.findall(ns + "node"):
            visit(node, base)
    result = []
    for color, chunks in by_color.items():
        offsets = np.cumsum([0] + [len(p) for p, _ in chunks[:-1]])
        pos = np.concatenate([p for p, _ in chunks])
        tri = np.concatenate([t + o for (_, t), o in zip(chunks, offsets)])
        result.append((pos, tri, color))
    return result


def _numbers(text: str, dtype) -> np.ndarray:
    """Whitespace-separated numbers of an XML text node."""
    return np.fromstring(text, dtype=dtype, sep=" ")


def _node_matrix(node, ns: str) -> np.ndarray:
    m = np.eye(4)
    for el in node:
        tag = el.tag[len(ns):]
        vals = floats(el.text, ())
        if tag == "matrix" and vals.size == 16:
            m = m @ vals.reshape(4, 4)
        elif tag == "translate" and vals.size == 3:
            t = np.eye(4)
            t[:3, 3] = vals
            m = m @ t
        elif tag == "scale" and vals.size == 3:
            m = m @ np.diag([*vals, 1.0])
        elif tag == "rotate" and vals.size == 4:
            axis = vals[:3] / (np.linalg.norm(vals[:3]) or 1.0)
            a = np.radians(vals[3])
            k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            r = np.eye(4)
            r[:3, :3] = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)
            m = m @ r
    return m


def simplify_mesh(pos: np.ndarray, tri: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices in each ``cell`` [m] grid cube into their mean,
    drop triangles that collapse and duplicates. Keeps the silhouette to about one cell."""
    pos = np.asarray(pos, dtype=float)
    tri = np.asarray(tri, dtype=np.int64)
    if len(tri) == 0:
        return pos[:0], tri
    keys = np.floor(pos / cell).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int per cell
    _, cluster, counts = np.unique(flat, return_inverse=True, return_counts=True)
    cluster = cluster.ravel()
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, cluster, pos)
    new_pos = sums / counts[:, None]
    t = cluster[tri]
    ok = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    t = t[ok]
    st = np.sort(t, axis=1)
    m = int(len(counts))
    if float(m) ** 3 < 9e18:
        _, first = np.unique((st[:, 0] * m + st[:, 1]) * m + st[:, 2], return_index=True)
    else:
        _, first = np.unique(st, axis=0, return_index=True)
    t = t[np.sort(first)]
    used, inv = np.unique(t.ravel(), return_inverse=True)
    return new_pos[used], inv.reshape(-1, 3)


def vertex_normals(pos: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit length; zero for unused vertices)."""
    pos = np.asarray(pos, dtype=float)
    a, b, c = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    u, v = b - a, c - a
    fn = np.column_stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                          u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                          u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]])
    n = np.zeros_like(pos)
    for k in range(3):
        np.add.at(n, tri[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


class MeshBundle:
    """All mesh files of one robot in one cache file (one read instead of one per mesh):
    ``robot-<digest>.npz`` keyed by every file's path, size and mtime, the cell size and
    :data:`MESH_CACHE_VERSION`; a missing or stale bundle is rebuilt through
    :func:`load_mesh` and written by :meth:`save`."""

    def __init__(self, files: Sequence[Path], cell: float = MESH_CELL) -> None:
        self.cell = cell
        key = repr(([file_key(Path(f)) for f in files], float(cell), MESH_CACHE_VERSION))
        self.path = mesh_cache_dir() / f"robot-{hashlib.sha1(key.encode()).hexdigest()[:20]}.npz"
        self.parts: dict[str, list[MeshPart] | None] = {}
        self.loaded = self._load()

    def get(self, file: Path) -> list[MeshPart] | None:
        """The parts of ``file`` (None: it cannot be read)."""
        name = str(Path(file))
        if name not in self.parts:
            self.parts[name] = load_mesh(file, self.cell)
        return self.parts[name]

    def _load(self) -> bool:
        if not self.path.is_file():
            return False
        try:
            with np.load(self.path) as z:
                table = z["table"]  # per part: file index, vertices, triangles, rgba
                pos, tri, nrm = z["pos"], z["tri"], z["nrm"]
                names = json.loads(bytes(z["names"]).decode())
        except (OSError, ValueError, KeyError):
            return False
        for name in names:
            self.parts[name] = []
        v0 = t0 = 0
        for fi, nv, nt, rgba in table:
            rgba = int(rgba)
            color = ((rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255, rgba & 255)
            self.parts[names[fi]].append(MeshPart(pos[v0: v0 + nv], tri[t0: t0 + nt],
                                                  nrm[v0: v0 + nv], color))
            v0, t0 = v0 + nv, t0 + nt
        return True

    def save(self) -> None:
        """Write the bundle atomically (a read-only cache only costs time); not when it was
        read from disk or a file is missing (looked for again next time)."""
        if self.loaded or not self.parts or any(v is None for v in self.parts.values()):
            return
        names = list(self.parts)
        rows, pos, tri, nrm = [], [], [], []
        for fi, name in enumerate(names):
            for part in self.parts[name]:
                rows.append((fi, len(part.positions), len(part.triangles),
                             int(pack_rgba(np.array([part.rgba]))[0])))
                pos.append(part.positions)
                tri.append(part.triangles)
                nrm.append(part.normals)
        arrays = {
            "table": np.array(rows, dtype=np.int64).reshape(-1, 4),
            "pos": np.concatenate(pos) if pos else np.zeros((0, 3), np.float32),
            "tri": np.concatenate(tri) if tri else np.zeros((0, 3), np.uint32),
            "nrm": np.concatenate(nrm) if nrm else np.zeros((0, 3), np.float32),
            "names": np.frombuffer(json.dumps(names).encode(), dtype=np.uint8),
        }
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, **arrays)
            os.replace(tmp, self.path)
        except OSError:
            pass
