"""Room layouts: the shell of a rectangular room, an L-shaped room, a corridor or a large
open-plan room, and furniture made of boxes, with a walkable floor grid for the camera paths.

World frame: metres, z up (gravity along -z), the floor at z = 0, as ScanNet's meshes.
The shell is built from the floor plan (a rectilinear polygon, counter-clockwise): the
floor and ceiling are its rectangles, each wall is one quad per polygon edge, all with
normals pointing into the room, so the faces seen from inside are exactly the walls of
the room (an L-shape is no union of two boxes with inner faces left over).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy import ndimage

from bench.synthetic.textures import TextureBank, add_flat_paints, face_frames, make_texture_bank

KINDS = ("room", "lshape", "corridor", "openplan")
RANDOM_KINDS = {"room": 0.45, "lshape": 0.35, "corridor": 0.2}  # make_room's draw when no kind is given


@dataclass
class FloorPlan:
    """polygon: N x 2 counter-clockwise corners; rects: (x0, y0, x1, y1) tiles of the
    floor sharing whole edges; height: floor-to-ceiling metres."""

    kind: str
    polygon: np.ndarray
    rects: list[tuple[float, float, float, float]]
    height: float


@dataclass
class Piece:
    """One piece of furniture: its boxes (lo, hi in its own frame, z up), a yaw about z
    and its placement (world xy of its frame's origin)."""

    kind: str
    boxes: list[tuple[np.ndarray, np.ndarray]]
    yaw: float
    xy: np.ndarray

    def transform(self) -> np.ndarray:
        T = trimesh.transformations.rotation_matrix(self.yaw, [0, 0, 1])
        T[:2, 3] = self.xy
        return T

    def footprint(self) -> np.ndarray:
        """4 x 2 world xy corners of the piece's bounding rectangle."""
        lo = np.min([b[0] for b in self.boxes], axis=0)
        hi = np.max([b[1] for b in self.boxes], axis=0)
        c = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        T = self.transform()
        return c @ T[:2, :2].T + T[:2, 3]

    @property
    def top(self) -> float:
        return float(max(b[1][2] for b in self.boxes))


@dataclass
class SyntheticRoom:
    """A room ready to render.

    mesh: coarse triangles (shell normals inward, furniture outward); per face:
    face_texture (texture index), face_u / face_v (F x 3 texture axes), face_scale
    (texels per metre), face_offset (F x 2 texels). `grid_origin` (xy of cell (0, 0)'s
    centre), `cell` (m), `floor` / `free` (boolean Ny x Nx masks: inside the plan / away
    from furniture), `walkable` (where cameras may stand, one connected region). `light`: the scene's lighting parameters.
    """

    plan: FloorPlan
    pieces: list[Piece]
    mesh: trimesh.Trimesh
    face_texture: np.ndarray
    face_u: np.ndarray
    face_v: np.ndarray
    face_scale: np.ndarray
    face_offset: np.ndarray
    bank: TextureBank
    grid_origin: np.ndarray
    cell: float
    floor: np.ndarray
    free: np.ndarray
    walkable: np.ndarray
    light: dict = field(default_factory=dict)

    @property
    def textures(self) -> list[np.ndarray]:
        return self.bank.textures

    def clearance(self) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m, Ny x Nx) of each cell to the nearest wall and to the nearest furniture."""
        to_wall = ndimage.distance_transform_edt(self.floor) * self.cell
        to_furniture = ndimage.distance_transform_edt(self.free) * self.cell
        return to_wall, to_furniture

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer (row, col) cells of world xy points (N x 2)."""
        ij = np.rint((np.asarray(xy)[..., ::-1] - self.grid_origin[::-1]) / self.cell).astype(np.int64)
        return ij


def _rectangle(a: float, b: float):
    """An a x b rectangle's polygon and its one floor tile."""
    return [(0, 0), (a, 0), (a, b), (0, b)], [(0, 0, a, b)]


def _l_shape(a: float, b: float, ca: float, cb: float):
    """An a x b rectangle less its corner (ca..a, cb..b): polygon and floor tiles."""
    return [(0, 0), (a, 0), (a, cb), (ca, cb), (ca, b), (0, b)], [(0, 0, ca, cb), (ca, 0, a, cb), (0, cb, ca, b)]


def floor_plan(kind: str, rng: np.random.Generator) -> FloorPlan:
    """A floor plan of the given kind with random dimensions."""
    h = rng.uniform(2.4, 3.0)
    if kind == "room":
        a, b = rng.uniform(3.0, 6.5), rng.uniform(3.0, 6.0)
        poly, rects = _rectangle(a, b)
    elif kind == "corridor":
        length, width = rng.uniform(6.0, 10.0), rng.uniform(1.7, 2.4)
        a, b = (length, width) if rng.random() < 0.5 else (width, length)
        poly, rects = _rectangle(a, b)
    elif kind == "lshape":
        a, b = rng.uniform(5.0, 8.0), rng.uniform(4.5, 7.0)
        ca, cb = a * rng.uniform(0.4, 0.6), b * rng.uniform(0.4, 0.6)  # the cut corner (ca..a, cb..b)
        poly, rects = _l_shape(a, b, ca, cb)
    elif kind == "openplan":
        # a large room (views to 6-7 m): a plain rectangle, an L or a U; a partial dividing
        # wall may stand in it (place_furniture)
        a, b = rng.uniform(7.0, 10.0), rng.uniform(5.0, 8.0)
        shape = rng.choice(["rect", "lshape", "ushape"])
        if shape == "rect":
            poly, rects = _rectangle(a, b)
        elif shape == "lshape":
            ca, cb = a * rng.uniform(0.6, 0.75), b * rng.uniform(0.6, 0.75)  # a smaller cut than lshape's: still open
            poly, rects = _l_shape(a, b, ca, cb)
        else:
            x0, x1, cb = a * rng.uniform(0.3, 0.4), a * rng.uniform(0.6, 0.7), b * rng.uniform(0.5, 0.7)  # notch x0..x1, cb..b
            poly = [(0, 0), (a, 0), (a, b), (x1, b), (x1, cb), (x0, cb), (x0, b), (0, b)]
            rects = [(0, 0, x0, cb), (x0, 0, x1, cb), (x1, 0, a, cb), (0, cb, x0, b), (x1, cb, a, b)]
    else:
        raise ValueError(f"unknown room kind {kind!r}; known: {', '.join(KINDS)}")
    return FloorPlan(kind, np.array(poly, dtype=np.float64), rects, h)


def _quad(p0, p1, p2, p3, normal) -> tuple[np.ndarray, np.ndarray]:
    """Two triangles of a planar quad, wound so that their normal is `normal`."""
    v = np.array([p0, p1, p2, p3], dtype=np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    n = np.cross(v[1] - v[0], v[2] - v[0])
    if n @ normal < 0:
        f = f[:, ::-1]
    return v, f


def shell_parts(plan: FloorPlan) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(surface, vertices, faces) of the floor, ceiling and every wall, normals inward."""
    h = plan.height
    parts = []
    for x0, y0, x1, y1 in plan.rects:
        parts.append(("floor", *_quad((x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0), (0, 0, 1))))
        parts.append(("ceiling", *_quad((x0, y0, h), (x1, y0, h), (x1, y1, h), (x0, y1, h), (0, 0, -1))))
    poly = plan.polygon
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        d = q - p
        inward = np.array([-d[1], d[0], 0.0]) / np.linalg.norm(d)  # left of a CCW edge
        parts.append(("wall", *_quad((*p, 0), (*q, 0), (*q, h), (*p, h), inward)))
    return parts


def inside_plan(plan: FloorPlan, xy: np.ndarray) -> np.ndarray:
    """Whether world xy points (... x 2) lie on the floor of the plan."""
    xy = np.asarray(xy)
    inside = np.zeros(xy.shape[:-1], bool)
    for x0, y0, x1, y1 in plan.rects:
        inside |= (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)
    return inside


# ------------------------------------------------------------------------ furniture


def _piece_boxes(kind: str, rng: np.random.Generator, max_depth: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes of one piece in its own frame: x along the wall, y away from it, z up; the
    piece's back is at y = 0 and its bottom at z = 0."""
    B = lambda lo, hi: (np.array(lo, float), np.array(hi, float))  # noqa: E731
    if kind == "table":
        w, d, h = rng.uniform(0.8, 1.6), min(rng.uniform(0.6, 1.0), max_depth), rng.uniform(0.70, 0.78)
        leg, top = 0.05, 0.04
        boxes = [B((0, 0, h - top), (w, d, h))]
        for x in (0.03, w - 0.03 - leg):
            for y in (0.03, d - 0.03 - leg):
                boxes.append(B((x, y, 0), (x + leg, y + leg, h - top)))
        return boxes
    if kind == "shelf":
        w, d, h = rng.uniform(0.6, 1.2), min(rng.uniform(0.3, 0.45), max_depth), rng.uniform(1.75, 2.1)
        boxes = [B((0, 0, 0), (w, d, h))]
        return boxes
    if kind == "bed":
        w, d, h = rng.uniform(1.9, 2.1), min(rng.uniform(0.9, 1.6), max_depth), rng.uniform(0.45, 0.6)
        return [B((0, 0, 0), (w, d, h)), B((0, 0, h), (0.06, d, h + 0.45))]  # mattress, headboard
    if kind == "cabinet":
        w, d, h = rng.uniform(0.4, 1.0), min(rng.uniform(0.35, 0.6), max_depth), rng.uniform(0.5, 1.0)
        return [B((0, 0, 0), (w, d, h))]
    if kind == "armchair":
        w, d, h = rng.uniform(0.5, 0.8), rng.uniform(0.5, 0.8), rng.uniform(0.4, 0.9)
        return [B((0, 0, 0), (w, d, h))]
    raise ValueError(f"unknown furniture kind {kind!r}")


FURNITURE = {  # kind -> pieces that may stand in it (weights as listed)
    "room": ("table", "shelf", "bed", "cabinet", "armchair"),
    "lshape": ("table", "shelf", "bed", "cabinet", "armchair", "table"),
    "corridor": ("shelf", "cabinet"),
    "openplan": ("table", "shelf", "bed", "cabinet", "armchair", "table", "armchair"),
}
N_PIECES = {"room": (3, 6), "lshape": (4, 8), "corridor": (1, 3), "openplan": (6, 12)}
PARTITION_P = 0.6  # chance that an open-plan room has a partial dividing wall


def _partition(plan: FloorPlan, rng: np.random.Generator) -> Piece:
    """A partial dividing wall, floor to ceiling, standing out from a wall (at 30-70 % of
    its length) across 35-55 % of the room."""
    i = int(rng.integers(len(plan.polygon)))
    p, q = plan.polygon[i], plan.polygon[(i + 1) % len(plan.polygon)]
    d = q - p
    length = np.linalg.norm(d)
    inward = np.array([-d[1], d[0]]) / length
    extent = np.ptp(plan.polygon @ inward)
    thick = rng.uniform(0.1, 0.15)
    box = (np.zeros(3), np.array([thick, rng.uniform(0.35, 0.55) * extent, plan.height]))
    # 1 mm off the wall: its footprint stays inside the plan whatever the rounding
    xy = p + d / length * rng.uniform(0.3, 0.7) * length + inward * 0.001
    return Piece("partition", [box], float(np.arctan2(d[1], d[0])), xy)


def _rasterize(corners: np.ndarray, origin: np.ndarray, cell: float, shape) -> np.ndarray:
    """Cells (Ny x Nx) whose centres lie inside a convex quad (4 x 2 corners, any winding)."""
    ny, nx = shape
    ys, xs = np.mgrid[0:ny, 0:nx]
    px, py = xs * cell + origin[0], ys * cell + origin[1]
    d0, d1 = corners[1] - corners[0], corners[2] - corners[1]
    orientation = np.sign(d0[0] * d1[1] - d0[1] * d1[0])
    inside = np.ones(shape, bool)
    for i in range(4):
        p, q = corners[i], corners[(i + 1) % 4]
        cross = (q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0])
        inside &= cross * orientation >= 0
    return inside


def place_furniture(plan: FloorPlan, rng: np.random.Generator, cell: float, wall_clear: float, furn_clear: float):
    """Furniture placed by rejection: inside the floor, apart from each other, and never
    cutting the walkable floor into pieces. Returns (pieces, grid origin, floor, free,
    walkable)."""
    # the grid overhangs the plan by two cells, so that distances to walls are finite
    lo = plan.polygon.min(0) - 2 * cell
    hi = plan.polygon.max(0) + 2 * cell
    shape = tuple(int(n) for n in np.ceil((hi - lo) / cell)[::-1])
    origin = lo + cell / 2
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
    floor = inside_plan(plan, np.stack([xs * cell + origin[0], ys * cell + origin[1]], -1))
    occupied = np.zeros(shape, bool)

    def walkable(occ):
        w = ndimage.distance_transform_edt(floor) * cell >= wall_clear
        w &= ndimage.distance_transform_edt(~occ) * cell >= furn_clear
        return w

    pieces: list[Piece] = []

    def place(piece: Piece) -> bool:
        """Add piece if it stays on the floor, clear of the others, and keeps the walkable floor whole."""
        nonlocal occupied
        cells = _rasterize(piece.footprint(), origin, cell, shape)
        grown = ndimage.binary_dilation(cells, iterations=2)
        if not inside_plan(plan, piece.footprint()).all() or (cells & ~floor).any() or (grown & occupied).any() or not cells.any():
            return False
        occ = occupied | cells
        w = walkable(occ)
        _, n = ndimage.label(w)
        if n != 1 or w.sum() * cell**2 < 1.5:
            return False  # the camera could no longer walk the whole room
        occupied = occ
        pieces.append(piece)
        return True

    if plan.kind == "openplan" and rng.random() < PARTITION_P:
        for _ in range(8):
            if place(_partition(plan, rng)):
                break
    want = len(pieces) + int(rng.integers(*N_PIECES[plan.kind], endpoint=True))
    options = FURNITURE[plan.kind]
    max_depth = 0.45 if plan.kind == "corridor" else 2.0
    for _ in range(want * 8):
        if len(pieces) == want:
            break
        kind = options[int(rng.integers(len(options)))]
        boxes = _piece_boxes(kind, rng, max_depth)
        if kind in ("table", "armchair") and rng.random() < 0.6:
            # free-standing, turned about the vertical
            yaw = rng.uniform(0, 2 * np.pi) if kind == "armchair" else rng.choice([0, np.pi / 2]) + rng.normal(0, 0.15)
            xy = rng.uniform(plan.polygon.min(0), plan.polygon.max(0))
        else:
            # back against a wall, 2 cm off it
            i = int(rng.integers(len(plan.polygon)))
            p, q = plan.polygon[i], plan.polygon[(i + 1) % len(plan.polygon)]
            d = q - p
            length = np.linalg.norm(d)
            width = max(b[1][0] for b in boxes)
            if width > length - 0.1:
                continue
            yaw = np.arctan2(d[1], d[0])
            t = rng.uniform(0.05, length - width - 0.05)
            inward = np.array([-d[1], d[0]]) / length
            xy = p + d / length * t + inward * 0.02
        place(Piece(kind, boxes, float(yaw), np.asarray(xy, float)))
    return pieces, origin, floor, ~occupied, walkable(occupied)


def _surface_mesh(plan: FloorPlan, pieces: list[Piece]):
    """Concatenated triangles with each face's surface category and part index."""
    verts, faces, surface, part = [], [], [], []
    n = 0
    parts = shell_parts(plan)
    for k, (name, v, f) in enumerate(parts):
        verts.append(v)
        faces.append(f + n)
        n += len(v)
        surface += [name] * len(f)
        part += [k] * len(f)
    k = len(parts)
    for piece in pieces:
        T = piece.transform()
        for lo, hi in piece.boxes:
            box = trimesh.creation.box(bounds=np.stack([lo, hi]))
            box.apply_transform(T)
            verts.append(box.vertices)
            faces.append(box.faces + n)
            n += len(box.vertices)
            surface += ["wall" if piece.kind == "partition" else "furniture"] * len(box.faces)
            part += [k] * len(box.faces)
        k += 1
    return np.concatenate(verts), np.concatenate(faces), np.array(surface), np.array(part)


def make_room(seed: int, kind: str | None = None, cell: float = 0.05, wall_clear: float = 0.6, furn_clear: float = 0.45,
              low_texture: float = 0.0) -> SyntheticRoom:
    """A furnished room of `kind` (random among RANDOM_KINDS when None), deterministic from seed.

    wall_clear / furn_clear: the cameras' minimum distance (m) to walls / furniture.
    low_texture: probability that each material of the room (a texture its surfaces use)
    is replaced by a flat paint of its own (textures.FLAT_NOISE), drawn from a separate
    generator so that the room is otherwise unchanged."""
    rng = np.random.default_rng(seed)
    if kind is None:
        kind = list(RANDOM_KINDS)[int(rng.choice(len(RANDOM_KINDS), p=list(RANDOM_KINDS.values())))]
    plan = floor_plan(kind, rng)
    pieces, origin, floor, free, walkable = place_furniture(plan, rng, cell, wall_clear, furn_clear)
    bank = make_texture_bank(rng)
    v, f, surface, part = _surface_mesh(plan, pieces)
    mesh = trimesh.Trimesh(v, f, process=False)
    normals = mesh.face_normals
    # one texture, scale and offset per side of a part (faces of a side share a normal)
    side = part * 6 + np.argmax(np.abs(normals), axis=1) * 2 + (normals.max(axis=1) > 0.5)
    uniq, inv = np.unique(side, return_inverse=True)
    choices = {"floor": bank.floors, "ceiling": bank.ceilings, "wall": bank.walls, "furniture": bank.furniture}
    surf_of_side = np.empty(len(uniq), object)
    surf_of_side[inv] = surface
    # the two halves of an L-shaped floor or a wall pair keep one material per surface
    per_surface = {s: int(rng.choice(choices[s])) for s in choices}
    tex_side = np.array([per_surface[s] if s in ("floor", "ceiling") else int(rng.choice(choices[s])) for s in surf_of_side])
    wall_tex = per_surface["wall"]
    tex_side = np.where((surf_of_side == "wall") & (rng.random(len(uniq)) < 0.5), wall_tex, tex_side)
    if low_texture > 0:
        flat_rng = np.random.default_rng([seed, 5, 4])  # scene.py lists the scene's generators
        used = np.unique(tex_side)
        flat = used[flat_rng.random(len(used)) < low_texture]
        lut = np.arange(len(bank.textures))
        lut[flat] = add_flat_paints(bank, flat_rng, len(flat))
        tex_side = lut[tex_side]
    face_u, face_v = face_frames(normals)
    light = dict(
        ambient=rng.uniform(0.3, 0.5),
        sun_dir=np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), -1.0]),
        sun=rng.uniform(0.15, 0.35),
        lamp_xy=rng.uniform(plan.polygon.min(0) + 0.5, plan.polygon.max(0) - 0.5),
        lamp=rng.uniform(0.3, 0.6),
        lamp_falloff_m=rng.uniform(2.0, 4.0),
        tint=rng.uniform(0.92, 1.05, 3),
        vignette=rng.uniform(0.1, 0.3),
    )
    light["sun_dir"] /= np.linalg.norm(light["sun_dir"])
    light["lamp_pos"] = np.array([*light["lamp_xy"], plan.height - 0.3])
    return SyntheticRoom(
        plan=plan,
        pieces=pieces,
        mesh=mesh,
        face_texture=tex_side[inv],
        face_u=face_u,
        face_v=face_v,
        face_scale=rng.uniform(150, 400, len(uniq))[inv],
        face_offset=rng.uniform(0, 512, (len(uniq), 2))[inv],
        bank=bank,
        grid_origin=origin,
        cell=cell,
        floor=floor,
        free=free,
        walkable=walkable,
        light=light,
    )
