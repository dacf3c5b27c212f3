"""hullskel.worker.curve.field: charges, the FFT and direct-sum fields against the naive sum, divergence."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from hullskel.worker.curve import field as wf
from hullskel.worker.curve.field import charge_layer, repulsive_field
from naive_field import cylinder, naive_charges, naive_unit_field, random_blob, tube

MAX_DEG = 0.1  # the bound on the direction error
# the FFT form's transform libraries: ducc0 (the default when installed) and scipy's fallback
BACKENDS = ["scipy"] + (["ducc0"] if importlib.util.find_spec("ducc0") else [])


@pytest.fixture(params=BACKENDS)
def fft_backend(request):
    before = wf.set_fft_backend(request.param)
    yield request.param
    wf.set_fft_backend(before)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors (..., 3), robust near 0 (atan2 of cross and dot)."""
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1)))


def _cone(n: int, flip: bool) -> np.ndarray:
    """Mask of a cone along z over an 8 x 8 cross-section (wide end at z = 0 or n - 1)."""
    z, y, x = np.mgrid[:n, :8, :8].astype(float)
    r = 1.0 + 3.0 * ((n - 1 - z) if not flip else z) / (n - 1)
    return np.hypot(x - 3.5, y - 3.5) <= r


def shapes():
    occ_touch = np.zeros((9, 7, 8), bool)
    occ_touch[:, 2:5, :] = True  # touches four faces of the box: charges outside the grid
    return {
        "cylinder": cylinder(14, 3.0, 1)[0],
        "blob": random_blob((14, 12, 10), seed=3, fill=0.45),
        "tube": tube((12, 16, 11), (2, 2, 2), (8, 13, 9), 2.5),
        "touching": occ_touch,
        "voxel": np.pad(np.ones((1, 1, 1), bool), 2),
        "margins": np.pad(random_blob((10, 9, 8), seed=5, fill=0.4), ((3, 1), (0, 4), (2, 2))),
        # bounding boxes of 8 and 16 voxels: the FFT leaves a face layer to the direct sum
        "cone_up": tube((16, 8, 8), (3.5, 3.5, 0), (3.5, 3.5, 15), 3.6) & _cone(16, False),
        "cone_down": tube((16, 8, 8), (3.5, 3.5, 0), (3.5, 3.5, 15), 3.6) & _cone(16, True),
    }


@pytest.mark.parametrize("name", list(shapes()))
def test_charge_layer_matches_naive(name):
    occ = shapes()[name]
    got = np.argwhere(charge_layer(occ))[:, ::-1] - 1  # (x, y, z) in object voxels
    want = naive_charges(occ)
    assert {tuple(p) for p in got} == {tuple(p) for p in want.astype(int)}
    assert not (charge_layer(occ)[1:-1, 1:-1, 1:-1] & occ).any()  # charges are outside


@pytest.mark.parametrize("name", list(shapes()))
@pytest.mark.parametrize("method", ["fft", "split", "direct"])
def test_field_matches_naive_sum(name, method, fft_backend):
    occ = shapes()[name]
    ref = naive_unit_field(occ)
    f = repulsive_field(occ, method=method)
    assert f.method == method
    assert f.vectors.shape == occ.shape + (3,) and f.vectors.dtype == np.float32
    err = angle_deg(f.vectors[occ], ref[occ])
    assert err.max() < MAX_DEG, f"{name}/{method}: {err.max():.4f} deg"
    assert not f.vectors[~occ].any()  # zero outside the object
    norms = np.linalg.norm(f.vectors[occ], axis=-1)
    np.testing.assert_allclose(norms[np.linalg.norm(ref[occ], axis=-1) > 0], 1.0, atol=1e-5)


@pytest.mark.parametrize("order", [1, 2, 4, 5])
def test_other_force_orders(order):
    occ = shapes()["blob"]
    ref = naive_unit_field(occ, order)
    for method in ("fft", "direct"):
        f = repulsive_field(occ, force_order=order, method=method)
        assert angle_deg(f.vectors[occ], ref[occ]).max() < MAX_DEG


def test_float64_fft_is_tighter():
    occ = shapes()["blob"]
    ref = naive_unit_field(occ)
    f64 = repulsive_field(occ, method="fft", dtype="float64")
    # the float32 storage of the unit vectors bounds what any method can show
    assert angle_deg(f64.vectors[occ], ref[occ]).max() < 0.01


def test_fft_wraparound_is_corrected_exactly(fft_backend):
    # two blobs at opposite ends of a long box: a circular convolution makes each feel
    # the other through the wrap-around, and the aliased pairs' correction must undo it
    occ = np.zeros((40, 6, 6), bool)
    occ[1:4, 1:5, 1:5] = True
    occ[36:39, 1:5, 1:5] = True
    ref = naive_unit_field(occ)
    f = repulsive_field(occ, method="fft")
    assert angle_deg(f.vectors[occ], ref[occ]).max() < MAX_DEG
    box = occ[1:39, 1:5, 1:5]
    for padded in ((40, 8, 8), (76, 10, 10), (78, 12, 12)):  # n + 2 (wraps), 2n, 2n + 2
        got = wf.normalise_masked(*wf.fft_raw_field(box, padded=padded), box)
        assert angle_deg(got[box], ref[1:39, 1:5, 1:5][box]).max() < MAX_DEG, padded


@pytest.mark.parametrize("name", ["cone_up", "cone_down", "blob", "tube", "touching", "voxel"])
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_fft_is_exact_for_any_period(name, dtype, fft_backend):
    """Every even period from ``n + 2`` (most pairs aliased) through ``2n`` (only the
    pairs ``n`` apart, the symmetric table's ``L / 2`` entry) to ``2n + 2`` (none)."""
    occ = shapes()[name]
    ref = naive_unit_field(occ)
    tol = MAX_DEG if dtype == "float32" else 0.01
    n = np.array(occ.shape)
    for padded in (n + 2 + n % 2, 2 * n, 2 * n + 2, np.maximum(n + 2 + n % 2, (3 * n) // 4 * 2)):
        padded = tuple(int(v) for v in np.maximum(padded, n + 2 + n % 2))
        got = wf.normalise_masked(*wf.fft_raw_field(occ, dtype=dtype, padded=padded), occ)
        assert angle_deg(got[occ], ref[occ]).max() < tol, (name, padded)


def test_fft_lengths_come_from_a_fixed_ladder():
    ladder = wf.fft_lengths(128)
    assert all(v % 2 == 0 for v in ladder) and ladder[-1] >= 2 * 128 + 2
    for v in ladder:  # products of 2, 3 and 5: fast for pocketfft
        for p in (2, 3, 5):
            while v % p == 0:
                v //= p
        assert v == 1
    assert len([v for v in ladder if 64 <= v < 128]) == 5  # five steps an octave
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(12):  # human-like boxes at resolution 128: a tall column, varied widths
        occ = np.zeros((127, int(rng.integers(30, 70)), int(rng.integers(30, 70))), bool)
        occ[:, 5:-5, 5:-5] = rng.random(occ[:, 5:-5, 5:-5].shape) < 0.9
        plan = wf.fft_plan(occ)
        assert set(plan.padded) <= set(ladder)
        seen.add(plan.padded)
    assert len(seen) < 12


def test_octant_spectra_match_the_full_transform(fft_backend):
    """The DST/DCT octant is exactly ``-i`` times the rfftn of the symmetric table, with
    either library's DCT-I/DST-I (the spectra follow the backend)."""
    import scipy.fft as sfft

    for padded in ((16, 12, 10), (24, 8, 20)):
        for order in (3, 2):
            axes = []
            for length in padded:
                i = np.arange(length)
                axes.append(np.where(i <= length // 2, i, i - length).astype(np.float64))
            dz, dy, dx = np.meshgrid(*axes, indexing="ij")
            r2 = dx * dx + dy * dy + dz * dz
            w = np.divide(1.0, r2 ** (0.5 * (order + 1)), out=np.zeros_like(r2), where=r2 > 0)
            octant = wf._octant_spectra(padded, order, "float64")
            for c, (d, axis) in enumerate(((dx, 2), (dy, 1), (dz, 0))):
                table = d * w
                table[(slice(None),) * axis + (padded[axis] // 2,)] = 0.0  # odd: 0 at L / 2
                full = sfft.rfftn(table)
                assert np.abs(full.real).max() < 1e-12
                jz = np.arange(padded[0])
                jy = np.arange(padded[1])
                fz = np.minimum(jz, padded[0] - jz)
                fy = np.minimum(jy, padded[1] - jy)
                sz = np.where((jz > padded[0] // 2) & (c == 2), -1.0, 1.0)
                sy = np.where((jy > padded[1] // 2) & (c == 1), -1.0, 1.0)
                a = octant[c][fz][:, fy] * sz[:, None, None] * sy[None, :, None]
                np.testing.assert_allclose(-full.imag, a, atol=1e-12 * np.abs(a).max())


@pytest.mark.skipif("ducc0" not in BACKENDS, reason="ducc0 not installed")
def test_octant_spectra_float32_same_bits_either_backend():
    """The spectrum cache is not keyed by backend: ducc0's float32 tables must be
    scipy's bits (float64 within a few ulps)."""
    before = wf.set_fft_backend("scipy")
    try:
        for padded in ((48, 36, 40), (60, 24, 30), (240, 30, 64)):
            want32 = wf._octant_spectra(padded, 3, "float32")
            want64 = wf._octant_spectra(padded, 3, "float64")
            wf.set_fft_backend("ducc0")
            got32 = wf._octant_spectra(padded, 3, "float32")
            got64 = wf._octant_spectra(padded, 3, "float64")
            wf.set_fft_backend("scipy")
            np.testing.assert_array_equal(got32, want32)
            np.testing.assert_allclose(got64, want64, rtol=0, atol=1e-14 * np.abs(want64).max())
    finally:
        wf.set_fft_backend(before)


def _naive_kernel_spectrum(octant_c: np.ndarray, padded, c: int) -> np.ndarray:
    """``K_c = -i A_c`` on the whole ``(Lz, Ly, Lx // 2 + 1)`` half spectrum, unfolded from
    the octant by the symmetries the kernel table has (odd along axis ``c``, even along
    the others), one index at a time."""
    Lz, Ly, _ = padded
    hz, hy = Lz // 2, Ly // 2
    out = np.zeros((Lz, Ly, octant_c.shape[2]), dtype=np.complex128)
    for jz in range(Lz):
        for jy in range(Ly):
            fz, fy, s = jz, jy, 1.0
            if jz > hz:
                fz = Lz - jz
                s *= -1.0 if c == 2 else 1.0
            if jy > hy:
                fy = Ly - jy
                s *= -1.0 if c == 1 else 1.0
            out[jz, jy] = -1j * s * octant_c[fz, fy].astype(np.float64)
    return out


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_spectral_product_matches_the_unfolded_spectrum(dtype):
    """The fast fold-and-multiply (y-major, on float pairs) against the naive product with
    the unfolded spectrum; float32 to the bit (the same two real products)."""
    from hullskel.worker.curve._field_kernels import spectral_product

    rng = np.random.default_rng(4)
    cdtype = np.complex64 if dtype == "float32" else np.complex128
    for padded in ((16, 12, 10), (10, 14, 8)):
        octant = wf._octant_spectra(padded, 3, dtype)
        W = padded[2] // 2 + 1
        qhat = (rng.normal(size=(padded[0], padded[1], W)) * (1 + 1j)).astype(cdtype)
        qhat += (1j * rng.normal(size=qhat.shape)).astype(cdtype)
        for c in range(3):
            want = qhat.astype(np.complex128) * _naive_kernel_spectrum(octant[c], padded, c)
            y_major = np.ascontiguousarray(qhat.transpose(1, 0, 2))
            got = np.empty_like(y_major)
            spectral_product(y_major, octant[c], c, got)
            got = got.transpose(1, 0, 2)
            if dtype == "float32":  # each part is one float32 product, exactly rounded
                np.testing.assert_array_equal(got, want.astype(np.complex64))
            else:
                np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)


def test_forward_transform_is_the_zero_padded_rfftn(fft_backend):
    """``_forward`` (pruned, in place, y-major) against numpy's plain rfftn of ``q``
    zero-padded to the FFT lengths."""
    occ = shapes()["blob"]
    q = charge_layer(occ)
    for padded in ((24, 20, 16), (18, 16, 14)):
        big = np.zeros(padded)
        big[: q.shape[0], : q.shape[1], : q.shape[2]] = q
        want = np.fft.rfftn(big)
        got = wf._forward(q, padded, "float64", 1).transpose(1, 0, 2)
        np.testing.assert_allclose(got, want, atol=1e-9 * np.abs(want).max())


def _alias_pair_by_pair(pts, chs, h, L, order):
    """The wrapped pairs' correction summed pair by pair: for each charge at least half a
    period away along an axis, the true ``d / |d|^(n + 1)`` minus the wrapped one's."""
    want = np.zeros((len(pts), 3))
    for i, p in enumerate(pts):
        d = p - chs
        far = (np.abs(d) >= h).any(axis=1)
        d = d[far].astype(np.float64)
        want[i] = (d * ((d * d).sum(1) ** (-0.5 * (order + 1)))[:, None]).sum(0)
        w = np.where(d > h, d - L, np.where(d < -h, d + L, d))
        r2 = (w * w).sum(1)
        inv = np.divide(1.0, r2, out=np.zeros_like(r2), where=r2 > 0)
        t = w * (inv ** (0.5 * (order + 1)))[:, None]
        t[np.abs(d) == h] = 0.0  # the odd component's L / 2 entry
        want[i] -= t.sum(0)
    return want


def test_alias_correction_matches_pair_by_pair():
    """Force order 3 (the default, its own branch of the kernel), and the general-order
    branch (``force_order != 3``), runs that start mid-list included."""
    from hullskel.worker.curve._field_kernels import alias_correction

    occ = shapes()["blob"]
    q = charge_layer(occ)
    pts, chs = np.argwhere(occ) + 1, np.argwhere(q)
    cases = [(3, p) for p in ((16, 14, 12), (28, 24, 20), (16, 24, 12))]
    cases += [(n, p) for n in (1, 2, 5) for p in ((16, 14, 12), (16, 24, 12))]
    for order, padded in cases:
        L = np.array(padded)
        h = L // 2
        want = _alias_pair_by_pair(pts, chs, h, L, order)
        got = alias_correction(pts, chs, h, L, order)
        np.testing.assert_allclose(got, want, atol=1e-5 * np.abs(want).max())


def test_add_alias_correction_adds_the_rows_in_place():
    from hullskel.worker.curve._field_kernels import add_alias_correction, alias_correction

    occ = shapes()["blob"]
    q = charge_layer(occ)
    pts, chs = np.argwhere(occ) + 1, np.argwhere(q)
    L = np.array((16, 14, 12))
    corr = alias_correction(pts, chs, L // 2, L, 3)
    assert np.abs(corr).max() > 0
    for dtype in (np.float32, np.float64):
        base = np.random.default_rng(1).normal(size=(3,) + occ.shape).astype(dtype)
        fx, fy, fz = (b.copy() for b in base)
        add_alias_correction(fx, fy, fz, pts, chs, L // 2, L, 3)
        z, y, x = (pts[:, a] - 1 for a in range(3))
        for got, b, axis in ((fx, base[0], 2), (fy, base[1], 1), (fz, base[2], 0)):
            want = b.copy()
            want[z, y, x] += corr[:, axis].astype(dtype)
            np.testing.assert_array_equal(got, want)


def test_fft_backend_default_and_switch():
    """ducc0 when installed (unless HULLSKEL_FFT=scipy), and both give the same field."""
    import os

    want = "ducc0" if "ducc0" in BACKENDS and os.environ.get("HULLSKEL_FFT") != "scipy" else "scipy"
    assert wf.fft_backend() == want
    with pytest.raises(ValueError):
        wf.set_fft_backend("fftw")
    occ = shapes()["blob"]
    fields = {}
    for name in BACKENDS:
        before = wf.set_fft_backend(name)
        try:
            fields[name] = repulsive_field(occ, method="fft").vectors
        finally:
            wf.set_fft_backend(before)
    for name, v in fields.items():
        assert angle_deg(v[occ], fields["scipy"][occ]).max() < 0.01, name


def test_fft_threads_follow_numbas_cap():
    import numba

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)  # what a process-pool worker's NUMBA_NUM_THREADS gives
        assert wf._fft_workers() == 1
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        assert wf._fft_workers() == min(2, numba.config.NUMBA_NUM_THREADS)
    finally:
        numba.set_num_threads(before)


def _cores(shape):
    """A few core boxes of the split form: inner, one corner, one voxel, one slab."""
    nz, ny, nx = shape
    yield (1, 1, 1), (nz - 1, ny - 1, max(2, nx - 3))
    yield (0, 0, 0), (min(3, nz), min(2, ny), min(4, nx))
    yield (nz // 2, ny // 2, nx // 2), (nz // 2 + 1, ny // 2 + 1, nx // 2 + 1)
    yield (0, 0, nx // 3), (nz, ny, nx - nx // 3)


@pytest.mark.parametrize("name", ["blob", "tube", "touching", "margins", "cone_up"])
def test_split_form_is_exact_for_any_core(name):
    occ = shapes()[name]
    ref = naive_unit_field(occ)
    for core in _cores(occ.shape):
        fx, fy, fz = wf.split_raw_field(occ, core=core)
        got = wf.normalise_masked(fx, fy, fz, occ)
        assert angle_deg(got[occ], ref[occ]).max() < MAX_DEG, core


def _wide_figure() -> np.ndarray:
    """A T-shaped solid: a 40-voxel column with thin 3 x 3 arms reaching 50 voxels out."""
    occ = np.zeros((44, 12, 110), bool)
    occ[2:42, 2:10, 49:61] = True
    occ[30:33, 5:8, 2:108] = True
    return occ


def test_split_core_leaves_out_thin_arms_and_auto_takes_it(monkeypatch):
    monkeypatch.setattr(wf, "SPLIT_MIN_S", 0.0)  # a human-sized box is too slow a test
    occ = _wide_figure()
    lo, hi, cost = wf.split_core(occ)
    assert lo[2] > 30 and hi[2] < 80  # the core is about the column, not the arm span
    full = wf.fft_plan(occ).cost  # the whole box's FFT, with its aliased pairs
    assert cost < wf.SPLIT_GAIN * full
    assert wf.choose_method(occ) == "split"
    f = repulsive_field(occ)
    assert f.method == "split"
    ref = repulsive_field(occ, method="direct")
    assert angle_deg(f.vectors[occ], ref.vectors[occ]).max() < MAX_DEG


def test_prefix_sum_matches_float64_direct_sum():
    from hullskel.worker.curve._field_kernels import (
        SERIAL_MAX_PAIRS,
        direct_field_sum,
        prefix_field_sum32,
    )

    rng = np.random.default_rng(1)
    pts = rng.integers(0, 40, (4000, 3)).astype(np.float64)
    ch = rng.integers(-1, 41, (3000, 3)).astype(np.float64)
    counts = rng.integers(0, len(ch) + 1, len(pts))
    assert counts.sum() > SERIAL_MAX_PAIRS  # the parallel, chunked path
    got = prefix_field_sum32(pts, ch, counts, 3)
    for i in range(0, len(pts), 97):
        want = direct_field_sum(pts[i : i + 1], ch[: counts[i]], 3)[0]
        np.testing.assert_allclose(got[i], want, rtol=2e-4, atol=1e-6 * np.abs(want).max() + 1e-12)


def test_kernel_spectra_shared_by_boxes_with_the_same_lengths():
    blob = random_blob((20, 12, 10), seed=3, fill=0.45)
    plans = {n: wf.fft_plan(blob[:n]) for n in range(10, 21)}
    # boxes of other heights (as consecutive frames have) that take the same ladder
    # lengths: one kernel spectrum serves both
    n1, n2 = next(
        (i, j) for i in plans for j in plans if i < j and plans[i].padded == plans[j].padded
    )
    wf.clear_spectrum_cache()
    for occ in (blob[:n1], blob[:n2]):
        ref = naive_unit_field(occ)
        got = wf.normalise_masked(*wf.fft_raw_field(occ), occ)
        assert angle_deg(got[occ], ref[occ]).max() < MAX_DEG
    info = wf.spectrum_cache_info()
    assert info["misses"] == 1 and info["hits"] == 1


def test_kernel_spectra_cached_per_box():
    occ = shapes()["blob"]
    wf.clear_spectrum_cache()
    repulsive_field(occ, method="fft")
    repulsive_field(occ, method="fft")
    info = wf.spectrum_cache_info()
    assert info["misses"] == 1 and info["hits"] == 1


def test_warm_spectra_make_the_first_frame_a_hit():
    occ = shapes()["blob"]
    shape = wf.fft_shape(occ)
    wf.clear_spectrum_cache()
    assert wf.warm_spectra(shapes=[shape]) == 1
    assert wf.warm_spectra(shapes=[shape]) == 0  # already held
    info = wf.spectrum_cache_info()
    assert info["misses"] == 0 and info["entries"] == 1  # warming is not a frame's miss
    repulsive_field(occ, method="fft")
    assert wf.spectrum_cache_info()["hits"] == 1
    assert all(set(s) <= set(wf.fft_lengths(128)) for s in wf.COMMON_SHAPES[128])


def test_spectrum_cache_is_bounded_in_bytes(monkeypatch):
    cache = wf._SpectrumCache(max_bytes=3 * wf._octant_spectra((16, 16, 16), 3, "float32").nbytes)
    for n in (16, 18, 20, 24, 16):
        cache.get((n, 16, 16), 3, "float32")
    info = cache.info()
    assert info["bytes"] <= cache.max_bytes and info["entries"] == 2
    assert (info["hits"], info["misses"]) == (0, 5)  # the first 16 was dropped, then again


def test_divergence_is_central_difference_of_unit_field():
    occ = cylinder(16, 4.0, 1)[0]
    ref = naive_unit_field(occ)
    f = repulsive_field(occ)
    nz, ny, nx = occ.shape
    want = np.zeros(occ.shape)
    for z, y, x in np.argwhere(occ):
        if 0 < z < nz - 1 and 0 < y < ny - 1 and 0 < x < nx - 1:
            if all(
                occ[z + a, y + b, x + c]
                for a, b, c in [(0, 0, 1), (0, 0, -1), (0, 1, 0), (0, -1, 0), (1, 0, 0), (-1, 0, 0)]
            ):
                want[z, y, x] = 0.5 * (
                    ref[z, y, x + 1, 0] - ref[z, y, x - 1, 0]
                    + ref[z, y + 1, x, 1] - ref[z, y - 1, x, 1]
                    + ref[z + 1, y, x, 2] - ref[z - 1, y, x, 2]
                )  # fmt: skip
    np.testing.assert_allclose(f.divergence, want, atol=1e-4)
    # the grid-scanning kernel (the frozen bench copy's) gives the same central differences
    from hullskel.worker.curve._field_kernels import unit_divergence

    scan = unit_divergence(np.ascontiguousarray(ref, dtype=np.float32), occ)
    np.testing.assert_allclose(scan, want, atol=1e-5)
    # the axis is a sink: the most negative divergence lies on it
    z, y, x = np.unravel_index(np.argmin(f.divergence), occ.shape)
    assert abs(x - (nx - 1) / 2) <= 0.5 and abs(y - (ny - 1) / 2) <= 0.5


def test_auto_picks_by_size():
    sparse = np.zeros((48, 48, 48), bool)  # a short wire in a big box: few pairs
    sparse[20:30, 24, 24] = True
    assert wf.choose_method(sparse) == "direct"
    assert repulsive_field(sparse).method == "direct"
    big = np.zeros((128, 30, 60), bool)  # a human-sized solid: the FFT
    big[2:-2, 5:-5, 5:-5] = True
    assert wf.choose_method(big[2:-2, 5:-5, 5:-5]) == "fft"  # a solid box: nothing to split
    assert repulsive_field(big).method == "fft"


def test_deterministic_and_edge_cases():
    occ = shapes()["blob"]
    a, b = repulsive_field(occ, method="fft"), repulsive_field(occ, method="fft")
    assert np.array_equal(a.vectors, b.vectors) and np.array_equal(a.divergence, b.divergence)
    empty = repulsive_field(np.zeros((4, 5, 6), bool))
    assert not empty.vectors.any() and len(empty.charges) == 0
    with pytest.raises(ValueError):
        repulsive_field(np.zeros((4, 5), bool))
    with pytest.raises(ValueError):
        repulsive_field(occ, method="magic")
    with pytest.raises(ValueError):
        repulsive_field(occ, force_order=0)
