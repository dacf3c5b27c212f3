"""Accuracy of the rigid skeleton (MPJPE per joint and per group) per body family.

    .venv/bin/python bench/accuracy.py --quick            # a few frames, < 2 min
    .venv/bin/python bench/accuracy.py --family makehuman  # one body family (default: all)
    .venv/bin/python bench/accuracy.py                    # every group, ~10 min on 2 cores
    .venv/bin/python bench/accuracy.py --skeleton thinning  # only the 3-D thinning baseline
    .venv/bin/python bench/accuracy.py --noise-parts --skeleton ours  # noise kinds one by one
    .venv/bin/python bench/accuracy.py --split dev --more --fit --family generator  # +110 dev frames

Each frame is rendered (fixed seeds) and run as a job runs it (``ours``:
``hullskel.worker.pipeline.run_frame``: carve, repulsive-force curve skeleton, rigid stage,
and with ``--fit`` the body fit, the product's default); the baseline is 3-D thinning
(``skimage.morphology.skeletonize``) of the same hull fed to the same rigid stage, no fit.
It prints MPJPE (mm) per joint and group, the share of frames with all 15 joints, the share
with left/right right, with and without the true segment lengths, the rigid stage's, the
fit's and the whole frame's median time (every kernel compiled first on the bundled sample,
``pipeline.warm_up``, so that no stage time is Numba's compile); ``--json PATH`` writes the
per-group figures (``tests/test_accuracy_regression.py`` holds the README's quick-subset
figures with them).

Body families (``--family``), each reported in its own tables:
- ``generator``: our own bodies (``hullskel.worker.synthetic.make_capture``), groups below;
  the dev split adds ``styl_clean7`` / ``styl_noise7`` / ``styl_cams4``: stylised figures
  far from the sheet's proportions (``Subject.stylised``), the dev stand-in for CesiumMan;
- ``makehuman``: the MakeHuman CC0 mesh posed by the split's DeepMimic clips (its ``mocap``
  clips in clean7 / noise7 / cams4, its ``hard`` clips in hard), statures per split;
- ``cesiumman``: Khronos' CesiumMan at several times of its own walk; test split only (one
  body, one 2 s walk: any dev frame would share both with the test frames).
The mesh families (``hullskel.worker.synthetic.meshes``) read ``../shared/data`` beside the
repository and are skipped when it is absent; ``--noise-parts`` runs the generator only
(the meshes have no body parts for ``missing_limb``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hullskel.worker.rigid.skeleton import JOINT_NAMES, RigidError, rigid_skeleton  # noqa: E402

_OFFSETS = np.array(
    [
        (dz, dy, dx)
        for dz in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dx in (-1, 0, 1)
        if (dz, dy, dx) != (0, 0, 0)
    ]
)


def thinning_polylines(
    occupancy: np.ndarray, origin: np.ndarray, voxel_size: float
) -> list[np.ndarray]:
    """3-D thinning skeleton (skimage) traced into world-space polylines ``[(M, 3)]``.

    Chains of 26-connected skeleton voxels are cut at voxels whose neighbour count is not
    two (ends and junctions); cycles are cut at an arbitrary voxel.
    """
    from skimage.morphology import skeletonize

    skel = skeletonize(np.asarray(occupancy, dtype=bool)) > 0
    vox = np.argwhere(skel)  # (N, 3) z, y, x
    if len(vox) == 0:
        return []
    index = {tuple(v): i for i, v in enumerate(vox.tolist())}
    nbrs: list[list[int]] = []
    for v in vox:
        nb = [index.get(tuple(v + o)) for o in _OFFSETS]
        nbrs.append([j for j in nb if j is not None])
    deg = np.array([len(n) for n in nbrs])
    seen_edge: set[tuple[int, int]] = set()
    chains: list[list[int]] = []
    nodes = [i for i in range(len(vox)) if deg[i] != 2]

    def walk(a: int, b: int) -> list[int]:
        chain = [a, b]
        seen_edge.add((min(a, b), max(a, b)))
        prev, cur = a, b
        while deg[cur] == 2:
            nxt = [j for j in nbrs[cur] if j != prev]
            if not nxt:
                break
            e = (min(cur, nxt[0]), max(cur, nxt[0]))
            if e in seen_edge:
                break
            seen_edge.add(e)
            prev, cur = cur, nxt[0]
            chain.append(cur)
        return chain

    for a in nodes:
        if deg[a] == 0:
            chains.append([a])
        for b in nbrs[a]:
            if (min(a, b), max(a, b)) not in seen_edge:
                chains.append(walk(a, b))
    for a in range(len(vox)):  # pure cycles
        for b in nbrs[a]:
            if (min(a, b), max(a, b)) not in seen_edge:
                chains.append(walk(a, b))
    xyz = vox[:, ::-1].astype(np.float64)
    return [np.asarray(origin, dtype=np.float64) + voxel_size * xyz[c] for c in chains]


def mpjpe(pred: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> dict[str, float]:
    """Per-joint Euclidean error (same units as the inputs)."""
    return {
        n: float(np.linalg.norm(np.asarray(pred[n]) - np.asarray(truth[n]))) for n in JOINT_NAMES
    }


def left_right_ok(pred: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> bool:
    """True when the labelled assignment is closer to the truth than the mirrored one."""
    pairs = [
        (f"left_{j}", f"right_{j}") for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")
    ]
    same = swapped = 0.0
    for a, b in pairs:
        same += np.linalg.norm(pred[a] - truth[a]) + np.linalg.norm(pred[b] - truth[b])
        swapped += np.linalg.norm(pred[a] - truth[b]) + np.linalg.norm(pred[b] - truth[a])
    return bool(same <= swapped)


def body_bias(pred: dict, truth: dict, up: np.ndarray) -> dict[str, np.ndarray]:
    """Signed error of each joint along the subject's (up, forward, lateral=left) axes, mm.

    The axes come from the truth: lateral is the hips' and shoulders' left-right line made
    perpendicular to up, forward = lateral x up (so that left = up x forward, API.md).
    """
    up = np.asarray(up, float) / np.linalg.norm(up)
    lat = sum(
        np.asarray(truth[f"left_{j}"], float) - np.asarray(truth[f"right_{j}"], float)
        for j in ("hip", "shoulder")
    )
    lat = lat - up * (lat @ up)
    lat /= max(np.linalg.norm(lat), 1e-9)
    fwd = np.cross(lat, up)
    axes = np.stack([up, fwd, lat])
    return {
        j: axes @ (np.asarray(pred[j], float) - np.asarray(truth[j], float))
        for j in truth
        if j in pred
    }


def _rigid_on(polylines, hull, up, params):
    t0 = time.perf_counter()
    try:
        r = rigid_skeleton(polylines, hull, up, params)
    except RigidError as exc:
        return None, (time.perf_counter() - t0) * 1e3, str(exc)
    return r, (time.perf_counter() - t0) * 1e3, None


class _Answer:
    """What the records need of one run: joints, confidence and stage times (ms)."""

    def __init__(self, joints: dict, confidence: dict, timings: dict, lengths: dict | None = None):
        self.joints = {n: np.asarray(v, float) for n, v in joints.items()}
        self.confidence = confidence
        self.timings = timings
        self.lengths = lengths  # the fit's segment lengths (None without the fit)


def _pipeline_on(cap, params: dict):
    """``ours``: the product's own frame (``pipeline.run_frame``: carve, field, skeleton,
    rigid stage and, with ``params.fit``, the body fit exactly as a job runs them)."""
    from hullskel.worker.params import PipelineError
    from hullskel.worker.pipeline import run_frame

    try:
        res = run_frame(cap.rig, cap.silhouettes, params)
    except PipelineError as exc:
        return None, str(exc)
    lengths = (res.get("fit") or {}).get("lengths")
    return _Answer(res["joints"], res["confidence"], res["timings_ms"], lengths), None


UPRIGHT = ("a_pose", "t_pose", "stand", "walk", "kick")
#: Tune on ``dev``, report ``test`` (the default): the splits share no seed (so no subject,
#: yaw or noise draw) and no mocap clip.
SPLITS = {
    "dev": {
        "seeds": (1, 2),
        "mocap": ("walk", "run", "jump", "punch"),
        # (clip, time, yaw): the clips' middles, then upside down, sideways, mid-roll and
        # on the floor (cartwheel 0.4-0.7 is 90-140 deg from up, roll 0.25-0.4 tucked and
        # inverted, getup_facedown on the floor, spin horizontal in the air); a turned
        # frame (yaw) on the generator is a random subject
        "hard": (
            ("crawl", 0.5, 0.0),
            ("cartwheel", 0.5, 0.0),
            ("roll", 0.5, 0.0),
            ("crawl", 0.2, 75.0),
            ("crawl", 0.8, 75.0),
            ("cartwheel", 0.4, 75.0),
            ("cartwheel", 0.45, 0.0),
            ("cartwheel", 0.55, 75.0),
            ("cartwheel", 0.6, 0.0),
            ("cartwheel", 0.7, 75.0),
            ("roll", 0.25, 0.0),
            ("roll", 0.3, 0.0),
            ("roll", 0.35, 75.0),
            ("roll", 0.4, 75.0),
            ("getup_facedown", 0.3, 0.0),
            ("getup_facedown", 0.6, 0.0),
            ("getup_facedown", 0.7, 75.0),
            ("spin", 0.45, 0.0),
            ("spin", 0.5, 75.0),
        ),
    },
    "test": {
        "seeds": (11, 12),
        "mocap": ("jog", "kick", "dance_a", "zombie_walk"),
        "hard": ("getup_faceup", "backflip", "sideflip"),
    },
}
MOCAP = SPLITS["test"]["mocap"]
HARD = SPLITS["test"]["hard"]


def hard_frames(split: str) -> list[tuple[str, float, float]]:
    """(clip, time as a share of the clip, yaw deg) of a split's hard group: a bare clip
    name is its middle, unturned."""
    return [(h, 0.5, 0.0) if isinstance(h, str) else h for h in SPLITS[split]["hard"]]


FAMILIES = ("generator", "makehuman", "cesiumman")
#: The mesh families per split (seeds and clips come from SPLITS). MakeHuman is one body,
#: so only its stature varies; CesiumMan is one body with one walk, kept for the test split.
MESH_SPLITS = {
    "dev": {"statures": (1600.0, 1750.0), "cesium_times": ()},
    "test": {
        "statures": (1550.0, 1700.0, 1850.0, 1950.0),
        "cesium_times": (0.1, 0.46, 0.82, 1.18, 1.54, 1.9),
    },
}
#: (group, mesh_capture kwargs) of the upright-like groups, same cameras and noise as the
#: generator's clean7 / noise7 / cams4.
MESH_GROUPS = (
    ("clean7", {"n_cameras": 7}),
    ("noise7", {"n_cameras": 7, "noise": "realistic"}),
    ("cams4", {"n_cameras": 4}),
)


#: ``--noise-parts``: each kind of silhouette noise the issue names, alone, at the
#: strength of the "realistic" preset (``hullskel.worker.synthetic.noise.NOISE_PRESETS``), and all of
#: them together without calibration error ("sil7"; noise7 adds 0.25 deg / 4 mm of it).
NOISE_PARTS = {
    "rag7": {"ragged": 1.5},
    "salt7": {"salt_pepper": 0.001},
    "holes7": {"holes": 3},
    "shadow7": {"shadow": 1.0},
    "miss7": {"missing_limb": 1},
    "sil7": {"ragged": 1.5, "salt_pepper": 0.001, "holes": 3, "shadow": 1.0, "missing_limb": 1},
}
#: Dev split only: stylised figures (``Subject.stylised``: legs 0.70-0.80 of the sheet's for
#: the stature, arms 0.8-1.2, a big head), the stand-in for the test split's CesiumMan (a
#: test-only body, never tuned on); seeds of their own, the three upright settings.
STYLISED = {"seeds": (6, 7), "groups": ("styl_clean7", "styl_noise7", "styl_cams4")}
#: ``--more`` (dev split only): more generator frames on seeds no split uses, for a choice
#: the dev split's groups of ten leave open (one frame moves a group's mean by a tenth of its
#: change): the five upright poses of a random subject per seed, turned by a pose- and
#: seed-dependent yaw, under the noise preset (70 frames) and with 4 clean cameras (40).
MORE = {
    "more_noise7": (tuple(range(20, 34)), 7, "realistic"),
    "more_cams4": (tuple(range(20, 28)), 4, None),
}
GROUPS = (
    "clean7", "noise7", "cams4", *STYLISED["groups"], "distort8", "calib7", "hands_up", "mocap",
    "hard", *MORE, *NOISE_PARTS,
)  # fmt: skip


def more_frames() -> list[tuple[str, dict]]:
    """(group, make_capture kwargs) of ``--more``'s frames (:data:`MORE`)."""
    out = []
    for group, (seeds, n_cameras, noise) in MORE.items():
        for seed in seeds:
            for i, pose in enumerate(UPRIGHT):
                kw = dict(pose=pose, n_cameras=n_cameras, seed=seed, subject="random")
                kw["yaw_deg"] = (37.0 * (i + 1) + 13.0 * seed) % 360.0
                if noise:
                    kw["noise"] = noise
                out.append((group, kw))
    return out


def frames(quick: bool, noise_parts: bool = False, split: str = "test") -> list[tuple[str, dict]]:
    """(group, make_capture kwargs) for every benchmark frame of a split; fixed seeds.

    The first seed of a split is the average subject facing +Y, the second a random subject
    (stature, build, proportions drawn from the seed) turned by a pose-dependent yaw.
    """
    out: list[tuple[str, dict]] = []
    first, second = SPLITS[split]["seeds"]
    if noise_parts:
        for seed in (first, second):
            for i, pose in enumerate(UPRIGHT):
                yaw = 0.0 if seed == first else 37.0 * (i + 1)
                subj = None if seed == first else "random"
                for group, spec in NOISE_PARTS.items():
                    out.append(
                        (
                            group,
                            dict(
                                pose=pose,
                                n_cameras=7,
                                noise=spec,
                                seed=seed,
                                yaw_deg=yaw,
                                subject=subj,
                            ),
                        )
                    )
        return out
    n_up = 2 if quick else len(UPRIGHT)
    seeds = (first,) if quick else (first, second)
    for seed in seeds:
        for i, pose in enumerate(UPRIGHT[:n_up]):
            yaw = 0.0 if seed == first else 37.0 * (i + 1)
            subj = None if seed == first else "random"
            out.append(
                ("clean7", dict(pose=pose, n_cameras=7, seed=seed, yaw_deg=yaw, subject=subj))
            )
            out.append(
                (
                    "noise7",
                    dict(
                        pose=pose,
                        n_cameras=7,
                        noise="realistic",
                        seed=seed,
                        yaw_deg=yaw,
                        subject=subj,
                    ),
                )
            )
            out.append(
                ("cams4", dict(pose=pose, n_cameras=4, seed=seed, yaw_deg=yaw, subject=subj))
            )
            if not quick:
                out.append(
                    (
                        "distort8",
                        dict(
                            pose=pose,
                            n_cameras=8,
                            distortion=True,
                            seed=seed,
                            yaw_deg=yaw,
                            subject=subj,
                        ),
                    )
                )
                out.append(
                    (
                        "calib7",
                        dict(
                            pose=pose,
                            n_cameras=7,
                            noise={"calibration": [0.5, 8.0]},
                            seed=seed,
                            yaw_deg=yaw,
                            subject=subj,
                        ),
                    )
                )
    if split == "dev":
        for seed in STYLISED["seeds"][:1] if quick else STYLISED["seeds"]:
            for i, pose in enumerate(UPRIGHT[:n_up]):
                base = dict(pose=pose, seed=seed, yaw_deg=37.0 * (i + 1) + 11.0 * seed)
                for group, extra in zip(
                    STYLISED["groups"],
                    ({"n_cameras": 7}, {"n_cameras": 7, "noise": "realistic"}, {"n_cameras": 4}),
                    strict=True,
                ):
                    out.append((group, {**base, **extra, "subject": "stylised"}))
    if not quick:
        # hands above the head (issue 17's own group): the rule "head = highest point" and a
        # hull that merges raised arms with the head are what this group tests
        for seed in seeds:
            for k, yaw in enumerate((0.0, 120.0)):
                subj = None if seed == first else "random"
                yaw = yaw if seed == first else 37.0 * (k + 2)
                out.append(
                    (
                        "hands_up",
                        dict(pose="arms_up", n_cameras=7, seed=seed, yaw_deg=yaw, subject=subj),
                    )
                )
        for clip in SPLITS[split]["mocap"]:
            for k in (0.3, 0.7):
                out.append(
                    ("mocap", dict(pose=f"deepmimic:{clip}:{k}", n_cameras=7, seed=first + 2))
                )
        for clip, t, yaw in hard_frames(split):
            turned = dict(yaw_deg=yaw, subject="random") if yaw else {}
            pose = f"deepmimic:{clip}:{t}"
            out.append(("hard", dict(pose=pose, n_cameras=7, seed=first + 3, **turned)))
    return out


def mesh_frames(family: str, quick: bool, split: str = "test") -> list[tuple[str, dict]]:
    """(group, mesh_capture kwargs incl. ``family``) of a mesh family for a split.

    makehuman: each mocap clip of the split at 0.3 and 0.7 of its length in clean7, noise7
    and cams4, each hard clip at 0.5 in hard (7 clean cameras); statures cycle through the
    split's, seeds through its two. cesiumman (test only): each time of the split in
    clean7, noise7 and cams4, native stature (1507 mm), turned 37 deg more each time.
    --quick: the first clip at 0.3 (the first time) in the three upright groups.
    """
    sp, msp = SPLITS[split], MESH_SPLITS[split]
    seeds, statures = sp["seeds"], msp["statures"]
    out: list[tuple[str, dict]] = []
    if family == "makehuman":
        poses = [(c, k) for c in sp["mocap"] for k in (0.3, 0.7)]
        if quick:
            poses = poses[:1]
        for i, (clip, k) in enumerate(poses):
            base = dict(
                family=family,
                pose_or_time=f"deepmimic:{clip}:{k}",
                seed=seeds[i % 2],
                stature=statures[i % len(statures)],
            )
            out += [(g, {**base, **extra}) for g, extra in MESH_GROUPS]
        if not quick:
            for i, (clip, t, yaw) in enumerate(hard_frames(split)):
                out.append(
                    (
                        "hard",
                        dict(
                            family=family,
                            pose_or_time=f"deepmimic:{clip}:{t}",
                            n_cameras=7,
                            seed=seeds[0] + 3,
                            stature=statures[i % len(statures)],
                            **({"yaw_deg": yaw} if yaw else {}),
                        ),
                    )
                )
    elif family == "cesiumman":
        times = msp["cesium_times"][:1] if quick else msp["cesium_times"]
        for i, t in enumerate(times):
            base = dict(family=family, pose_or_time=t, seed=seeds[i % 2], yaw_deg=37.0 * i)
            out += [(g, {**base, **extra}) for g, extra in MESH_GROUPS]
    else:
        raise ValueError(f"not a mesh family: {family!r}")
    return out


def _capture(kw: dict):
    from hullskel.worker.synthetic.capture import make_capture
    from hullskel.worker.synthetic.mocap import clip_frames

    kw = dict(kw)
    if "family" in kw:
        from hullskel.worker.synthetic.meshes import mesh_capture

        return mesh_capture(**kw)
    pose = kw["pose"]
    if pose.startswith("deepmimic:"):
        _, clip, frac = pose.split(":")
        fr = clip_frames(clip, "deepmimic")
        kw["pose"] = fr[int(float(frac) * (len(fr) - 1))]
    return make_capture(**kw)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="a few frames (< 2 min)")
    ap.add_argument(
        "--split", choices=tuple(SPLITS), default="test", help="tune on dev, report test"
    )
    ap.add_argument("--skeleton", choices=("both", "ours", "thinning"), default="both")
    ap.add_argument(
        "--family",
        choices=(*FAMILIES, "all"),
        default="all",
        help="body family: our generator, MakeHuman, CesiumMan (default: all, one table each)",
    )
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--verbose", action="store_true", help="one line per frame")
    ap.add_argument(
        "--fit", action="store_true", help="the body fit after the rigid stage (prints its ms)"
    )
    ap.add_argument(
        "--noise-parts",
        action="store_true",
        help="instead: each kind of silhouette noise alone, upright frames (generator only)",
    )
    ap.add_argument(
        "--more",
        action="store_true",
        help="with --split dev: 110 more generator frames on seeds no split uses (MORE)",
    )
    ap.add_argument("--json", metavar="PATH", help="also write the per-group figures as JSON")
    ap.add_argument(
        "--fill-holes",
        type=int,
        default=None,
        help="silhouette hole filling in px (default: the pipeline's; 0: off)",
    )
    args = ap.parse_args(argv)
    if args.more and args.split != "dev":
        ap.error("--more adds dev frames: use it with --split dev")
    # the pipeline's own carving stage: silhouette hole filling, then the exact carve
    from hullskel.worker.params import PipelineError, parse_params
    from hullskel.worker.pipeline import carve_stage

    carve_params = parse_params({"resolution": args.resolution, "fill_holes": args.fill_holes})
    frame_params = {"resolution": args.resolution, "fit": bool(args.fit)}
    if args.fill_holes is not None:
        frame_params["fill_holes"] = args.fill_holes

    # (skeleton, lengths, group, errors|None, lr_ok, ms, error, bias|None, family[, confidence])
    records = []
    summary: dict = {}  # --json
    stage_times: dict[str, list[dict]] = {}  # family -> timings_ms of every "ours" run
    # (family, upright-or-not) -> the fit's measured segment lengths over the truth's
    length_ratios: dict[tuple[str, bool], list[dict[str, float]]] = {}
    t_start = time.perf_counter()
    families = FAMILIES if args.family == "all" else (args.family,)
    todo: list[tuple[str, str, dict]] = []  # (family, group, capture kwargs)
    for fam in families:
        if fam == "generator":
            todo += [(fam, g, kw) for g, kw in frames(args.quick, args.noise_parts, args.split)]
            if args.more:
                todo += [(fam, g, kw) for g, kw in more_frames()]
            continue
        from hullskel.worker.synthetic.meshes import data_available

        if args.noise_parts:
            print(f"[{fam}: skipped, --noise-parts runs the generator only]")
        elif not data_available(fam):
            print(f"[{fam}: skipped, its data is not in ../shared/data]")
        else:
            fr = mesh_frames(fam, args.quick, args.split)
            if not fr:
                print(f"[{fam}: no frames in the {args.split} split]")
            todo += [(fam, g, kw) for g, kw in fr]
    if args.skeleton != "thinning":
        # every kernel compiled once on the bundled sample (no bench frame): the first
        # frame's stage times are then a warm worker's, not Numba's compile (seconds)
        from hullskel.worker.pipeline import warm_up

        warm_up(spectra=False)
    for fam, group, kw in todo:
        cap = _capture(kw)
        truth = cap.joints
        hull = None
        for sk in ("ours", "thinning"):
            if args.skeleton not in ("both", sk):
                continue
            if sk == "thinning" and hull is None:
                try:
                    hull = carve_stage(cap.rig, cap.silhouettes, carve_params)
                except PipelineError as exc:
                    for given in (False, True):
                        records.append(
                            (sk, given, group, None, False, math.nan, f"carve: {exc}", None, fam)
                        )
                    continue
            for given in (False, True):
                params: dict = (
                    {"subject": {"segment_lengths": cap.truth["segment_lengths"]}} if given else {}
                )
                if sk == "ours":
                    r, err = _pipeline_on(cap, {**frame_params, **params})
                    ms = r.timings.get("rigid", math.nan) if r is not None else math.nan
                    if r is not None:
                        stage_times.setdefault(fam, []).append(r.timings)
                        tl = cap.truth.get("segment_lengths")
                        if r.lengths and tl and not given:
                            key = (fam, group.startswith("styl"))
                            length_ratios.setdefault(key, []).append(
                                {k: r.lengths[k] / tl[k] for k in tl if k in r.lengths}
                            )
                else:  # the baseline: 3-D thinning fed to the same rigid stage, no fit
                    pl = thinning_polylines(hull.occupancy, hull.origin, hull.voxel_size)
                    r, ms, err = _rigid_on(pl, hull, cap.rig.up, params)
                if r is None:
                    records.append((sk, given, group, None, False, ms, err, None, fam))
                    continue
                e = mpjpe(r.joints, truth)
                ok = left_right_ok(r.joints, truth)
                bias = body_bias(r.joints, truth, cap.rig.up)
                records.append((sk, given, group, e, ok, ms, None, bias, fam, r.confidence))
                if args.verbose:
                    pose = kw.get("pose", kw.get("pose_or_time"))
                    print(
                        f"{fam[:9]:9s} {sk:8s} {'L' if given else '-'} {group:8s} "
                        f"{str(pose)[:28]:28s} "
                        f"{np.mean(list(e.values())):6.1f} mm lr={'ok' if ok else 'X'} "
                        f"{ms:5.1f} ms conf_lr={r.confidence['left_right']:.2f}"
                    )
    for fam in families:
        fr = [r for r in records if r[8] == fam]
        if fr:
            _report(fr, fam)
            _report_bias(fr, fam)
            _report_confidence(fr, fam)
        for (f, styl), rows in sorted(length_ratios.items()):
            if f != fam:
                continue
            print(
                f"fit lengths / truth [family: {fam}{', stylised groups' if styl else ''}] "
                f"(mean over {len(rows)} frames, estimated lengths): "
                + ", ".join(f"{n} {np.mean([r[n] for r in rows]):.2f}" for n in rows[0])
            )
        ts = stage_times.get(fam)
        if ts:
            fit = [t["fit"] for t in ts if "fit" in t]
            total = [t["total"] for t in ts]
            if fit:
                print(
                    f"fit [family: {fam}]: median {np.median(fit):.1f} ms, max {np.max(fit):.1f} ms"
                )
            print(
                f"whole frame [family: {fam}] (carve to joints, in-process): median "
                f"{np.median(total):.1f} ms, p90 {np.percentile(total, 90):.1f} ms over "
                f"{len(total)} runs"
            )
        if args.json:
            summary[fam] = _summary(fr)
    counts = ", ".join(f"{f} {sum(t[0] == f for t in todo)}" for f in families)
    print(
        f"\n[{len(todo)} frames ({args.split} split: {counts}), resolution {args.resolution}, "
        f"{time.perf_counter() - t_start:.0f} s]"
    )
    if args.json:
        summary["_meta"] = {
            "split": args.split, "quick": bool(args.quick), "fit": bool(args.fit),
            "resolution": args.resolution, "frames": len(todo),
        }  # fmt: skip
        Path(args.json).write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    return 0


def _summary(records) -> dict:
    """``--json``: per group MPJPE (mm, ours, estimated and given lengths), left/right share
    and frames; and the largest per-joint bias on the upright groups."""
    out: dict = {"groups": {}}
    for g in sorted({r[2] for r in records}, key=GROUPS.index):
        gr = [r for r in records if r[0] == "ours" and r[2] == g]
        if not gr:
            continue
        cell: dict = {"frames": sum(1 for r in gr if not r[1])}
        for given in (False, True):
            ok = [r for r in gr if r[1] == given and r[3] is not None]
            key = "given" if given else "est"
            cell[key] = (
                round(float(np.mean([np.mean(list(r[3].values())) for r in ok])), 2) if ok else None
            )
            if not given:
                cell["lr"] = round(float(np.mean([r[4] for r in gr if not r[1]])), 3)
                cell["all15"] = round(len(ok) / max(cell["frames"], 1), 3)
        out["groups"][g] = cell
    rc = confidence_rank_correlation(records)
    if rc:
        out["confidence_rank_correlation"] = rc
    up = [
        r
        for r in records
        if r[0] == "ours" and not r[1] and r[7] is not None and r[2] not in ("mocap", "hard")
    ]
    if up:
        out["largest_bias"] = round(
            max(float(np.abs(np.mean([r[7][n] for r in up], axis=0)).max()) for n in JOINT_NAMES), 2
        )
    return out


def _report(records, family: str = "generator") -> None:
    groups = sorted({r[2] for r in records}, key=GROUPS.index)
    print(
        f"\nMPJPE mm per group [family: {family}] (mean over frames and joints); all15 = share "
        "of frames with 15 joints; lr = share with left/right right"
    )
    print(f"{'skeleton':9s} {'lengths':8s} " + " ".join(f"{g:>22s}" for g in groups))
    for sk in ("ours", "thinning"):
        for given in (False, True):
            rs = [r for r in records if r[0] == sk and r[1] == given]
            if not rs:
                continue
            cells = []
            for g in groups:
                gr = [r for r in rs if r[2] == g]
                ok = [r for r in gr if r[3] is not None]
                m = np.mean([np.mean(list(r[3].values())) for r in ok]) if ok else math.nan
                all15 = len(ok) / max(len(gr), 1)
                lr = np.mean([r[4] for r in gr]) if gr else math.nan
                cells.append(f"{m:6.1f} a{all15:4.0%} lr{lr:4.0%}")
            print(
                f"{sk:9s} {'given' if given else 'est.':8s} " + " ".join(f"{c:>22s}" for c in cells)
            )
    print(f"\nMPJPE mm per joint [family: {family}] (upright groups: all but mocap and hard)")
    print(
        f"{'skeleton':9s} {'lengths':8s} "
        + " ".join(f"{n.replace('left_', 'l_').replace('right_', 'r_'):>10s}" for n in JOINT_NAMES)
    )
    for sk in ("ours", "thinning"):
        for given in (False, True):
            rs = [
                r
                for r in records
                if r[0] == sk
                and r[1] == given
                and r[3] is not None
                and r[2] not in ("mocap", "hard")
            ]
            if not rs:
                continue
            print(
                f"{sk:9s} {'given' if given else 'est.':8s} "
                + " ".join(f"{np.mean([r[3][n] for r in rs]):10.1f}" for n in JOINT_NAMES)
            )
    for sk in ("ours", "thinning"):
        ms = [r[5] for r in records if r[0] == sk and np.isfinite(r[5])]
        if ms:
            print(
                f"rigid stage on {sk} [family: {family}]: median {np.median(ms):.1f} ms, "
                f"max {np.max(ms):.1f} ms over {len(ms)} runs"
            )
    fails = [r for r in records if r[6]]
    for r in fails[:10]:
        print(f"failed [{family}]: {r[0]} {r[2]}: {r[6]}")


def confidence_rank_correlation(records) -> dict[str, float | int] | None:
    """Spearman's rank correlation of confidence and error (ours, estimated lengths): per
    frame (mean joint confidence against MPJPE) and per joint (pooled over frames).  A
    confidence that means something is lower where the error is higher: rho < 0."""
    from scipy.stats import spearmanr

    rs = [r for r in records if r[0] == "ours" and not r[1] and r[3] is not None and len(r) > 9]
    if len(rs) < 3:
        return None
    conf = [r[9].get("joints") or {} for r in rs]
    frame_c = [np.mean([float(c[n]) for n in JOINT_NAMES if n in c]) for c in conf]
    frame_e = [np.mean(list(r[3].values())) for r in rs]
    joint_c = [float(c[n]) for c in conf for n in JOINT_NAMES if n in c]
    joint_e = [r[3][n] for r, c in zip(rs, conf, strict=True) for n in JOINT_NAMES if n in c]
    out: dict[str, float | int] = {"frames": len(rs)}
    for key, (c, e) in (("frame_rho", (frame_c, frame_e)), ("joint_rho", (joint_c, joint_e))):
        rho = spearmanr(c, e).statistic if np.ptp(c) > 0 and np.ptp(e) > 0 else math.nan
        out[key] = round(float(rho), 3)
    return out


def _report_confidence(records, family: str = "generator") -> None:
    rc = confidence_rank_correlation(records)
    if rc:
        print(
            f"confidence vs error [family: {family}] (Spearman, ours, est. lengths; < 0 is "
            f"good): per frame {rc['frame_rho']:+.2f}, per joint {rc['joint_rho']:+.2f} "
            f"over {rc['frames']} frames"
        )


def _report_bias(records, family: str = "generator") -> None:
    """Mean signed error per joint along up / forward / lateral (ours, estimated lengths),
    on the upright groups: a systematic error shows here, where MPJPE only says 'off'."""
    rs = [
        r
        for r in records
        if r[0] == "ours" and not r[1] and r[7] is not None and r[2] not in ("mocap", "hard")
    ]
    if not rs:
        return
    print(
        f"\nbias mm [family: {family}] (mean signed error; ours, estimated lengths, upright "
        "groups): up / forward / lateral(+left)"
    )
    worst = 0.0
    for n in JOINT_NAMES:
        b = np.mean([r[7][n] for r in rs], axis=0)
        worst = max(worst, float(np.abs(b).max()))
        print(f"  {n:15s} {b[0]:+7.1f} {b[1]:+7.1f} {b[2]:+7.1f}")
    print(f"  largest |bias|: {worst:.1f} mm (target < 15 on every upright group)")
    # the target is per group: each group's own largest (a group's bias can hide in the mean)
    cells = []
    for g in sorted({r[2] for r in rs}, key=GROUPS.index):
        gr = [r for r in rs if r[2] == g]
        means = {n: np.abs(np.mean([r[7][n] for r in gr], axis=0)) for n in JOINT_NAMES}
        n = max(means, key=lambda k: float(means[k].max()))
        axis = ("up", "fwd", "lat")[int(np.argmax(means[n]))]
        cells.append(f"{g} {float(means[n].max()):.1f} ({n} {axis})")
    print(f"  largest |bias| per group: {', '.join(cells)} mm")


if __name__ == "__main__":
    raise SystemExit(main())
