"""The rigid skeleton: 15 joints from a curve skeleton and its volume (paper section 5).

``rigid_skeleton`` runs torso -> linking/segmentation -> joints -> left/right on any
curve skeleton given as world-space polylines (ours, or a 3-D thinning for the
benchmark's baseline). Beyond the paper: the shoulders are placed beside the neck along
the body's lateral line (the long axis of the chest's cross-section, averaged with the
line between the upper arms) instead of by eq. 5, the hips along the same line;
left/right takes the lateral line's sign from anatomy (toes point forward, knees bend
forward, elbows backward). Where the body shows its own proportions they replace the
priors of :mod:`hullskel.worker.rigid.priors`: the head centre is measured from the end
of the spine's skeleton, the neck divides torso-to-head as the sheet's segments do, and a
leg standing on the floor gives its own thigh and shank (stylised or unusual bodies differ
from the sheet by up to 30 %). A limb that the skeleton does not show (merged into the trunk,
cut off by a bad silhouette) is filled in from the anatomy with a low confidence and a
warning, so that every frame the torso and spine can be found for yields all 15 joints;
otherwise :class:`RigidError` names the step that could not proceed. A distal bone the
skeleton stops short of (a forearm or shank cut away by one view's silhouette) continues
the proximal bone (:func:`_reach`); a continued standing shank that lands below the
volume also gives back the stature the hull's extent lost.

All of that leans on the rig's up (legs are the lowest chains, the head the highest, the
feet stand on the volume's bottom, the stature is the volume's extent along up). A body
that is not upright -- crawling, rolling, upside down in a cartwheel -- is told from the
hull itself (:func:`_body_frame`): the trunk's axis (its thickest skeleton points) is far
from up, or the head (the thickest extremity) is at its bottom end. Such a frame is
labelled in the body's own frame: the trunk axis, pelvis to chest, replaces up; the head
is the thick tip, the feet the two extremities farthest from it along the skeleton; the
stature is the skeleton's head-to-foot span; no leg stands on a floor, and knees and
elbows may sit at a fold of their limb (:func:`_step_folded`). Upright frames take none of
these paths and keep their answers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hullskel.worker.rigid.joints import (
    _voxels_near,
    chest_lateral,
    foot_direction,
    segment_lengths,
    step_along,
)
from hullskel.worker.rigid.limbs import (
    HEAD_ABOVE_TORSO,
    HEAD_CUBE,
    Limb,
    Segmentation,
    arc_length,
    cut_at_junction,
    geodesic_from,
    neighbours,
    resample_polylines,
    segment_skeleton,
    skeleton_tips,
    unit,
)
from hullskel.worker.rigid.priors import ANKLE_HEIGHT, FILL_LENGTHS, TORSO_ABOVE_HIPS
from hullskel.worker.rigid.torso import (
    TRUNK_CORE_SHARE,
    box_density,
    occupied_xyz,
    summed_area_table,
    surface_distance,
    torso_point,
    trunk_axis,
)
from numba import njit

JOINT_NAMES = (
    "torso", "neck", "head",
    "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)  # fmt: skip

#: Point spacing of the resampled skeleton, in voxels.
SPACING_VOXELS = 1.5
#: Torso joint above the legs' skeleton junction, along the spine, in statures.
TORSO_ABOVE_JUNCTION = 0.045
#: Hip-joint midpoint below the torso joint, in statures (API.md's torso definition).
HIP_BELOW_TORSO = TORSO_ABOVE_HIPS


#: The head centre below the end of the spine's curve skeleton, in statures: a systematic
#: offset of the curve skeleton, measured on the dev frames of all three body families
#: (generator 0.026, MakeHuman 0.035, CesiumMan bind and off-bench times 0.028 H, each
#: within 0.008 H), although their heads are 0.12-0.22 H tall.
HEAD_BELOW_SKELETON_END = 0.03


class RigidError(Exception):
    """The rigid stage could not proceed: ``step`` (torso, linking, ...) and ``detail``."""

    def __init__(self, step: str, detail: str):
        self.step = step
        self.detail = detail
        super().__init__(f"{step}: {detail}")


@dataclass
class Rigid:
    """15 joints (world), the five segments, confidences and warnings."""

    joints: dict[str, np.ndarray]
    segments: dict[str, np.ndarray]
    confidence: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    height: float = 0.0


def _subject(params: Any) -> tuple[float | None, dict[str, float] | None, np.ndarray | None]:
    """(height, segment_lengths, facing_hint) from an API.md params dict or a Params object."""
    if params is None:
        return None, None, None
    if isinstance(params, dict):
        subject = params.get("subject") or {}
        height = subject.get("height")
        lengths = subject.get("segment_lengths")
        hint = params.get("facing_hint")
    else:
        height = getattr(params, "height", None)
        lengths = getattr(params, "segment_lengths", None)
        hint = getattr(params, "facing_hint", None)
    height = float(height) if height not in (None, 0) else None
    if lengths:
        lengths = {k: float(v) for k, v in lengths.items() if v not in (None, 0)} or None
    else:
        lengths = None
    if hint is not None:
        hint = np.asarray(hint, dtype=np.float64).reshape(3)
        hint = unit(hint) if np.all(np.isfinite(hint)) else None
        if hint is not None and not np.any(hint):
            hint = None
    return height, lengths, hint


@njit(cache=True)
def _mean_rows(xyz):
    """Column means ``(3,)`` of voxel indices ``xyz`` (N, 3), N > 0: ``xyz.mean(axis=0)``
    without its strided pass. The sums are of whole numbers below 2**53, exact in any
    order, so the quotient is the very one numpy's mean gives."""
    s = np.zeros(3)
    for i in range(xyz.shape[0]):
        s[0] += xyz[i, 0]
        s[1] += xyz[i, 1]
        s[2] += xyz[i, 2]
    return s / xyz.shape[0]


@dataclass
class _Voxels:
    """The occupied voxels, found once per frame: grid indices ``xyz`` (N, 3) (x, y, z)
    and their coordinate ``c`` (N,) along the rig's up, in voxels from voxel [0, 0, 0]."""

    xyz: np.ndarray
    c: np.ndarray

    def along_up(self, origin: np.ndarray, voxel: float, up: np.ndarray) -> np.ndarray:
        """World coordinate ``(N,)`` along the rig's ``up`` of every occupied voxel centre."""
        return float(origin @ up) + voxel * self.c


def _cog_and_extent(
    occupancy: np.ndarray, origin: np.ndarray, voxel: float, up: np.ndarray
) -> tuple[np.ndarray, float, _Voxels]:
    """Centre of gravity (section 5.1) and the volume's extent along ``up`` (the stature
    of an upright subject), from one pass over the voxels, and those voxels (for the
    sole's and the top's heights)."""
    xyz = occupied_xyz(occupancy)
    c = xyz @ up
    return (
        origin + voxel * _mean_rows(xyz),
        float((c.max() - c.min() + 1.0) * voxel),
        _Voxels(xyz, c),
    )


def _straight(a: np.ndarray, direction: np.ndarray, length: float, step: float) -> np.ndarray:
    m = max(int(math.ceil(length / step)), 2)
    return a[None] + np.linspace(0.0, length, m + 1)[:, None] * unit(direction)[None]


#: The trunk's axis (:func:`hullskel.worker.rigid.torso.trunk_axis`) at least this cosine
#: from the rig's up is a vertical trunk (upright, or upside down): dev frames standing,
#: walking, running and jumping 0.82-1.0, cartwheels 0.78, crawling and rolling 0.19-0.33
#: (53 deg from up is the boundary).
UPRIGHT_COS = 0.6
#: A skeleton point this thick (share of the thickest point's surface distance) or more
#: ends in a head: dev frames' heads 0.37-0.59, hands and feet 0.1-0.3 (a shadow blob or a
#: fat hull at the floor can reach 0.5, so the thickest tip alone does not decide upright).
HEAD_THICKNESS = 0.35
#: Arc length along the skeleton from the head's end to a foot's end, in statures: dev
#: frames of both families, upright and clean, 1.14-1.24 (the skeleton runs from inside
#: the head to the toes, and the legs' path bends through the pelvis).
HEAD_TO_FOOT_SPAN = 1.19
#: An upside-down body's feet are above the trunk's centre (statures; dev cartwheels and
#: rolls: 0.08-0.45 H).
FEET_ABOVE_TRUNK = 0.0
#: The head's end is nearer the trunk's centre along the skeleton than either foot's, by
#: this factor at least (0.35 H against 0.6-0.7 H; dev frames 0.44-0.55).
HEAD_NEARER_TRUNK = 0.75


#: A tip's thickness is the largest along its last stretch, this many trunk thicknesses
#: (the thickest point's surface distance, ~0.06 H) long: the skeleton may run on from the
#: head's centre to the top of the skull (0.09 H on dev cartwheels), where the tip point
#: itself is as thin as a hand.
TIP_REACH = 2.0


def _tip_thickness(
    pts: np.ndarray, th: np.ndarray, arc: np.ndarray, tips: np.ndarray, reach: float
) -> np.ndarray:
    """The thickest ``th`` ``(T,)`` within ``reach`` (world) of each tip on its own branch
    (points no more than ``1.5 reach`` nearer the root along the skeleton, ``arc``: a hand
    held by the face does not take the head's thickness)."""
    out = np.empty(len(tips))
    for i, t in enumerate(tips):
        d2 = np.sum((pts - pts[t]) ** 2, axis=1)
        near = (d2 <= reach * reach) & (arc >= arc[t] - 1.5 * reach)
        out[i] = th[near].max() if near.any() else th[t]
    return out


@dataclass
class _BodyFrame:
    """A subject that is not upright: its trunk ``axis`` (unit, pelvis to chest, world),
    ``tilt`` from the rig's up (radians), the ``head`` and ``feet`` skeleton-point
    indices, and the ``stature`` (world units) from the skeleton's span."""

    axis: np.ndarray
    tilt: float
    head: int
    feet: tuple[int, ...]
    stature: float


def _body_frame(
    pts: np.ndarray,
    occ: np.ndarray,
    origin: np.ndarray,
    voxel: float,
    up: np.ndarray,
    spacing: float,
    occupied: np.ndarray | None = None,
) -> _BodyFrame | None:
    """None when the subject is upright, else its own frame (:class:`_BodyFrame`).

    The trunk is the thickest part of a body: its axis comes from the skeleton's
    thickest points. The head is the thickest of the skeleton's extremities (a round,
    thick tip; hands and feet are thin), the feet are the two extremities farthest from
    it along the skeleton, and the head's side of the trunk is the chest's. A trunk
    within :data:`UPRIGHT_COS` of up with the head's end upwards is upright; so is one
    whose top holds a thick tip (a head) even if a thicker tip lies below (a foot in a
    shadow blob): only a body whose every high extremity is thin, and one of whose feet is
    above its trunk, is upside down; a top as thick as the trunk (a back curled in a roll)
    is no head. A head tip thin as a hand (its skeleton runs on to the skull's top) is
    measured along its last stretch (:func:`_tip_thickness`) when no tip is thick. A "head" farther from the trunk along the skeleton
    than its feet ends a limb, and the rig's up stays. Upright frames keep the rig's up
    and every rule that leans on it (lowest points are feet, the floor); this function
    answers None for them, and when it cannot tell.

    Parameters
    ----------
    pts : (N, 3) float
        Resampled curve-skeleton points, world units.
    occ : (nz, ny, nx) bool
        The volume.
    origin : (3,) float
        World centre of voxel [0, 0, 0].
    voxel : float
        Voxel size, world units.
    up : (3,) float
        The rig's unit up vector.
    spacing : float
        The skeleton points' spacing, world units.
    occupied : (M, 3) float or None
        The volume's occupied voxel indices (x, y, z; :func:`occupied_xyz`), if found.

    Returns
    -------
    _BodyFrame or None
    """
    th = surface_distance(occ, origin, voxel, pts, occupied)
    if not np.any(th > 0):
        return None
    centre, a = trunk_axis(pts, th)
    if not np.any(a):
        return None
    upright_axis = abs(float(a @ up)) >= UPRIGHT_COS
    top = int(np.argmax(pts @ up))
    if upright_axis and HEAD_THICKNESS * th.max() <= th[top] < TRUNK_CORE_SHARE * th.max():
        # a vertical trunk with a thick top: upright (the common case, cheap); a top as
        # thick as the trunk is the trunk itself (the back of a body curled in a roll)
        return None
    nbrs = neighbours(pts, 8.0 * spacing)
    root = int(np.argmin(np.linalg.norm(pts - centre, axis=1)))
    arc, _ = geodesic_from(pts, nbrs, spacing, root)
    tips = skeleton_tips(pts, arc, 3.0 * spacing, 6.0 * spacing)
    if len(tips) < 3:
        return None
    tip_th = th[tips]
    if tip_th.max() < HEAD_THICKNESS * th.max():
        tip_th = _tip_thickness(pts, th, arc, tips, TIP_REACH * float(th.max()))
    head = int(tips[np.argmax(tip_th)])
    if tip_th.max() < HEAD_THICKNESS * th.max():
        return None  # no tip is a head: nothing better than the rig's up to go on
    axis = a if float((pts[head] - centre) @ a) >= 0 else -a
    if upright_axis:
        if float(axis @ up) > 0:
            return None
        high = (pts[tips] - centre) @ up > 0
        if np.any(tip_th[high] >= HEAD_THICKNESS * th.max()):
            return None  # a head above the trunk: upright, a foot merely looked thicker
    arc_h, _ = geodesic_from(pts, nbrs, spacing, head)
    others = [int(t) for t in tips if t != head and np.isfinite(arc_h[t])]
    if len(others) < 2:
        return None
    others.sort(key=lambda t: -arc_h[t])
    feet = tuple(others[:2])
    if arc[head] > HEAD_NEARER_TRUNK * min(arc[f] for f in feet):
        return None  # the "head" ends a limb (a foot in a shadow blob): not a body's frame
    stature = float(np.mean(arc_h[list(feet)])) / HEAD_TO_FOOT_SPAN
    if upright_axis and np.all((pts[list(feet)] - centre) @ up < FEET_ABOVE_TRUNK * stature):
        # Upside down, a foot is up in the air (both, in a handstand; one, mid-cartwheel
        # with the legs apart). A "head" whose farthest extremities all hang below the
        # trunk is a foot (thick in a shadow blob) of an upright body whose head the
        # skeleton lost (a fist against the face).
        return None
    tilt = math.acos(float(np.clip(axis @ up, -1.0, 1.0)))
    return _BodyFrame(axis, tilt, head, feet, stature)


def rigid_skeleton(
    polylines: list[np.ndarray], hull: Any, up: np.ndarray, params: Any = None
) -> Rigid:
    """15 joints of the subject from its curve skeleton.

    Parameters
    ----------
    polylines : list of (M, 3) float
        The curve skeleton, world coordinates (rig units).
    hull : object with ``occupancy`` (nz, ny, nx) bool, ``origin`` (3,) world centre of
        voxel [0, 0, 0] and ``voxel_size`` (rig units) -- :class:`hullskel.worker.hull.carve.Hull`.
    up : (3,) float
        The rig's up vector (any unit vector).
    params : dict (API.md params) or ``hullskel.worker.params.Params`` or None
        ``subject.height``, ``subject.segment_lengths`` and ``facing_hint`` are used.

    Returns
    -------
    Rigid
        ``joints`` {name: (3,) world} for all 15 names of API.md, ``segments`` {spine,
        left_leg, right_leg, left_arm, right_arm: (M, 3) world, root first},
        ``confidence`` {"left_right": float, "joints": {name: float}} in [0, 1].

    Raises
    ------
    RigidError
        When the skeleton or volume is empty or no torso/leg could be linked.
    """
    warnings: list[str] = []
    up = unit(np.asarray(up, dtype=np.float64).reshape(3))
    if not np.any(up):
        up = np.array([0.0, 0.0, 1.0])
    occ = np.asarray(hull.occupancy, dtype=bool)
    origin = np.asarray(hull.origin, dtype=np.float64)
    voxel = float(hull.voxel_size)
    height_given, lengths_given, hint = _subject(params)
    if not occ.any():
        raise RigidError("torso", "the volume is empty")
    cog, height_hull, vox = _cog_and_extent(occ, origin, voxel, up)
    spacing = SPACING_VOXELS * voxel
    pts = resample_polylines(list(polylines or []), spacing)
    if len(pts) < 10:
        raise RigidError("torso", f"the curve skeleton has {len(pts)} points; too few for a body")
    # Is the subject upright? If not, the trunk's own axis (pelvis to chest) plays the
    # part of ``up`` from here on, the stature comes from the skeleton's span rather than
    # the volume's extent along up, the extremities are told apart by shape and there is
    # no floor to stand on.
    frame = _body_frame(pts, occ, origin, voxel, up, spacing, vox.xyz)
    starts = None
    if frame is not None:
        up = frame.axis
        height_hull = frame.stature
        starts = {"legs": list(frame.feet), "spine": [frame.head]}
        warnings.append(
            f"the subject is not upright (trunk {math.degrees(frame.tilt):.0f} deg from up): "
            "limbs labelled from the body's shape, stature from its skeleton"
        )
    height = height_given or height_hull

    # 5.1 torso
    # Volume density only where the torso can be (the snap looks near the centre of gravity).
    d_cog = np.linalg.norm(pts - cog, axis=1)
    where = np.flatnonzero(d_cog < 0.3 * height)
    if len(where) < 8:
        where = np.arange(len(pts))
    dens = np.zeros(len(pts))
    sat = summed_area_table(occ)  # both density lookups share the volume's table
    dens[where] = box_density(occ, origin, voxel, pts[where], 0.07 * height, sat)
    _, torso_idx = torso_point(pts, cog, radius=0.15 * height, density=dens)

    # 5.2 linking and segmentation
    above = np.flatnonzero(pts @ up > pts[torso_idx] @ up + HEAD_ABOVE_TORSO * height)
    tip_density = np.zeros(len(pts))
    tip_density[above] = box_density(occ, origin, voxel, pts[above], HEAD_CUBE * height, sat)
    seg = segment_skeleton(pts, torso_idx, up, height, spacing, tip_density, starts)
    warnings.extend(seg.warnings)
    if not seg.legs:
        detail = "no leg could be linked from the lowest skeleton points to the torso"
        if len(polylines or []) < 3:
            # a curve skeleton of one or two pieces has lost its limbs: at low resolution a
            # limb a few voxels thick leaves no curve of its own
            detail += (
                f" (the curve skeleton has {len(polylines or [])} piece(s) and no limbs; at "
                f"{voxel:.3g} rig units a voxel, thin limbs drop out: a higher "
                "params.resolution may help)"
            )
        raise RigidError("linking", detail)
    if height_given is None:
        # stature = the volume's extent along up (upright subjects). Tried and dropped: the
        # skeleton's spine plus shorter leg for bent subjects -- better on the bench's mocap
        # frames, worse on held-out frames of the same clips (path lengths are too noisy).
        height = height_hull
    lengths = segment_lengths(height, lengths_given)
    filled: list[tuple[np.ndarray, np.ndarray]] = []
    # the sole: the volume's bottom along up (a body that is not upright stands on no floor)
    floor = (
        None if frame is not None else float(np.min(vox.along_up(origin, voxel, up))) - 0.5 * voxel
    )
    given = frozenset(lengths_given or {})
    rigid = _joints(
        seg,
        occ,
        origin,
        voxel,
        up,
        height,
        lengths,
        hint,
        spacing,
        list(warnings),
        filled,
        floor,
        given,
        frame is not None,
    )
    if height_given is None and filled and frame is None:
        # An ankle continued below the volume's lowest point: the standing shank and foot
        # are missing from the hull (one view lost them), so the hull's extent is short of
        # the stature. The stature then reaches from the top down to that ankle plus the
        # ankle's height above the sole; a few rounds settle the lengths it scales.
        top = float(np.max(vox.along_up(origin, voxel, up))) + 0.5 * voxel
        bottom = top - height_hull
        for _ in range(3):
            if not filled:
                break
            # only a leg whose skeleton runs down to the volume's bottom (the volume
            # stops where the leg does) and whose ankle lands below it
            low = min(
                (float(a @ up) for a, end in filled if float(end @ up) < bottom + 0.06 * height),
                default=math.inf,
            )
            if low > bottom - 0.02 * height:
                break
            height = min(
                max(height, (top - low) / (1.0 - ANKLE_ABOVE_SOLE)), MAX_STATURE_GAIN * height_hull
            )
            filled = []
            rigid = _joints(
                seg,
                occ,
                origin,
                voxel,
                up,
                height,
                segment_lengths(height, lengths_given),
                hint,
                spacing,
                list(warnings),
                filled,
                floor,
                given,
            )
    return rigid


#: The ankle joint's height above the sole, in statures (ANTHROPOMETRY.md: 0.039 H).
ANKLE_ABOVE_SOLE = ANKLE_HEIGHT
#: The stature recovered from a continued shank stays within this factor of the hull's
#: extent (a shank is ~0.25 H).
MAX_STATURE_GAIN = 1.35


def _joints(
    seg: Segmentation,
    occ: np.ndarray,
    origin: np.ndarray,
    voxel: float,
    up: np.ndarray,
    height: float,
    L: dict[str, float],
    hint: np.ndarray | None,
    spacing: float,
    warnings: list[str],
    shank_filled: list[tuple[np.ndarray, np.ndarray]] | None = None,
    floor: float | None = None,
    given: frozenset[str] = frozenset(),
    folded: bool = False,
) -> Rigid:
    """The 15 joints on a segmentation; ``floor`` is the sole's height along ``up`` (the
    volume's bottom), ``given`` the names of the segment lengths the caller gave (those
    are not measured); ``folded``: knees and elbows may sit at a fold of their limb's path
    (:func:`_step_folded`; a body that is not upright crawls, tucks and kneels)."""
    step_joint = _step_folded if folded else step_along
    shank_filled = [] if shank_filled is None else shank_filled
    torso = seg.points[seg.torso_index].copy()
    conf: dict[str, float] = {}
    conf["torso"] = 0.9

    # Spine: torso -> neck -> head.
    if seg.spine is not None:
        spine = seg.spine.path
        spine_conf = 0.9 - 0.4 * seg.spine.tightness
    else:
        spine = _straight(torso, up, FILL_LENGTHS["spine"] * height, spacing)
        spine_conf = 0.1
    legs: list[Limb] = list(seg.legs)
    trunk = spine  # every trunk point, for cutting the arms at their junction
    axis0 = unit(spine[-1] - torso) if np.any(spine[-1] - torso) else up

    # The torso point again, now from the pelvis: the legs' skeletons meet at a
    # junction below the navel; the torso joint lies TORSO_ABOVE_JUNCTION * H above it
    # along the spine (a systematic offset of the curve skeleton, measured by the bench).
    junction = torso
    j_radius = max(2.5 * spacing, 0.03 * height)
    leg_start = [0, 0]
    if len(legs) == 2:
        ja = _common_prefix(legs[0].path, legs[1].path, j_radius)
        jb = _common_prefix(legs[1].path, legs[0].path, j_radius)
        leg_start = [ja, jb]
        junction = legs[0].path[ja]
        chain = np.concatenate([legs[0].path[ja::-1], spine[1:]])
        trunk = np.concatenate([chain, legs[1].path[: jb + 1]])
        t2, _, ok = step_along(chain, junction, TORSO_ABOVE_JUNCTION * height)
        if ok and (t2 - junction) @ up < 0.5 * TORSO_ABOVE_JUNCTION * height:
            # The step must go up the spine. A leg path that loops up through the pelvis
            # before turning down puts the junction above the torso point (which sits too
            # low), and the chain then leads down into the legs: step up the spine from
            # its point nearest the junction instead.
            chain = spine[_nearest(spine, junction) :]
            t2, _, ok = step_along(chain, junction, TORSO_ABOVE_JUNCTION * height)
            ok = ok and (t2 - junction) @ up > 0.5 * TORSO_ABOVE_JUNCTION * height
        if ok:
            torso = t2
            spine = np.concatenate([[torso], chain[_nearest(chain, torso) + 1 :]])
    neck, k, ok = step_along(spine, torso, L["torso_neck"])
    conf["neck"] = spine_conf * (1.0 if ok else 0.4)
    head, _, ok = step_along(spine, neck, L["neck_head"], k + 1)
    if not ok:  # the head's skeleton ends near its centre: stay on the spine's line
        head = neck + unit(spine[-1] - neck) * L["neck_head"] if np.any(spine[-1] - neck) else head
    top = spine[-1]
    if seg.spine is not None and (top - neck) @ axis0 > 0.5 * L["neck_head"]:
        # The spine's skeleton ends inside the head a fixed share of the stature above
        # the head's centre, whatever the head's size (CesiumMan's is 0.22 H tall): the
        # head is measured from the body, not stepped from the neck by the sheet's length.
        head = step_along(spine[::-1], top, HEAD_BELOW_SKELETON_END * height)[0]
        ok = True
        if "torso_neck" not in given:
            # Both ends of the trunk are measured now: the neck divides torso-to-head as
            # the sheet's segments do, whatever the stature estimate (a crouching
            # subject's hull is shorter than its stature).
            share = L["torso_neck"] / (L["torso_neck"] + L["neck_head"])
            nk, _, on_spine = step_along(spine, torso, share * float(np.linalg.norm(head - torso)))
            if on_spine:
                neck = nk
    conf["head"] = spine_conf * (1.0 if ok else 0.6)
    axis = unit(neck - torso)
    if not np.any(axis):
        axis = axis0

    while len(legs) < 2:
        warnings.append("a leg was not found on the skeleton; it is placed from the anatomy")
        legs.append(
            Limb(
                "leg_fill",
                _straight(torso, -axis, FILL_LENGTHS["leg"] * height, spacing),
                np.zeros(0, np.int64),
                1.0,
                False,
            )
        )
    arms: list[Limb] = list(seg.arms)
    while len(arms) < 2:
        warnings.append("an arm was not found on the skeleton; it is placed from the anatomy")
        arms.append(
            Limb(
                "arm_fill",
                _straight(neck, -axis, FILL_LENGTHS["arm"] * height, spacing),
                np.zeros(0, np.int64),
                1.0,
                False,
            )
        )
    arm_parts = [
        cut_at_junction(arm, trunk, j_radius)[0] if arm.linked else arm.path for arm in arms
    ]

    # The body's lateral line (the subject's left or right, not yet which): the chest's
    # long axis, else the line between the thighs, else between the upper arms.
    thigh = [
        step_along(leg.path, junction, 0.12 * height, leg_start[i])[0] for i, leg in enumerate(legs)
    ]
    uppers = [_upper_arm(part, neck, L) for part in arm_parts]
    lat, ratio = chest_lateral(occ, origin, voxel, neck, axis, height)
    if ratio < 1.15 or not np.any(lat):
        for d in (
            thigh[0] - thigh[1],
            uppers[0] - uppers[1],
            np.cross(axis, [1.0, 0, 0]),
            np.cross(axis, [0, 1.0, 0]),
        ):
            lat = unit(d - (d @ axis) * axis)
            if np.linalg.norm(d - (d @ axis) * axis) > 1e-6 * height:
                break
    # The chest's section is a second-hand cue where few views carve it (four cameras leave
    # a polygon whose long axis follows the cameras): where both arms are linked and hang
    # apart, the line between the upper arms, an independent measurement of the same
    # lateral direction, is averaged in.
    between = uppers[0] - uppers[1]
    between = between - (between @ axis) * axis
    if all(a.linked for a in arms) and np.linalg.norm(between) > UPPER_ARMS_APART * height:
        u = unit(between)
        lat = unit(lat + (u if u @ lat >= 0 else -u))

    def line_occ(a: np.ndarray, d: np.ndarray, length: float) -> float:
        return _line_occupancy(occ, origin, voxel, a, d, length)

    # Legs: hips beside the pelvis along the lateral line (the skeleton's legs meet
    # medially, the femoral heads are lateral), then hip -> knee -> ankle along each leg.
    drop = min(HIP_BELOW_TORSO * height, 0.95 * L["torso_hip"])
    hip_mid = torso - drop * axis
    half = math.sqrt(max(L["torso_hip"] ** 2 - drop**2, 0.0))
    leg_signs = (1.0, -1.0) if (thigh[0] - thigh[1]) @ lat >= 0 else (-1.0, 1.0)
    hips = [hip_mid + leg_signs[i] * half * lat for i in range(len(legs))]

    # A leg whose foot stands on the floor shows its own length: the ankle is where its
    # path comes down to the ankle's height and the knee splits hip-ankle as thigh to
    # shank (legs differ from the sheet's by up to 30 %, CesiumMan's). A leg in the air
    # takes the standing legs' measured lengths.
    def occ_near(c: np.ndarray, r: float) -> np.ndarray:
        return _voxels_near(occ, origin, voxel, c, r)

    standing: list[tuple[np.ndarray, np.ndarray, int] | None] = [None] * len(legs)
    if floor is not None and not {"hip_knee", "knee_ankle"} & given:
        standing = [
            _standing_leg(leg.path, hips[i], leg_start[i], up, floor, height, L, occ_near)
            for i, leg in enumerate(legs)
        ]
    measured = [m for m in standing if m is not None]
    Lleg = dict(L)
    if measured:
        Lleg["hip_knee"] = float(
            np.mean([np.linalg.norm(m[0] - hp) for m, hp in zip(standing, hips, strict=True) if m])
        )
        Lleg["knee_ankle"] = float(np.mean([np.linalg.norm(m[1] - m[0]) for m in measured]))
    leg_joints = []
    for i, leg in enumerate(legs):
        c = 0.9 - 0.4 * leg.tightness if leg.linked else 0.1
        hip = hips[i]
        if standing[i] is not None:
            knee, ankle, k = standing[i]
            ok2 = ok3 = True
            shin = step_along(leg.path, knee, 0.5 * np.linalg.norm(ankle - knee), k + 1)[0]
        else:
            knee, k, ok2 = step_joint(leg.path, hip, Lleg["hip_knee"], leg_start[i])
            shin = step_along(leg.path, knee, 0.5 * Lleg["knee_ankle"], k + 1)[0]
            ankle, k, ok3 = _reach(
                leg.path,
                knee,
                Lleg["knee_ankle"],
                k + 1,
                knee - hip,
                line_occ,
                share=MISSING_SHANK_SHARE,
            )
            if not ok3 and np.linalg.norm(ankle - leg.path[-1]) > 0.4 * Lleg["knee_ankle"]:
                shank_filled.append((ankle, leg.path[-1]))  # most of the shank is off the skeleton
        leg_joints.append(
            {
                "hip": hip,
                "knee": knee,
                "ankle": ankle,
                "sign": leg_signs[i],
                "shin": shin,
                "bent": ok2,
                "conf": (c, c * (1 if ok2 else 0.4), c * (1 if ok3 else 0.4)),
                "path": leg.path,
            }
        )

    # Arms: shoulders beside the neck, elbow and wrist along each arm.
    arm_signs = (1.0, -1.0) if (uppers[0] - uppers[1]) @ lat >= 0 else (-1.0, 1.0)
    arm_joints = [
        _arm_joints(arm, part, sgn, lat, neck, L, line_occ, step_joint)
        for arm, part, sgn in zip(arms, arm_parts, arm_signs, strict=True)
    ]

    # Left / right: which way along the lateral line is the subject's left.
    forward_axis = unit(np.cross(lat, axis))  # the subject's forward if +lat is its left
    score, lr_conf = _facing(
        leg_joints, arm_joints, occ, origin, voxel, axis, forward_axis, height, hint
    )
    plus_is_left = score >= 0
    leg_joints.sort(key=lambda j: -j["sign"] if plus_is_left else j["sign"])
    arm_joints.sort(key=lambda j: -j["sign"] if plus_is_left else j["sign"])
    sep = min(abs(float((thigh[0] - thigh[1]) @ lat)), abs(float((uppers[0] - uppers[1]) @ lat)))
    lr_conf = float(np.clip(lr_conf * math.tanh(sep / (0.08 * height)), 0.0, 1.0))

    joints = {"torso": torso, "neck": neck, "head": head}
    segments: dict[str, np.ndarray] = {"spine": spine}
    for side, lj, aj in (
        ("left", leg_joints[0], arm_joints[0]),
        ("right", leg_joints[1], arm_joints[1]),
    ):
        for name, cv in zip(("hip", "knee", "ankle"), lj["conf"], strict=True):
            joints[f"{side}_{name}"] = lj[name]
            conf[f"{side}_{name}"] = cv * (0.5 + 0.5 * lr_conf)
        for name, cv in zip(("shoulder", "elbow", "wrist"), aj["conf"], strict=True):
            joints[f"{side}_{name}"] = aj[name]
            conf[f"{side}_{name}"] = cv * (0.5 + 0.5 * lr_conf)
        segments[f"{side}_leg"] = lj["path"]
        segments[f"{side}_arm"] = aj["path"]
    joints = {n: np.asarray(joints[n], dtype=np.float64) for n in JOINT_NAMES}
    confidence = {
        "left_right": round(lr_conf, 4),
        "joints": {n: round(float(np.clip(conf[n], 0, 1)), 4) for n in JOINT_NAMES},
    }
    return Rigid(joints, segments, confidence, warnings, height)


#: A leg stands when its skeleton ends this close (statures) above the sole ...
STANDING_END = 0.03
#: ... in a foot: the hull at the floor reaches this far (statures) along its long axis
#: around the leg's end (a foot is 0.152 H long, a shank's section ~0.06 H across; a shank
#: cut off by a view's silhouette ends in a section, not a foot).
FOOT_MIN_EXTENT = 0.12


def _standing_leg(
    path: np.ndarray,
    hip: np.ndarray,
    start: int,
    up: np.ndarray,
    floor: float,
    height: float,
    L: dict[str, float],
    occ_near: Callable[[np.ndarray, float], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, int] | None:
    """Knee and ankle of a leg standing on the floor, measured on its own path.

    The ankle is where the path (hip to foot) first comes down to the ankle centre's height
    above the sole (ANTHROPOMETRY.md: 0.039 H), or where it turns forward into the foot
    before that (below twice that height, going more across than down); the knee is the
    path point that splits the hip-to-ankle distances as the thigh to the shank.

    Parameters
    ----------
    path : (M, 3) float
        The leg's skeleton path, torso first, world units.
    hip : (3,) float
        The hip joint, world units.
    start : int
        Index of the path's first point below the legs' junction.
    up : (3,) float
        Unit up vector.
    floor : float
        The sole's coordinate along ``up`` (the volume's bottom), world units.
    height : float
        Stature H, world units.
    L : dict
        Segment lengths (world units); ``hip_knee`` / ``knee_ankle`` give the split.
    occ_near : callable or None
        ``occ_near(centre, radius)`` -> (K, 3) occupied voxel centres near a point; with
        it, the leg only stands where the hull at the floor is a foot
        (:data:`FOOT_MIN_EXTENT`), not a shank's cut section.

    Returns
    -------
    (knee, ankle, k) or None
        World points ``(3,)`` and the knee's segment index on ``path``; None when the leg
        does not stand or its measured thigh plus shank is outside 0.6-1.2 of ``L``'s.
    """
    h = path @ up - floor
    if len(path) < 4 or h[-1] > STANDING_END * height:
        return None
    if occ_near is not None:
        foot = occ_near(path[-1], 0.13 * height)
        foot = foot[(foot @ up - floor) < 1.5 * ANKLE_HEIGHT * height]
        if len(foot) < 3:
            return None
        flat = foot - np.outer(foot @ up, up)
        flat = flat - flat.mean(axis=0)
        w, v = np.linalg.eigh(flat.T @ flat)
        along = flat @ v[:, 2]
        if float(along.max() - along.min()) < FOOT_MIN_EXTENT * height:
            return None
    low = np.flatnonzero((h <= ANKLE_HEIGHT * height) & (np.arange(len(path)) > start))
    if len(low) == 0 or low[0] == 0:
        return None
    j = int(low[0])
    # interpolate the crossing of the ankle height between points j - 1 and j
    a, b = h[j - 1], h[j]
    t = float(np.clip((a - ANKLE_HEIGHT * height) / (a - b), 0.0, 1.0)) if a > b else 1.0
    ankle = path[j - 1] + t * (path[j] - path[j - 1])
    # A path that runs on into the foot above the ankle's height turns forward at the
    # ankle first: the first point near the floor where it goes more across than down.
    step = np.diff(path, axis=0)
    down = -(step @ up)
    across = np.linalg.norm(step - np.outer(step @ up, up), axis=1)
    corner = np.flatnonzero(
        (np.arange(1, len(path)) > start)
        & (np.arange(1, len(path)) < j)
        & (h[1:] < 2.0 * ANKLE_HEIGHT * height)
        & (across > np.abs(down))
    )
    if len(corner):
        j = int(corner[0]) + 1
        ankle = path[j].copy()
    share = L["hip_knee"] / (L["hip_knee"] + L["knee_ankle"])
    seg = path[start:j]
    if len(seg) < 2:
        return None
    dh = np.linalg.norm(seg - hip, axis=1)
    da = np.linalg.norm(seg - ankle, axis=1)
    f = dh / np.maximum(dh + da, 1e-9)
    above = np.flatnonzero(f >= share)
    if len(above) == 0 or above[0] == 0:
        return None
    m = int(above[0])
    u = float(np.clip((share - f[m - 1]) / max(f[m] - f[m - 1], 1e-9), 0.0, 1.0))
    knee = seg[m - 1] + u * (seg[m] - seg[m - 1])
    total = float(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    prior = L["hip_knee"] + L["knee_ankle"]
    if not 0.6 * prior <= total <= 1.2 * prior:
        return None
    return knee, ankle, start + m - 1


def _common_prefix(a: np.ndarray, b: np.ndarray, radius: float) -> int:
    """Index of the last point of path ``a``'s initial run that stays near path ``b``."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(b).query(a, k=1)
    off = np.flatnonzero(d >= radius)
    return int(max(off[0] - 1, 0)) if len(off) else len(a) - 1


def _nearest(path: np.ndarray, p: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(path - p, axis=1)))


#: :func:`_step_folded`: the joint is looked for within this many times the bone's length
#: of path (the path starts beside the proximal joint, not on it: the legs' junction is
#: medial to the hips) ...
FOLD_SLACK = 1.3
#: ... and a fold counts when the path comes this close to the bone's length before it
#: turns back (a path that never gets that far is short, not folded).
FOLD_REACH = 0.7


def _step_folded(
    path: np.ndarray, origin: np.ndarray, length: float, start: int = 0
) -> tuple[np.ndarray, int, bool]:
    """:func:`step_along` for a limb that may fold back on itself at the joint.

    A knee bent past a right angle (kneeling, crawling, a tucked roll) brings the path
    back towards the hip before the thigh's length is reached, and the first path point
    that far from the hip is down the shank or in the foot. Within :data:`FOLD_SLACK`
    times ``length`` of arc from ``start`` the joint is the first point at ``length``
    from ``origin``; where the path gets no farther than that, its farthest point from
    ``origin`` (the fold) if at least :data:`FOLD_REACH` of ``length`` away.

    Parameters
    ----------
    path : (M, 3) float
        The limb's path, root first, world units.
    origin : (3,) float
        The proximal joint, world units.
    length : float
        The bone's length, world units.
    start : int
        The first segment to search.

    Returns
    -------
    (point, segment index, reached)
        As :func:`step_along`.
    """
    p, k, ok = step_along(path, origin, length, start)
    start = max(0, min(int(start), len(path) - 1))
    if len(path) - start < 2:
        return p, k, ok
    s = arc_length(path[start:])
    window = np.flatnonzero(s <= FOLD_SLACK * length) + start
    if ok and k + 1 <= window[-1]:
        return p, k, ok
    d = np.linalg.norm(path[window] - origin, axis=1)
    j = int(window[np.argmax(d)])
    if float(d.max()) < FOLD_REACH * length:
        return p, k, ok
    return path[j].copy(), max(j - 1, start), True


def _bend(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Offset ``(3,)`` of ``b`` from the line through ``a`` and ``c`` (a limb's bend)."""
    u = c - a
    n2 = float(u @ u)
    return b - (a + float((b - a) @ u) / n2 * u) if n2 > 0 else np.zeros(3)


def _soft(v: np.ndarray, floor: float) -> np.ndarray:
    """``v`` shrunk by ``floor`` in length (cues below their noise level count for nothing)."""
    n = float(np.linalg.norm(v))
    return v * (1.0 - floor / n) if n > floor else np.zeros(3)


#: Weights and noise floors (statures) of the facing cues: feet point forward, knees
#: bend forward, elbows bend backward (the forearm folds to the front).
FACING_CUES = {"foot": (1.0, 0.008), "knee": (1.0, 0.012), "elbow": (0.5, 0.015)}
#: Half the width of the band (statures, across the body) the foot cue looks in: a
#: forefoot is ~0.055 H wide; a shadow blob on the floor spreads much wider.
FOOT_HALF_WIDTH = 0.045


def _facing(
    leg_joints: list[dict],
    arm_joints: list[dict],
    occ: np.ndarray,
    origin: np.ndarray,
    voxel: float,
    axis: np.ndarray,
    forward_axis: np.ndarray,
    height: float,
    hint: np.ndarray | None,
) -> tuple[float, float]:
    """Evidence (world units along ``forward_axis``) that ``forward_axis`` is the
    subject's forward, and how sure we are of its sign, in [0, 1]."""

    def across(v: np.ndarray) -> np.ndarray:
        return v - (v @ axis) * axis

    lat = np.cross(axis, forward_axis)

    w_f, f_f = FACING_CUES["foot"]
    w_k, f_k = FACING_CUES["knee"]
    w_e, f_e = FACING_CUES["elbow"]
    total = np.zeros(3)
    for lj in leg_joints:
        f = across(
            foot_direction(
                occ,
                origin,
                voxel,
                lj["ankle"],
                lj["knee"],
                0.13 * height,
                lat,
                FOOT_HALF_WIDTH * height,
            )
        )
        # The leg's skeleton also turns into the foot at its end: end minus the point
        # 0.12 H before it, across the body axis.
        path = lj["path"]
        corner, _, ok = step_along(path[::-1], path[-1], 0.12 * height)
        g = across(path[-1] - corner) if ok else np.zeros(3)
        if (
            np.linalg.norm(g) > 0.03 * height
            and np.linalg.norm(f) > FACING_CUES["foot"][1] * height
        ):
            f = f + 0.03 * height * unit(g)
        total += w_f * _soft(f, f_f * height)
        # The knee's bend, measured mid-shin (an ankle placed too far would slide into the
        # foot and fake a backward bend).
        if lj["bent"]:
            total += w_k * _soft(across(_bend(lj["hip"], lj["knee"], lj["shin"])), f_k * height)
    for aj in arm_joints:
        if aj["bent"]:
            total -= w_e * _soft(
                across(_bend(aj["shoulder"], aj["elbow"], aj["fore"])), f_e * height
            )
    score = float(total @ forward_axis)
    conf = math.tanh(abs(score) / (0.03 * height))
    if hint is not None:
        h = float(hint @ forward_axis)
        if abs(h) > 0.2:
            return math.copysign(1.0, h) * 1e3 * height, max(0.9, conf)
    return score, conf


#: The upper arms' line counts for the lateral direction when the arms' upper parts are
#: this far apart (statures): their points lie at least half the neck-to-shoulder 0.105 H
#: from the neck, so arms on either side of the chest are 0.1 H apart or more; closer,
#: both lie on one side or in front, and their line is not the lateral one.
UPPER_ARMS_APART = 0.1


#: Where a distal bone is missing entirely (the path stops at the elbow), the joint is
#: put this share of the bone's length along the proximal bone's direction: a forearm
#: cut away by a silhouette hole mostly continues the upper arm, one folded onto the
#: chest (jogging, punching) leaves the skeleton at the elbow too; halfway hedges both.
MISSING_BONE_SHARE = 0.5
#: The same for a missing shank (knee to ankle): legs fold far less often than arms, and
#: a shank cut away by one view's silhouette (it matched the background) continues the
#: thigh.
MISSING_SHANK_SHARE = 1.0


def _reach(
    path: np.ndarray,
    origin: np.ndarray,
    length: float,
    start: int = 0,
    straight: np.ndarray | None = None,
    occ_test: Callable[[np.ndarray, np.ndarray, float], float] | None = None,
    share: float | None = None,
) -> tuple[np.ndarray, int, bool]:
    """:func:`step_along`, and where the path ends short of ``length`` (a hand or foot
    carved away, a limb cut by a silhouette hole) the joint is put ``length`` from
    ``origin`` towards the path's end: the bone goes on where the volume stops. Where
    the path stops at ``origin`` itself (the whole distal bone is missing), the joint
    continues the proximal bone's direction ``straight``: all the way where the volume
    holds the straight continuation (``occ_test(origin, direction, length)``, its occupied
    share), else :data:`MISSING_BONE_SHARE` of it."""
    p, k, ok = step_along(path, origin, length, start)
    if not ok:
        d = p - origin
        n = float(np.linalg.norm(d))
        if n > 0.25 * length:
            p = origin + d * (length / n)
        elif straight is not None and np.any(straight):
            share = MISSING_BONE_SHARE if share is None else share
            if occ_test is not None and occ_test(origin, unit(straight), length) > 0.3:
                share = 1.0  # the volume goes on straight: the skeleton missed it
            p = origin + share * length * unit(straight)
    return p, k, ok


def _upper_arm(part: np.ndarray, neck: np.ndarray, L: dict[str, float]) -> np.ndarray:
    """Mean of an arm path's points between half the shoulder width and the upper arm's
    middle (its distance from the neck): which side of the body the arm hangs on."""
    d = np.linalg.norm(part - neck, axis=1)
    sel = (d > 0.5 * L["neck_shoulder"]) & (d < L["neck_shoulder"] + 0.6 * L["shoulder_elbow"])
    return part[sel].mean(axis=0) if sel.any() else part.mean(axis=0)


def _line_occupancy(
    occ: np.ndarray,
    origin: np.ndarray,
    voxel: float,
    a: np.ndarray,
    direction: np.ndarray,
    length: float,
) -> float:
    """Occupied share of the hull along ``a + t * direction``, t in [0.4, 1.2] ``length``
    (is the straight continuation of a bone in the volume?)."""
    t = np.linspace(0.4, 1.2, 17) * length
    ijk = np.rint((a[None] + t[:, None] * direction[None] - origin) / voxel).astype(np.int64)[
        :, ::-1
    ]
    inside = np.all((ijk >= 0) & (ijk < np.array(occ.shape)), axis=1)
    if not inside.any():
        return 0.0
    z, y, x = ijk[inside].T
    return float(occ[z, y, x].sum()) / len(t)


def _arm_joints(
    arm: Limb,
    part: np.ndarray,
    sign: float,
    lat: np.ndarray,
    neck: np.ndarray,
    L: dict[str, float],
    line_occ: Callable[[np.ndarray, np.ndarray, float], float] | None = None,
    step_joint: Callable[..., tuple[np.ndarray, int, bool]] = step_along,
) -> dict:
    """Shoulder, elbow and wrist of one arm; ``part`` is its path beyond the trunk;
    ``step_joint`` places the elbow (:func:`step_along`, or :func:`_step_folded`).

    The shoulder lies level with the neck (API.md), ``neck_shoulder`` from it along the
    lateral line ``sign * lat``; elbow and wrist are stepped along the arm's own path
    from the shoulder. (Eq. 5 serves the same purpose in the paper -- moving the arm's
    junction with the spine up to the neck -- but with arms held close to the body the
    corrected path runs below the shoulder and every joint down the arm inherits the
    error.)
    """
    c = 0.85 - 0.4 * arm.tightness if arm.linked else 0.1
    sh = neck + sign * L["neck_shoulder"] * lat
    k = _nearest(part, sh)
    path = np.concatenate([[sh], part[k + 1 :]]) if k + 1 < len(part) else np.stack([sh, part[-1]])
    el, k, ok2 = step_joint(path, sh, L["shoulder_elbow"])
    # A joint found on segment k (points k, k + 1) steps on from point k + 1: point k lies
    # behind it (a path jumping from the shoulder to a hand beside the hip has its
    # shoulder end a full upper arm away from the elbow).
    fore = step_along(path, el, 0.5 * L["elbow_wrist"], k + 1)[0]
    wr, k, ok3 = _reach(path, el, L["elbow_wrist"], k + 1, el - sh, line_occ)
    return {
        "shoulder": sh,
        "elbow": el,
        "wrist": wr,
        "sign": sign,
        "fore": fore,
        "bent": ok3,
        "conf": (c, c * (1 if ok2 else 0.4), c * (1 if ok3 else 0.4)),
        "path": np.concatenate([[neck], path]),
    }
