"""Accuracy on synthetic takes: consecutive mocap frames in one fixed rig, single frames
against the same frames sent as a take.

    .venv/bin/python bench/take_accuracy.py                      # test split, hard clips
    .venv/bin/python bench/take_accuracy.py --split dev --clips crawl,roll
    .venv/bin/python bench/take_accuracy.py --span 0.45:0.55 --family generator

Issue 17 asks for the hard group (crawl, cartwheel, roll, get-up, flips) within 80 mm as
single frames and 60 mm as a take; ``bench/accuracy.py`` has single frames only (one frame
per clip, each with its own framed rig). Here each clip of the split's hard list (or
``--clips``) becomes a take: every frame of the clip within ``--span`` (fractions of its
length, at the clip's own frame rate), on one rig that frames the whole span (the union of
the frames' silhouettes), the body moving through it as the clip moves it. Bodies: our
generator (the average subject, as in ``bench/accuracy.py``'s hard group) and the MakeHuman
CC0 mesh posed by the same DeepMimic frames (the split's first stature). Seven clean
cameras, 640x480, resolution 128, the default params (the fit on).

Each frame runs twice: alone (``pipeline.run_frame``, as one job) and in the take, through
the service's own take code in process (``real_capture.as_take``: held segment lengths, the
previous frame's pose as the fit's extra start, left/right over the whole take, flagged
frames bridged, the filter). Strict MPJPE (no relabelling) against the truth joints of each
frame (API.md's joint centres; see docs/mesh_bodies.md for the mesh). No input repeats: the
frames of a take differ, and the single and take runs are separate jobs on the same frames.
Tune on ``--split dev``; quote ``test``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH))

from accuracy import MESH_SPLITS, SPLITS, hard_frames, left_right_ok, mpjpe  # noqa: E402
from real_capture import as_take  # noqa: E402

FAMILIES = ("generator", "makehuman")


def _png(mask: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.asarray(mask, dtype=np.uint8) * 255)
    assert ok
    return buf.tobytes()


def _bodies(family: str, clip: str, span: tuple[float, float], split: str, step: int = 1):
    """(frames per second, [(vertices/faces or generator body, truth joints)]) of the span,
    every ``step``-th frame (a slower camera on the same motion)."""
    from hullskel.worker.synthetic.meshes.capture import deepmimic_clip

    dm = deepmimic_clip(clip)
    n = len(dm)
    ks = range(int(round(span[0] * (n - 1))), int(round(span[1] * (n - 1))) + 1, step)
    fps = 1.0 / float(np.median(dm.dt)) / step
    out = []
    if family == "generator":
        from hullskel.worker.synthetic.body import posed_body
        from hullskel.worker.synthetic.mocap import clip_frames

        poses = clip_frames(clip, "deepmimic")
        for k in ks:
            body = posed_body(poses[k])
            out.append((body, {j: np.asarray(v, float) for j, v in body.joints.items()}))
    else:
        from hullskel.worker.synthetic.meshes.capture import pose_mesh

        stature = MESH_SPLITS[split]["statures"][0]
        for k in ks:
            V, F, J, _ = pose_mesh(family, dm.frames[k], stature)
            out.append(((V, F), {j: np.asarray(v, float) for j, v in J.items()}))
    return fps, out


def _shifted(family: str, item, shift: np.ndarray):
    if family == "generator":
        return item.translated(shift.tolist())
    V, F = item
    return V + shift, F


def _render(family: str, item, rig) -> dict[str, np.ndarray]:
    if family == "generator":
        from hullskel.worker.synthetic.render import render_silhouettes

        return render_silhouettes(item, rig)
    from hullskel.worker.synthetic.meshes.mesh_render import render_masks

    return render_masks(rig, *item)


def _bounds(family: str, item) -> tuple[np.ndarray, np.ndarray]:
    if family == "generator":
        return item.bounds()
    V = item[0]
    return V.min(0), V.max(0)


def make_take(
    family: str, clip: str, span: tuple[float, float], split: str, seed: int, step: int = 1
):
    """(fps, rig, [(name, pngs, truth)]): the span's frames on one rig framing all of them."""
    from hullskel.worker.synthetic.rigs import framed_rig

    fps, items = _bodies(family, clip, span, split, step)
    mid = items[len(items) // 2][1]
    c = 0.5 * (mid["left_hip"] + mid["right_hip"])
    shift = np.array([-c[0], -c[1], 0.0])
    items = [(_shifted(family, it, shift), {j: v + shift for j, v in t.items()}) for it, t in items]
    lo = np.min([_bounds(family, it)[0] for it, _ in items], axis=0)
    hi = np.max([_bounds(family, it)[1] for it, _ in items], axis=0)
    framing = items[:: max(1, len(items) // 6)] + [items[-1]]  # the union frames the span

    def union(rig):
        masks = [_render(family, it, rig) for it, _ in framing]
        return {k: np.logical_or.reduce([m[k] for m in masks]) for k in masks[0]}

    rng = np.random.default_rng(seed)
    rig, _ = framed_rig(
        union,
        7,
        3500.0,
        width=640,
        height=480,
        distortion=False,
        rng=int(rng.integers(2**32)),
        target=0.5 * (lo + hi),
    )
    frames = []
    for i, (it, truth) in enumerate(items):
        sil = _render(family, it, rig)
        frames.append((f"{clip}:{i:03d}", {k: _png(m) for k, m in sil.items()}, truth))
    return fps, rig, frames


def _errors(joints: dict | None, truth: dict) -> tuple[float, bool]:
    if joints is None:
        return float("nan"), False
    J = {n: np.asarray(v, float) for n, v in joints.items()}
    return float(np.mean(list(mpjpe(J, truth).values()))), left_right_ok(J, truth)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", choices=tuple(SPLITS), default="test")
    ap.add_argument("--clips", help="comma-separated DeepMimic clips (default: the split's hard)")
    ap.add_argument("--family", choices=(*FAMILIES, "all"), default="all")
    ap.add_argument("--span", default="0.35:0.65", help="fractions of each clip: start:stop")
    ap.add_argument(
        "--step", type=int, default=1, help="every step-th frame of the clip (a slower camera)"
    )
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--params", help="extra params JSON (e.g. '{\"fit\": false}')")
    ap.add_argument("--json", help="write the per-frame figures here")
    args = ap.parse_args(argv)
    try:
        from hullskel.worker.synthetic.mocap import deepmimic_dir

        if deepmimic_dir() is None:
            raise FileNotFoundError
    except (ImportError, FileNotFoundError):
        print("skipped: the DeepMimic clips are not there (../shared/data beside the repo)")
        return 0
    from hullskel.worker.hull.camera import parse_rig
    from hullskel.worker.io.silhouettes import decode_silhouettes
    from hullskel.worker.pipeline import run_frame

    span = tuple(float(x) for x in args.span.split(":"))
    # the split's hard clips, each once (its hard group lists clips at several times)
    default = list(dict.fromkeys(clip for clip, *_ in hard_frames(args.split)))
    clips = args.clips.split(",") if args.clips else default
    fams = FAMILIES if args.family == "all" else (args.family,)
    params = {"resolution": args.resolution, **(json.loads(args.params) if args.params else {})}
    seed = SPLITS[args.split]["seeds"][0] + 3
    rows, per_frame = [], []
    for fam in fams:
        for clip in clips:
            t0 = time.perf_counter()
            fps, rig, frames = make_take(fam, clip, span, args.split, seed, args.step)
            rig_json = rig.to_dict()
            prig = parse_rig(rig_json)
            single, ms = {}, []
            for name, pngs, _ in frames:
                t1 = time.perf_counter()
                try:
                    res = run_frame(prig, decode_silhouettes(prig, pngs), params)
                    single[name] = res["joints"]
                except Exception as exc:  # noqa: BLE001 - a failed frame is counted
                    print(f"{name}: {type(exc).__name__}: {exc}", file=sys.stderr)
                    single[name] = None
                ms.append((time.perf_counter() - t1) * 1e3)
            take, stats = as_take(rig_json, [(n, p) for n, p, _ in frames], params, fps, 3, True)
            es, et, ls, lt = [], [], [], []
            for name, _, truth in frames:
                e1, l1 = _errors(single[name], truth)
                e2, l2 = _errors(take[name], truth)
                es.append(e1)
                et.append(e2)
                ls.append(l1)
                lt.append(l2)
                per_frame.append(
                    {"family": fam, "clip": clip, "frame": name, "single_mm": e1, "take_mm": e2}
                )
            es_a, et_a = np.array(es), np.array(et)
            rows.append(
                (fam, clip, len(frames), fps, es_a, et_a, np.mean(ls), np.mean(lt), np.median(ms))
            )
            print(
                f"[{fam} {clip}: {len(frames)} frames at {fps:.0f} fps, "
                f"{time.perf_counter() - t0:.0f} s]",
                flush=True,
            )

    def cell(a: np.ndarray) -> str:
        ok = a[np.isfinite(a)]
        if not len(ok):
            return "failed"
        return f"{ok.mean():.1f} / {np.median(ok):.1f} / {ok.max():.0f}"

    print(
        f"\n{args.split} split, span {args.span}, step {args.step}, resolution {args.resolution}, params "
        f"{json.dumps(params)}; strict MPJPE mm, mean / median / worst frame; left/right share"
    )
    print("| family | clip | frames | single frames | as a take | l/r single | l/r take | ms |")
    print("|---|---|---|---|---|---|---|---|")
    for fam, clip, n, _fps, es_a, et_a, ls, lt, ms in rows:
        print(
            f"| {fam} | {clip} | {n} | {cell(es_a)} | {cell(et_a)} | {ls:.0%} | {lt:.0%} | "
            f"{ms:.0f} |"
        )
    for fam in fams:
        es_a = np.concatenate([r[4] for r in rows if r[0] == fam])
        et_a = np.concatenate([r[5] for r in rows if r[0] == fam])
        print(f"| {fam} | all | {len(es_a)} | {cell(es_a)} | {cell(et_a)} | | | |")
    es_a = np.concatenate([r[4] for r in rows])
    et_a = np.concatenate([r[5] for r in rows])
    print(f"| all | all | {len(es_a)} | {cell(es_a)} | {cell(et_a)} | | | |")
    if args.json:
        Path(args.json).write_text(json.dumps(per_frame, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
