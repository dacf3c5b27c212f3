"""Silhouettes from raw camera frames and a background plate (OpenCV background subtraction).

For rigs that have no segmentation of their own: each camera gives colour frames and one
background plate (the empty scene).  A pixel is foreground when its colour differs from the
plate's by more than a threshold, measured so that a cast shadow (darker than the plate by
a bounded factor, same chromaticity) does not count: by default the chromaticity
distortion of Horprasert et al. (``space="shadow"``), else a CIE Lab distance with the
lightness difference down-weighted (``space="lab"``).  Morphology
removes speckle and closes gaps, small components are dropped and holes filled.

The visual hull is an intersection: a pixel wrongly marked background in one view cuts the
body in 3-D, a pixel wrongly marked foreground costs nothing unless every view agrees.  The
defaults therefore err towards foreground (generous closing, hole filling).

No clean plate?  :func:`median_plate` takes the per-pixel temporal median of a clip; it is
right wherever the subject covers a pixel in fewer than half of the frames, and wrong (the
subject is baked into the plate) where the subject stands still -- see docs/ecosystem.md.
:func:`refine_plate` re-estimates the plate from the frames segmented as background.

Static clutter that differs from the plate (a door opened, people walking behind) is
removed with ``ignore`` masks, or by :func:`volume_roi`: the projection of the capture
volume (a world box) into a camera, outside which nothing can be the subject.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from hullskel.worker.hull.camera import Camera, Rig


class SegmentError(ValueError):
    """Frames, plates or masks that do not fit together (size, dtype, camera name)."""


@dataclass(frozen=True)
class SegmentParams:
    """Background subtraction settings.  Pixel sizes are for an image 1080 rows high and
    scale with the image's height (a 480-row image uses 4/9 of them).

    threshold : distance (see ``space``) above which a pixel is foreground.
    luminance_weight : weight of the lightness difference (shadows: < 1).
    open_px : opening kernel diameter (removes speckle); 0 = off.
    close_px : closing kernel diameter (bridges gaps, thin limbs); 0 = off.
    min_area : components smaller than this fraction of the image are dropped.
    keep : keep at most this many components (largest first); 0 = all.
    keep_fraction : drop components smaller than this fraction of the largest.
    fill_holes : fill enclosed background (conservative for carving).
    blur_px : Gaussian pre-blur of frame and plate (compression noise); 0 = off.
    space : "lab" (weighted CIE Lab distance) or "shadow" (Horprasert-style: brightness
        ratio alpha = <I, E> / |E|^2 and chromaticity distortion |I - alpha E| / |E|, in
        percent; a pixel whose alpha is in ``shadow_range`` counts only by its chroma, so
        cast shadows and dimming vanish, at the cost of missing grey-on-grey subjects).
    shadow_range : (lo, hi) brightness ratios treated as shading, for ``space="shadow"``.
    """

    threshold: float = 8.0
    luminance_weight: float = 0.35
    open_px: int = 5
    close_px: int = 15
    min_area: float = 2e-4
    keep: int = 3
    keep_fraction: float = 0.05
    fill_holes: bool = True
    blur_px: int = 5
    space: str = "shadow"
    shadow_range: tuple[float, float] = (0.4, 1.2)


def _check_image(img: np.ndarray, what: str) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 2:
        a = cv2.cvtColor(a.astype(np.uint8), cv2.COLOR_GRAY2BGR)
    if a.ndim != 3 or a.shape[2] != 3:
        raise SegmentError(f"{what}: expected (h, w, 3) BGR or (h, w) grey, got {a.shape}")
    if a.dtype != np.uint8:
        raise SegmentError(f"{what}: expected uint8, got {a.dtype}")
    return a


# --------------------------------------------------------------------------- plates


def median_plate(frames: np.ndarray | Iterable[np.ndarray], band_rows: int = 64) -> np.ndarray:
    """Per-pixel temporal median of ``frames`` ``(N, h, w, 3)`` uint8 -> ``(h, w, 3)`` uint8.

    Computed in bands of ``band_rows`` rows so the temporary copy stays small.
    """
    F = frames if isinstance(frames, np.ndarray) else np.stack(list(frames))
    if F.ndim != 4 or F.dtype != np.uint8 or F.shape[0] == 0:
        raise SegmentError(f"frames: expected (N, h, w, 3) uint8, got {F.shape} {F.dtype}")
    out = np.empty(F.shape[1:], np.uint8)
    for r in range(0, F.shape[1], band_rows):
        out[r : r + band_rows] = np.median(F[:, r : r + band_rows], axis=0).astype(np.uint8)
    return out


def refine_plate(
    frames: np.ndarray,
    masks: np.ndarray,
    plate: np.ndarray,
    min_samples: int = 5,
    band_rows: int = 32,
) -> np.ndarray:
    """Median over the frames where each pixel was segmented *background*.

    Pixels with fewer than ``min_samples`` background frames keep ``plate``'s value (the
    subject covered them nearly all the time: no clip can tell what is behind them).
    ``frames`` (N, h, w, 3) uint8, ``masks`` (N, h, w) bool foreground.
    """
    if masks.shape != frames.shape[:3]:
        raise SegmentError(f"masks {masks.shape} do not match frames {frames.shape[:3]}")
    out = plate.copy()
    for r in range(0, frames.shape[1], band_rows):
        f = frames[:, r : r + band_rows].astype(np.float32)
        bg = ~masks[:, r : r + band_rows]
        f[~bg] = np.nan
        n = bg.sum(0)
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med = np.nanmedian(f, axis=0)
        ok = n >= min_samples
        out[r : r + band_rows][ok] = np.clip(np.round(med[ok]), 0, 255).astype(np.uint8)
    return out


# --------------------------------------------------------------------------- per frame


REFERENCE_ROWS = 1080


def _px(size: int, rows: int) -> int:
    """A ``SegmentParams`` pixel size at an image of ``rows`` rows (0 stays off)."""
    return 0 if size <= 0 else max(1, int(round(size * rows / REFERENCE_ROWS)))


def _lab(img: np.ndarray, blur_px: int) -> np.ndarray:
    blur_px = _px(blur_px, img.shape[0])
    if blur_px > 1:
        k = blur_px | 1
        img = cv2.GaussianBlur(img, (k, k), 0)
    return cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_BGR2LAB)


def foreground_distance(
    frame: np.ndarray, plate: np.ndarray, params: SegmentParams | None = None
) -> np.ndarray:
    """(h, w) float32 weighted Lab distance between ``frame`` and ``plate`` (BGR uint8)."""
    p = params or SegmentParams()
    frame = _check_image(frame, "frame")
    plate = _check_image(plate, "plate")
    if frame.shape != plate.shape:
        raise SegmentError(f"frame {frame.shape} and plate {plate.shape} differ in size")
    if p.space == "shadow":
        return _shadow_distance(_blur(frame, p.blur_px), _blur(plate, p.blur_px), p)
    if p.space != "lab":
        raise SegmentError(f"space must be 'lab' or 'shadow', got {p.space!r}")
    d = _lab(frame, p.blur_px) - _lab(plate, p.blur_px)
    d[..., 0] *= p.luminance_weight
    return np.sqrt((d * d).sum(-1))


def _blur(img: np.ndarray, blur_px: int) -> np.ndarray:
    k = _px(blur_px, img.shape[0])
    f = img.astype(np.float32)
    return cv2.GaussianBlur(f, (k | 1, k | 1), 0) if k > 1 else f


def _shadow_distance(img: np.ndarray, bg: np.ndarray, p: SegmentParams) -> np.ndarray:
    """Chromaticity distortion (percent of |bg|) plus a brightness term outside the shading
    range (Horprasert et al. 1999, simplified)."""
    ee = (bg * bg).sum(-1) + 1e-6
    alpha = (img * bg).sum(-1) / ee
    norm = np.sqrt(ee) + 30.0  # dark pixels: noise dominates their chroma
    cd = np.sqrt(((img - alpha[..., None] * bg) ** 2).sum(-1)) / norm * 100.0
    lo, hi = p.shadow_range
    a = np.maximum(alpha, 1e-3)
    outside = np.maximum(0.0, np.maximum(np.log(lo / a), np.log(a / hi)))
    b = 100.0 * p.luminance_weight * outside
    return np.sqrt(cd * cd + b * b).astype(np.float32)


def _disk(d: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d | 1, d | 1))


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Foreground plus every background region not connected to the image border."""
    m = mask.astype(np.uint8)
    padded = np.pad(m, 1)
    flood = padded.copy()
    cv2.floodFill(flood, None, (0, 0), 1)
    return (m | (1 - flood[1:-1, 1:-1])).astype(bool)


def clean_mask(mask: np.ndarray, params: SegmentParams | None = None) -> np.ndarray:
    """Morphology (open, close), component filtering and hole filling of a raw mask."""
    p = params or SegmentParams()
    m = mask.astype(np.uint8)
    open_px, close_px = _px(p.open_px, m.shape[0]), _px(p.close_px, m.shape[0])
    if open_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disk(open_px))
    if close_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disk(close_px))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n > 1:
        areas = stats[1:, cv2.CC_STAT_AREA]
        order = np.argsort(-areas)
        keep = np.zeros(n, bool)
        min_px = max(1.0, p.min_area * m.size, p.keep_fraction * areas[order[0]])
        for rank, j in enumerate(order):
            if (p.keep and rank >= p.keep) or areas[j] < min_px:
                break
            keep[j + 1] = True
        m = keep[labels].astype(np.uint8)
    out = m.astype(bool)
    return fill_holes(out) if p.fill_holes else out


def segment_frame(
    frame: np.ndarray,
    plate: np.ndarray,
    params: SegmentParams | None = None,
    ignore: np.ndarray | None = None,
    roi: np.ndarray | None = None,
) -> np.ndarray:
    """Silhouette ``(h, w)`` bool of one BGR frame against its background plate.

    ``ignore``: bool mask of static clutter forced to background; ``roi``: bool mask outside
    which everything is background (e.g. :func:`volume_roi`).
    """
    p = params or SegmentParams()
    raw = foreground_distance(frame, plate, p) > p.threshold
    for m, what, inside in ((ignore, "ignore", False), (roi, "roi", True)):
        if m is None:
            continue
        m = np.asarray(m, bool)
        if m.shape != raw.shape:
            raise SegmentError(f"{what} mask {m.shape} does not match the frame {raw.shape}")
        raw &= m if inside else ~m
    out = clean_mask(raw, p)
    if roi is not None:
        out &= np.asarray(roi, bool)
    return out


# --------------------------------------------------------------------------- rig level


def volume_roi(
    camera: Camera, lo: Any, hi: Any, margin_px: int = 0, samples: int = 9
) -> np.ndarray:
    """Bool ``(height, width)`` mask of where the world box ``[lo, hi]`` can appear.

    Points sampled on the box's edges are projected (so lens distortion bends the edges
    correctly) and their convex hull is filled, then dilated by ``margin_px``.  A box that
    lies partly behind the camera is treated as covering the whole image (no pruning).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    s = np.linspace(0.0, 1.0, samples)
    pts = []
    for a in range(3):
        b, c = [i for i in range(3) if i != a]
        for vb in (lo[b], hi[b]):
            for vc in (lo[c], hi[c]):
                p = np.empty((samples, 3))
                p[:, a] = lo[a] + s * (hi[a] - lo[a])
                p[:, b], p[:, c] = vb, vc
                pts.append(p)
    P = np.concatenate(pts)
    mask = np.zeros((camera.height, camera.width), np.uint8)
    if np.any(camera.depth(P) <= 0):
        mask[:] = 1
        return mask.astype(bool)
    uv = camera.project(P)
    hull = cv2.convexHull(np.round(uv).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1)
    if margin_px > 0:
        mask = cv2.dilate(mask, _disk(2 * margin_px + 1))
    return mask.astype(bool)


def fit_to_camera(image: np.ndarray, camera: Camera, fill: int = 0) -> np.ndarray:
    """Pad (with ``fill``) or crop an image at its right/bottom edge to the camera's size.

    For videos whose encoder cropped or padded a few columns at the end (the Pose2Sim demo:
    1080-wide decodes of 1088-wide calibrated images); pixel coordinates are kept.
    """
    h, w = image.shape[:2]
    out = image[: camera.height, : camera.width]
    pad_h, pad_w = camera.height - out.shape[0], camera.width - out.shape[1]
    if pad_h or pad_w:
        if max(pad_h, pad_w) > 64:
            raise SegmentError(
                f"{camera.name}: image {w}x{h} is far from the calibrated "
                f"{camera.width}x{camera.height}; refusing to pad"
            )
        widths = [(0, pad_h), (0, pad_w)] + [(0, 0)] * (image.ndim - 2)
        out = np.pad(out, widths, constant_values=fill)
    return out


def segment_capture(
    rig: Rig,
    frames: Mapping[str, np.ndarray],
    plates: Mapping[str, np.ndarray],
    params: SegmentParams | None = None,
    ignore: Mapping[str, np.ndarray] | None = None,
    roi: Mapping[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Silhouettes ``{camera name: (height, width) bool}`` for one multi-camera frame.

    ``frames`` and ``plates`` are BGR uint8 images keyed by camera name, of the camera's size
    (use :func:`fit_to_camera` first where a decoder cropped).  The result feeds
    ``hullskel.worker.hull.carve.carve_hull`` / ``hullskel.worker.pipeline.run_frame`` directly.
    """
    out: dict[str, np.ndarray] = {}
    for cam in rig.cameras:
        if cam.name not in frames or cam.name not in plates:
            raise SegmentError(f"{cam.name}: a frame and a plate are needed for every camera")
        f = _check_image(frames[cam.name], f"{cam.name} frame")
        if f.shape[:2] != (cam.height, cam.width):
            raise SegmentError(
                f"{cam.name}: frame is {f.shape[1]}x{f.shape[0]}, camera is {cam.width}x{cam.height}"
            )
        out[cam.name] = segment_frame(
            f,
            plates[cam.name],
            params,
            ignore=None if ignore is None else ignore.get(cam.name),
            roi=None if roi is None else roi.get(cam.name),
        )
    unknown = set(frames) - set(rig.names)
    if unknown:
        raise SegmentError(f"frames for unknown cameras: {sorted(unknown)}")
    return out


def grabcut_refine(
    frame: np.ndarray,
    mask: np.ndarray,
    roi: np.ndarray | None = None,
    iterations: int = 4,
    scale: float = 0.5,
    sure_px: int = 15,
) -> np.ndarray:
    """Refine a rough silhouette with GrabCut (colour models of subject and scene).

    The rough mask's eroded core is *probable* foreground, the rest of ``roi`` probable
    background, outside ``roi`` sure background.  Useful when the plate is poor (a subject
    baked into a median plate leaves holes that a colour model can fill).  Run at ``scale``
    for speed; the result is upsampled to the frame's size.
    """
    frame = _check_image(frame, "frame")
    h, w = mask.shape
    small = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    sh, sw = small.shape[:2]
    m = cv2.resize(mask.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST)
    gc = np.full((sh, sw), cv2.GC_PR_BGD, np.uint8)
    gc[m > 0] = cv2.GC_PR_FGD
    k = max(1, int(sure_px * scale))
    core = cv2.erode(m, _disk(2 * k + 1))
    gc[core > 0] = cv2.GC_FGD
    if roi is not None:
        r = cv2.resize(roi.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST)
        gc[r == 0] = cv2.GC_BGD
    if not np.any((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)):
        return np.zeros((h, w), bool)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)
    cv2.grabCut(small, gc, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    fg = ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)).astype(np.uint8)
    return cv2.resize(fg, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
