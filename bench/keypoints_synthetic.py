"""2-D keypoints in the body fit, on generator frames: silhouettes alone vs silhouettes +
keypoints, same frames, same run (issue 17 item 7's synthetic check).

    .venv/bin/python bench/keypoints_synthetic.py --split dev      # tune here
    .venv/bin/python bench/keypoints_synthetic.py --split test     # report this
    .venv/bin/python bench/keypoints_synthetic.py --split dev --weight 1 --scale 6

Each frame of ``bench/accuracy.py``'s generator groups (its ``frames``) runs through
``pipeline.run_frame`` twice, as a job runs it: as given, and with ``params.keypoints`` made
from the TRUE joints projected through the cameras that made the images (``true_rig``) with
``--noise-px`` of Gaussian noise, a share ``--drop`` left out at random, confidences drawn in
0.6..1 times the BlazePose mapping's joint weights (``keypoints.BLAZEPOSE_JOINTS``: the hips
and the head at 0.3), and in one random view one left/right pair swapped at confidence 0.2
(a landmark model's typical mistake). The order of the two runs alternates frame by frame.
Prints MPJPE (mm), the share of frames with left and right right, per group and in all, and
the fit's median ms and iterations in both. ``--time-term``: the keypoint term's own cost
per frame, its calls counted in every fit with keypoints times each call's cost timed on a
7-view frame (a linearisation: ``normal_equations`` with the term minus without,
interleaved; a trial evaluation: the pose of two parameter vectors and their residuals).
The fit's whole time is too noisy a difference for ~2 ms (other iteration counts, the load).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from accuracy import _capture, frames, left_right_ok  # noqa: E402
from hullskel.worker.joint_set import JOINT_NAMES  # noqa: E402
from hullskel.worker.rigid.fit import keypoints as KP  # noqa: E402
from hullskel.worker.rigid.fit.energy import project  # noqa: E402

SIDES = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")


def _view(cam):
    """The projection of ``energy.project`` at full resolution for camera ``cam``."""
    from types import SimpleNamespace

    return SimpleNamespace(K=cam.K, dist=cam.dist, R=cam.R, t=cam.t, scale=1.0)


def synthetic_keypoints(
    cap, rng, noise_px: float, drop: float, swap: bool = True, offset_mm: float = 0.0
) -> dict:
    """``params.keypoints`` from the capture's true joints (see the module's docstring);
    ``offset_mm``: each joint's keypoints are of a point that far from it, in a random
    direction, the same in every view (a landmark model's own joint definition: it
    triangulates to a point off the joint centre)."""
    off = {}
    for name in KP.BLAZEPOSE_JOINTS:
        d = rng.normal(size=3)
        off[name] = offset_mm * d / np.linalg.norm(d)
    out = {}
    for cam in cap.true_rig.cameras:
        joints = {}
        for name, (_, w) in KP.BLAZEPOSE_JOINTS.items():
            if rng.random() < drop:
                continue
            X = np.asarray(cap.joints[name], float) + off[name]
            uv, z = project(_view(cam), X[None])
            if z[0] <= 1e-6:
                continue
            xy = uv[0] + rng.normal(0.0, noise_px, 2)
            if not (0 <= xy[0] < cam.width and 0 <= xy[1] < cam.height):
                continue
            joints[name] = [float(xy[0]), float(xy[1]), float(rng.uniform(0.6, 1.0) * w)]
        out[cam.name] = joints
    if swap:
        cam = rng.choice(sorted(out))
        j = SIDES[int(rng.integers(len(SIDES)))]
        a, b = out[cam].get(f"left_{j}"), out[cam].get(f"right_{j}")
        if a and b:
            out[cam][f"left_{j}"], out[cam][f"right_{j}"] = [*b[:2], 0.2], [*a[:2], 0.2]
    return out


def _mpjpe(pred, truth) -> float:
    return float(np.mean([np.linalg.norm(np.asarray(pred[n]) - truth[n]) for n in JOINT_NAMES]))


class CallCounter:
    """Counts the keypoint term's calls (``Keypoints.linearise``, ``.residuals``) in the
    fits it wraps (the class's methods, patched for the run)."""

    def __init__(self) -> None:
        self.counts = {"linearise": 0, "residuals": 0}
        for name in self.counts:
            orig = getattr(KP.Keypoints, name)

            def wrapped(obj, *a, _orig=orig, _name=name, **kw):
                self.counts[_name] += 1
                return _orig(obj, *a, **kw)

            setattr(KP.Keypoints, name, wrapped)


def unit_costs(reps: int = 300) -> dict[str, float]:
    """ms of one of each of the keypoint term's additions to a fit, on a 7-view frame at
    the fine level: a linearisation (``normal_equations`` with the keypoints minus without,
    interleaved: the term's rows, their Jacobian and their share of the normal equations)
    and a trial evaluation of two parameter vectors (their pose and the term's residuals,
    which ``solve.levenberg_marquardt`` adds to the image residuals' evaluation)."""
    from hullskel.worker.joint_set import segment_lengths_of
    from hullskel.worker.rigid.fit.energy import make_views
    from hullskel.worker.rigid.fit.jacobian import normal_equations
    from hullskel.worker.rigid.fit.model import N_PARAMS, BodyModel
    from hullskel.worker.rigid.fit.solve import HUBER_PX
    from hullskel.worker.synthetic.capture import make_capture

    cap = make_capture("walk", n_cameras=7, seed=1)
    kp = KP.make_keypoints(
        cap.rig, synthetic_keypoints(cap, np.random.default_rng(0), 3.0, 0.0, swap=False)
    )
    model = BodyModel(cap.joints, segment_lengths_of(cap.joints), 1750.0, cap.rig.up)
    views = make_views(cap.rig, cap.silhouettes, 0.5)
    theta = np.random.default_rng(1).normal(0.0, 0.1, N_PARAMS)
    trial = np.vstack([theta, 0.5 * theta])
    with_kp, without, trials = [], [], []
    for i in range(reps):  # interleaved: the machine's load shifts both alike
        for kpi, out in (
            ((kp, with_kp), (None, without)) if i % 2 else ((None, without), (kp, with_kp))
        ):
            t0 = time.perf_counter()
            normal_equations(model, views, theta, HUBER_PX, kpi)
            out.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        kp.residuals(model.pose(trial).joints)
        trials.append(time.perf_counter() - t0)
    return {
        "keypoints": len(kp),
        "linearise_ms": 1e3 * (float(np.median(with_kp)) - float(np.median(without))),
        "trial_ms": 1e3 * float(np.median(trials)),
        "normal_equations_ms": 1e3 * float(np.median(without)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", choices=("dev", "test"), default="dev")
    ap.add_argument("--quick", action="store_true", help="bench/accuracy.py's quick subset")
    ap.add_argument("--groups", help="comma-separated groups (default: all)")
    ap.add_argument("--max-frames", type=int, help="the first N frames only")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--noise-px", type=float, default=3.0)
    ap.add_argument("--drop", type=float, default=0.15)
    ap.add_argument(
        "--offset-mm", type=float, default=0.0, help="keypoints of points this far off the joints"
    )
    ap.add_argument("--weight", type=float, default=None, help="keypoints.W_KP (tuning)")
    ap.add_argument("--scale", type=float, default=None, help="keypoints.SCALE_PX (tuning)")
    ap.add_argument("--time-term", action="store_true", help="also time the term's own cost")
    ap.add_argument("--json", help="write the per-frame records here")
    args = ap.parse_args(argv)
    from hullskel.worker.params import PipelineError
    from hullskel.worker.pipeline import run_frame

    if args.weight is not None:  # read by keypoints.make_keypoints at each call
        KP.W_KP = args.weight
    if args.scale is not None:
        KP.SCALE_PX = args.scale
    todo = frames(args.quick, split=args.split)
    if args.groups:
        keep = set(args.groups.split(","))
        todo = [(g, kw) for g, kw in todo if g in keep]
    todo = todo[: args.max_frames]
    records = []
    counter = CallCounter()
    for i, (group, kw) in enumerate(todo):
        cap = _capture(kw)
        rng = np.random.default_rng(1000 + i)
        kps = synthetic_keypoints(cap, rng, args.noise_px, args.drop, offset_mm=args.offset_mm)
        rec = {"group": group, "frame": i}
        order = ("alone", "keypoints") if i % 2 == 0 else ("keypoints", "alone")
        for how in order:
            params = {"resolution": args.resolution}
            if how == "keypoints":
                params["keypoints"] = kps
            before = dict(counter.counts)
            try:
                res = run_frame(cap.rig, cap.silhouettes, params)
            except PipelineError as exc:
                rec[how] = {"error": str(exc)}
                continue
            J = {n: np.asarray(v, float) for n, v in res["joints"].items()}
            fit = res.get("fit") or {}
            rec[how] = {
                "mpjpe": _mpjpe(J, cap.joints),
                "lr": bool(left_right_ok(J, cap.joints)),
                "fit_ms": float(res["timings_ms"].get("fit", float("nan"))),
                "iterations": int(fit.get("iterations", 0)),
                "hypothesis": fit.get("hypothesis"),
                "calls": {k: counter.counts[k] - before[k] for k in before},
            }
        records.append(rec)
        a, k = rec.get("alone", {}), rec.get("keypoints", {})
        print(
            f"{i:3d} {group:<12} alone {a.get('mpjpe', float('nan')):6.1f} mm lr {a.get('lr')!s:5} "
            f"| keypoints {k.get('mpjpe', float('nan')):6.1f} mm lr {k.get('lr')!s:5} "
            f"({a.get('hypothesis')} -> {k.get('hypothesis')})",
            flush=True,
        )
    print(
        f"\n[{len(records)} generator frames, {args.split} split, resolution {args.resolution}, "
        f"keypoints: {args.noise_px} px noise, {args.offset_mm} mm off the joints, "
        f"{args.drop:.0%} dropped, one pair swapped at 0.2; "
        f"W_KP {KP.W_KP}, SCALE_PX {KP.SCALE_PX}]"
    )
    groups = sorted({r["group"] for r in records}, key=[r["group"] for r in records].index)
    print(f"{'group':<12} {'n':>3}  {'alone mm':>9} {'lr':>5}  {'+kp mm':>8} {'lr':>5}")
    for g in [*groups, "all"]:
        rs = [r for r in records if (g == "all" or r["group"] == g)]
        rs = [r for r in rs if "mpjpe" in r.get("alone", {}) and "mpjpe" in r.get("keypoints", {})]
        if not rs:
            continue
        am = np.mean([r["alone"]["mpjpe"] for r in rs])
        km = np.mean([r["keypoints"]["mpjpe"] for r in rs])
        al = np.mean([r["alone"]["lr"] for r in rs])
        kl = np.mean([r["keypoints"]["lr"] for r in rs])
        print(f"{g:<12} {len(rs):>3}  {am:>9.1f} {al:>5.0%}  {km:>8.1f} {kl:>5.0%}")
    both = [
        r for r in records if "fit_ms" in r.get("alone", {}) and "fit_ms" in r.get("keypoints", {})
    ]
    if both:
        fa = np.median([r["alone"]["fit_ms"] for r in both])
        fk = np.median([r["keypoints"]["fit_ms"] for r in both])
        ia = np.median([r["alone"]["iterations"] for r in both])
        ik = np.median([r["keypoints"]["iterations"] for r in both])
        ratio = np.median([r["keypoints"]["fit_ms"] / r["alone"]["fit_ms"] for r in both])
        print(
            f"fit: median {fa:.1f} ms ({ia:.0f} iterations) alone, {fk:.1f} ms ({ik:.0f}) with "
            f"keypoints; per-frame ratio median {ratio:.2f}"
        )
        worse = [r for r in both if r["keypoints"]["mpjpe"] > r["alone"]["mpjpe"] + 5.0]
        print(f"frames over 5 mm worse with keypoints: {len(worse)} of {len(both)}")
    if args.time_term and both:
        u = unit_costs()
        lin = np.array([r["keypoints"]["calls"]["linearise"] for r in both])
        res = np.array([r["keypoints"]["calls"]["residuals"] for r in both])
        added = lin * u["linearise_ms"] + res * u["trial_ms"]
        print(
            f"keypoint term ({u['keypoints']} keypoints, 7 views): {u['linearise_ms']:.3f} ms a "
            f"linearisation (normal equations {u['normal_equations_ms']:.2f} ms without), "
            f"{u['trial_ms']:.3f} ms a trial evaluation; per frame {np.median(lin):.0f} and "
            f"{np.median(res):.0f} calls (median): {np.median(added):.2f} ms added at the median "
            f"(p90 {np.percentile(added, 90):.2f}, max {added.max():.2f})"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
