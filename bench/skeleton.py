"""Time carve and the curve skeleton on a stream of distinct frames (resolution 128).

No input is timed twice, as in a real stream.  The frames:

- ``clip``: a DeepMimic mocap clip (``--clip``, default ``walk``) at 60 fps -- the clip's
  30 fps frames and the midpoints between them -- on one random subject, 7 clean views,
  640x480 (``hullskel.worker.synthetic.make_capture``);
- ``mix``: random subjects in the parametric poses, 7 clean views, every third frame 4
  noisy views (ragged silhouettes).

Each frame is carved (``carve_hull``), then ``repulsive_field`` (``--method``, default
auto), ``critical_points`` and ``trace_skeleton`` run once; the table gives the median
and p90 of each stage per group and over all frames, and the kernel-spectrum cache's hits
and misses over the timed frames (``field.spectrum_cache_info``).  Before the frames the
process warms up as a worker does (``hullskel.worker.pipeline.warm_up``: Numba kernels
and the common FFT shapes' spectra; ``--no-warm`` skips the spectra).

Before/after: the field as it was before the fixed FFT lengths (``bench/_field_per_shape.py``,
a frozen copy: per-shape padded lengths, full complex spectra in an lru_cache of 6) runs
on the same hulls, interleaved frame by frame with the new one (``--no-before`` skips
it); both columns and their ratio come from the same run.  On ``--accuracy`` frames per
group the new field is checked against the float64 direct sum (max direction error).
``--compare`` (default on) adds skimage 3-D thinning and kimimaro TEASAR on four frames
(each skipped when not installed); ``--naive`` (default on) times the numpy naive sum on
one frame.

    .venv/bin/python bench/skeleton.py [--frames 60] [--mix 21] [--resolution 128]
        [--method auto] [--no-before] [--no-warm] [--accuracy 2] [--no-naive]
        [--no-compare] [--json out.json]

Flags changed with the distinct-frame stream: ``--repeats`` is still accepted and
ignored (no frame is timed twice); ``--frames``, ``--mix``, ``--clip``, ``--resolution``,
``--no-before``, ``--no-warm``, ``--accuracy`` and ``--json`` are new.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "bench")]

from hullskel.worker import synthetic as syn  # noqa: E402
from hullskel.worker.curve import field as wf  # noqa: E402
from hullskel.worker.curve.critical import critical_points  # noqa: E402
from hullskel.worker.curve.field import repulsive_field  # noqa: E402
from hullskel.worker.curve.streamlines import trace_skeleton  # noqa: E402
from hullskel.worker.hull.carve import carve_hull  # noqa: E402

STAGES = ("carve", "field", "critical", "streamlines")
MIX_POSES = ("walk", "a_pose", "t_pose", "arms_up", "kick", "stoop", "crouch")


# --------------------------------------------------------------------------- frames


def clip_60fps(name: str, n: int) -> list:
    """The first ``n`` frames of a DeepMimic clip at 60 fps: its 30 fps frames and the
    midpoints between neighbours (directions averaged and renormalised)."""
    frames = syn.clip_frames(name)
    out = []
    for a, b in zip(frames, frames[1:] + frames[:1], strict=True):
        out.append(a)
        mid = {}
        for k, v in a.vectors.items():
            m = np.asarray(v, float) + np.asarray(b.vectors[k], float)
            mid[k] = m / max(np.linalg.norm(m), 1e-12)
        root = None if a.root is None or b.root is None else 0.5 * (a.root + b.root)
        out.append(syn.Pose(a.name, mid, root))
        if len(out) >= n:
            break
    return out[:n]


def make_frames(args) -> list[dict]:
    """The distinct frames: ``{"group", "label", "rig", "silhouettes"}`` each."""
    frames = []
    subject = syn.Subject.random(args.seed)
    for i, pose in enumerate(clip_60fps(args.clip, args.frames)):
        cap = syn.make_capture(pose, n_cameras=7, seed=args.seed, subject=subject)
        frames.append({"group": "clip", "label": f"{args.clip}:{i}", "cap": cap})
    for i in range(args.mix):
        pose = MIX_POSES[i % len(MIX_POSES)]
        noisy = i % 3 == 2
        cap = syn.make_capture(
            pose,
            n_cameras=4 if noisy else 7,
            seed=args.seed + 100 + i,
            subject="random",
            noise={"ragged": 1.5} if noisy else None,
        )
        label = f"{pose}{' noisy' if noisy else ''} #{i}"
        frames.append({"group": "mix", "label": label, "cap": cap})
    return frames


# --------------------------------------------------------------------------- timing


def timed(fn, *args, **kwargs):
    """``(fn(*args, **kwargs), wall ms)``."""
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, (time.perf_counter() - t) * 1e3


def angle_max_deg(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(np.float64), b.astype(np.float64)
    ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), (a * b).sum(1)))
    return float(ang.max()) if len(ang) else 0.0


def stats(values) -> str:
    v = np.asarray(values, dtype=np.float64)
    return f"{np.median(v):.1f} / {np.percentile(v, 90):.1f}" if len(v) else "-"


def run(args) -> dict:
    before = None
    if args.before:
        import _field_per_shape as before

    # a worker's warm-up: Numba kernels, and (new) the common FFT shapes' spectra
    from hullskel.worker import pipeline

    t = time.perf_counter()
    pipeline.warm_up(spectra=args.warm)
    warm_ms = (time.perf_counter() - t) * 1e3
    if before is not None:  # its kernels are the same Numba functions, compiled above
        before._kernel_spectra.cache_clear()

    t = time.perf_counter()
    frames = make_frames(args)
    print(
        f"{len(frames)} distinct frames made in {time.perf_counter() - t:.1f} s; warm-up {warm_ms:.0f} ms"
    )
    wf.reset_spectrum_counters()
    rows = []
    check = {"clip": args.accuracy, "mix": args.accuracy}
    for k, fr in enumerate(frames):
        cap = fr["cap"]
        hull, t_carve = timed(carve_hull, cap.rig, cap.silhouettes, args.resolution)
        occ = hull.occupancy
        row = {"group": fr["group"], "label": fr["label"], "shape": list(occ.shape)}
        # before and after interleaved, the order alternating (the same load for each)
        order = ("new", "before") if k % 2 == 0 else ("before", "new")
        for which in order:
            if which == "new":
                fld, row["field"] = timed(repulsive_field, occ, method=args.method)
            elif before is not None:
                old, row["field_before"] = timed(before.repulsive_field, occ)
                row["before_method"] = old.method
        crit, row["critical"] = timed(critical_points, fld.vectors, fld.inside)
        skel, row["streamlines"] = timed(trace_skeleton, fld, crit, hull.origin, hull.voxel_size)
        row["carve"] = t_carve
        row["method"] = fld.method
        sub = occ[wf._bounding_box(occ)]
        row["box"] = list(sub.shape)
        row["fft_shape"] = list(wf.fft_shape(sub)) if fld.method == "fft" else None
        row["ends"] = len(skel.end_points())
        row["components"] = skel.n_components()
        if check[fr["group"]] > 0 and fr["group"] in ("clip", "mix"):
            check[fr["group"]] -= 1
            ref = repulsive_field(occ, method="direct").vectors[occ]
            row["err_deg"] = angle_max_deg(fld.vectors[occ], ref)
            if before is not None:
                row["err_before_deg"] = angle_max_deg(old.vectors[occ], ref)
        rows.append(row)
    cache = wf.spectrum_cache_info()
    return {"rows": rows, "cache": cache, "warm_ms": warm_ms, "frames": frames}


def report(args, res: dict) -> None:
    rows = res["rows"]
    groups = [("clip", f"{args.clip} 60 fps"), ("mix", "mix"), (None, "all")]
    print(
        f"\nmedian / p90 ms per stage, resolution {args.resolution}, field {args.method}, "
        "each frame timed once"
    )
    head = "| frames | n | " + " | ".join(STAGES) + " | curve total |"
    if args.before:
        head += " field before | before / after (medians) |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for g, name in groups:
        rs = [r for r in rows if g is None or r["group"] == g]
        if not rs:
            continue
        total = [r["field"] + r["critical"] + r["streamlines"] for r in rs]
        line = f"| {name} | {len(rs)} | " + " | ".join(stats([r[s] for r in rs]) for s in STAGES)
        line += f" | {stats(total)} |"
        if args.before:
            fb = [r["field_before"] for r in rs]
            ratio = np.median(fb) / np.median([r["field"] for r in rs])
            line += f" {stats(fb)} | {ratio:.2f}x |"
        print(line)
    c = res["cache"]
    n = c["hits"] + c["misses"]
    rate = f"{100.0 * c['hits'] / n:.0f}%" if n else "-"
    print(
        f"\nkernel-spectrum cache over the timed frames: {c['hits']} hits, {c['misses']} misses "
        f"(hit rate {rate}); {c['entries']} shapes held, {c['bytes'] / 2**20:.0f} MiB; "
        f"warm-up {res['warm_ms']:.0f} ms"
    )
    shapes: dict[tuple, int] = {}
    for r in rows:
        if r["fft_shape"]:
            shapes[tuple(r["fft_shape"])] = shapes.get(tuple(r["fft_shape"]), 0) + 1
    methods = {m: sum(r["method"] == m for r in rows) for m in ("fft", "split", "direct")}
    print(
        f"field forms: {methods}; FFT shapes ({len(shapes)}): "
        + ", ".join(
            f"{'x'.join(map(str, s))} x{k}" for s, k in sorted(shapes.items(), key=lambda t: -t[1])
        )
    )
    errs = [(r["label"], r["err_deg"], r.get("err_before_deg")) for r in rows if "err_deg" in r]
    if errs:
        print(
            "max direction error against the float64 direct sum (new"
            + (" / before" if args.before else "")
            + "): "
            + ", ".join(
                f"{lab} {e:.4f}" + (f" / {b:.4f}" if b is not None else "") + " deg"
                for lab, e, b in errs
            )
        )


def extras(args, res: dict) -> None:
    """skimage thinning, kimimaro TEASAR and the naive sum on a few frames."""
    frames = [f for f in res["frames"]]
    picks = [frames[0], frames[len(frames) // 3], frames[-2], frames[-1]]
    hulls = [carve_hull(f["cap"].rig, f["cap"].silhouettes, args.resolution) for f in picks]
    if args.naive:
        from naive_field import naive_raw_field

        occ = hulls[0].occupancy
        _, naive_ms = timed(naive_raw_field, occ)
        _, direct_ms = timed(repulsive_field, occ, method="direct")
        print(
            f"\nnaive numpy sum on {picks[0]['label']}: {naive_ms:.0f} ms; parallel direct sum "
            f"{direct_ms:.0f} ms ({naive_ms / direct_ms:.0f}x)"
        )
    if not args.compare:
        return
    from hullskel.worker.curve.streamlines import curve_skeleton

    print(
        "\n| frame | ours: ends / comps / ms | thinning: ends / comps / ms | TEASAR: ends / comps / ms |"
    )
    print("|---|---|---|---|")
    for f, h in zip(picks, hulls, strict=True):
        s, ms = timed(curve_skeleton, h.occupancy, h.origin, h.voxel_size)
        cells = [f"{len(s.end_points())} / {s.n_components()} / {ms:.0f}"]
        for fn in (thinning, teasar):
            try:
                e, c, dt = fn(h.occupancy, h.voxel_size)
                cells.append(f"{e} / {c} / {dt * 1e3:.0f}")
            except ImportError as exc:
                cells.append(f"({exc.name} not installed)")
        print(f"| {f['label']} | " + " | ".join(cells) + " |")


def graph_stats(n_vertices: int, edges: np.ndarray) -> tuple[int, int]:
    """(end points, connected components) of an undirected graph."""
    deg = np.bincount(np.asarray(edges, dtype=np.int64).ravel(), minlength=n_vertices)
    parent = list(range(n_vertices))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in np.asarray(edges, dtype=np.int64).reshape(-1, 2):
        parent[root(int(a))] = root(int(b))
    return int((deg == 1).sum()), len({root(i) for i in range(n_vertices)})


def thinning(occ: np.ndarray, voxel_size: float) -> tuple[int, int, float]:
    """skimage 3-D thinning: (end voxels, 26-connected components, seconds)."""
    from scipy import ndimage
    from skimage.morphology import skeletonize

    t = time.perf_counter()
    sk = skeletonize(occ)
    dt = time.perf_counter() - t
    sk = sk > 0
    nb = ndimage.convolve(sk.astype(np.uint8), np.ones((3, 3, 3), np.uint8), mode="constant")
    ends = int((sk & (nb == 2)).sum())  # itself + one neighbour
    _, ncomp = ndimage.label(sk, structure=np.ones((3, 3, 3)))
    return ends, int(ncomp), dt


def teasar(occ: np.ndarray, voxel_size: float) -> tuple[int, int, float]:
    """kimimaro TEASAR: (end vertices, components, seconds)."""
    import kimimaro

    labels = np.ascontiguousarray(occ.transpose(2, 1, 0)).astype(np.uint32)  # x, y, z
    t = time.perf_counter()
    skels = kimimaro.skeletonize(
        labels,
        teasar_params={"scale": 1.5, "const": 300},  # kimimaro's documented defaults (nm)
        anisotropy=(voxel_size, voxel_size, voxel_size),
        dust_threshold=0,
        fix_branching=True,
        progress=False,
        parallel=1,
    )
    dt = time.perf_counter() - t
    s = skels[1]
    ends, comps = graph_stats(len(s.vertices), s.edges)
    return ends, comps, dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="clip frames at 60 fps")
    ap.add_argument("--mix", type=int, default=21, help="frames of the subject/pose mix")
    ap.add_argument("--clip", default="walk", help="DeepMimic clip")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=None, help="ignored: no frame is timed twice")
    ap.add_argument("--no-before", dest="before", action="store_false")
    ap.add_argument("--no-warm", dest="warm", action="store_false", help="no spectra at warm-up")
    ap.add_argument("--accuracy", type=int, default=2, help="frames per group checked")
    ap.add_argument("--no-naive", dest="naive", action="store_false")
    ap.add_argument("--no-compare", dest="compare", action="store_false")
    ap.add_argument("--json", default=None, help="write the per-frame rows here")
    ap.add_argument(
        "--method",
        default="auto",
        choices=["auto", "split", "fft", "direct"],
        help="field form of the stage columns",
    )
    args = ap.parse_args()
    try:
        import numba

        threads = numba.get_num_threads()
    except ImportError:
        threads = 0
    print(
        f"numba threads {threads}; FFT {wf.fft_backend()}; load average "
        f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} "
        f"cpus; clip {args.clip} x{args.frames}, mix x{args.mix}"
        + ("; --repeats is ignored (distinct frames)" if args.repeats is not None else "")
    )
    res = run(args)
    report(args, res)
    extras(args, res)
    if args.json:
        Path(args.json).write_text(
            json.dumps({"rows": res["rows"], "cache": res["cache"]}, indent=1)
        )
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
