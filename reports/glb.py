"""A compact glTF 2.0 binary (.glb) of one coloured mesh or point cloud, for the report's
3D view (reports.viewer).

Compact where the browser needs no more: positions are 16-bit integers over the shape's
bounding box (KHR_mesh_quantization; the node's scale and translation give metres back),
indices 16-bit where the vertices allow, no normals (the viewer shades each triangle from
its screen-space derivatives), and per-vertex values are one byte each in attributes of
their own (`_ERROR_0`, `_ERROR_1`, ...: the error colour map's index, so one GT geometry
carries the completeness colours of every method). Each vertex attribute keeps the 4-byte
element alignment the format asks for; the padding costs nothing once the file is gzipped,
as the report stores it. `spatial_order` puts triangles and vertices in the order of their
place in the room first, which gzip rewards (a fifth off a decimated room mesh).
"""
from __future__ import annotations

import json
import struct

import numpy as np

GLB_MAGIC, GLB_VERSION = 0x46546C67, 2  # "glTF"
JSON_CHUNK, BIN_CHUNK = 0x4E4F534A, 0x004E4942  # "JSON", "BIN\0"
UNSIGNED_BYTE, UNSIGNED_SHORT, UNSIGNED_INT = 5121, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
POINTS_MODE, TRIANGLES_MODE = 0, 4
QUANT_LEVELS = 65535  # uint16 positions: a 10 m room in steps of 0.15 mm
QUANTIZATION = "KHR_mesh_quantization"


def _pad4(data: bytes, fill: bytes = b"\0") -> bytes:
    return data + fill * (-len(data) % 4)


def quantize_positions(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N x 3 uint16, lo (3,), extent (3,)): positions (metres) as integers over their box;
    position = lo + extent * q / QUANT_LEVELS. A flat axis gets a 1 mm extent."""
    p = np.asarray(positions, np.float64)
    lo = p.min(axis=0) if len(p) else np.zeros(3)
    extent = np.maximum((p.max(axis=0) if len(p) else np.zeros(3)) - lo, 1e-3)
    q = np.clip(np.round((p - lo) / extent * QUANT_LEVELS), 0, QUANT_LEVELS).astype(np.uint16)
    return q, lo, extent


MORTON_BITS = 10  # per axis: 1024 cells along each side of the box


def _morton(cells: np.ndarray) -> np.ndarray:
    """N uint64 Morton codes of N x 3 integer cells below 2**MORTON_BITS (bits interleaved)."""
    code = np.zeros(len(cells), np.uint64)
    for bit in range(MORTON_BITS):
        for axis in range(3):
            code |= ((cells[:, axis].astype(np.uint64) >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return code


def spatial_order(positions: np.ndarray, faces: np.ndarray | None,
                  values: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray | None, dict]:
    """The same shape with its triangles in Morton order of their centres and its vertices
    in order of first use (a point cloud: its points in Morton order): neighbours in the
    room become neighbours in the file. Returns (positions, faces, values) renumbered."""
    p = np.asarray(positions, np.float64)
    values = values or {}
    if faces is None or not len(faces):
        span = np.maximum(np.ptp(p, axis=0), 1e-9) if len(p) else np.ones(3)
        order = np.argsort(_morton(((p - p.min(axis=0)) / span * (2 ** MORTON_BITS - 1)).astype(np.int64)),
                           kind="stable")
        return p[order], faces, {k: np.asarray(v)[order] for k, v in values.items()}
    faces = np.asarray(faces, np.int64)
    centres = p[faces].mean(axis=1)
    span = np.maximum(np.ptp(centres, axis=0), 1e-9)
    cells = ((centres - centres.min(axis=0)) / span * (2 ** MORTON_BITS - 1)).astype(np.int64)
    faces = faces[np.argsort(_morton(cells), kind="stable")]
    flat = faces.ravel()
    _, first = np.unique(flat, return_index=True)
    used = flat[np.sort(first)]  # vertices by first use; unused ones dropped
    new_index = np.full(len(p), -1, np.int64)
    new_index[used] = np.arange(len(used))
    return p[used], new_index[faces], {k: np.asarray(v)[used] for k, v in values.items()}


def glb_bytes(positions: np.ndarray, faces: np.ndarray | None = None,
              values: dict[str, np.ndarray] | None = None) -> bytes:
    """The .glb of a mesh (faces M x 3) or, with faces None, a point cloud. positions: N x 3
    metres; values: attribute name (`_ERROR_0`, must start with '_') -> N uint8, one byte a
    vertex (read by the viewer as `_error_0`, GLTFLoader lowercases custom names)."""
    positions = np.asarray(positions)
    if positions.ndim != 2 or positions.shape[1] != 3 or not len(positions):
        raise ValueError(f"glb_bytes: positions must be N x 3 with N > 0, got shape {positions.shape}")
    n = len(positions)
    q, lo, extent = quantize_positions(positions)
    views, accessors, blobs = [], [], []

    def add_view(data: bytes, target: int, stride: int | None = None) -> int:
        offset = sum(len(b) for b in blobs)
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data), "target": target}
        if stride:
            view["byteStride"] = stride
        views.append(view)
        blobs.append(_pad4(data))
        return len(views) - 1

    padded = np.zeros((n, 4), np.uint16)  # 8-byte elements: 4-byte aligned
    padded[:, :3] = q
    accessors.append({"bufferView": add_view(padded.tobytes(), ARRAY_BUFFER, 8), "componentType": UNSIGNED_SHORT,
                      "normalized": True, "count": n, "type": "VEC3",
                      "min": q.min(axis=0).tolist(), "max": q.max(axis=0).tolist()})
    attributes = {"POSITION": 0}
    for name, v in (values or {}).items():
        v = np.asarray(v)
        if not name.startswith("_") or v.shape != (n,) or v.dtype != np.uint8:
            raise ValueError(f"glb_bytes: value {name!r} must be named '_...' and hold {n} uint8, got "
                             f"{v.dtype} {v.shape}")
        wide = np.zeros((n, 4), np.uint8)
        wide[:, 0] = v
        accessors.append({"bufferView": add_view(wide.tobytes(), ARRAY_BUFFER, 4), "componentType": UNSIGNED_BYTE,
                          "normalized": True, "count": n, "type": "SCALAR"})
        attributes[name] = len(accessors) - 1
    primitive = {"attributes": attributes, "mode": POINTS_MODE}
    if faces is not None:
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or (len(faces) and (faces.min() < 0 or faces.max() >= n)):
            raise ValueError(f"glb_bytes: faces must be M x 3 indices below {n}, got shape {faces.shape}")
        small = n <= np.iinfo(np.uint16).max
        index = faces.astype(np.uint16 if small else np.uint32).ravel()
        accessors.append({"bufferView": add_view(index.tobytes(), ELEMENT_ARRAY_BUFFER),
                          "componentType": UNSIGNED_SHORT if small else UNSIGNED_INT, "count": int(index.size),
                          "type": "SCALAR"})
        primitive.update(indices=len(accessors) - 1, mode=TRIANGLES_MODE)
    body = b"".join(blobs)
    doc = {"asset": {"version": "2.0", "generator": "reconbench reports.glb"},
           "extensionsUsed": [QUANTIZATION], "extensionsRequired": [QUANTIZATION],
           "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0, "translation": lo.tolist(), "scale": extent.tolist()}],
           "meshes": [{"primitives": [primitive]}], "buffers": [{"byteLength": len(body)}],
           "bufferViews": views, "accessors": accessors}
    text = _pad4(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    total = 12 + 8 + len(text) + 8 + len(body)
    return (struct.pack("<III", GLB_MAGIC, GLB_VERSION, total) + struct.pack("<II", len(text), JSON_CHUNK) + text
            + struct.pack("<II", len(body), BIN_CHUNK) + body)
