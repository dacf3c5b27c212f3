"""Time the visual-hull carve: 7 cameras of 640x480, resolutions 64, 128, 256.

Prints the median wall time of ``carve_hull`` (everything: silhouette tables, capture
and subject boxes, octree carve, clean-up) per resolution, a per-stage split at 128, and
the naive reference (per-voxel ``cv2.projectPoints`` carve + scipy clean-up, on the same
grid) at 64 for the speed-up.  The subject is ``worker.synthetic``'s posed body in its
ring rig (with lens distortion); if that module is missing, a crude ellipsoid body.

    .venv/bin/python bench/carve.py [--repeats 30] [--pose a_pose]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from naive import crude_subject, naive_carve, naive_clean  # noqa: E402

from worker import carve  # noqa: E402


def subject(pose: str):
    try:
        from worker import synthetic
    except ImportError:
        return crude_subject(7, dist=[-0.18, 0.05, 5e-4, -5e-4, 0.0]), "crude ellipsoids"
    rig = synthetic.ring_rig(7, distortion=True, rng=0)
    body = synthetic.posed_body(pose, rng=0)
    return (rig, synthetic.render_silhouettes(body, rig)), f"synthetic {pose!r}"


def median_ms(fn, repeats: int) -> tuple[float, float]:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    ts = np.array(ts) * 1e3
    return float(np.median(ts)), float(np.percentile(ts, 10))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--pose", default="a_pose")
    args = ap.parse_args()
    (rig, sils), what = subject(args.pose)
    cams = rig.cameras
    print(f"subject: {what}; {len(cams)} cameras {cams[0].width}x{cams[0].height}; "
          f"numba threads {_threads()}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")
    carve.carve_hull(rig, sils, 64)  # compile / load the numba cache
    for res in (64, 128, 256):
        n = args.repeats if res < 256 else max(5, args.repeats // 3)
        med, p10 = median_ms(lambda r=res: carve.carve_hull(rig, sils, r), n)
        h = carve.carve_hull(rig, sils, res)
        print(f"carve_hull res {res:4d}: median {med:7.2f} ms (p10 {p10:6.2f}) over {n}; "
              f"grid {h.shape}, {int(h.occupancy.sum())} voxels, removed {h.removed_voxels}, "
              f"filled {h.filled_voxels}")
    # per-stage split at 128
    res = 128
    s = carve._check_silhouettes(rig, sils)
    tb = carve._tables(rig, s)
    lo, hi = carve.subject_box(rig, tb, res)
    grid = carve.grid_for_box(lo, hi, res)
    occ = carve._carve(tb, grid)
    stages = {
        "tables": lambda: carve._tables(rig, s),
        "capture box": lambda: carve.capture_box(rig, tb),
        "subject box": lambda: carve.subject_box(rig, tb, res),
        "octree carve": lambda: carve._carve(tb, grid),
        "clean-up": lambda: carve.clean_hull(occ),
    }
    split = {k: median_ms(f, args.repeats)[0] for k, f in stages.items()}
    print("stages at 128 (median ms): " + ", ".join(f"{k} {v:.2f}" for k, v in split.items())
          + " (subject box includes capture box)")
    grid64 = carve.hull_grid(rig, sils, 64)

    def naive():
        raw = naive_carve(rig, sils, grid64.origin, grid64.voxel_size, grid64.shape)
        naive_clean(raw)

    nmed, _ = median_ms(naive, max(3, args.repeats // 5))
    fmed, _ = median_ms(lambda: carve.carve_hull(rig, sils, 64), args.repeats)
    print(f"naive res 64: median {nmed:.1f} ms vs fast {fmed:.2f} ms: {nmed / fmed:.0f}x")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def _threads() -> int:
    import numba

    return numba.get_num_threads()


if __name__ == "__main__":
    main()
