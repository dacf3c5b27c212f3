"""Speed and accuracy of the body fit (``hullskel.worker.rigid.fit``) alone, old vs new.

    nice -n 10 .venv/bin/python bench/fit.py                 # 16 distinct frames, both modes
    nice -n 10 .venv/bin/python bench/fit.py --frames 8 --mode analytic
    nice -n 10 .venv/bin/python bench/fit.py --profile       # cProfile of the new mode
    nice -n 10 .venv/bin/python bench/fit.py --mode lengths  # fixed lengths vs the pipeline's
    cp -r worker/rigid/fit /tmp/fit_before   # ... edit the fit, then, same run, interleaved:
    nice -n 10 .venv/bin/python bench/fit.py --frames 24 --mode analytic --against /tmp/fit_before

Every frame is a distinct synthetic capture (``make_capture``: parametric and mocap poses,
random subjects, seeds and yaws, 7 cameras 640x480); the rigid stage runs once per frame
(``run_frame``, resolution 128) and its output is what the fit starts from, exactly as the
pipeline calls it. Each mode then fits every frame once (no input is repeated within a
mode; the modes see the same inputs, interleaved frame by frame so that machine load hits
both alike). Printed per mode: median / p90 ms, median LM iterations, MPJPE (mm) against
the truth, and the new/old ratio of the medians. ``--mode fd`` is the old path (forward
finite-difference Jacobian, every hypothesis fitted fully); ``analytic`` the new one, the
pipeline's own call. ``--mode lengths`` runs ``fixed`` (the analytic fit with the segment
lengths held at the anthropometric priors and the raw silhouettes, the fit before #17)
against ``analytic``. ``--against DIR`` adds mode ``before``: the pipeline's call of the
fit package copied to ``DIR`` (another version, e.g. before a change), interleaved with
the others frame by frame, so that a before/after ratio on a loaded machine is fair.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hullskel.worker.joint_set import JOINT_NAMES  # noqa: E402

POSES = (
    "stand", "walk", "a_pose", "t_pose", "kick", "stoop", "crouch", "arms_up",
    "deepmimic:walk:0.3", "deepmimic:run:0.6", "deepmimic:jump:0.5", "deepmimic:punch:0.4",
    "deepmimic:walk:0.8", "deepmimic:run:0.2", "deepmimic:jump:0.15", "deepmimic:punch:0.75",
)  # fmt: skip


def fit_inputs(n: int, seed0: int = 100) -> list[tuple]:
    """(name, capture, fit_body kwargs) of ``n`` distinct frames: the pipeline's own call
    of the fit recorded (the fit itself skipped)."""
    import hullskel.worker.rigid.fit as fitpkg
    from hullskel.worker.pipeline import run_frame
    from hullskel.worker.synthetic.capture import make_capture

    real = fitpkg.fit_body
    seen: list[dict] = []

    def record(*args, **kw):
        seen.append({"args": args, "kw": kw})
        raise RuntimeError("recorded")

    out = []
    fitpkg.fit_body = record
    try:
        for i in range(n):
            pose = POSES[i % len(POSES)]
            seed = seed0 + i
            yaw = float((37 * i) % 360)
            cap = make_capture(pose, n_cameras=7, seed=seed, subject="random", yaw_deg=yaw)
            seen.clear()
            run_frame(cap.rig, cap.silhouettes, {"resolution": 128})
            if seen:
                out.append((f"{pose}/s{seed}", cap, seen[0]))
    finally:
        fitpkg.fit_body = real
    return out


def load_fit_copy(path: str):
    """``fit_body`` of a copy of the fit package at ``path``, loaded beside the working
    tree's (its modules import each other by their package name, so the copy is imported
    under that name first and then set aside)."""
    import importlib.util

    import hullskel.worker.rigid  # noqa: F401

    name = "hullskel.worker.rigid.fit"
    saved = {k: v for k, v in sys.modules.items() if k == name or k.startswith(name + ".")}
    for k in saved:
        del sys.modules[k]
    spec = importlib.util.spec_from_file_location(
        name, str(Path(path) / "__init__.py"), submodule_search_locations=[str(path)]
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    fit = mod.fit_body
    for k in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
        del sys.modules[k]
    sys.modules.update(saved)
    import inspect

    # an older copy lacks the newer keywords (e.g. keypoints): those it does not take
    # are left out when they are None, as the pipeline's default
    known = set(inspect.signature(fit).parameters)

    def fit_copy(*args, **kw):
        extra = [k for k in kw if k not in known]
        if any(kw[k] is not None for k in extra):
            raise TypeError(f"the copy at {path} takes no {extra}")
        return fit(*args, **{k: v for k, v in kw.items() if k in known})

    return fit_copy


def mpjpe(a: dict, b: dict) -> float:
    return float(
        np.mean([np.linalg.norm(np.asarray(a[k]) - np.asarray(b[k])) for k in JOINT_NAMES])
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument(
        "--mode", choices=("both", "fd", "analytic", "fixed", "lengths"), default="both"
    )
    ap.add_argument("--profile", action="store_true", help="cProfile the new mode")
    ap.add_argument("--verbose", action="store_true", help="one line per frame")
    ap.add_argument(
        "--against", metavar="DIR", help="a copy of worker/rigid/fit to compare with (before)"
    )
    args = ap.parse_args()
    before = load_fit_copy(args.against) if args.against else None
    from hullskel.worker.rigid.fit import fit_body

    t0 = time.perf_counter()
    frames = fit_inputs(args.frames)
    print(f"{len(frames)} distinct frames prepared in {time.perf_counter() - t0:.1f} s")
    modes = {"both": ("fd", "analytic"), "lengths": ("fixed", "analytic")}.get(
        args.mode, (args.mode,)
    )
    if before is not None:
        modes = ("before", *modes)

    def mode_kw(m: str) -> dict:
        """fit_body keywords of a mode over the pipeline's own."""
        if m == "fixed":
            return {"jacobian": "analytic", "free_lengths": False, "fill_holes": 0}
        if m == "before":
            return {}
        return {"jacobian": m}

    def fit_of(m: str):
        return before if m == "before" else fit_body

    # warm the compiled kernels on a frame outside the measured set
    warm = fit_inputs(1, seed0=99)
    for m in modes:
        fit_of(m)(*warm[0][2]["args"], **{**warm[0][2]["kw"], **mode_kw(m)})
    stats: dict[str, dict[str, list]] = {
        m: {"ms": [], "it": [], "err": [], "hyp": []} for m in modes
    }
    prof = None
    if args.profile:
        import cProfile

        prof = cProfile.Profile()
    for i, (name, cap, call) in enumerate(frames):
        # alternate the order too: the one run second finds the caches warmer
        for m in modes if i % 2 == 0 else modes[::-1]:
            on = prof is not None and m == modes[-1]
            if on:
                prof.enable()
            t = time.perf_counter()
            f = fit_of(m)(*call["args"], **{**call["kw"], **mode_kw(m)})
            ms = (time.perf_counter() - t) * 1e3
            if on:
                prof.disable()
            s = stats[m]
            s["ms"].append(ms)
            s["it"].append(f.iterations)
            s["err"].append(mpjpe(f.joints, cap.joints))
            s["hyp"].append(f.hypothesis)
            if args.verbose:
                print(f"  {name:28s} {m:8s} {ms:7.1f} ms {f.iterations:3d} it "
                      f"{s['err'][-1]:6.1f} mm {f.hypothesis}")  # fmt: skip
    print(
        f"{'mode':9s} {'median ms':>9s} {'p90 ms':>7s} {'iters':>6s} {'MPJPE mm':>9s} {'p90 mm':>7s}"
    )
    for m in modes:
        s = stats[m]
        print(
            f"{m:9s} {np.median(s['ms']):9.1f} {np.percentile(s['ms'], 90):7.1f} "
            f"{np.median(s['it']):6.0f} {np.mean(s['err']):9.1f} {np.percentile(s['err'], 90):7.1f}"
        )
    if len(modes) == 2:
        old, new = modes
        a, b = (np.asarray(stats[m]["ms"]) for m in modes)
        d = np.abs(np.asarray(stats[old]["err"]) - np.asarray(stats[new]["err"]))
        same = sum(x == y for x, y in zip(stats[old]["hyp"], stats[new]["hyp"], strict=True))
        print(
            f"{new}/{old}: median ratio {np.median(b / a):.3f}, ratio of medians "
            f"{np.median(b) / np.median(a):.3f}; |MPJPE difference| median {np.median(d):.2f} mm, "
            f"max {np.max(d):.2f} mm; same hypothesis on {same}/{len(frames)} frames"
        )
    if prof is not None:
        import pstats

        pstats.Stats(prof).sort_stats("cumulative").print_stats(30)


if __name__ == "__main__":
    main()
