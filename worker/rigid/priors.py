"""Anthropometric priors of the rigid stage, as fractions of stature H.

Every number here comes from ``../shared/design/ANTHROPOMETRY.md`` (Drillis & Contini, 1966,
as reproduced in D. A. Winter, *Biomechanics and Motor Control of Human Movement*, Fig. 4.1)
or from API.md's joint definitions; each says which line of the sheet it is. They are
population averages: real people differ by several percent per segment, and stylised figures
(CesiumMan: legs 0.71-0.74 of these) by much more, so the rigid stage measures a body's own
proportions where the hull shows them and falls back on these where it does not.

``tests/worker/rigid/test_priors.py`` checks the tables against the sheet itself.
"""

from __future__ import annotations

#: Landmark heights above the floor, standing (ANTHROPOMETRY.md, first table).
LANDMARK_HEIGHTS: dict[str, float] = {
    "top_of_head": 1.000,
    "eyes": 0.936,
    "chin": 0.870,
    "shoulder_acromion": 0.818,
    "chest_nipple": 0.720,
    "elbow": 0.630,
    "hip_trochanter": 0.530,
    "wrist": 0.485,
    "knuckles": 0.377,
    "knee": 0.285,
    "ankle": 0.039,
}

#: Lengths and widths (ANTHROPOMETRY.md, second table).
SHEET_LENGTHS: dict[str, float] = {
    "head_height": 0.130,  # head and neck to chin
    "shoulder_width": 0.259,  # biacromial
    "chest_width": 0.174,
    "hip_width": 0.191,
    "upper_arm": 0.186,  # shoulder to elbow
    "forearm": 0.146,  # elbow to wrist
    "hand": 0.108,
    "thigh": 0.245,  # hip to knee
    "shank": 0.246,  # knee to ankle
    "foot_length": 0.152,
    "foot_height": 0.039,
}

#: Joint centres (ANTHROPOMETRY.md, "What follows for API.md's joints"): the ankle centre
#: 0.039 H above the floor.
ANKLE_HEIGHT = LANDMARK_HEIGHTS["ankle"]
#: The head centre lies between the eyes' and the top's heights: 0.93-0.94 H upright.
HEAD_CENTRE_HEIGHT = 0.935
HEAD_CENTRE_RANGE = (0.93, 0.94)
#: Hip joint centres 0.09-0.10 H apart (medial to the trochanters' 0.191 H).
HIP_CENTRES_APART = 0.095
HIP_CENTRES_RANGE = (0.09, 0.10)
#: Shoulder centres 0.20-0.22 H apart (below and medial to the acromions' 0.259 H).
SHOULDER_CENTRES_APART = 0.21
SHOULDER_CENTRES_RANGE = (0.20, 0.22)
#: API.md: the torso joint lies 6 % of stature above the midpoint of the hip joints.
TORSO_ABOVE_HIPS = 0.06
#: The chin's depth below the head's top (the crown): 1.000 - 0.870.
CHIN_BELOW_TOP = LANDMARK_HEIGHTS["top_of_head"] - LANDMARK_HEIGHTS["chin"]
#: The neck joint (API.md: level with the shoulder centres) below the chin: 0.870 - 0.818.
NECK_BELOW_CHIN = LANDMARK_HEIGHTS["chin"] - LANDMARK_HEIGHTS["shoulder_acromion"]

#: The eight segment lengths of ``params.subject.segment_lengths`` (API.md), as fractions
#: of H, for API.md's joint centres:
#:
#: - ``torso_neck``: shoulder height 0.818 H minus the torso's (hip 0.530 H + 0.06 H); both
#:   joint centres sit "a little below" their landmarks, which cancels in the difference.
#: - ``neck_head``: head centre 0.935 H minus the neck's 0.818 H.
#: - ``torso_hip``: torso to one hip centre, 0.06 H down and half of 0.095 H across.
#: - ``hip_knee`` / ``knee_ankle``: thigh 0.245 H / shank 0.246 H.
#: - ``neck_shoulder``: half of the shoulder centres' 0.21 H.
#: - ``shoulder_elbow`` / ``elbow_wrist``: upper arm 0.186 H / forearm 0.146 H.
LENGTH_RATIOS: dict[str, float] = {
    "torso_neck": round(
        LANDMARK_HEIGHTS["shoulder_acromion"]
        - LANDMARK_HEIGHTS["hip_trochanter"]
        - TORSO_ABOVE_HIPS,
        4,
    ),
    "neck_head": round(HEAD_CENTRE_HEIGHT - LANDMARK_HEIGHTS["shoulder_acromion"], 4),
    "torso_hip": round((TORSO_ABOVE_HIPS**2 + (0.5 * HIP_CENTRES_APART) ** 2) ** 0.5, 4),
    "hip_knee": SHEET_LENGTHS["thigh"],
    "knee_ankle": SHEET_LENGTHS["shank"],
    "neck_shoulder": 0.5 * SHOULDER_CENTRES_APART,
    "shoulder_elbow": SHEET_LENGTHS["upper_arm"],
    "elbow_wrist": SHEET_LENGTHS["forearm"],
}

#: A limb the skeleton does not show is drawn this long (H) from where it starts: a leg
#: from the torso to the ankle (0.06 H down to the hips, thigh, shank), an arm from the
#: neck to the wrist (upper arm + forearm), the spine from the torso to the head centre.
FILL_LENGTHS: dict[str, float] = {
    "leg": TORSO_ABOVE_HIPS + SHEET_LENGTHS["thigh"] + SHEET_LENGTHS["shank"],
    "arm": SHEET_LENGTHS["upper_arm"] + SHEET_LENGTHS["forearm"],
    "spine": LENGTH_RATIOS["torso_neck"] + LENGTH_RATIOS["neck_head"],
}


def segment_lengths(height: float, given: dict[str, float] | None = None) -> dict[str, float]:
    """All eight segment lengths, world units.

    Parameters
    ----------
    height : float
        Stature H of the subject (world units, e.g. mm).
    given : dict or None
        Known lengths (``params.subject.segment_lengths``, world units); positive values
        replace the priors, others are ignored.

    Returns
    -------
    dict
        ``{name: length}`` for the eight names of :data:`LENGTH_RATIOS`.
    """
    out = {k: v * float(height) for k, v in LENGTH_RATIOS.items()}
    for k, v in (given or {}).items():
        if k in out and v is not None and float(v) > 0:
            out[k] = float(v)
    return out
