"""Whole captures of the mesh bodies: a posed mesh, a ring rig, its silhouettes and the truth.

:func:`mesh_capture` is the mesh families' counterpart of
:func:`hullskel.worker.synthetic.capture.make_capture`: the result has the same ``rig``,
``silhouettes``, ``joints``, ``truth`` (with ``segment_lengths``) and ``true_rig``, so a
bench can treat both alike.  The rig is the generator's
:func:`hullskel.worker.synthetic.rigs.ring_rig`, aimed and zoomed the way ``make_capture``
does it (middle of the body's bounding box; focal length x 0.85 until no silhouette touches
an image border).

Noise goes through :func:`hullskel.worker.synthetic.noise.apply_noise`: ``ragged``,
``salt_pepper``, ``holes`` and ``calibration`` work on the bare masks; ``shadow`` needs the
ankles and the stature, taken from the joint truth (a stand-in generator body built by
``body_from_joints``, of which only the shadow is drawn), so it is refused for Vlasic
frames, which have no joints; ``missing_limb`` needs the body's parts and is refused for
every mesh family (NotImplementedError), so the ``hard`` preset is not available here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from hullskel.worker.hull.camera import Rig
from hullskel.worker.io.capture import write_capture
from hullskel.worker.joint_set import BONES, JOINT_NAMES, segment_lengths_of
from hullskel.worker.synthetic._common import _rot_z
from hullskel.worker.synthetic.body import Subject, body_from_joints
from hullskel.worker.synthetic.meshes import deepmimic as dmm
from hullskel.worker.synthetic.meshes import vlasic
from hullskel.worker.synthetic.meshes.cesiumman import DATA as CM_DATA
from hullskel.worker.synthetic.meshes.cesiumman import CesiumMan
from hullskel.worker.synthetic.meshes.makehuman import DATA as MH_DATA
from hullskel.worker.synthetic.meshes.makehuman import MakeHuman
from hullskel.worker.synthetic.meshes.mesh_render import render_masks
from hullskel.worker.synthetic.noise import NOISE_PRESETS, apply_noise
from hullskel.worker.synthetic.rigs import framed_rig

FAMILIES = ("makehuman", "cesiumman", "vlasic")
#: MakeHuman's default stature here (mm); the mesh itself is 1666 mm tall in the file.
MAKEHUMAN_STATURE = 1750.0


@lru_cache(maxsize=1)
def makehuman() -> MakeHuman:
    """The MakeHuman body (loaded once per process, ~1 s)."""
    return MakeHuman()


@lru_cache(maxsize=1)
def cesiumman() -> CesiumMan:
    """The CesiumMan body (loaded once per process)."""
    return CesiumMan()


@lru_cache(maxsize=1)
def deepmimic_character() -> dmm.Character:
    return dmm.load_character()


@lru_cache(maxsize=32)
def deepmimic_clip(name: str) -> dmm.Clip:
    return dmm.load_clip(name)


def data_available(family: str) -> bool:
    """Whether ../shared/data holds what ``family`` needs."""
    if family == "makehuman":
        return (MH_DATA / "base.obj").is_file() and (
            dmm.DATA / "humanoid3d_character.json"
        ).is_file()
    if family == "cesiumman":
        return CM_DATA.is_file()
    if family == "vlasic":
        return vlasic.DATA.is_dir() and bool(vlasic.frames())
    raise ValueError(f"unknown mesh family {family!r}; one of {FAMILIES}")


@dataclass(frozen=True, eq=False)
class MeshCapture:
    """A capture of a mesh body: what a pipeline gets (``rig``, ``silhouettes``) and the truth.

    ``joints``: {name: (3,) mm} (None for Vlasic frames, which have no skeleton);
    ``truth``: the truth.json dict (joints as lists, ``segment_lengths``, family, pose, ...);
    ``rig`` may carry calibration error, ``true_rig`` rendered the silhouettes;
    ``vertices`` (N, 3) mm and ``faces`` (M, 3) are the posed mesh in the rig frame.
    """

    rig: Rig
    silhouettes: dict[str, np.ndarray]
    joints: dict[str, np.ndarray] | None
    truth: dict[str, Any]
    true_rig: Rig
    vertices: np.ndarray
    faces: np.ndarray
    family: str

    def write(self, directory: str | Path) -> Path:
        return write_capture(directory, self.rig, self.silhouettes, self.truth)


def _frame_of(clip: dmm.Clip, frac: float) -> int:
    """The frame a fraction of the clip picks (as bench/accuracy.py picks generator frames)."""
    if not 0.0 <= frac <= 1.0:
        raise ValueError(f"clip fraction {frac} outside [0, 1]")
    return int(frac * (len(clip) - 1))


def pose_mesh(
    family: str, pose_or_time: Any = None, stature: float | None = None
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray] | None, dict[str, Any]]:
    """(vertices mm, faces, joints or None, meta) of one body, not yet centred.

    ``makehuman``: ``pose_or_time`` is "rest" (or None: MH's own A-pose), a DeepMimic clip
    and a fraction of it, "walk:0.3" (also "deepmimic:walk:0.3"; frame int(0.3 (n - 1))),
    or a raw 44-number DeepMimic frame; ``stature`` defaults to 1750 mm.
    ``cesiumman``: animation time in seconds (clamped to the 0-2 s walk; None = bind pose);
    ``stature`` defaults to the figure's own 1507 mm.
    ``vlasic``: "samba/mesh_0040" (or ("samba", 40)); ``stature`` is not supported.
    """
    if family == "makehuman":
        mh = makehuman()
        H = float(stature or MAKEHUMAN_STATURE)
        if pose_or_time is None or (isinstance(pose_or_time, str) and pose_or_time == "rest"):
            V, J = mh.rest(H)
            return V, mh.F, J, {"pose": "rest", "stature_mm": H}
        ch = deepmimic_character()
        if isinstance(pose_or_time, str):
            parts = pose_or_time.split(":")
            if parts[0] == "deepmimic":
                parts = parts[1:]
            if len(parts) != 2:
                raise ValueError(f"makehuman pose {pose_or_time!r}: want 'clip:fraction' or 'rest'")
            clip = deepmimic_clip(parts[0])
            k = _frame_of(clip, float(parts[1]))
            V, J, ex = mh.pose_deepmimic(ch, clip.frames[k], H)
            meta = {"pose": f"deepmimic:{parts[0]}:{parts[1]}", "clip": parts[0], "frame": k}
        else:
            V, J, ex = mh.pose_deepmimic(ch, np.asarray(pose_or_time, dtype=np.float64), H)
            meta = {"pose": "deepmimic frame"}
        meta.update(stature_mm=H, ground_shift_mm=float(ex["ground_shift_mm"]))
        return V, mh.F, J, meta
    if family == "cesiumman":
        cm = cesiumman()
        t = None if pose_or_time is None else float(pose_or_time)
        V, J = cm.pose(t, stature)
        H = float(stature or cm.stature_m * 1000.0)
        return V, cm.F, J, {"pose": "bind" if t is None else f"walk t={t:.3f} s", "time_s": t,
                            "stature_mm": H}  # fmt: skip
    if family == "vlasic":
        if stature:
            raise ValueError("vlasic meshes are real performers: no stature scaling")
        if isinstance(pose_or_time, str):
            seq, fr = pose_or_time.split("/")
        else:
            seq, fr = pose_or_time
        V, F, info = vlasic.load(seq, fr)
        return V, F, None, {"pose": f"{seq}/{info['frame']}", **info}
    raise ValueError(f"unknown mesh family {family!r}; one of {FAMILIES}")


def _mesh_noise(sil, joints, stature, rig, noise, rng):
    spec = NOISE_PRESETS[noise] if isinstance(noise, str) else dict(noise or {})
    if spec.get("missing_limb"):
        raise NotImplementedError("missing_limb noise needs body parts: not supported on meshes")
    proxy = None
    if spec.get("shadow"):
        if joints is None:
            raise NotImplementedError("shadow noise needs the ankles: not supported without joints")
        # a generator body on the mesh's joints: apply_noise draws only its floor shadow
        proxy = body_from_joints(joints, Subject(height=float(stature)))
    noisy, out_rig = apply_noise(sil, proxy, rig, spec, rng)
    return noisy, out_rig, spec


def mesh_capture(
    family: str,
    pose_or_time: Any = None,
    n_cameras: int = 7,
    seed: int = 0,
    noise: dict[str, Any] | str | None = None,
    stature: float | None = None,
    yaw_deg: float = 0.0,
    width: int = 640,
    height: int = 480,
    distortion: bool = False,
    radius: float = 3500.0,
) -> MeshCapture:
    """Render a capture of a mesh body, deterministic in its arguments.

    ``family`` / ``pose_or_time`` / ``stature``: see :func:`pose_mesh`.  The body is moved
    horizontally so that its hip midpoint (Vlasic: the bounding-box centre) is on the ring's
    axis and turned by ``yaw_deg`` about it; heights are kept.  ``seed`` draws the rig's
    jitter and the noise; ``noise`` is a ``NOISE_PRESETS`` name or dict (see the module
    docstring for what meshes do not support).
    """
    V, F, J, meta = pose_mesh(family, pose_or_time, stature)
    if J is not None:
        c = 0.5 * (J["left_hip"] + J["right_hip"])
    else:
        c = 0.5 * (V.min(0) + V.max(0))
    shift = np.array([-c[0], -c[1], 0.0])
    Rz = _rot_z(yaw_deg)
    V = (V + shift) @ Rz.T
    if J is not None:
        J = {k: Rz @ (np.asarray(J[k], dtype=np.float64) + shift) for k in JOINT_NAMES}
    rng = np.random.default_rng(seed)
    target = 0.5 * (V.min(0) + V.max(0))
    rig_seed = int(rng.integers(2**32))
    rig, sil = framed_rig(
        lambda r: render_masks(r, V, F),
        n_cameras,
        radius,
        width=width,
        height=height,
        distortion=distortion,
        rng=rig_seed,
        target=target,
    )
    H = meta.get("stature_mm") or float(np.ptp(V[:, 2]))
    noisy, out_rig, spec = _mesh_noise(sil, J, H, rig, noise, rng)
    truth: dict[str, Any] = {
        "units": "mm",
        "family": family,
        **meta,
        "seed": seed,
        "noise": noise if isinstance(noise, str) else spec,
        "noise_spec": spec,
        "distortion": distortion,
        "yaw_deg": yaw_deg,
        "shift_mm": shift.tolist(),
        "true_rig": rig.to_dict() if out_rig is not rig else None,
    }
    if J is not None:
        truth.update(
            joint_names=list(JOINT_NAMES),
            joints={k: [float(x) for x in J[k]] for k in JOINT_NAMES},
            bones=[list(b) for b in BONES],
            segment_lengths=segment_lengths_of(J),
        )
    for k, v in list(truth.items()):  # JSON-safe (numpy scalars and lists from the loaders)
        if isinstance(v, np.generic):
            truth[k] = v.item()
        elif isinstance(v, float) and not math.isfinite(v):
            truth[k] = None
    return MeshCapture(out_rig, noisy, J, truth, rig, V, F, family)
