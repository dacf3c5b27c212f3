"""Visual hull: carve the voxels whose centres every camera sees inside its silhouette.

The pipeline (ALGORITHM.md section 1):

1. Silhouettes become summed-area tables of their foreground bounding boxes.
2. Capture volume: the points whose projections fall inside every silhouette's 2-D box.
   Without distortion this is the intersection of pyramids (4 planes per camera), a
   convex polytope whose bounding box is found exactly by enumerating its vertices.  With
   distortion each 2-D box is first mapped to normalised camera coordinates (its border is
   undistorted, then the box is widened by 2 %), which can only enlarge the volume.  (Only
   the principal branch of the distortion model counts: points far outside the field of
   view that strong barrel distortion folds back into the image are not in the volume.)
3. Subject box: a conservative coarse carve of the capture volume, done as one
   branch-and-bound per face of the box (octree cells, summed-area tables, interval bounds
   on the distortion), gives the bounding box of the hull itself.  Stray foreground
   pixels that inflate the 2-D boxes therefore do not inflate the grid.
4. Grid: ``resolution`` voxels along the box's longest side, cubic voxels, plus a
   ``MARGIN``-voxel empty margin on every side.
5. Fine carve: coarse-to-fine octree over blocks of the grid (blocks in parallel for
   large grids); a cell is decided at once when provably all in or all out for a camera
   (summed-area table over a conservative bound of its image), cameras that see a cell
   all in are skipped for its children, and cells of a few voxels test each centre.
6. Clean-up: keep the largest 26-connected component, fill enclosed (6-connected)
   cavities.

Semantics (identical in ``tests/naive.py``): voxel ``(iz, iy, ix)`` with centre
``origin + voxel_size * (ix, iy, iz)`` is occupied when, for every camera, the centre
projects (``Camera.project``, the full OpenCV model) to ``(u, v)`` with pixel
``(floor(u + 0.5), floor(v + 0.5))`` inside the image and set in the silhouette.  A centre
outside a camera's image, or at or behind the camera, counts as outside.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numba
import numpy as np
from hullskel.worker.hull import _carve_kernels as _k
from hullskel.worker.hull.camera import Rig, camera_arrays

MARGIN = 2  # empty voxels around the subject box on every side
BLOCK = 16  # voxels a side of the octree roots (the unit of parallel work)
LEAF = 2  # cells at most this many voxels a side test every centre (measured best)
MAX_RESOLUTION = 1024
# Grids smaller than this carve on one thread: below it (128 is ~0.5 M voxels) the work is
# a few ms, and on a busy 2-core machine a parallel region's start and barrier cost more.
PARALLEL_MIN_VOXELS = 2_000_000
_MAX_POLY_CAMERAS = 12  # the capture box from a subset of cameras is still a valid bound
# The policy ALGORITHM.md asks results to state, in words a warning can quote.
OUT_OF_VIEW_POLICY = "a voxel whose centre falls outside any camera's image is carved away"


class CarveError(ValueError):
    """The silhouettes cannot be carved: missing, malformed, or no common volume.

    ``camera`` names the camera at fault, or is None when the rig as a whole is.
    """

    def __init__(self, msg: str, camera: str | None = None):
        self.camera = camera
        super().__init__(msg)


@dataclass
class Hull:
    """A carved, cleaned visual hull on a regular grid.

    Attributes
    ----------
    occupancy : (nz, ny, nx) bool
        Occupied voxels, indexed ``[z, y, x]``.
    origin : (3,) float64
        World ``(x, y, z)`` of the centre of voxel ``[0, 0, 0]``, rig units.
    voxel_size : float
        Edge of a (cubic) voxel, rig units.
    removed_voxels : int
        Voxels carved but dropped by the clean-up (components other than the largest).
    filled_voxels : int
        Empty voxels of enclosed cavities that the clean-up filled.
    """

    occupancy: np.ndarray
    origin: np.ndarray
    voxel_size: float
    removed_voxels: int
    filled_voxels: int = 0

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.occupancy.shape)

    def centers(self) -> np.ndarray:
        """(M, 3) float64 world ``(x, y, z)`` of the occupied voxel centres, rig units."""
        idx = np.argwhere(self.occupancy)[:, ::-1].astype(np.float64)  # (ix, iy, iz)
        return self.origin + self.voxel_size * idx


@dataclass
class _Tables:
    """Silhouettes packed for the kernels (see ``hullskel.worker.hull._carve_kernels``)."""

    sat: np.ndarray  # flat int32 summed-area tables
    meta: np.ndarray  # (C, 6) int64 [offset, x0, y0, cw, ch, bit_offset]
    bboxes: np.ndarray  # (C, 4) int64 [x0, x1, y0, y1] inclusive foreground box
    arrays: tuple  # camera_arrays(rig)
    model: np.ndarray  # (C,) int64: 0 no distortion, 1 k1 k2 p1 p2 k3, 2 rational too
    bits: np.ndarray  # flat uint8 foreground crops

    @property
    def has_dist(self) -> np.ndarray:
        return self.model > 0


def _check_silhouettes(rig: Rig, silhouettes: Mapping[str, np.ndarray]) -> list[np.ndarray]:
    """The silhouettes in rig order, as C-contiguous (h, w) bool; CarveError naming the camera."""
    if not isinstance(silhouettes, Mapping):
        raise CarveError("silhouettes must be a mapping camera name -> (h, w) bool array")
    unknown = sorted(set(silhouettes) - set(rig.names))
    if unknown:
        raise CarveError(f"silhouette for unknown camera {unknown[0]!r}", unknown[0])
    out = []
    for cam in rig.cameras:
        if cam.name not in silhouettes:
            raise CarveError(f"camera {cam.name!r}: silhouette missing", cam.name)
        s = np.asarray(silhouettes[cam.name])
        if s.shape != (cam.height, cam.width):
            raise CarveError(
                f"camera {cam.name!r}: silhouette has shape {list(s.shape)}, "
                f"expected [{cam.height}, {cam.width}] (height, width)",
                cam.name,
            )
        if s.dtype != np.bool_:
            if not (np.issubdtype(s.dtype, np.integer) or np.issubdtype(s.dtype, np.floating)):
                raise CarveError(f"camera {cam.name!r}: silhouette must be bool", cam.name)
            s = s != 0
        out.append(np.ascontiguousarray(s))
    return out


def _fg_bbox(s: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, x1, y0, y1) inclusive foreground box of a (h, w) bool image; -1s when empty."""
    w = s.shape[1]
    # rows by 8-byte words when they fit: several times faster than a bool scan
    rows = s.view(np.uint64).any(axis=1) if w % 8 == 0 else s.any(axis=1)
    ys = np.flatnonzero(rows)
    if ys.size == 0:
        return -1, -1, -1, -1
    xs = np.flatnonzero(s[ys[0] : ys[-1] + 1].any(axis=0))
    return int(xs[0]), int(xs[-1]), int(ys[0]), int(ys[-1])


HOLE_FRACTION = 0.0013  # of the image area: 400 px at 640x480 (~ a 7 cm hole at 3.5 m)


def fill_silhouette_holes(mask: np.ndarray, max_area: int | None = None) -> np.ndarray:
    """Fill background holes of at most ``max_area`` pixels enclosed by the foreground.

    A visual hull is an intersection, so a hole in one view is a tunnel through the hull:
    segmentation drop-outs inside the body are the costliest silhouette noise.  Large
    enclosed background (between the legs when a shadow closes the gap, between arm and
    torso) is kept: it is real.  This is a pre-step of the pipeline; :func:`carve_hull`
    itself carves exactly the silhouettes it is given.

    Parameters
    ----------
    mask : (h, w) bool
    max_area : int, optional
        Pixels; default ``HOLE_FRACTION`` of the image area.  0 returns the mask unchanged.

    Returns
    -------
    (h, w) bool, a new array.
    """
    mask = np.asarray(mask, dtype=bool)
    if max_area is None:
        max_area = int(HOLE_FRACTION * mask.size)
    out = mask.copy()
    if max_area <= 0:
        return out
    # Only background inside the foreground's box can be enclosed: every pixel outside
    # it reaches the image border through background, so flooding the box from a
    # 1-pixel frame around it is flooding the image from its border (4x-6x fewer pixels
    # for a person in a 640x480 view).
    fx0, fx1, fy0, fy1 = _fg_bbox(np.ascontiguousarray(mask))
    if fx0 < 0:
        return out
    crop = mask[fy0 : fy1 + 1, fx0 : fx1 + 1]
    bg = np.ones((crop.shape[0] + 2, crop.shape[1] + 2), np.uint8)
    bg[1:-1, 1:-1] = ~crop
    cv2.floodFill(bg, None, (0, 0), 0, flags=4)
    enclosed = np.ascontiguousarray(bg[1:-1, 1:-1])
    x0, x1, y0, y1 = _fg_bbox(enclosed.view(bool))
    if x0 < 0:
        return out
    # size each enclosed piece, in its box only (labelling the whole image costs ~2 ms)
    box = enclosed[y0 : y1 + 1, x0 : x1 + 1]
    _, labels, stats, _ = cv2.connectedComponentsWithStats(box, connectivity=4)
    fill = stats[:, cv2.CC_STAT_AREA] <= max_area
    fill[0] = False  # label 0: not enclosed background
    out[fy0 + y0 : fy0 + y1 + 1, fx0 + x0 : fx0 + x1 + 1] |= fill[labels]
    return out


def _tables(rig: Rig, sils: list[np.ndarray]) -> _Tables:
    C = len(sils)
    bboxes = np.empty((C, 4), np.int64)
    for c, s in enumerate(sils):
        x0, x1, y0, y1 = _fg_bbox(s)
        if x0 < 0:
            name = rig.cameras[c].name
            raise CarveError(
                f"silhouettes do not intersect: camera {name!r} has an empty silhouette", name
            )
        bboxes[c] = (x0, x1, y0, y1)
    cw = bboxes[:, 1] - bboxes[:, 0] + 1
    ch = bboxes[:, 3] - bboxes[:, 2] + 1
    sizes = (cw + 1) * (ch + 1)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    sat = np.empty(int(sizes.sum()), np.int32)
    npix = cw * ch
    boffsets = np.concatenate([[0], np.cumsum(npix)[:-1]])
    bits = np.empty(int(npix.sum()), np.uint8)
    for c, s in enumerate(sils):
        _k._sat_into(
            s, bboxes[c, 0], bboxes[c, 2], cw[c], ch[c], sat[offsets[c] :], bits[boffsets[c] :]
        )
    meta = np.stack([offsets, bboxes[:, 0], bboxes[:, 2], cw, ch, boffsets], axis=1).astype(
        np.int64
    )
    arrays = camera_arrays(rig)
    model = np.array(
        [
            2 if np.any(c.dist[5:] != 0.0) else 1 if np.any(c.dist != 0.0) else 0
            for c in rig.cameras
        ],
        dtype=np.int64,
    )
    return _Tables(sat, meta, bboxes, arrays, model, bits)


# --------------------------------------------------------------------------- boxes


def _normalised_box(cam, box: np.ndarray) -> np.ndarray:
    """[x0, x1, y0, y1] in normalised (undistorted) coordinates enclosing a pixel box's preimage."""
    u0, u1, v0, v1 = box
    n = 16
    s = np.linspace(0.0, 1.0, n)
    us = np.concatenate([u0 + (u1 - u0) * s, np.full(n, u1), u1 - (u1 - u0) * s, np.full(n, u0)])
    vs = np.concatenate([np.full(n, v0), v0 + (v1 - v0) * s, np.full(n, v1), v1 - (v1 - v0) * s])
    K = cam.K
    yd = (vs - K[1, 2]) / K[1, 1]
    xd = (us - K[0, 2] - K[0, 1] * yd) / K[0, 0]  # skew handled here: cv2 ignores K[0, 1]
    pts = np.stack([xd, yd], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    und = cv2.undistortPoints(pts, np.eye(3), cam.dist, None, None, None, crit).reshape(-1, 2)
    x0, y0 = und.min(axis=0)
    x1, y1 = und.max(axis=0)
    # the border curves between samples (and the iteration stops early): widen by 2 %
    ex, ey = 0.02 * (x1 - x0) + 1e-9, 0.02 * (y1 - y0) + 1e-9
    return np.array([x0 - ex, x1 + ex, y0 - ey, y1 + ey])


def capture_box(
    rig: Rig, tables: _Tables, max_cameras: int = _MAX_POLY_CAMERAS
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) world box bounding the points that project inside every 2-D silhouette box.

    Raises CarveError when that set is empty or unbounded (e.g. one camera, or parallel
    viewing directions).
    """
    C = len(rig.cameras)
    idx = np.arange(C)
    if C > max_cameras:  # vertex enumeration is O(m^4): a spread-out subset suffices
        idx = np.unique(np.linspace(0, C - 1, max_cameras).round().astype(int))
    centres = np.stack([c.center for c in rig.cameras])
    mid = centres.mean(axis=0)
    spread = float(np.abs(centres - mid).max())
    scale = max(spread, float(np.abs(centres).max()), 1.0)
    half = 1e3 * scale
    rows, fronts = [], []
    for c in idx:
        cam = rig.cameras[c]
        x0, x1, y0, y1 = tables.bboxes[c]
        # pixel index i covers u in [i - 0.5, i + 0.5); one pixel more for safety
        box = np.array([x0 - 1.5, x1 + 1.5, y0 - 1.5, y1 + 1.5], dtype=np.float64)
        if tables.has_dist[c]:
            A = np.eye(3)
            box = _normalised_box(cam, box)
        else:
            A = cam.K
        u0, u1, v0, v1 = box
        for a in (A[0] - u0 * A[2], u1 * A[2] - A[0], A[1] - v0 * A[2], v1 * A[2] - A[1]):
            rows.append(np.append(cam.R.T @ a, a @ cam.t))
        fronts.append(np.append(cam.R[2], cam.t[2]))
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            rows.append(np.append(n, half - sign * mid[axis]))
    planes = np.array(rows)
    planes /= np.linalg.norm(planes[:, :3], axis=1, keepdims=True)
    fronts = np.array(fronts)
    fronts /= np.linalg.norm(fronts[:, :3], axis=1, keepdims=True)
    b = _k.polytope_bounds(planes, fronts, 1e-9 * half)
    if np.isnan(b[0]):
        raise CarveError("silhouettes do not intersect: their 2-D boxes share no 3-D point")
    lo, hi = b[0::2], b[1::2]
    if np.any(lo <= mid - 0.99 * half) or np.any(hi >= mid + 0.99 * half):
        if len(idx) < C:  # the subset may be degenerate: all cameras then
            return capture_box(rig, tables, max_cameras=C)
        raise CarveError(
            "the viewing cones of the silhouettes do not close a bounded volume "
            "(too few cameras, or viewing directions too close to parallel)"
        )
    return lo, hi


def subject_box(rig: Rig, tables: _Tables, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) world box enclosing every point of the visual hull (conservative, near tight)."""
    lo, hi = capture_box(rig, tables)
    # leaf cells about one voxel: the bound is then within a voxel of tight (MARGIN covers it)
    depth = int(math.ceil(math.log2(resolution)))
    for _ in range(3):
        b = _k.hull_bounds(*tables.arrays, tables.sat, tables.meta, tables.model, lo, hi, depth)
        if np.isnan(b).any():
            raise CarveError("silhouettes do not intersect: no point is inside every silhouette")
        nlo, nhi = b[0::2], b[1::2]
        shrunk = (nhi - nlo).max() < 0.7 * (hi - lo).max()
        lo, hi = nlo, nhi
        if not shrunk:  # cells were already small against the result: bound is tight
            break
    return lo, hi


@dataclass(frozen=True)
class Grid:
    """A regular voxel grid: centre of voxel (iz, iy, ix) = origin + voxel_size * (ix, iy, iz)."""

    origin: np.ndarray  # (3,) world xyz, rig units
    voxel_size: float  # rig units
    shape: tuple[int, int, int]  # (nz, ny, nx)


def grid_for_box(lo: np.ndarray, hi: np.ndarray, resolution: int, margin: int = MARGIN) -> Grid:
    """``resolution`` cubic voxels along the box's longest side, ``margin`` more each side."""
    ext = np.asarray(hi, np.float64) - np.asarray(lo, np.float64)
    vs = float(ext.max()) / resolution
    if not vs > 0.0:
        raise CarveError("the subject's bounding box is degenerate")
    n = np.maximum(np.ceil(ext / vs - 1e-9), 1).astype(np.int64) + 2 * margin
    origin = 0.5 * (np.asarray(lo) + np.asarray(hi)) - 0.5 * (n - 1) * vs  # box centred
    return Grid(origin, vs, (int(n[2]), int(n[1]), int(n[0])))


def hull_grid(rig: Rig, silhouettes: Mapping[str, np.ndarray], resolution: int = 128) -> Grid:
    """The grid :func:`carve_hull` carves for these silhouettes (validates them too)."""
    _check_resolution(resolution)
    tables = _tables(rig, _check_silhouettes(rig, silhouettes))
    return grid_for_box(*subject_box(rig, tables, resolution), resolution)


def _check_resolution(resolution: int) -> None:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise CarveError(f"resolution must be an integer, got {resolution!r}")
    if not 4 <= resolution <= MAX_RESOLUTION:
        raise CarveError(f"resolution must be in 4..{MAX_RESOLUTION}, got {resolution}")


# --------------------------------------------------------------------------- carving


def carve_grid(rig: Rig, silhouettes: Mapping[str, np.ndarray], grid: Grid) -> np.ndarray:
    """(nz, ny, nx) bool: raw carve of ``grid`` (no clean-up), semantics of the module doc."""
    tables = _tables(rig, _check_silhouettes(rig, silhouettes))
    return _carve(tables, grid)


def _carve(tables: _Tables, grid: Grid) -> np.ndarray:
    nz, ny, nx = grid.shape
    args = (
        *tables.arrays,
        tables.sat,
        tables.meta,
        tables.model,
        np.asarray(grid.origin, np.float64),
        float(grid.voxel_size),
        nz,
        ny,
        nx,
        BLOCK,
        LEAF,
        tables.bits,
    )
    T = numba.get_num_threads()
    if T == 1 or nz * ny * nx < PARALLEL_MIN_VOXELS:
        return _k.carve_octree_serial(*args)
    gz, gy, gx = (-(-n // BLOCK) for n in grid.shape)
    # prange gives each thread one contiguous run of its range: deal rows of blocks (all
    # x at one (z, y)) round-robin so each thread gets empty and boundary blocks alike,
    # and no two threads write the same cache lines of the occupancy
    rows = np.arange(gz * gy)
    order = np.concatenate(
        [(rows[rows % T == r][:, None] * gx + np.arange(gx)).ravel() for r in range(T)]
    ).astype(np.int64)
    return _k.carve_octree(*args, order)


def clean_hull(occupancy: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Keep the largest 26-connected component and fill its enclosed cavities.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool

    Returns
    -------
    cleaned : (nz, ny, nx) bool
    removed : int
        Occupied voxels outside the largest component (phantoms, noise).
    filled : int
        Empty voxels not 6-connected to the grid's border (cavities), now occupied.
    """
    occ = np.ascontiguousarray(occupancy, dtype=bool)
    out, removed, filled = _k.clean_runs(occ)
    return out, int(removed), int(filled)


def carve_hull(rig: Rig, silhouettes: Mapping[str, np.ndarray], resolution: int = 128) -> Hull:
    """Visual hull of the silhouettes: carve, keep the largest component, fill cavities.

    Parameters
    ----------
    rig : Rig
        Calibrated cameras (``hullskel.worker.hull.camera.parse_rig``).
    silhouettes : dict[str, (h, w) bool]
        One silhouette per camera of the rig, keyed by camera name, ``True`` = foreground;
        ``h, w`` = the camera's height and width.  Non-bool numbers count as nonzero.
    resolution : int
        Voxels along the longest side of the subject's bounding box (4..1024).  The grid
        adds ``MARGIN`` empty voxels on every side.

    Returns
    -------
    Hull
        Occupancy ``[z, y, x]``, origin (world centre of voxel [0, 0, 0]), voxel size in
        rig units, and the clean-up counts.  A voxel is occupied when its centre projects
        into the foreground of every camera; a centre outside a camera's image (or behind
        it) counts as outside, so every camera must see the whole subject.

    Raises
    ------
    CarveError
        A silhouette is missing, of the wrong shape, or for an unknown camera (the message
        names the camera); or the silhouettes have no common volume.
    """
    _check_resolution(resolution)
    tables = _tables(rig, _check_silhouettes(rig, silhouettes))
    grid = grid_for_box(*subject_box(rig, tables, resolution), resolution)
    occ = _carve(tables, grid)
    occ, removed, filled = clean_hull(occ)
    if not occ.any():
        raise CarveError("silhouettes do not intersect: no voxel centre is inside every silhouette")
    return Hull(occ, np.asarray(grid.origin, np.float64), float(grid.voxel_size), removed, filled)
