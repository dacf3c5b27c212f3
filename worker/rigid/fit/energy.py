"""The fit's energy, per camera in its own image, and its priors. No term reads the hull.

For each camera at one pyramid level (:class:`View`):

- ``E_out``: the projected outline of every capsule (both sides at four stations along
  the axis, and the two end caps) looked up in the distance transform of the silhouette's
  background (``cv2.distanceTransform``: 0 inside the silhouette, the distance to it
  outside; computed in a window around the silhouette, :data:`DT_MARGIN_PX`), bilinearly
  so that it has a gradient;
- ``E_cover``: silhouette pixels (an even subsample of the contour and of the interior) and
  their distance to the nearest projected capsule (closed form: distance to the projected
  axis segment less the projected radius, clipped at 0).

Residuals are in full-resolution pixels at every level. The robust losses are applied by
the solver (Huber on ``E_out``, Cauchy on ``E_cover``: ``solve.COVER_CAUCHY_PX``); the
priors (:func:`prior_residuals`) are in the same pixel-equivalent units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from hullskel.worker.rigid.fit.model import (
    LENGTH_PARAMS,
    LIMBS,
    N_PARAMS,
    SL_SPINE,
    BodyModel,
    Pose,
    cross,
)
from numba import njit

#: Outline stations along each capsule's axis (both sides at each) plus the two caps.
STATIONS = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
#: ``dt_out`` is computed in a window of the silhouette's box grown by this many
#: full-resolution px on each side (and as wide and high in every view of a level, so the
#: views stack), exact there; outside it, the lookup adds the distance to the window to
#: the value at its nearest window point (:func:`lookup_out`: an upper bound, with a
#: gradient towards the silhouette). The model's outline is that far out only in a
#: hypothesis far off, where the Huber loss is linear anyway. The distance transforms of
#: whole images were ~55 % of the views' making (~10 ms a frame, after the solver the
#: largest item); the windows are as high as the images at the usual framing, so this
#: saved ~25 % of it.
DT_MARGIN_PX = 48.0
#: Silhouette samples per camera (contour, interior) at a level (the default of
#: :func:`make_views`; ``solve.COARSE_SAMPLES`` on the coarse level).
N_CONTOUR, N_INTERIOR = 110, 40


@dataclass
class View:
    """One camera at one pyramid level: ``scale`` level px per image px."""

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    f: float
    scale: float
    dt_out: np.ndarray  # float32 (h, w) level px: distance to the silhouette, in `window`
    dt_in: np.ndarray  # float32 (h, w) level px: distance to the background
    samples: np.ndarray  # (S, 2) level px (x, y) of silhouette pixels
    #: ``(x0, y0, W, H)`` level px: ``dt_out`` covers the image from ``(x0, y0)`` on, the
    #: level's image is ``W`` x ``H`` (see :func:`lookup_out`); None: ``dt_out`` is the
    #: whole image.
    window: np.ndarray | None = None

    def win(self) -> np.ndarray:
        """``window`` as a float array (the whole image where it is None)."""
        if self.window is not None:
            return np.asarray(self.window, dtype=np.float64)
        h, w = self.dt_out.shape
        return np.array([0.0, 0.0, w, h])


def level_masks(
    silhouettes: dict[str, np.ndarray],
    scale: float,
    fill_holes: int | None = 0,
    halves: dict | None = None,
) -> dict[str, np.ndarray]:
    """The silhouettes (bool, full resolution) resampled to ``scale``.

    ``fill_holes``: background holes of at most this many full-resolution px enclosed by
    the silhouette are filled, as the carve fills them (``params.fill_holes``; None: the
    carve's default share of the image, ``hullskel.worker.hull.carve.HOLE_FRACTION``; 0:
    none); done at the level's resolution, where it costs a quarter or less of the full
    image's. ``halves``: a dict that keeps each silhouette's half-resolution area means
    (uint8), which the 1/2 level and the first halving of the 1/4 level share: pass the
    same dict for both levels of one frame (the masks are the same as without)."""
    from hullskel.worker.hull.carve import HOLE_FRACTION, fill_silhouette_holes

    out = {}
    for name, sil in silhouettes.items():
        m = np.ascontiguousarray(sil, dtype=bool)
        if scale != 1.0:
            w = max(int(round(m.shape[1] * scale)), 8)
            h = max(int(round(m.shape[0] * scale)), 8)
            if scale == 0.25 and m.shape[1] == 4 * w and m.shape[0] == 4 * h:
                # two halvings: OpenCV's area resize has a fast path for halving only
                # (~10x faster than one quartering); the means of the 2x2 means are the
                # 4x4 means, up to the uint8 rounding between them
                m = _half_means(m, name, halves)
            elif scale == 0.5 and m.shape[1] == 2 * w and m.shape[0] == 2 * h:
                m = _half_means(m, name, halves)
            else:
                m = m.view(np.uint8) * np.uint8(255)
            if m.shape != (h, w):
                m = cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA)
            m = m > 127
        if fill_holes != 0 and m.any():
            full = HOLE_FRACTION * sil.size if fill_holes is None else float(fill_holes)
            # in the silhouette's box grown by a background rim, which every hole lies in
            # and every background path out of the box crosses (the same fill as the whole
            # image's, at a fraction of its flood fill)
            x, y, bw, bh = cv2.boundingRect(m.view(np.uint8))
            y0, y1 = max(y - 1, 0), min(y + bh + 1, m.shape[0])
            x0, x1 = max(x - 1, 0), min(x + bw + 1, m.shape[1])
            m = m.copy()
            m[y0:y1, x0:x1] = fill_silhouette_holes(
                m[y0:y1, x0:x1], max(int(full * scale * scale), 1)
            )
        out[name] = m
    return out


def _half_means(m: np.ndarray, name: str, halves: dict | None) -> np.ndarray:
    """uint8 2x2 area means (0..255) of bool mask ``m``, kept in ``halves`` by ``name``."""
    if halves is not None and name in halves and halves[name][0] is m:
        return halves[name][1]
    half = cv2.resize(
        m.view(np.uint8) * np.uint8(255),
        (m.shape[1] // 2, m.shape[0] // 2),
        interpolation=cv2.INTER_AREA,
    )
    if halves is not None:
        halves[name] = (m, half)
    return half


class ViewList(list):
    """:func:`make_views`' answer: a list of :class:`View` that also carries them packed
    for the kernels that take every view in one call (``packed``, see
    :func:`pack_views`; None: the per-view kernels). One call instead of one per view
    saves the per-call cost of a compiled kernel's ~17 arguments and the joining of the
    per-view arrays: ~4 us a view, 3-7 % of an evaluation, ~40 evaluations a frame."""

    packed: tuple | None = None


def pack_views(views: list[View]) -> tuple | None:
    """The views stacked for :func:`_views_kernel` and ``jacobian._views_normal_kernel``:
    ``(K (V, 3, 3), dist (V, 8), R (V, 3, 3), t (V, 3), f (V,), scale (V,), dt_out
    (V, h, w) float32, windows (V, 4), samples (V, S, 2) level px, zero-padded, sample
    counts (V,))``; None where the views' windows or distortion vectors differ in size,
    or no view. The views' ``dt_out`` become views into the stack (no second copy)."""
    if not views or len({v.dt_out.shape for v in views}) != 1:
        return None
    if {np.asarray(v.dist).shape for v in views} != {(8,)}:
        return None
    V = len(views)
    S = max(len(v.samples) for v in views)
    samples = np.zeros((V, S, 2))
    nsm = np.empty(V, np.int64)
    for i, v in enumerate(views):
        samples[i, : len(v.samples)] = v.samples
        nsm[i] = len(v.samples)
    dts = np.stack([np.asarray(v.dt_out, np.float32) for v in views])
    for i, v in enumerate(views):
        v.dt_out = dts[i]
    return (
        np.stack([np.asarray(v.K, np.float64) for v in views]),
        np.stack([np.asarray(v.dist, np.float64) for v in views]),
        np.stack([np.asarray(v.R, np.float64) for v in views]),
        np.stack([np.asarray(v.t, np.float64).reshape(3) for v in views]),
        np.array([v.f for v in views], np.float64),
        np.array([v.scale for v in views], np.float64),
        dts,
        np.stack([v.win() for v in views]),
        samples,
        nsm,
    )


def make_views(
    rig,
    silhouettes: dict[str, np.ndarray],
    scale: float,
    inner: bool = True,
    fill_holes: int | None = 0,
    n_samples: tuple[int, int] = (N_CONTOUR, N_INTERIOR),
    halves: dict | None = None,
) -> list[View]:
    """Views of every camera that has a silhouette, at ``scale`` (0.25, 0.5, 1).
    ``inner``: also the distance transform inside the silhouette (``dt_in``, only the
    radius estimate reads it; without, a 1x1 zero). ``fill_holes``: as
    :func:`level_masks`. ``n_samples``: the silhouette samples (contour, interior) each
    view's ``E_cover`` takes, evenly spaced (at most; fewer where there are fewer
    pixels). ``halves``: as :func:`level_masks` (one dict for the levels of a frame).
    Returns a :class:`ViewList`."""
    views = ViewList()
    masks = level_masks(
        {c.name: silhouettes[c.name] for c in rig.cameras if c.name in silhouettes},
        scale, fill_holes, halves,
    )  # fmt: skip
    cams = [c for c in rig.cameras if c.name in masks and masks[c.name].any()]
    boxes = {c.name: cv2.boundingRect(masks[c.name].view(np.uint8)) for c in cams}
    # one window size for the level (the views stack): the largest box, grown
    margin = int(math.ceil(DT_MARGIN_PX * scale))
    ww = max((b[2] for b in boxes.values()), default=0) + 2 * margin
    wh = max((b[3] for b in boxes.values()), default=0) + 2 * margin
    for cam in cams:
        m = masks[cam.name]
        m8 = m.view(np.uint8)
        H_, W_ = m8.shape
        x, y, bw, bh = boxes[cam.name]
        # the window holds the box (so the transform in it is exact: all of the
        # silhouette is inside), centred on it, inside the image
        cw, ch = min(ww, W_), min(wh, H_)
        wx = min(max(x - (cw - bw) // 2, 0), W_ - cw)
        wy = min(max(y - (ch - bh) // 2, 0), H_ - ch)
        dt_out = cv2.distanceTransform(
            1 - m8[wy : wy + ch, wx : wx + cw], cv2.DIST_L2, cv2.DIST_MASK_PRECISE
        )
        # the silhouette's bounding box grown by one pixel: every pixel of its rim is
        # background, so the distance to the background of any pixel inside is found
        # inside it (the nearest background pixel clamped to the box is as near, and is
        # background): the transform of the crop, pasted into zeros, is the whole image's
        x0, y0 = max(x - 1, 0), max(y - 1, 0)
        x1, y1 = min(x + bw + 1, m8.shape[1]), min(y + bh + 1, m8.shape[0])
        crop = m8[y0:y1, x0:x1]
        if inner:
            dt_in = np.zeros(m8.shape, np.float32)
            dt_in[y0:y1, x0:x1] = cv2.distanceTransform(crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        else:
            dt_in = np.zeros((1, 1), np.float32)
        contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cpts = np.concatenate([c.reshape(-1, 2) for c in contours], axis=0).astype(np.float64)
        cpts = cpts[np.linspace(0, len(cpts) - 1, min(n_samples[0], len(cpts))).astype(int)]
        # (x, y) in row-major order, as np.nonzero's, at a quarter of its cost
        nz = cv2.findNonZero(crop).reshape(-1, 2)
        pick = np.linspace(0, len(nz) - 1, min(n_samples[1], len(nz))).astype(int)
        ipts = (nz[pick] + np.array([x0, y0])).astype(np.float64)
        views.append(
            View(
                K=cam.K,
                dist=cam.dist,
                R=cam.R,
                t=cam.t,
                f=0.5 * float(cam.K[0, 0] + cam.K[1, 1]),
                scale=float(scale),
                dt_out=dt_out.astype(np.float32, copy=False),
                dt_in=dt_in.astype(np.float32, copy=False),
                samples=np.concatenate([cpts, ipts], axis=0),
                window=np.array([wx, wy, W_, H_], np.float64),
            )
        )
    views.packed = pack_views(views)
    return views


def project(v: View, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points ``(..., 3)`` -> level pixels ``(..., 2)`` and depth ``(...)`` (OpenCV
    model with distortion; pixel centres as in OpenCV at every level)."""
    xc = X @ v.R.T + v.t
    z = np.maximum(xc[..., 2], 1e-6)
    x, y = xc[..., 0] / z, xc[..., 1] / z
    d = v.dist
    if np.any(d):
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        r2 = x * x + y * y
        rad = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        x, y = (
            x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
        )
    K = v.K
    u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
    w = K[1, 1] * y + K[1, 2]
    s = v.scale
    return np.stack([(u + 0.5) * s - 0.5, (w + 0.5) * s - 0.5], axis=-1), z


def bilinear(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``img`` at ``pts`` (..., 2) (x, y), clamped to the image, bilinear."""
    h, w = img.shape
    x = np.clip(pts[..., 0], 0.0, w - 1.001)
    y = np.clip(pts[..., 1], 0.0, h - 1.001)
    x0, y0 = x.astype(np.intp), y.astype(np.intp)
    fx, fy = x - x0, y - y0
    i00 = img[y0, x0]
    i01 = img[y0, x0 + 1]
    i10 = img[y0 + 1, x0]
    i11 = img[y0 + 1, x0 + 1]
    return (i00 * (1 - fx) + i01 * fx) * (1 - fy) + (i10 * (1 - fx) + i11 * fx) * fy


def lookup_out(v: View, pts: np.ndarray) -> np.ndarray:
    """``v.dt_out`` at level px ``pts`` (..., 2) (x, y), bilinear: clamped to the image
    (as :func:`bilinear`), then, outside ``v.window``, the value at the nearest window
    point plus the distance to it (an upper bound of the distance to the silhouette)."""
    x0, y0, W, H = v.win()
    h, w = v.dt_out.shape
    x = np.clip(pts[..., 0], 0.0, W - 1.001) - x0
    y = np.clip(pts[..., 1], 0.0, H - 1.001) - y0
    xq, yq = np.clip(x, 0.0, w - 1.001), np.clip(y, 0.0, h - 1.001)
    q = np.stack([xq, yq], axis=-1)
    return bilinear(v.dt_out, q) + np.sqrt((x - xq) ** 2 + (y - yq) ** 2)


def projected_capsules(v: View, model: BodyModel, pose: Pose):
    """Level-px ends ``(B, K, 2)`` and radii ``(B, K)`` of every capsule in view ``v``."""
    ua, za = project(v, pose.a)
    ub, zb = project(v, pose.b)
    k = v.f * v.scale
    return ua, ub, k * model.radii[:, 0] / za, k * model.radii[:, 1] / zb


def outline_points(ua, ub, ra, rb) -> np.ndarray:
    """``(B, K, 2 * len(STATIONS) + 2, 2)``: both sides of each capsule at the stations and
    its two caps."""
    ab = ub - ua
    n = np.linalg.norm(ab, axis=-1, keepdims=True)
    u = np.where(n > 1e-6, ab / np.maximum(n, 1e-6), np.array([1.0, 0.0]))
    nor = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    t = STATIONS[None, None, :, None]
    c = ua[:, :, None] + t * ab[:, :, None]
    r = (ra[:, :, None] + STATIONS[None, None] * (rb - ra)[:, :, None])[..., None]
    left = c + r * nor[:, :, None]
    right = c - r * nor[:, :, None]
    caps = np.stack([ua - ra[..., None] * u, ub + rb[..., None] * u], axis=2)
    return np.concatenate([left, right, caps], axis=2)


def capsule_distance(pts: np.ndarray, ua, ub, ra, rb) -> np.ndarray:
    """Distance ``(B, S)`` of level-px points ``(S, 2)`` to the union of the projected
    capsules (0 inside)."""
    return _capsule_distance_kernel(
        np.ascontiguousarray(pts, dtype=np.float64),
        np.ascontiguousarray(ua, dtype=np.float64),
        np.ascontiguousarray(ub, dtype=np.float64),
        np.ascontiguousarray(ra, dtype=np.float64),
        np.ascontiguousarray(rb, dtype=np.float64),
    )


@njit(cache=True)
def _capsule_distance_kernel(pts, ua, ub, ra, rb):  # pragma: no cover - compiled
    B, K = ua.shape[0], ua.shape[1]
    S = pts.shape[0]
    out = np.empty((B, S))
    for b in range(B):
        for s in range(S):
            px, py = pts[s, 0], pts[s, 1]
            best = 1e30
            for k in range(K):
                ax, ay = ua[b, k, 0], ua[b, k, 1]
                dx, dy = ub[b, k, 0] - ax, ub[b, k, 1] - ay
                qx, qy = px - ax, py - ay
                den = dx * dx + dy * dy
                t = (qx * dx + qy * dy) / den if den > 1e-9 else 0.0
                t = min(max(t, 0.0), 1.0)
                ex, ey = qx - t * dx, qy - t * dy
                d = math.sqrt(ex * ex + ey * ey) - (ra[b, k] + t * (rb[b, k] - ra[b, k]))
                if d < best:
                    best = d
            out[b, s] = best if best > 0.0 else 0.0
    return out


def image_residuals(model: BodyModel, views: list[View], pose: Pose) -> tuple[np.ndarray, int]:
    """``(B, N)`` image residuals (full-res px) and how many of them are ``E_out``'s.

    One compiled kernel per view (:func:`_view_kernel`); :func:`image_residuals_numpy` is
    its vectorised NumPy twin (the tests hold them equal)."""
    a = np.ascontiguousarray(pose.a)
    b = np.ascontiguousarray(pose.b)
    radii = np.ascontiguousarray(model.radii)
    # capsules of rows 1.. that are those of row 0 (a finite-difference row that moves one
    # limb leaves the other capsules bit for bit): their work is row 0's, copied
    same = np.all(a == a[:1], axis=2) & np.all(b == b[:1], axis=2)
    same[0] = False
    packed = getattr(views, "packed", None)
    if packed is not None:  # every view in one call
        return _views_kernel(*packed, a, b, radii, STATIONS, same), n_outline(views, model)
    outs, covs = [], []
    for v in views:
        o, c = _view_kernel(
            v.K, v.dist, v.R, v.t, v.f, v.scale, v.dt_out, v.win(), v.samples, a, b, radii,
            STATIONS, same,
        )  # fmt: skip
        outs.append(o)
        covs.append(c)
    out = np.concatenate(outs, axis=1)
    return np.concatenate([out, *covs], axis=1), out.shape[1]


def image_residuals_numpy(
    model: BodyModel, views: list[View], pose: Pose
) -> tuple[np.ndarray, int]:
    """The NumPy twin of :func:`image_residuals` (same residuals, same order)."""
    outs, covs = [], []
    for v in views:
        ua, ub, ra, rb = projected_capsules(v, model, pose)
        pts = outline_points(ua, ub, ra, rb)
        B = pts.shape[0]
        outs.append(lookup_out(v, pts).reshape(B, -1) / v.scale)
        covs.append(capsule_distance(v.samples, ua, ub, ra, rb) / v.scale)
    out = np.concatenate(outs, axis=1)
    return np.concatenate([out, *covs], axis=1), out.shape[1]


@njit(cache=True)
def _project1(K, dist, R, t, s, x, y, z):  # pragma: no cover - compiled
    xc = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
    yc = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
    zc = max(R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2], 1e-6)
    xn, yn = xc / zc, yc / zc
    k1, k2, p1, p2, k3, k4, k5, k6 = (
        dist[0],
        dist[1],
        dist[2],
        dist[3],
        dist[4],
        dist[5],
        dist[6],
        dist[7],
    )
    r2 = xn * xn + yn * yn
    rad = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = xn * rad + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * rad + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    w = K[1, 1] * yd + K[1, 2]
    return (u + 0.5) * s - 0.5, (w + 0.5) * s - 0.5, zc


@njit(cache=True)
def _lookup1(dt, win, x, y):  # pragma: no cover - compiled
    """:func:`lookup_out` at one point: ``dt`` the window's transform, ``win`` its
    ``(x0, y0, W, H)``."""
    x = min(max(x, 0.0), win[2] - 1.001) - win[0]
    y = min(max(y, 0.0), win[3] - 1.001) - win[1]
    h, w = dt.shape
    xq = min(max(x, 0.0), w - 1.001)
    yq = min(max(y, 0.0), h - 1.001)
    ex, ey = x - xq, y - yq
    return _bilinear1(dt, xq, yq) + math.sqrt(ex * ex + ey * ey)


@njit(cache=True)
def _bilinear1(img, x, y):  # pragma: no cover - compiled
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.001)
    y = min(max(y, 0.0), h - 1.001)
    x0, y0 = int(x), int(y)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bot = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bot * fy


@njit(cache=True)
def _view_kernel(
    K, dist, R, t, f, s, dt, win, samples, A, Bc, radii, stations, same
):  # pragma: no cover
    B, nk = A.shape[0], A.shape[1]
    ns = stations.shape[0]
    nsm = samples.shape[0]
    per = 2 * ns + 2
    out = np.empty((B, nk * per))
    cov = np.empty((B, nsm))
    ua = np.empty((nk, 2))
    ab = np.empty((nk, 2))
    ra = np.empty(nk)
    rb = np.empty(nk)
    d0 = np.empty((nsm, nk))  # row 0's distance of every sample to every capsule
    mid = np.empty((nk, 2))
    reach = np.empty(nk)  # no point of capsule k is farther than this from mid[k]
    fs = f * s
    anysame = False
    for b in range(B):
        for k in range(nk):
            anysame = anysame or same[b, k]
    for b in range(B):
        for k in range(nk):
            if same[b, k]:
                for i in range(per):
                    out[b, k * per + i] = out[0, k * per + i]
                continue
            ax, ay, za = _project1(K, dist, R, t, s, A[b, k, 0], A[b, k, 1], A[b, k, 2])
            bx, by, zb = _project1(K, dist, R, t, s, Bc[b, k, 0], Bc[b, k, 1], Bc[b, k, 2])
            ua[k, 0], ua[k, 1] = ax, ay
            dx, dy = bx - ax, by - ay
            ab[k, 0], ab[k, 1] = dx, dy
            r0 = fs * radii[k, 0] / za
            r1 = fs * radii[k, 1] / zb
            ra[k], rb[k] = r0, r1
            n = math.sqrt(dx * dx + dy * dy)
            mid[k, 0], mid[k, 1] = ax + 0.5 * dx, ay + 0.5 * dy
            reach[k] = 0.5 * n + max(r0, r1, 0.0) + 1e-6
            if n > 1e-6:
                ux, uy = dx / n, dy / n
            else:
                ux, uy = 1.0, 0.0
            nx, ny = -uy, ux
            base = k * per
            for i in range(ns):
                ti = stations[i]
                cx, cy = ax + ti * dx, ay + ti * dy
                r = r0 + ti * (r1 - r0)
                out[b, base + i] = _lookup1(dt, win, cx + r * nx, cy + r * ny) / s
                out[b, base + ns + i] = _lookup1(dt, win, cx - r * nx, cy - r * ny) / s
            out[b, base + 2 * ns] = _lookup1(dt, win, ax - r0 * ux, ay - r0 * uy) / s
            out[b, base + 2 * ns + 1] = _lookup1(dt, win, bx + r1 * ux, by + r1 * uy) / s
        kb = 0  # the nearest capsule of the sample before: the contour's next is likely near it
        for j in range(nsm):
            px, py = samples[j, 0], samples[j, 1]
            if not anysame:
                # the exact skips below, with a near ``best`` from the first capsule tried;
                # a covered sample is done (its residual is 0 whichever capsule covers it)
                best = _capsule_d(
                    px, py, ua[kb, 0], ua[kb, 1], ab[kb, 0], ab[kb, 1], ra[kb], rb[kb]
                )  # fmt: skip
                k0 = kb
                for k in range(nk):
                    if best <= 0.0:
                        break
                    if k == k0:
                        continue
                    # exact skip: every point of the capsule is over best away
                    lim = best + reach[k]
                    mx, my = px - mid[k, 0], py - mid[k, 1]
                    if mx * mx + my * my > lim * lim:
                        continue
                    d = _capsule_d(px, py, ua[k, 0], ua[k, 1], ab[k, 0], ab[k, 1], ra[k], rb[k])
                    if d < best:
                        best = d
                        kb = k
                cov[b, j] = (best if best > 0.0 else 0.0) / s
                continue
            best = 1e30
            for k in range(nk):
                if same[b, k]:
                    if d0[j, k] < best:
                        best = d0[j, k]
                    continue
                d = _capsule_d(px, py, ua[k, 0], ua[k, 1], ab[k, 0], ab[k, 1], ra[k], rb[k])
                if b == 0:
                    d0[j, k] = d
                if d < best:
                    best = d
            cov[b, j] = (best if best > 0.0 else 0.0) / s
    return out, cov


@njit(cache=True)
def _capsule_d(px, py, ax, ay, dx, dy, r0, r1):  # pragma: no cover - compiled
    """Signed distance (level px, < 0 inside) of point ``(px, py)`` to the projected
    capsule from ``(ax, ay)`` along ``(dx, dy)`` with radii ``r0`` .. ``r1``."""
    qx, qy = px - ax, py - ay
    den = dx * dx + dy * dy
    tt = (qx * dx + qy * dy) / den if den > 1e-9 else 0.0
    tt = min(max(tt, 0.0), 1.0)
    ex, ey = qx - tt * dx, qy - tt * dy
    return math.sqrt(ex * ex + ey * ey) - (r0 + tt * (r1 - r0))


@njit(cache=True)
def _views_kernel(
    Ks, dists, Rs, ts, fs, ss, dts, wins, samples, nsm, A, Bc, radii, stations, same
):  # pragma: no cover - compiled
    """:func:`_view_kernel` of every view of :func:`pack_views`, into one ``(B, N)``
    array in :func:`image_residuals`' order (every view's ``E_out``, then every view's
    ``E_cover``)."""
    V = Ks.shape[0]
    B, nk = A.shape[0], A.shape[1]
    n = nk * (2 * stations.shape[0] + 2)
    out = np.empty((B, V * n + nsm.sum()))
    off = V * n
    for v in range(V):
        o, c = _view_kernel(
            Ks[v], dists[v], Rs[v], ts[v], fs[v], ss[v], dts[v], wins[v],
            samples[v, : nsm[v]], A, Bc, radii, stations, same,
        )  # fmt: skip
        out[:, v * n : (v + 1) * n] = o
        out[:, off : off + nsm[v]] = c
        off += nsm[v]
    return out


#: Prior weights, px-equivalents: per radian of a joint rotation away from the start, per
#: unit (sine) of a joint-limit violation.
W_REG, W_KNEE, W_HIP, W_TWIST, W_HEAD = 4.0, 60.0, 40.0, 40.0, 40.0
#: ... but the spine's bend and twist (the chest on the pelvis, ``SL_SPINE``) per radian
#: from the start: with ``W_REG`` the fit tilted the pelvis under a still chest to fit the
#: buttocks with the thighs (dev MakeHuman, clean: the fitted torso 33 mm further forward
#: of the hips than the truth's, the rigid stage's 2 mm). Dev split: MakeHuman 24.8 / 36.1
#: / 73.0 / 86.1 mm (clean 7, noise 7, 4 cameras, hard) -> 25.7 / 34.4 / 68.2 / 65.0, with
#: given lengths clean 23.9 -> 17.9; the generator's groups 0.2-2.1 mm better but hard
#: (35.9 -> 36.8); 20 and 150 about as good, 400 worse on hard.
W_SPINE = 60.0
#: Free segment lengths: px-equivalents per unit of relative change from the model's
#: length (the given one; free, the anthropometric prior with the limbs and the trunk
#: measured on the rigid joints, ``solve.measured_lengths``). The trunk segments
#: (``W_LEN_TRUNK``) each on its own: held hard where the joints lie deep in the trunk
#: (torso_hip: with less, the pelvis widened into silhouette noise, +10-25 %; torso_neck:
#: grew 10 % with the arms raised over the head); each limb's two bones by their mean change (``W_LIMB_TOTAL``: weak, the
#: silhouettes see the limb's end: a 10 % longer arm moves the hand by 5-8 px in every
#: view) and their difference (``W_LIMB_SPLIT``: strong, a straight limb does not show
#: where along it the knee or elbow is: with 15, straight legs sent the knee to the
#: bound). Tuned on the dev split (generator, MakeHuman).
W_LEN_TRUNK = {"torso_neck": 150.0, "neck_head": 20.0, "torso_hip": 300.0, "neck_shoulder": 30.0}
W_LIMB_TOTAL, W_LIMB_SPLIT = 15.0, {"leg": 300.0, "arm": 300.0}


def _length_prior_matrix() -> np.ndarray:
    """(n, 8) rows of the length prior's residuals in the relative changes ``s``."""
    names = list(LENGTH_PARAMS)
    rows = []
    for name, w in W_LEN_TRUNK.items():
        r = np.zeros(len(names))
        r[names.index(name)] = w
        rows.append(r)
    for limb, a, b in (("leg", "hip_knee", "knee_ankle"), ("arm", "shoulder_elbow", "elbow_wrist")):
        for w, sg in ((W_LIMB_TOTAL, 1.0), (W_LIMB_SPLIT[limb], -1.0)):
            r = np.zeros(len(names))
            r[names.index(a)], r[names.index(b)] = 0.5 * w, 0.5 * sg * w
            rows.append(r)
    return np.array(rows)


W_LEN = _length_prior_matrix()
#: Relative length change beyond which a hinge (:data:`W_LEN_BOUND` px per unit) holds
#: it: a length outside 0.65..1.35 of the model's (the prior, or the rigid stage's
#: measurement, itself within ``solve.MEASURED_CLIP`` of the prior) is not this body's.
LEN_BOUND, W_LEN_BOUND = 0.35, 500.0


def prior_residuals(model: BodyModel, theta: np.ndarray, pose: Pose) -> np.ndarray:
    """``(B, n)`` soft priors: a weak pull of the joint rotations to the start (a firmer one of
    the spine's, :data:`W_SPINE`; and, with
    free lengths, of the lengths to the model's, within :data:`LEN_BOUND`), knees that
    bend backwards only, thighs not far behind the pelvis, a spine twist under ~40 deg, the
    head above the neck. Soft (hinges) so the solver never stalls on a clamp.

    Compiled (:func:`_prior_kernel`: the NumPy version cost ~10 % of a fit in call
    overhead); :func:`prior_residuals_numpy` is its twin."""
    th = np.ascontiguousarray(np.atleast_2d(np.asarray(theta, dtype=np.float64)))
    (u1l, u2l), (u1r, u2r) = pose.dirs[LIMBS[0][0]], pose.dirs[LIMBS[1][0]]
    return _prior_kernel(
        th, u1l, u2l, u1r, u2r, pose.left_p, pose.fwd_p, pose.twist, pose.dirs["head"][0],
        pose.up_c, W_LEN,
        np.array([W_REG, W_KNEE, W_HIP, W_TWIST, W_HEAD, LEN_BOUND, W_LEN_BOUND, W_SPINE]),
    )  # fmt: skip


@njit(cache=True)
def _prior_kernel(
    th, u1l, u2l, u1r, u2r, left_p, fwd_p, twist, d_head, up_c, wlen, w
):  # pragma: no cover - compiled
    B, P = th.shape
    nl = P - 27
    nr = 21 + (wlen.shape[0] + nl if nl > 0 else 0) + 6
    out = np.empty((B, nr))
    for b in range(B):
        i = 0
        for k in range(6, 27):
            out[b, i] = (w[7] if k < 9 else w[0]) * th[b, k]  # 6..8: SL_SPINE
            i += 1
        if nl > 0:
            for r in range(wlen.shape[0]):
                acc = 0.0
                for k in range(nl):
                    acc += wlen[r, k] * th[b, 27 + k]
                out[b, i] = acc
                i += 1
            for k in range(nl):
                out[b, i] = w[6] * max(abs(th[b, 27 + k]) - w[5], 0.0)
                i += 1
        for leg in range(2):
            u1 = u1l[b] if leg == 0 else u1r[b]
            u2 = u2l[b] if leg == 0 else u2r[b]
            cx = u1[1] * u2[2] - u1[2] * u2[1]
            cy = u1[2] * u2[0] - u1[0] * u2[2]
            cz = u1[0] * u2[1] - u1[1] * u2[0]
            bend = cx * left_p[b, 0] + cy * left_p[b, 1] + cz * left_p[b, 2]
            out[b, i] = w[1] * max(-bend - 0.05, 0.0)
            fw = u1[0] * fwd_p[b, 0] + u1[1] * fwd_p[b, 1] + u1[2] * fwd_p[b, 2]
            out[b, i + 1] = w[2] * max(-fw - 0.5, 0.0)
            i += 2
        out[b, i] = w[3] * max(abs(twist[b]) - 0.7, 0.0)
        hu = d_head[b, 0] * up_c[b, 0] + d_head[b, 1] * up_c[b, 1] + d_head[b, 2] * up_c[b, 2]
        out[b, i + 1] = w[4] * max(-hu, 0.0)
    return out


def prior_residuals_numpy(model: BodyModel, theta: np.ndarray, pose: Pose) -> np.ndarray:
    """The NumPy twin of :func:`prior_residuals` (same residuals, same order)."""
    th = np.atleast_2d(theta)
    res = [W_SPINE * th[:, SL_SPINE], W_REG * th[:, SL_SPINE.stop : N_PARAMS]]
    if th.shape[1] > N_PARAMS:  # free lengths: a pull to the given ones, and bounds
        s = th[:, N_PARAMS:]
        res.append(s @ W_LEN.T)
        res.append(W_LEN_BOUND * np.maximum(np.abs(s) - LEN_BOUND, 0.0))
    for name, *_ in LIMBS[:2]:
        u1, u2 = pose.dirs[name]
        bend = np.sum(cross(u1, u2) * pose.left_p, axis=-1)  # > 0: bends backwards
        res.append(W_KNEE * np.maximum(-bend - 0.05, 0.0)[:, None])
        res.append(W_HIP * np.maximum(-np.sum(u1 * pose.fwd_p, axis=-1) - 0.5, 0.0)[:, None])
    res.append(W_TWIST * np.maximum(np.abs(pose.twist) - 0.7, 0.0)[:, None])
    d_head = pose.dirs["head"][0]
    res.append(W_HEAD * np.maximum(-np.sum(d_head * pose.up_c, axis=-1), 0.0)[:, None])
    return np.concatenate(res, axis=1)


def n_outline(views: list[View], model: BodyModel) -> int:
    """How many of :func:`residuals`' image residuals are ``E_out``'s (the outline's
    points: every capsule's in every view; ``E_cover``'s follow them)."""
    return len(views) * len(model.radii) * (2 * len(STATIONS) + 2)


def residuals(model: BodyModel, views: list[View], theta: np.ndarray) -> tuple[np.ndarray, int]:
    """All residuals ``(B, N)`` of parameter vectors ``(B, P)``: image ones first (robust
    loss), then the priors; returns also the number of image residuals."""
    pose = model.pose(theta)
    img, _ = image_residuals(model, views, pose)
    return np.concatenate([img, prior_residuals(model, theta, pose)], axis=1), img.shape[1]


def render_mask(model: BodyModel, theta: np.ndarray, cam, scale: float = 1.0) -> np.ndarray:
    """The model's silhouette in camera ``cam`` (bool, the camera's size): pixels inside a
    projected capsule. For tests and pictures."""
    v = View(
        K=cam.K,
        dist=cam.dist,
        R=cam.R,
        t=cam.t,
        f=0.5 * float(cam.K[0, 0] + cam.K[1, 1]),
        scale=scale,
        dt_out=np.zeros((1, 1), np.float32),
        dt_in=np.zeros((1, 1), np.float32),
        samples=np.zeros((0, 2)),
    )
    pose = model.pose(np.asarray(theta)[None])
    ua, ub, ra, rb = projected_capsules(v, model, pose)
    h, w = int(round(cam.height * scale)), int(round(cam.width * scale))
    yy, xx = np.mgrid[0:h, 0:w]
    pts = np.column_stack([xx.ravel(), yy.ravel()]).astype(np.float64)
    out = np.zeros(len(pts), dtype=bool)
    for i in range(0, len(pts), 40000):
        out[i : i + 40000] = capsule_distance(pts[i : i + 40000], ua, ub, ra, rb)[0] <= 0.0
    return out.reshape(h, w)
