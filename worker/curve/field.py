"""Repulsive force field of a voxel volume (ALGORITHM.md section 2, eqs. 1-3).

Charges sit on the boundary of the object grown by one voxel layer (as pfSkel does):
the charges are the voxels outside the object with an object 6-neighbour, and the field
is computed at every object voxel.  Growing keeps an interior in limbs only one or two
voxels thick (wrists and ankles at resolution 128), which would otherwise be all charges
and have no field, and it keeps the field finite at every object voxel.

The field ``F(P) = sum_i (P - C_i) / |P - C_i|^(n+1)`` is a convolution of the charge
indicator with ``k(d) = d / |d|^(n+1)``, so exact forms exist and one is picked by size:
an FFT convolution, a parallel direct sum, and the split form (FFT over a core box, the
rest summed directly).  Vectors are normalised to unit length after summing (magnitudes
span orders of magnitude).  All work on the object's bounding box (the carve's empty
margins would only grow the FFT).

The FFT form is fast on a stream of distinct frames:

- *Fixed lengths.*  Each axis takes its period from one ladder of fast even lengths
  (:func:`fft_lengths`: ``2^k * {1, 9/8, 5/4, 3/2, 15/8}``), so the boxes of different
  frames share a few FFT shapes and their kernel spectra (at resolution 128 a walking
  subject takes ``240 x {48..96} x {48..96}``; :data:`COMMON_SHAPES` are computed at
  warm-up, :func:`warm_spectra`).
- *Circular, corrected.*  A period may be shorter than the ``2n + 1`` of a linear
  convolution: the pairs more than half a period apart on some axis then pick up a
  wrong table entry, and :func:`~hullskel.worker.curve._field_kernels.alias_correction`
  replaces it pair by pair with the true kernel, so the form stays exact.  A human's
  extremities are thin, so few pairs are that far apart: :func:`fft_plan` picks per
  axis the length minimising FFT time plus correction time (a standing box pads to about
  ``1.9 n`` along its height and ``1.3-1.8 n`` across, against ``2n`` before).
- *Small, real spectra.*  The kernel table is laid out symmetrically, so each component's
  spectrum is ``-i`` times a real array that is even or odd along every axis: one octant
  of it, from DST-I/DCT-Is of one octant of the table (:func:`_octant_spectra`; float64,
  stored float32), is all that is kept (1/16 of a full complex spectrum; 2-4 MB for a
  human box), and :func:`~hullskel.worker.curve._field_kernels.spectral_product` folds
  it while multiplying.  The cache is an LRU bounded in bytes with hit/miss counters
  (:func:`spectrum_cache_info`).
- *Pruned.*  The transforms skip what no object voxel needs: the forward x pass runs only
  on the rows holding a charge and the inverse x passes only on the rows holding an
  object voxel (each about a third of a human box's rows; the field is 0 on the others),
  the inverse keeps only the box along z and y, and the forward pads once and transforms
  in place.  The correction visits only the voxels that have a pair half a period away.
- *Layout and library.*  The spectrum is held y-major, ``(Ly, Lz, Lx / 2 + 1)``, so the
  long z passes stride 300 bytes, not 20-70 kB; the transforms are ``ducc0.fft``'s
  (pocketfft's successor, in place on strided views; ``scipy.fft`` when ducc0 is not
  installed or ``HULLSKEL_FFT=scipy``).  Together 9 % off the field on bench/throughput.py's
  frames against scipy on the z-major layout, directions within 0.003 degree of it.
- *Threads.*  The FFTs run on as many threads as Numba (at most 2), so a process-pool
  worker capped to one thread (``NUMBA_NUM_THREADS``) runs one FFT thread, not two.
- *float32.*  The transforms and the correction run in float32: against the float64
  direct sum the direction error is about 0.0004 degree on 128-voxel human hulls
  (bench/skeleton.py prints it), well under the 0.1 degree bound; ``dtype="float64"`` is
  there for anything stricter.

The divergence that picks level-2 seeds is that of the *unit* field, by central
differences: the raw field's divergence is exact as a convolution (``(3 - m)/|r|^m``)
but it is a charge-density-like quantity that is most negative next to the surface,
while the sinks that mark the skeleton are where the *directions* converge, which only
the unit field shows (pfSkel's seed rule is also on the unit field).

Array conventions: grids ``[z, y, x]``; vectors ``(..., 3)`` hold ``(fx, fy, fz)`` in
voxel axes ``(x, y, z)``; voxel-space points are ``(x, y, z)`` with voxel
``[iz, iy, ix]`` centred at ``(ix, iy, iz)``.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
import scipy.fft as sfft
from hullskel.worker.curve._field_kernels import (
    add_alias_correction,
    box_coordinates,
    direct_field_sum,
    normalise_at,
    normalise_masked,  # noqa: F401 - re-exported (tests normalise raw components with it)
    occupied_bounds,
    prefix_field_sum32,
    scatter_unit,
    spectral_product,
    unit_divergence_at,
)


def _load_ducc():
    """``ducc0.fft`` unless ``HULLSKEL_FFT=scipy`` or it is not installed."""
    if os.environ.get("HULLSKEL_FFT", "").lower() == "scipy":
        return None
    try:
        import ducc0.fft as ducc_fft
    except ImportError:
        return None
    return ducc_fft


#: The library of the FFT form's transforms: ``ducc0.fft`` (pocketfft's successor: the same
#: algorithms, but it transforms a strided view in place, and its passes across the
#: y-major spectrum's first axis are 25-35 % faster), or None for ``scipy.fft`` (the
#: fallback); the kernel spectra's DCT/DST follow it.  :func:`set_fft_backend`.
_ducc = _load_ducc()


def set_fft_backend(name: str) -> str:
    """Use ``"ducc0"`` or ``"scipy"`` for the FFT form's transforms (tests, benchmarks);
    returns the backend used before.  ImportError for ``"ducc0"`` when not installed."""
    global _ducc
    before = fft_backend()
    if name == "scipy":
        _ducc = None
    elif name == "ducc0":
        import ducc0.fft as ducc_fft

        _ducc = ducc_fft
    else:
        raise ValueError(f"FFT backend must be 'ducc0' or 'scipy', got {name!r}")
    return before


def fft_backend() -> str:
    """``"ducc0"`` or ``"scipy"``: the library the FFT form's transforms use now."""
    return "scipy" if _ducc is None else "ducc0"


#: Cost model of :func:`choose_method` (seconds), fitted to bench/skeleton.py runs on the
#: 2-core dev box (standing human at 128: 2.1e8 pairs in 71 ms direct; FFT boxes of
#: 1.0e6 and 3.0e6 cells in 16 and 35-48 ms): the direct sum costs about this much per
#: (object voxel, charge) pair ...
DIRECT_S_PER_PAIR = 0.35e-9
#: ... and the FFT about this much per ``P log2 P`` of its padded size ``P``, plus a
#: fixed cost for its dozen transform calls.
FFT_S_PER_PLOGP = 0.75e-9
FFT_S_FIXED = 3.0e-4
#: The float32 direct sum of the split form's remainder costs about this much per pair
#: (2.5-3x below the float64 sum: 8 SIMD lanes against 4; same bench runs).
DIRECT32_S_PER_PAIR = 0.2e-9
#: The exact correction of the FFT's aliased pairs (:func:`fft_plan`) costs about this
#: much per pair (a float32 SIMD sum over sorted runs with a dozen more operations than
#: the direct sum's).  Fitted, with :data:`FFT_S_PER_PLOGP`, on one thread over the FFT
#: lengths next to the chosen ones on 14 hulls of bench/skeleton.py's stream (1.95e-9 to
#: 2.0e-9, FFT 0.67e-9 to 0.71e-9 per ``P log2 P``); the correction only visits the
#: points with a pair that far apart, so it has no per-voxel cost to model.
ALIAS_S_PER_PAIR = 2.0e-9
#: :func:`choose_method` takes the split form only when its predicted cost is below this
#: share of the whole-box FFT's: the model is rough (the direct sum suffers more than the
#: FFT when the cores are busy), and a near tie is not worth leaving the plain FFT for.
SPLIT_GAIN = 0.6
#: ... and searches for a core only where the whole-box FFT is predicted to take longer
#: than this.  The search costs 2-14 ms, and since the FFT form corrects its aliased
#: pairs (a wide box no longer doubles its period) the split form lost to it on every
#: hull of bench/skeleton.py's stream, the kick and crouch boxes included.
SPLIT_MIN_S = 0.15


def _fft_workers() -> int:
    """Threads for each ``scipy.fft`` call: Numba's thread count, at most 2.

    scipy's threads answer to no environment variable, so without this each process-pool
    worker (capped by ``NUMBA_NUM_THREADS`` to ``cores // workers``) would still run
    two FFT threads, and two workers on two cores would fight over them.  Numba's count
    is the worker's cap (``numba.set_num_threads`` included); more than 2 threads gain
    little on boxes this small.
    """
    return max(1, min(2, numba.get_num_threads()))


@dataclass(frozen=True)
class Field:
    """Unit repulsive force field on a voxel grid.

    Attributes
    ----------
    vectors : (nz, ny, nx, 3) float32
        Unit field ``(fx, fy, fz)`` at object voxels; 0 outside the object and where
        the field vanishes exactly.
    divergence : (nz, ny, nx) float32
        Divergence of the unit field (per voxel) at voxels whose six neighbours are all
        inside; 0 elsewhere.
    inside : (nz, ny, nx) bool
        Where the field is defined (the object).
    charges : (C, 3) int64
        Charge voxels ``(ix, iy, iz)``; may be -1 or ``n`` (one layer outside the grid).
    force_order : int
        ``n`` of eq. 1.
    method : str
        ``"split"``, ``"fft"`` or ``"direct"``: which exact form computed it.
    """

    vectors: np.ndarray
    divergence: np.ndarray
    inside: np.ndarray
    charges: np.ndarray
    force_order: int
    method: str


def charge_layer(occupancy: np.ndarray) -> np.ndarray:
    """Charge voxels: outside the object, with an object 6-neighbour (the grown layer).

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool

    Returns
    -------
    (nz + 2, ny + 2, nx + 2) bool
        Charge indicator on the grid padded by one voxel on every side (voxel
        ``[iz, iy, ix]`` of ``occupancy`` is ``[iz + 1, iy + 1, ix + 1]`` here).
    """
    p = np.pad(np.asarray(occupancy, dtype=bool), 1)
    grown = p.copy()
    grown[1:] |= p[:-1]
    grown[:-1] |= p[1:]
    grown[:, 1:] |= p[:, :-1]
    grown[:, :-1] |= p[:, 1:]
    grown[:, :, 1:] |= p[:, :, :-1]
    grown[:, :, :-1] |= p[:, :, 1:]
    return grown & ~p


def _ladder(limit: int) -> tuple[int, ...]:
    """The fixed FFT lengths up to ``limit``: ``2^k * {1, 9/8, 5/4, 3/2, 15/8}``, even, >= 8.

    Five steps an octave (ratios 1.07-1.25), all products of 2, 3 and 5 (fast for
    pocketfft).  A box takes its lengths from this ladder alone (:func:`fft_plan`), so the
    boxes of a stream of distinct frames share a few FFT shapes and their kernel spectra.
    """
    out = []
    k = 8
    while True:
        for num in (8, 9, 10, 12, 15):
            v = k * num // 8
            if v * 8 == k * num and v % 2 == 0 and v >= 8:
                out.append(v)
                if v >= limit:
                    return tuple(out)
        k *= 2


def fft_lengths(resolution: int) -> tuple[int, ...]:
    """The FFT lengths a field at carve ``resolution`` can use (a box is at most about
    ``resolution`` voxels long, and no length beyond ``2 n + 2`` is ever needed)."""
    return _ladder(2 * int(resolution) + 8)


#: A length is never below this share of its box (nor below ``n + 2``): shorter periods
#: wrap near pairs onto each other, whose correction is no longer small.
MIN_PERIOD_RATIO = 1.25


@dataclass(frozen=True)
class FFTPlan:
    """How the FFT convolution covers one box (see :func:`fft_plan`).

    Attributes
    ----------
    padded : tuple of 3 int
        FFT length per axis ``(Lz, Ly, Lx)``, from the fixed ladder (:func:`fft_lengths`);
        ``n + 2 <= L`` for an ``n``-voxel axis, but ``L`` may be below the ``2n + 1`` of a
        linear convolution.
    aliased : int
        (object voxel, charge) pairs more than half a period apart on some axis
        (predicted: summed over the axes): the circular convolution adds the wrong table
        entry for them, and :func:`~hullskel.worker.curve._field_kernels.alias_correction`
        replaces it by the true kernel, so the form stays exact.
    cost : float
        Predicted seconds (FFT plus correction).
    """

    padded: tuple[int, int, int]
    aliased: int
    cost: float


@dataclass(frozen=True)
class _Box:
    """A box's object and charges, with their coordinates found once: ``occ`` (n per
    axis), ``q`` (:func:`charge_layer`, n + 2), ``pts`` object voxels and ``chs`` charges
    as ``(z, y, x)`` indices of the padded grid (object voxels at 1 .. n)."""

    occ: np.ndarray
    q: np.ndarray
    pts: np.ndarray
    chs: np.ndarray


def _box(occ: np.ndarray, q: np.ndarray | None = None) -> _Box:
    if q is None:  # one pass for the charges and both coordinate lists
        return _Box(occ, *box_coordinates(np.ascontiguousarray(occ, dtype=bool)))
    return _Box(occ, q, np.argwhere(occ) + 1, np.argwhere(q))


def _plan(b: _Box) -> FFTPlan:
    """:func:`fft_plan` of a :class:`_Box`."""
    cands, pairs = [], []
    for axis, n in enumerate(b.occ.shape):
        ladder = np.asarray(_ladder(2 * n + 2))
        ok = ladder[(ladder >= n + 2) & (ladder >= MIN_PERIOD_RATIO * n)]
        # pairs per offset d = point - charge, index d + n + 1
        h_o = np.bincount(b.pts[:, axis], minlength=n + 2).astype(np.float64)
        h_c = np.bincount(b.chs[:, axis], minlength=n + 2).astype(np.float64)
        D = np.convolve(h_o, h_c[::-1])
        cum = np.concatenate(([0.0], np.cumsum(D)))
        h = ok // 2  # pairs with |d| >= h: d <= -h (index <= n + 1 - h) or d >= h
        lo = cum[np.clip(n + 2 - h, 0, len(D))]
        hi = cum[-1] - cum[np.clip(n + 1 + h, 0, len(D))]
        cands.append(ok)
        pairs.append(lo + hi)
    lz, ly, lx = np.meshgrid(*cands, indexing="ij")
    pz, py, px = np.meshgrid(*pairs, indexing="ij")
    aliased = pz + py + px
    cost = _fft_cost((lz * ly * lx).astype(np.float64)) + ALIAS_S_PER_PAIR * aliased
    k = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return FFTPlan((int(lz[k]), int(ly[k]), int(lx[k])), int(aliased[k]), float(cost[k]))


def fft_plan(occupancy: np.ndarray, charges: np.ndarray | None = None) -> FFTPlan:
    """FFT lengths for the field of ``occupancy`` (bool [z, y, x], a box): the cheapest.

    Per axis the candidates are the ladder lengths from ``max(n + 2, 1.25 n)`` up to the
    first that needs no correction (``>= 2n + 2``); the pick minimises the predicted FFT
    time (:data:`FFT_S_PER_PLOGP`) plus that of the aliased pairs' correction
    (:data:`ALIAS_S_PER_PAIR`).  A thin extremity (feet, head, hands) has few pairs that
    far apart, so a human box takes periods well below twice its size.
    """
    return _plan(_box(np.asarray(occupancy, dtype=bool), charges))


def fft_shape(occupancy: np.ndarray) -> tuple[int, int, int]:
    """FFT lengths ``(Lz, Ly, Lx)`` the field of ``occupancy`` (bool, [z, y, x]) uses."""
    return fft_plan(occupancy).padded


# --------------------------------------------------------------------------- spectra


def _octant_spectra(padded: tuple[int, int, int], force_order: int, dtype: str) -> np.ndarray:
    """Real factors ``A_c`` of the kernel spectra ``K_c = -i A_c`` on one octant.

    The table of ``k(d) = d / |d|^(n+1)`` is laid out symmetrically (offset ``i`` at index
    ``i <= L / 2``, ``i - L`` above; at ``L / 2`` the component odd along that axis is 0),
    so component ``c`` is odd along its own axis and even along the others: its DFT is
    ``-i`` times a real array, odd/even the same way, that a DST-I along axis ``c`` and
    DCT-Is along the others give from the octant ``0 <= d <= L / 2`` (float64; exact up to
    rounding against the full ``rfftn``, which tests/worker/curve/test_field.py checks).
    The transforms are ducc0's when it is the backend, else scipy's: a cache miss then
    takes 0.45-0.7x the time (17 shapes of the 128 stream), float64 within 4e-16 of
    scipy's and the float32 tables the same bits (all 9.1 M entries of those shapes).

    Returns ``(3, Lz / 2 + 1, Ly / 2 + 1, Lx / 2 + 1)`` of ``dtype``, components
    ``(x, y, z)``, frequencies ``0 .. L / 2`` per axis.
    """
    half = [length // 2 for length in padded]
    workers = _fft_workers()
    dz = np.arange(half[0] + 1, dtype=np.float64)[:, None, None]
    dy = np.arange(half[1] + 1, dtype=np.float64)[None, :, None]
    dx = np.arange(half[2] + 1, dtype=np.float64)[None, None, :]
    r2 = dx * dx + dy * dy + dz * dz
    r2[0, 0, 0] = 1.0
    w = 1.0 / (r2 * r2) if force_order == 3 else r2 ** (-0.5 * (force_order + 1))
    w[0, 0, 0] = 0.0  # the charge's own voxel
    out = np.empty((3, half[0] + 1, half[1] + 1, half[2] + 1), dtype=dtype)
    ducc = _ducc
    for c, (d, odd) in enumerate(((dx, 2), (dy, 1), (dz, 0))):
        t = d * w
        for axis in (2, 1, 0):
            if axis == odd:  # frequencies 1 .. L/2 - 1; 0 and L/2 are 0
                inner = [slice(None)] * 3
                inner[axis] = slice(1, half[axis])
                inner = tuple(inner)
                z = np.zeros_like(t)
                if ducc is not None:
                    ducc.dst(t[inner], type=1, axes=(axis,), out=z[inner], nthreads=workers)
                else:
                    z[inner] = sfft.dst(t[inner], type=1, axis=axis, workers=workers)
                t = z
            elif ducc is not None:
                t = ducc.dct(t, type=1, axes=(axis,), out=t, nthreads=workers)
            else:
                t = sfft.dct(t, type=1, axis=axis, overwrite_x=True, workers=workers)
        out[c] = t
    out.setflags(write=False)
    return out


#: Bytes of octant spectra kept per process (least recently used dropped first); a
#: 128-voxel human box's are 3-6 MB.  ``HULLSKEL_SPECTRUM_CACHE_MB`` overrides it.
SPECTRUM_CACHE_BYTES = int(float(os.environ.get("HULLSKEL_SPECTRUM_CACHE_MB", "192")) * 2**20)


class _SpectrumCache:
    """LRU of octant spectra by ``(padded, force_order, dtype)``, bounded in bytes; counts
    hits and misses (:func:`spectrum_cache_info`).  Thread-safe (thread executors)."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, padded: tuple[int, int, int], force_order: int, dtype: str) -> np.ndarray:
        key = (tuple(int(v) for v in padded), int(force_order), str(dtype))
        with self._lock:
            got = self._entries.get(key)
            if got is not None:
                self._entries.move_to_end(key)
                self.hits += 1
                return got
            self.misses += 1
        got = _octant_spectra(key[0], key[1], key[2])
        with self._lock:
            self._entries[key] = got
            self._entries.move_to_end(key)
            while len(self._entries) > 1 and self.nbytes() > self.max_bytes:
                self._entries.popitem(last=False)
        return got

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self._entries.values())

    def info(self) -> dict[str, int]:
        with self._lock:
            return {
                "hits": self.hits,
                "misses": self.misses,
                "entries": len(self._entries),
                "bytes": self.nbytes(),
            }

    def clear(self, counters: bool = True) -> None:
        with self._lock:
            self._entries.clear()
            if counters:
                self.hits = self.misses = 0


_SPECTRA = _SpectrumCache(SPECTRUM_CACHE_BYTES)


def spectrum_cache_info() -> dict[str, int]:
    """The kernel-spectrum cache: ``hits``, ``misses`` (since the last clear), ``entries``
    and ``bytes`` held."""
    return _SPECTRA.info()


def clear_spectrum_cache(counters: bool = True) -> None:
    """Empty the kernel-spectrum cache (and zero its counters unless ``counters=False``)."""
    _SPECTRA.clear(counters)


def reset_spectrum_counters() -> None:
    """Zero the hit and miss counters, keeping the spectra."""
    with _SPECTRA._lock:
        _SPECTRA.hits = _SPECTRA.misses = 0


#: The FFT shapes frames at a resolution mostly take, by resolution: at 128 a standing,
#: walking or running subject's box (about 127 voxels tall, 33-70 across) pads to 240
#: along z and 48-96 across (bench/skeleton.py prints the shapes of its stream: a
#: DeepMimic clip at 60 fps and a mix of subjects and poses).  :func:`warm_spectra`
#: computes these 36 (about 90 MB, under a second) before a worker reports ready.
COMMON_SHAPES: dict[int, tuple[tuple[int, int, int], ...]] = {
    128: tuple((240, a, b) for a in (48, 60, 64, 72, 80, 96) for b in (48, 60, 64, 72, 80, 96)),
}


def warm_spectra(
    resolution: int = 128, force_order: int = 3, shapes=None, dtype: str = "float32"
) -> int:
    """Compute (and cache) the kernel spectra of ``shapes`` (default: the common shapes
    at ``resolution``, :data:`COMMON_SHAPES`); returns how many were computed."""
    shapes = COMMON_SHAPES.get(int(resolution), ()) if shapes is None else shapes
    with _SPECTRA._lock:
        counters = _SPECTRA.hits, _SPECTRA.misses
    before = counters[1]
    for s in shapes:
        _SPECTRA.get(tuple(s), force_order, dtype)
    with _SPECTRA._lock:
        computed = _SPECTRA.misses - before
        _SPECTRA.hits, _SPECTRA.misses = counters  # warming is no frame's hit or miss
    return computed


# --------------------------------------------------------------------------- FFT form


def _forward(q: np.ndarray, padded: tuple[int, int, int], dtype: str, workers: int) -> np.ndarray:
    """Zero-padded rfft of the charge indicator ``q`` (bool) one axis at a time, pruned:
    the x pass transforms only the rows ``(z, y)`` that hold a charge (about a third of a
    human box's), the other rows of its output are 0 as their transform would be.

    Returns the spectrum y-major, ``(Ly, Lz, Lx // 2 + 1)``: the long z pass then runs
    along the middle axis (a 300-byte stride) instead of the first (20-70 kB), 15-25 %
    faster for scipy's pocketfft, its y pass 15 % slower, 4 % off the whole convolution (the
    same 1-D transforms as the z-major layout's, so with scipy the same bits)."""
    nz = q.shape[0]
    cdtype = np.complex64 if dtype == "float32" else np.complex128
    rz, ry = np.nonzero(q.any(axis=2))
    # one zero-padded array for all three passes, transformed in place: padding by
    # ``n=`` would copy the whole spectrum once more per axis (a fifth of this function)
    a = np.zeros((padded[1], padded[0], padded[2] // 2 + 1), dtype=cdtype)
    top = a[:, :nz]  # the y pass only where the charges' planes are
    if _ducc is not None:  # in place, strided views included (but no empty arrays)
        if len(rz):
            rows = np.zeros((len(rz), padded[2]), dtype=dtype)
            rows[:, : q.shape[2]] = q[rz, ry]
            a[ry, rz] = _ducc.r2c(rows, axes=(1,), nthreads=workers)
        _ducc.c2c(top, axes=(0,), out=top, nthreads=workers)
        return _ducc.c2c(a, axes=(1,), out=a, nthreads=workers)
    a[ry, rz] = sfft.rfft(q[rz, ry].astype(dtype), n=padded[2], axis=1, workers=workers)
    got = sfft.fft(top, axis=0, overwrite_x=True, workers=workers)
    if not np.may_share_memory(got, a):
        top[...] = got
    return sfft.fft(a, axis=1, overwrite_x=True, workers=workers)


def _inverse_kept(
    g: np.ndarray, out: tuple[slice, slice, slice], rows: tuple, padded, workers
) -> np.ndarray:
    """Inverse of :func:`_forward` (``g`` y-major, overwritten) computing only the ``out``
    region ``(z, y, x)`` (pruned): z and y in ``out``, and the last (x) pass only on
    ``rows`` (``(z, y)`` index arrays into the region: the rows that hold an object voxel,
    a third of a human box's).

    Returns the region ``[z, y, x]``, 0 on the rows left out.
    """
    rz, ry = rows
    if _ducc is not None and len(rz):  # in place; inorm=2: 1 / length per pass, as scipy
        _ducc.c2c(g, axes=(1,), forward=False, inorm=2, out=g, nthreads=workers)
        g = g[:, out[0]]
        _ducc.c2c(g, axes=(0,), forward=False, inorm=2, out=g, nthreads=workers)
        r = _ducc.c2r(
            g[ry + out[1].start, rz],
            axes=(1,),
            lastsize=padded[2],
            forward=False,
            inorm=2,
            nthreads=workers,
            allow_overwriting_input=True,
        )
    else:
        g = sfft.ifft(g, axis=1, overwrite_x=True, workers=workers)[:, out[0]]
        g = sfft.ifft(g, axis=0, overwrite_x=True, workers=workers)
        r = sfft.irfft(g[ry + out[1].start, rz], n=padded[2], axis=1, workers=workers)
    f = np.zeros((g.shape[1], out[1].stop - out[1].start, out[2].stop - out[2].start), r.dtype)
    f[rz, ry] = r[:, out[2]]
    return f


def _fft_conv(
    b: _Box, padded: tuple[int, int, int], force_order: int, dtype: str
) -> list[np.ndarray]:
    """Raw field ``[fx, fy, fz]`` of the charges ``b.q`` on the box ``b.occ`` (padded
    index ``1 .. n``): circular FFT convolution with period ``padded`` plus the exact
    correction of the aliased pairs at object voxels.  0 on the box's rows ``(z, y)``
    without an object voxel (nothing reads the field there)."""
    spectra = _SPECTRA.get(padded, force_order, dtype)
    workers = _fft_workers()
    qhat = _forward(b.q, padded, dtype, workers)
    out = tuple(slice(1, n + 1) for n in b.occ.shape)
    rows = np.nonzero(b.occ.any(axis=2))
    comps = []
    buf = np.empty_like(qhat)
    for c in range(3):
        spectral_product(qhat, spectra[c], c, buf)
        comps.append(_inverse_kept(buf, out, rows, padded, workers))  # buf is free again
    half = np.array([length // 2 for length in padded], dtype=np.int64)
    if any(h <= n for h, n in zip(half, b.occ.shape, strict=True)):  # |d| reaches n
        fx, fy, fz = comps
        add_alias_correction(fx, fy, fz, b.pts, b.chs, half, np.asarray(padded), force_order)
    return comps


def fft_raw_field(
    occupancy: np.ndarray,
    force_order: int = 3,
    dtype: str = "float32",
    padded: tuple[int, int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw field components ``(fx, fy, fz)`` on the whole grid by FFT convolution.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
    force_order : int
    dtype : {"float32", "float64"}
        Working precision of the transforms.
    padded : optional
        FFT lengths ``(Lz, Ly, Lx)``, even and ``>= n + 2`` per axis; default
        :func:`fft_plan`'s.

    Returns
    -------
    fx, fy, fz : (nz, ny, nx) arrays of ``dtype``, not normalised.  Exact up to
    rounding at object voxels (elsewhere the aliased pairs are not corrected).
    """
    b = _box(np.asarray(occupancy, dtype=bool))
    padded = _plan(b).padded if padded is None else tuple(int(v) for v in padded)
    if any(v % 2 or v < n + 2 for v, n in zip(padded, b.occ.shape, strict=True)):
        raise ValueError(f"FFT lengths {padded} must be even and >= n + 2 for {b.occ.shape}")
    return tuple(_fft_conv(b, padded, int(force_order), dtype))


def _fft_cost(size: np.ndarray) -> np.ndarray:
    """Predicted seconds of the FFT convolution over ``size`` padded cells."""
    size = np.asarray(size, dtype=np.float64)
    return FFT_S_FIXED + FFT_S_PER_PLOGP * size * np.log2(np.maximum(size, 2.0))


@lru_cache(maxsize=8)
def _axis_lengths(n_max: int) -> np.ndarray:
    """A rough FFT length for an ``n``-voxel axis, ``n = 0 .. n_max`` (the cost model of
    :func:`split_core`): the first ladder length ``>= 2n``, where the aliased pairs are only
    those exactly ``n`` apart (:func:`fft_plan` may take a shorter one)."""
    ladder = np.asarray(_ladder(2 * n_max + 2))
    n = np.arange(n_max + 1)
    return ladder[np.searchsorted(ladder, np.maximum(2 * n, n + 2))].astype(np.int64)


@lru_cache(maxsize=8)
def _intervals(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every ``[a, b)`` with ``0 <= a < b <= n`` as two index arrays (read-only)."""
    a, b = np.triu_indices(n + 1, 1)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def split_core(
    occupancy: np.ndarray, charges: np.ndarray | None = None
) -> tuple[tuple[int, int, int], tuple[int, int, int], float]:
    """Core box of the split form and its predicted cost.

    The split form (:func:`split_raw_field`) convolves by FFT only inside a core box:
    object voxels in ``[lo, hi)`` (per axis, ``[z, y, x]``) from the charges in that box
    grown by one voxel; every other (object voxel, charge) pair goes to the float32
    direct sum.  The FFT's cost grows with the padded box, about twice the core; the
    direct sum's with its pairs, so a core that leaves out thin, wide parts (the arms of
    an A- or T-pose: a few per cent of the voxels, half the box width) is much cheaper
    than the whole box.  The box is found by coordinate descent on the cost model
    (:data:`FFT_S_PER_PLOGP`, :data:`DIRECT32_S_PER_PAIR`): two sweeps over the axes,
    each trying every ``[lo, hi)`` of one axis, the others fixed.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
    charges : optional
        :func:`charge_layer` of ``occupancy``, if already at hand.

    Returns
    -------
    lo, hi : tuple of 3 int
        The core box (object voxel indices, ``hi`` exclusive).
    cost : float
        Predicted seconds.
    """
    occ = np.asarray(occupancy, dtype=bool)
    q = charge_layer(occ) if charges is None else charges
    n_obj, n_ch = float(occ.sum()), float(q.sum())
    lo, hi = [0, 0, 0], list(occ.shape)
    lengths = _axis_lengths(max(occ.shape))
    best = float("inf")
    for _ in range(2):
        for axis in (2, 0, 1):
            other = tuple(a for a in range(3) if a != axis)
            sl_o = tuple(slice(None) if a == axis else slice(lo[a], hi[a]) for a in range(3))
            sl_c = tuple(slice(None) if a == axis else slice(lo[a], hi[a] + 2) for a in range(3))
            cum_o = np.concatenate(([0], np.cumsum(occ[sl_o].sum(axis=other))))
            cum_c = np.concatenate(([0], np.cumsum(q[sl_c].sum(axis=other))))
            a, b = _intervals(occ.shape[axis])  # every core [a, b)
            n_in = (cum_o[b] - cum_o[a]).astype(np.float64)
            c_in = (cum_c[b + 2] - cum_c[a]).astype(np.float64)
            pairs = (n_obj - n_in) * n_ch + n_in * (n_ch - c_in)
            size = lengths[b - a].astype(np.float64)
            for o in other:
                size = size * lengths[hi[o] - lo[o]]
            cost = _fft_cost(size) + DIRECT32_S_PER_PAIR * pairs
            k = int(np.argmin(cost))
            if cost[k] < best:
                best = float(cost[k])
                lo[axis], hi[axis] = int(a[k]), int(b[k])
    return tuple(lo), tuple(hi), best


def split_raw_field(
    occupancy: np.ndarray,
    force_order: int = 3,
    dtype: str = "float32",
    core: tuple[tuple[int, int, int], tuple[int, int, int]] | None = None,
    charges: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw field components ``(fx, fy, fz)`` by FFT inside a core box plus a direct sum.

    Exact: the FFT adds, at object voxels of the core box, the charges of the core box
    grown by one voxel (:func:`_fft_conv`, aliased pairs corrected); the float32
    direct sum (:func:`~hullskel.worker.curve._field_kernels.prefix_field_sum32`) adds every other
    charge there and all charges at object voxels outside the core.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
    force_order : int
    dtype : {"float32", "float64"}
        FFT working precision (the remainder is a float32 sum either way).
    core : (lo, hi), optional
        Core box (object voxel indices per axis ``[z, y, x]``, ``hi`` exclusive);
        default :func:`split_core`.
    charges : optional
        :func:`charge_layer` of ``occupancy``, if already at hand.

    Returns
    -------
    fx, fy, fz : (nz, ny, nx) arrays of ``dtype``, not normalised; exact up to rounding
    at object voxels (meaningless elsewhere).
    """
    occ = np.asarray(occupancy, dtype=bool)
    q = charge_layer(occ) if charges is None else charges
    lo, hi = core if core is not None else split_core(occ, q)[:2]
    box_o = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    box_c = tuple(slice(a, b + 2) for a, b in zip(lo, hi, strict=True))
    q_core = q[box_c]
    core_box = _box(occ[box_o], q_core)
    comps = [np.zeros(occ.shape, dtype=dtype) for _ in range(3)]
    padded = _plan(core_box).padded
    for c, comp in enumerate(_fft_conv(core_box, padded, int(force_order), dtype)):
        comps[c][box_o] = comp
    by_fft = np.zeros_like(q)
    by_fft[box_c] = q_core
    rest = q & ~by_fft
    n_rest = int(rest.sum())
    idx = np.argwhere(occ)
    in_core = np.all((idx >= np.asarray(lo)) & (idx < np.asarray(hi)), axis=1)
    counts = np.where(in_core, n_rest, n_rest + int(by_fft.sum()))
    if counts.any():
        # the charges the FFT left out first: a core voxel sums just those, others all
        charges = np.concatenate((np.argwhere(rest), np.argwhere(by_fft))) - 1
        raw = prefix_field_sum32(
            idx[:, ::-1].astype(np.float32), charges[:, ::-1], counts, int(force_order)
        )
        for c in range(3):
            comps[c][idx[:, 0], idx[:, 1], idx[:, 2]] += raw[:, c].astype(dtype)
    return tuple(comps)


def direct_unit_field(occupancy: np.ndarray, force_order: int = 3) -> np.ndarray:
    """Unit field at object voxels by the parallel direct sum (float64 accumulation).

    Returns ``(nz, ny, nx, 3)`` float32 unit vectors, 0 outside.
    """
    occ = np.asarray(occupancy, dtype=bool)
    idx = np.argwhere(occ)  # (iz, iy, ix), C order: deterministic
    charges = np.argwhere(charge_layer(occ)) - 1
    points = idx[:, ::-1].astype(np.float64)
    raw = direct_field_sum(points, charges[:, ::-1].astype(np.float64), int(force_order))
    return scatter_unit(occ.shape[0], occ.shape[1], occ.shape[2], idx, raw)


def choose_method(occupancy: np.ndarray) -> str:
    """The exact form predicted to be fastest: ``"direct"``, ``"fft"`` or ``"split"``.

    The direct sum scales with (object voxels x charges), the FFT with the padded box;
    a thin or sparse object in a big box favours the direct sum, a wide one with thin
    parts (arms out) the split form (:func:`split_core`).
    """
    return _choose(np.asarray(occupancy, dtype=bool))[0]


def _choose(occ: np.ndarray, q: np.ndarray | None = None, b: _Box | None = None):
    """``(method, core, plan)`` of :func:`choose_method`; ``core`` is ``(lo, hi)`` or
    None, ``plan`` the whole box's :class:`FFTPlan`."""
    b = _box(occ, q) if b is None else b
    direct = DIRECT_S_PER_PAIR * float(len(b.pts)) * float(len(b.chs))
    plan = _plan(b)
    fft = plan.cost
    if min(fft, direct) > SPLIT_MIN_S:
        lo, hi, split = split_core(b.occ, b.q)
        if split < SPLIT_GAIN * min(fft, direct):
            return "split", (lo, hi), plan
    return ("direct", None, plan) if direct < fft else ("fft", None, plan)


def repulsive_field(
    occupancy: np.ndarray, force_order: int = 3, method: str = "auto", dtype: str = "float32"
) -> Field:
    """Unit repulsive force field and its divergence at every object voxel.

    Parameters
    ----------
    occupancy : (nz, ny, nx) bool
        The object (visual hull), indexed ``[z, y, x]``.
    force_order : int, default 3
        ``n`` in ``F = sum (P - C) / |P - C|^(n+1)`` (the paper finds 3 best).
    method : {"auto", "split", "fft", "direct"}
        Exact form to use: ``"split"`` FFT over a core box plus a float32 direct sum
        for the rest (:func:`split_raw_field`), ``"fft"`` FFT over the whole box
        (:func:`fft_raw_field`), ``"direct"`` float64 direct sum; ``"auto"`` picks
        by size (:func:`choose_method`).
    dtype : {"float32", "float64"}
        FFT working precision (the direct sum always accumulates in float64).

    Returns
    -------
    Field
    """
    occ = np.ascontiguousarray(occupancy, dtype=bool)
    if occ.ndim != 3:
        raise ValueError(f"occupancy must be 3-D, got shape {occ.shape}")
    if force_order < 1:
        raise ValueError(f"force_order must be >= 1, got {force_order}")
    # the field lives on the object's bounding box only: the carve's empty margins
    # would grow the padded FFT box for nothing
    box = _bounding_box(occ)
    sub = occ[box]
    core = plan = None
    b = _box(sub)
    q = b.q
    if method == "auto":
        method, core, plan = _choose(sub, q, b)
    start = np.array([sl.start for sl in box], dtype=np.int64)  # (z0, y0, x0)
    if method in ("split", "fft"):
        if method == "split":
            fx, fy, fz = split_raw_field(sub, force_order, dtype, core, q)
        else:
            padded = (plan or _plan(b)).padded
            fx, fy, fz = _fft_conv(b, padded, int(force_order), dtype)
        vectors = normalise_at(fx, fy, fz, b.pts, start, *occ.shape)
    elif method == "direct":
        vectors = np.zeros(occ.shape + (3,), dtype=np.float32)
        vectors[box] = direct_unit_field(sub, force_order)
    else:
        raise ValueError(f"method must be 'auto', 'split', 'fft' or 'direct', got {method!r}")
    lo = np.array([sl.start for sl in box[::-1]], dtype=np.int64)  # (x0, y0, z0)
    charges = b.chs[:, ::-1] - 1 + lo
    return Field(
        vectors=vectors,
        divergence=unit_divergence_at(vectors, occ, b.pts, start),
        inside=occ,
        charges=charges.astype(np.int64),
        force_order=int(force_order),
        method=method,
    )


def _bounding_box(occ: np.ndarray) -> tuple[slice, slice, slice]:
    """Slices of the smallest box holding every object voxel (the whole grid if empty)."""
    b = occupied_bounds(np.ascontiguousarray(occ, dtype=bool))
    if b[0] < 0:
        return tuple(slice(0, n) for n in occ.shape)
    return tuple(slice(int(b[2 * a]), int(b[2 * a + 1])) for a in range(3))
