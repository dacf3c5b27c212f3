"""The analytic Jacobian of the fit's residuals (``energy.residuals``) at one parameter vector.

The chain, per camera, for every capsule ``k``:

1. the capsule's ends ``a_k``, ``b_k`` (world) against the 27 parameters (35 with free
   segment lengths, which enter only here): ``dA``, ``dB`` ``(P, K, 3)``. The kinematic
   tree is smooth (rotations, translations, length factors, normalised frame vectors), so
   this factor is taken as a forward difference of the posed model with a tiny
   step (:data:`GEO_STEP`, 1e-6 rad): one batched call of ``BodyModel.pose`` (~0.6 ms),
   accurate to ~1e-6 relative. The non-smooth parts of the energy (distance-transform
   lookups, the nearest capsule, the clips) are all in steps 2-4, analytic.
2. the projection (OpenCV model with distortion) of both ends: level px ``(ax, ay)``,
   ``(bx, by)`` and the projected radii ``r0 = f s R0 / z_a``, ``r1 = f s R1 / z_b``, with
   their closed-form derivatives -> ``G[k]``, the gradients of the six 2-D primitives of
   the projected capsule, on the parameters the capsule moves with only (``act[k]``: the
   root's and those of the chain above it, 6-17 of the 27-35);
3. ``E_out``: each outline point is ``c(t) +- r(t) n`` or a cap ``a - r0 u``, ``b + r1 u``
   (``u`` the unit axis, ``n`` its normal), differentiated in the six primitives, times the
   bilinear gradient of the background distance transform at the point (zero where the
   lookup is clamped at the image border);
4. ``E_cover``: each silhouette sample's distance to its nearest projected capsule, the
   closed-form derivative of ``|q - t D| - r(t)`` (``t`` the projection on the axis, clamped
   at the ends) in that capsule's primitives; zero where the sample is covered (the clip).

Seams (where the energy is not differentiable and a one-sided finite difference and the
analytic derivative legitimately differ): outline points on a pixel boundary of the
bilinear lookup (the gradient jumps between cells), the silhouette edge (the distance
transform's kink), samples equidistant to two capsules (the min switches), axis-end
clamps of ``t`` and the coverage clip at 0. The analytic value is one of the one-sided
derivatives there; the tests compare with finite differences only on residuals away from
those seams. The priors (hinges on a few joint-angle functions) are differentiated by the
same forward difference as step 1.

The solver does not need the Jacobian itself but its normal equations: with
:func:`normal_equations` each row goes into ``J^T W J`` and ``J^T W r`` (IRLS weights:
Huber, or Cauchy on ``E_cover``'s rows) as it is made, over its capsule's parameters only,
and every view of a level is done in one compiled call; :func:`residuals_and_jacobian` materialises the Jacobian (the
tests' twin, and the finite-difference checks).
"""

from __future__ import annotations

import math

import numpy as np
from hullskel.worker.rigid.fit.energy import STATIONS, View, _capsule_d, prior_residuals
from hullskel.worker.rigid.fit.model import N_LENGTHS, N_PARAMS, BodyModel
from numba import njit

#: Step of the geometric forward difference: radians for rotations, 1/1000-stature units
#: for the translation (linear in it, so any step is exact).
GEO_STEP = np.r_[np.full(3, 1e-3), np.full(N_PARAMS - 3, 1e-6)]
#: With free lengths (``model.N_PARAMS_FREE``): the relative length changes, 1e-6 too.
GEO_STEP_FREE = np.r_[GEO_STEP, np.full(N_LENGTHS, 1e-6)]


def residuals_and_jacobian(
    model: BodyModel, views: list[View], theta: np.ndarray, keypoints=None
) -> tuple[np.ndarray, np.ndarray, int]:
    """(residuals ``(N,)``, Jacobian ``(N, P)``, number of image residuals) at ``theta``;
    the residuals are those of ``energy.residuals(model, views, theta[None])`` (then, with
    ``keypoints`` (``keypoints.Keypoints``), the keypoint term's, after the priors')."""
    r, (jouts, jcovs, jp), n_img = _linearise(model, views, theta, -1.0, keypoints=keypoints)
    return r, np.concatenate([*jouts, *jcovs, jp], axis=0), n_img


def normal_equations(
    model: BodyModel,
    views: list[View],
    theta: np.ndarray,
    huber: float,
    keypoints=None,
    cover: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(residuals ``(N,)``, ``J^T W J`` ``(P, P)``, ``J^T W r`` ``(P,)``, number of image
    residuals) at ``theta``, ``W`` the IRLS weights of the Huber loss at ``huber`` (px) on
    the image residuals (on ``E_cover``'s, with ``cover`` > 0, of the Cauchy loss at that
    scale, px) and 1 on the priors (as ``solve._robust``).

    The Jacobian of :func:`residuals_and_jacobian` is never materialised: the kernel sums
    its rows per capsule in the capsule's six 2-D primitives as it makes them and adds
    each capsule's sum to the normal equations once, over the parameters the capsule
    moves with only (a dozen of the 27-35 columns; and a third of the rows are all zero:
    covered samples, outline points inside the silhouette). ``keypoints``: as
    :func:`residuals_and_jacobian` (their rows at unit weight, as the priors')."""
    P = len(theta)
    H = np.zeros((P, P))
    g = np.zeros(P)
    r, (_, _, jp), n_img = _linearise(
        model, views, theta, float(huber), H, g, keypoints, float(cover)
    )
    _finish_normal(H, g, np.ascontiguousarray(jp), r[n_img:])
    return r, H, g, n_img


def _linearise(model, views, theta, huber, H=None, g=None, keypoints=None, cover=0.0):
    """(residuals, (per-view E_out Jacobians, per-view E_cover Jacobians, the priors' and
    the keypoints'), n_img); ``huber`` >= 0 accumulates the image rows into ``H``, ``g``
    instead (the per-view Jacobians come back empty), ``E_cover``'s with the Cauchy
    weights at ``cover`` where that is > 0."""
    theta = np.asarray(theta, dtype=np.float64)
    step = GEO_STEP if len(theta) == N_PARAMS else GEO_STEP_FREE
    T = np.vstack([theta[None], theta[None] + np.diag(step)])
    pose = model.pose(T)
    A = np.ascontiguousarray(pose.a[0])
    B = np.ascontiguousarray(pose.b[0])
    dA = np.ascontiguousarray((pose.a[1:] - pose.a[0]) / step[:, None, None])
    dB = np.ascontiguousarray((pose.b[1:] - pose.b[0]) / step[:, None, None])
    radii = np.ascontiguousarray(model.radii)
    if H is None:
        H, g = np.zeros((1, 1)), np.zeros(1)
    pri = prior_residuals(model, T, pose)
    jp = ((pri[1:] - pri[0]) / step[:, None]).T
    rp = pri[0]
    if keypoints is not None and len(keypoints):
        # the keypoint term's rows after the priors' (unit weight: already robustified),
        # through the joints' derivatives of the same forward difference; fused, straight
        # into H, g (``_finish_normal`` reads only the priors' rows of the residuals)
        dJ = (pose.joints[1:] - pose.joints[0]) / step[:, None, None]
        fused = huber >= 0.0
        rk, jk = keypoints.linearise(pose.joints[0], dJ, *((H, g) if fused else ()))
        rp = np.r_[rp, rk]
        if not fused:
            jp = np.vstack([jp, jk])
    packed = getattr(views, "packed", None)
    if huber >= 0.0 and packed is not None:  # every view in one call
        r_img = _views_normal_kernel(
            *packed, A, B, dA, dB, radii, STATIONS, float(huber), float(cover), H, g
        )  # fmt: skip
        return np.concatenate([r_img, rp]), ([], [], jp), len(r_img)
    outs, jouts, covs, jcovs = [], [], [], []
    for v in views:
        o, jo, c, jc = _view_jacobian_kernel(
            v.K, v.dist, v.R, v.t, v.f, v.scale, v.dt_out, v.win(), v.samples, A, B, dA, dB,
            radii, STATIONS, huber, float(cover), H, g,
        )  # fmt: skip
        outs.append(o)
        jouts.append(jo)
        covs.append(c)
        jcovs.append(jc)
    n_img = sum(len(o) for o in outs) + sum(len(c) for c in covs)
    r = np.concatenate([*outs, *covs, rp])
    return r, (jouts, jcovs, jp), n_img


@njit(cache=True)
def _project_grad(K, dist, R, t, s, X, dX, act, n):  # pragma: no cover - compiled
    """Level px (x, y), depth z of world point ``X`` (3,) and their gradients ``(3, n)``
    against the parameters ``act[:n]`` (those the point moves with), given ``dX``
    ``(P, 3)``."""
    xc = R[0, 0] * X[0] + R[0, 1] * X[1] + R[0, 2] * X[2] + t[0]
    yc = R[1, 0] * X[0] + R[1, 1] * X[1] + R[1, 2] * X[2] + t[1]
    zr = R[2, 0] * X[0] + R[2, 1] * X[1] + R[2, 2] * X[2] + t[2]
    zc = max(zr, 1e-6)
    xn, yn = xc / zc, yc / zc
    k1, k2, p1, p2, k3, k4, k5, k6 = (
        dist[0], dist[1], dist[2], dist[3], dist[4], dist[5], dist[6], dist[7],
    )  # fmt: skip
    r2 = xn * xn + yn * yn
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = num / den
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
    xd = xn * rad + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * rad + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    dxd_x = rad + 2 * xn * xn * drad + 2 * p1 * yn + 6 * p2 * xn
    dxd_y = 2 * xn * yn * drad + 2 * p1 * xn + 2 * p2 * yn
    dyd_x = 2 * xn * yn * drad + 2 * p1 * xn + 2 * p2 * yn
    dyd_y = rad + 2 * yn * yn * drad + 6 * p1 * yn + 2 * p2 * xn
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    w = K[1, 1] * yd + K[1, 2]
    # level px against (xn, yn)
    du_x = s * (K[0, 0] * dxd_x + K[0, 1] * dyd_x)
    du_y = s * (K[0, 0] * dxd_y + K[0, 1] * dyd_y)
    dw_x = s * K[1, 1] * dyd_x
    dw_y = s * K[1, 1] * dyd_y
    g = np.empty((3, n))
    live = 1.0 if zr > 1e-6 else 0.0
    for ip in range(n):
        p = act[ip]
        dx, dy, dz = dX[p, 0], dX[p, 1], dX[p, 2]
        dxc = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
        dyc = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
        dzc = (R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz) * live
        dxn = (dxc - xn * dzc) / zc
        dyn = (dyc - yn * dzc) / zc
        g[0, ip] = du_x * dxn + du_y * dyn
        g[1, ip] = dw_x * dxn + dw_y * dyn
        g[2, ip] = dzc
    return (u + 0.5) * s - 0.5, (w + 0.5) * s - 0.5, zc, g


@njit(cache=True)
def _lookup_grad(dt, win, x, y):  # pragma: no cover - compiled
    """(value, d/dx, d/dy) of ``energy._lookup1``: zero across the image clamp; outside
    the window, the distance to it adds its own gradient (the clamped bilinear's is zero
    along the axis it is clamped on)."""
    gx = 0.0 if x < 0.0 or x > win[2] - 1.001 else 1.0
    gy = 0.0 if y < 0.0 or y > win[3] - 1.001 else 1.0
    x = min(max(x, 0.0), win[2] - 1.001) - win[0]
    y = min(max(y, 0.0), win[3] - 1.001) - win[1]
    h, w = dt.shape
    xq = min(max(x, 0.0), w - 1.001)
    yq = min(max(y, 0.0), h - 1.001)
    val, dvx, dvy = _bilinear_grad(dt, xq, yq)
    ex, ey = x - xq, y - yq
    if ex != 0.0:
        dvx = 0.0
    if ey != 0.0:
        dvy = 0.0
    e = math.sqrt(ex * ex + ey * ey)
    if e > 0.0:
        val += e
        dvx += ex / e
        dvy += ey / e
    return val, dvx * gx, dvy * gy


@njit(cache=True)
def _bilinear_grad(img, x, y):  # pragma: no cover - compiled
    """(value, d/dx, d/dy) of the clamped bilinear lookup (``energy._bilinear1``)."""
    h, w = img.shape
    gx = 1.0
    gy = 1.0
    if x < 0.0 or x > w - 1.001:
        gx = 0.0
    if y < 0.0 or y > h - 1.001:
        gy = 0.0
    x = min(max(x, 0.0), w - 1.001)
    y = min(max(y, 0.0), h - 1.001)
    x0, y0 = int(x), int(y)
    fx, fy = x - x0, y - y0
    i00, i01 = img[y0, x0], img[y0, x0 + 1]
    i10, i11 = img[y0 + 1, x0], img[y0 + 1, x0 + 1]
    top = i00 * (1 - fx) + i01 * fx
    bot = i10 * (1 - fx) + i11 * fx
    val = top * (1 - fy) + bot * fy
    dvx = ((i01 - i00) * (1 - fy) + (i11 - i10) * fy) * gx
    dvy = (bot - top) * gy
    return val, dvx, dvy


@njit(cache=True)
def _view_jacobian_kernel(
    K, dist, R, t, f, s, dt, win, samples, A, Bc, dA, dB, radii, stations, huber, cover, H, g
):  # pragma: no cover - compiled
    """One view's residuals (as ``energy._view_kernel``'s row 0) and their Jacobians.

    ``huber`` < 0: the Jacobians are returned (``jout``, ``jcov``; ``H``, ``g`` untouched).
    ``huber`` >= 0 (px): they are not materialised (``(0, P)`` arrays come back): each row
    is added to the normal equations ``H += w j j^T`` (upper triangle), ``g += w j r``
    with the row's Huber IRLS weight ``w`` at that threshold (an ``E_cover`` row's, with
    ``cover`` > 0, its Cauchy weight at that scale, as ``solve._robust``). A row is
    ``c^T G[k]``, ``c`` its 6 coefficients on capsule ``k``'s primitives, so the rows are
    summed per capsule in the primitives (``M[k] += w c c^T``, ``b[k] += w r c``: 27
    products a row instead of ~6 n + n^2 / 2 for the row's ``n`` live parameters) and
    ``H += G^T M G``, ``g += G^T b`` once per capsule at the end."""
    nk = A.shape[0]
    P = dA.shape[0]
    ns = stations.shape[0]
    nsm = samples.shape[0]
    per = 2 * ns + 2
    fused = huber >= 0.0
    out = np.empty(nk * per)
    cov = np.empty(nsm)
    jout = np.zeros((0 if fused else nk * per, P))
    jcov = np.zeros((0 if fused else nsm, P))
    # the current row's Jacobian on its capsule's parameters act[k, :nact[k]] only (a
    # capsule moves with 6-17 of the 27-35: the root's, and those of the chain above it)
    jrow = np.zeros(P)
    M = np.zeros((nk if fused else 0, 6, 6))  # fused: w c c^T per capsule (upper triangle)
    bv = np.zeros((nk if fused else 0, 6))  # fused: w r c per capsule
    cr6 = np.empty(6)  # the row's coefficients on the six primitives
    prim = np.empty((nk, 6))  # ax, ay, bx, by, r0, r1
    G = np.empty((nk, 6, P))  # their gradients against act[k, ip]: G[k, :, ip]
    act = np.empty((nk, P), np.int64)  # the parameters capsule k moves with
    nact = np.zeros(nk, np.int64)
    fs = f * s
    dp = np.empty((2, 6))  # an outline point against the six primitives
    for k in range(nk):
        for p in range(P):
            if (
                dA[p, k, 0] != 0.0 or dA[p, k, 1] != 0.0 or dA[p, k, 2] != 0.0
                or dB[p, k, 0] != 0.0 or dB[p, k, 1] != 0.0 or dB[p, k, 2] != 0.0
            ):  # fmt: skip
                act[k, nact[k]] = p
                nact[k] += 1
        na = nact[k]
        ax, ay, za, ga = _project_grad(K, dist, R, t, s, A[k], dA[:, k, :], act[k], na)
        bx, by, zb, gb = _project_grad(K, dist, R, t, s, Bc[k], dB[:, k, :], act[k], na)
        r0 = fs * radii[k, 0] / za
        r1 = fs * radii[k, 1] / zb
        prim[k, 0], prim[k, 1], prim[k, 2], prim[k, 3], prim[k, 4], prim[k, 5] = (
            ax, ay, bx, by, r0, r1,
        )  # fmt: skip
        for ip in range(na):
            G[k, 0, ip] = ga[0, ip]
            G[k, 1, ip] = ga[1, ip]
            G[k, 2, ip] = gb[0, ip]
            G[k, 3, ip] = gb[1, ip]
            G[k, 4, ip] = -r0 / za * ga[2, ip]
            G[k, 5, ip] = -r1 / zb * gb[2, ip]
        dx, dy = bx - ax, by - ay
        n = math.sqrt(dx * dx + dy * dy)
        if n > 1e-6:
            ux, uy = dx / n, dy / n
            # d u / d (dx, dy) = (I - u u^T) / n
            uxx, uxy, uyy = (1 - ux * ux) / n, -ux * uy / n, (1 - uy * uy) / n
        else:
            ux, uy = 1.0, 0.0
            uxx, uxy, uyy = 0.0, 0.0, 0.0
        nx, ny = -uy, ux
        # d u against the primitives (ax, ay, bx, by): d(dx) = dbx - dax
        # dux = uxx d(dx) + uxy d(dy); duy = uxy d(dx) + uyy d(dy)
        base = k * per
        for i in range(per):
            for c in range(6):
                dp[0, c] = 0.0
                dp[1, c] = 0.0
            if i < 2 * ns:
                sg = 1.0 if i < ns else -1.0
                ti = stations[i % ns]
                r = r0 + ti * (r1 - r0)
                px = ax + ti * dx + sg * r * nx
                py = ay + ti * dy + sg * r * ny
                # c(t): (1 - t) a + t b
                dp[0, 0] += 1 - ti
                dp[0, 2] += ti
                dp[1, 1] += 1 - ti
                dp[1, 3] += ti
                # r(t)
                dp[0, 4] += sg * (1 - ti) * nx
                dp[0, 5] += sg * ti * nx
                dp[1, 4] += sg * (1 - ti) * ny
                dp[1, 5] += sg * ti * ny
                # n = (-uy, ux): dn_x = -duy, dn_y = dux; coefficient sg * r
                cr = sg * r
                # against (ax, ay): d(dx) = -dax, d(dy) = -day
                dp[0, 0] += cr * uxy
                dp[0, 1] += cr * uyy
                dp[0, 2] -= cr * uxy
                dp[0, 3] -= cr * uyy
                dp[1, 0] -= cr * uxx
                dp[1, 1] -= cr * uxy
                dp[1, 2] += cr * uxx
                dp[1, 3] += cr * uxy
            else:
                if i == 2 * ns:  # a - r0 u
                    px, py = ax - r0 * ux, ay - r0 * uy
                    dp[0, 0] += 1.0
                    dp[1, 1] += 1.0
                    dp[0, 4] -= ux
                    dp[1, 4] -= uy
                    cr = -r0
                else:  # b + r1 u
                    px, py = bx + r1 * ux, by + r1 * uy
                    dp[0, 2] += 1.0
                    dp[1, 3] += 1.0
                    dp[0, 5] += ux
                    dp[1, 5] += uy
                    cr = r1
                # cr * du
                dp[0, 0] -= cr * uxx
                dp[0, 1] -= cr * uxy
                dp[0, 2] += cr * uxx
                dp[0, 3] += cr * uxy
                dp[1, 0] -= cr * uxy
                dp[1, 1] -= cr * uyy
                dp[1, 2] += cr * uxy
                dp[1, 3] += cr * uyy
            val, gx, gy = _lookup_grad(dt, win, px, py)
            row = base + i
            out[row] = val / s
            if gx == 0.0 and gy == 0.0:
                continue  # inside the silhouette (or clamped): a zero row
            for c in range(6):
                cr6[c] = (gx * dp[0, c] + gy * dp[1, c]) / s
            if fused:
                _add_row(M[k], bv[k], cr6, val / s, _huber_weight(val / s, huber))
                continue
            for ip in range(nact[k]):
                jrow[ip] = 0.0
            for c in range(6):
                if cr6[c] != 0.0:
                    for ip in range(nact[k]):
                        jrow[ip] += cr6[c] * G[k, c, ip]
            for ip in range(nact[k]):
                jout[row, act[k, ip]] = jrow[ip]
    mid = np.empty((nk, 2))
    reach = np.empty(nk)  # no point of capsule k is farther than this from mid[k]
    for k in range(nk):
        dx, dy = prim[k, 2] - prim[k, 0], prim[k, 3] - prim[k, 1]
        mid[k, 0], mid[k, 1] = prim[k, 0] + 0.5 * dx, prim[k, 1] + 0.5 * dy
        reach[k] = 0.5 * math.sqrt(dx * dx + dy * dy) + max(prim[k, 4], prim[k, 5], 0.0) + 1e-6
    kb = 0  # the nearest capsule of the sample before: the contour's next is likely near it
    for j in range(nsm):
        px, py = samples[j, 0], samples[j, 1]
        # tried first, for a near ``best`` and many exact skips; ties go to the lowest
        # index, as in ``energy._view_kernel``'s ascending search
        k0 = kb
        best = _capsule_d(
            px, py, prim[k0, 0], prim[k0, 1], prim[k0, 2] - prim[k0, 0],
            prim[k0, 3] - prim[k0, 1], prim[k0, 4], prim[k0, 5],
        )  # fmt: skip
        for k in range(nk):
            if best <= 0.0:
                break  # covered: a zero residual and row, whichever capsule covers it
            if k == k0:
                continue
            lim = best + reach[k]  # exact skip: every point of the capsule is over best away
            mx, my = px - mid[k, 0], py - mid[k, 1]
            if mx * mx + my * my > lim * lim:
                continue
            d = _capsule_d(
                px, py, prim[k, 0], prim[k, 1], prim[k, 2] - prim[k, 0],
                prim[k, 3] - prim[k, 1], prim[k, 4], prim[k, 5],
            )  # fmt: skip
            if d < best or (d == best and k < kb):
                best = d
                kb = k
        cov[j] = (best if best > 0.0 else 0.0) / s
        if best <= 0.0:
            continue
        k = kb
        ax, ay, bx, by, r0, r1 = (
            prim[k, 0],
            prim[k, 1],
            prim[k, 2],
            prim[k, 3],
            prim[k, 4],
            prim[k, 5],
        )
        qx, qy = px - ax, py - ay
        dx, dy = bx - ax, by - ay
        den = dx * dx + dy * dy
        traw = (qx * dx + qy * dy) / den if den > 1e-9 else 0.0
        tt = min(max(traw, 0.0), 1.0)
        ex, ey = qx - tt * dx, qy - tt * dy
        en = math.sqrt(ex * ex + ey * ey)
        if en > 1e-12:
            hx, hy = ex / en, ey / en
        else:
            hx, hy = 0.0, 0.0
        # d|e| = -h . ((1 - t) da + t db) (e is perpendicular to D inside, t fixed at ends)
        c0 = -hx * (1 - tt)
        c1 = -hy * (1 - tt)
        c2 = -hx * tt
        c3 = -hy * tt
        c4 = -(1 - tt)
        c5 = -tt
        if den > 1e-9 and 0.0 < traw < 1.0:
            # - (r1 - r0) dt, dt = [-da . D + (q - 2 t D) . (db - da)] / D.D
            wr = -(r1 - r0) / den
            mx, my = qx - 2 * tt * dx, qy - 2 * tt * dy
            c0 += wr * (-dx - mx)
            c1 += wr * (-dy - my)
            c2 += wr * mx
            c3 += wr * my
        if fused:
            cr6[0], cr6[1], cr6[2], cr6[3], cr6[4], cr6[5] = (
                c0 / s, c1 / s, c2 / s, c3 / s, c4 / s, c5 / s,
            )  # fmt: skip
            w = _cauchy_weight(cov[j], cover) if cover > 0.0 else _huber_weight(cov[j], huber)
            _add_row(M[k], bv[k], cr6, cov[j], w)
            continue
        for ip in range(nact[k]):
            jrow[ip] = (
                c0 * G[k, 0, ip] + c1 * G[k, 1, ip] + c2 * G[k, 2, ip]
                + c3 * G[k, 3, ip] + c4 * G[k, 4, ip] + c5 * G[k, 5, ip]
            ) / s  # fmt: skip
        for ip in range(nact[k]):
            jcov[j, act[k, ip]] = jrow[ip]
    if fused:
        T = np.empty((6, P))
        for k in range(nk):
            live = False
            for c in range(6):
                if bv[k, c] != 0.0 or M[k, c, c] != 0.0:
                    live = True
            if not live:
                continue
            na = nact[k]
            # T = M G (M symmetric, its upper triangle kept), then H += G^T T, g += G^T b
            for c in range(6):
                for ip in range(na):
                    acc = 0.0
                    for e in range(6):
                        m = M[k, c, e] if c <= e else M[k, e, c]
                        acc += m * G[k, e, ip]
                    T[c, ip] = acc
            for ip in range(na):
                p = act[k, ip]
                acc = 0.0
                for c in range(6):
                    acc += G[k, c, ip] * bv[k, c]
                g[p] += acc
                for iq in range(ip, na):
                    acc = 0.0
                    for c in range(6):
                        acc += G[k, c, ip] * T[c, iq]
                    H[p, act[k, iq]] += acc
    return out, jout, cov, jcov


@njit(cache=True)
def _huber_weight(r, huber):  # pragma: no cover - compiled
    """The Huber loss' IRLS weight of residual ``r`` at threshold ``huber`` (px)."""
    a = abs(r)
    return 1.0 if a <= huber else huber / max(a, 1e-12)


@njit(cache=True)
def _cauchy_weight(r, scale):  # pragma: no cover - compiled
    """The Cauchy loss' IRLS weight of residual ``r`` at ``scale`` (px)."""
    q = r / scale
    return 1.0 / (1.0 + q * q)


@njit(cache=True)
def _add_row(M, b, c, r, w):  # pragma: no cover - compiled
    """One row ``c`` (6 primitive coefficients), residual ``r``, into a capsule's
    ``M += w c c^T`` (upper triangle), ``b += w r c``, ``w`` its IRLS weight."""
    for i in range(6):
        ci = w * c[i]
        if ci == 0.0:
            continue
        b[i] += ci * r
        for j in range(i, 6):
            M[i, j] += ci * c[j]


@njit(cache=True)
def _views_normal_kernel(
    Ks, dists, Rs, ts, fs, ss, dts, wins, samples, nsm, A, Bc, dA, dB, radii, stations, huber,
    cover, H, g,
):  # pragma: no cover - compiled  # fmt: skip
    """The fused :func:`_view_jacobian_kernel` of every view of ``energy.pack_views``:
    the image residuals ``(N,)`` in ``energy.image_residuals``' order, their rows added
    to ``H``, ``g``."""
    V = Ks.shape[0]
    nk = A.shape[0]
    n = nk * (2 * stations.shape[0] + 2)
    r = np.empty(V * n + nsm.sum())
    off = V * n
    for v in range(V):
        o, _, c, _ = _view_jacobian_kernel(
            Ks[v], dists[v], Rs[v], ts[v], fs[v], ss[v], dts[v], wins[v],
            samples[v, : nsm[v]], A, Bc, dA, dB, radii, stations, huber, cover, H, g,
        )  # fmt: skip
        r[v * n : (v + 1) * n] = o
        r[off : off + nsm[v]] = c
        off += nsm[v]
    return r


@njit(cache=True)
def _finish_normal(H, g, jp, rp):  # pragma: no cover - compiled
    """The priors' dense rows ``jp`` (n, P) at unit weight into ``H``, ``g``, then ``H``'s
    lower triangle from its upper one (compiled, not BLAS: see ``solve._normal_equations``)."""
    n, P = jp.shape
    for m in range(n):
        for p in range(P):
            cp = jp[m, p]
            if cp == 0.0:
                continue
            g[p] += cp * rp[m]
            for q in range(p, P):
                H[p, q] += cp * jp[m, q]
    for p in range(P):
        for q in range(p):
            H[p, q] = H[q, p]
