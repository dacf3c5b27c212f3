"""Ordinary video in, silhouette frame folders out: the work behind ``hullskel segment``.

Inputs, one per camera, matched to the rig's camera names by file stem
(:func:`match_cameras`):

- a video file (anything ``cv2.VideoCapture`` decodes): ``cam01.mp4``;
- a folder of that camera's frame images, in name order: ``cam01/000.jpg 001.jpg ...``;
- or frame folders holding one image per camera (``f000/cam01.jpg f000/cam02.jpg``, the
  layout this module writes), given in order.

Frames are matched by index: take frame ``i`` is frame ``i + offset[camera]`` of each camera
(``--offset cam02=3`` skips cam02's first 3 frames, for cameras that started early).  Each
camera has its own :class:`~hullskel.worker.takes.segmentation.PoseSegmenter`, so its crop
follows the person from frame to frame.  Masks are written as
``OUT/fNNN/<camera>.png`` (8-bit 0/255 grey, or 1-bit), sized as the rig's camera: a frame a
few pixels smaller or larger than its calibration (the Pose2Sim demo's cam01/cam02 decode
1080 wide, calibrated 1088) is padded or cropped on the right/bottom, anything else is
refused.  Optional overlay pictures (the frame with the mask and landmarks drawn on it) go
to ``OUT/overlay/<camera>/fNNN.jpg``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from hullskel.worker.takes.segmentation import PoseSegmenter, Segmentation

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
# how far (pixels, or this fraction of the side, whichever is larger) a decoded frame may
# differ from its calibrated size and still be padded/cropped on the right/bottom
SIZE_SLACK_PX = 16
SIZE_SLACK_FRAC = 0.02


class VideoError(ValueError):
    """Inputs that cannot be matched to the rig or read (names, sizes, unreadable files)."""


# --------------------------------------------------------------------------- camera sources


class VideoSource:
    """One camera's frames from a video file, decoded in order by OpenCV (BGR)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise VideoError(f"cannot open video {self.path}")
        self._next = 0

    def count(self) -> int | None:
        """Frames in the file as its header says (may be approximate), None when unknown."""
        n = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        return n if n > 0 else None

    def read(self, index: int) -> np.ndarray | None:
        """Frame ``index`` (indices must not go backwards); None past the end."""
        if index < self._next:
            raise ValueError("a video is read forwards only")
        while self._next < index:  # grab() skips without decoding into an array
            if not self._cap.grab():
                return None
            self._next += 1
        ok, frame = self._cap.read()
        if not ok:
            return None
        self._next += 1
        return frame

    def close(self) -> None:
        self._cap.release()


class ImageSource:
    """One camera's frames from a list of image files (one per frame, in order)."""

    def __init__(self, paths: Sequence[Path]):
        self.paths = [Path(p) for p in paths]

    def count(self) -> int:
        return len(self.paths)

    def read(self, index: int) -> np.ndarray | None:
        if index >= len(self.paths):
            return None
        p = self.paths[index]
        frame = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if frame is None:
            raise VideoError(f"cannot read image {p}")
        return frame

    def close(self) -> None:
        pass


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _images_in(folder: Path) -> list[Path]:
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=_natural_key,
    )


# --------------------------------------------------------------------------- matching


def _tokens(name: str) -> list[str]:
    return [t for t in re.split(r"[^0-9a-z]+", name.lower()) if t]


def match_camera(stem: str, names: Sequence[str]) -> str | None:
    """The rig camera a file stem names: the same name (any case), else the one camera whose
    name has the stem as a word (``cam01`` -> ``int_cam01_img``) or whose name is a word of
    the stem (``trial2_cam01`` -> ``cam01``).  None when no camera or several do."""
    exact = [n for n in names if n.lower() == stem.lower()]
    if len(exact) == 1:
        return exact[0]
    st = _tokens(stem)
    hits = [
        n
        for n in names
        if (len(st) == 1 and st[0] in _tokens(n)) or (n.lower() in st and len(_tokens(n)) == 1)
    ]
    return hits[0] if len(hits) == 1 else None


def match_cameras(inputs: Sequence[str | Path], names: Sequence[str]) -> dict[str, object]:
    """{rig camera name: VideoSource | ImageSource} for the inputs (videos, camera folders,
    or frame folders of ``<camera>.<image>``); raises VideoError on anything that does not
    fit (no such file, a name that matches no camera or several, a camera given twice)."""
    paths = [Path(p) for p in inputs]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise VideoError(f"no such file or folder: {', '.join(missing)}")
    if not paths:
        raise VideoError("no inputs given")
    folders = [p for p in paths if p.is_dir()]
    # frame folders: the folder's name is no camera, its images are named by camera
    frame_folders = [
        d
        for d in folders
        if match_camera(d.name, names) is None
        and any(match_camera(p.stem, names) for p in _images_in(d))
    ]
    if frame_folders:
        if len(frame_folders) != len(paths):
            raise VideoError(
                "give either frame folders (one image per camera each) or one video / "
                "folder per camera, not both"
            )
        per_cam: dict[str, list[Path]] = {}
        for i, d in enumerate(frame_folders):
            here = {}
            for p in _images_in(d):
                cam = match_camera(p.stem, names)
                if cam is not None:
                    if cam in here:
                        raise VideoError(f"{d}: two images for camera {cam}")
                    here[cam] = p
            if i == 0:
                per_cam = {c: [] for c in here}
            if set(here) != set(per_cam):
                raise VideoError(
                    f"{d}: cameras {sorted(here)} differ from the first folder's {sorted(per_cam)}"
                )
            for c, p in here.items():
                per_cam[c].append(p)
        return {c: ImageSource(ps) for c, ps in per_cam.items()}
    out: dict[str, object] = {}
    given: dict[str, Path] = {}
    for p in paths:
        cam = match_camera(p.stem if p.is_file() else p.name, names)
        if cam is None:
            raise VideoError(
                f"{p.name}: names none (or more than one) of the rig's cameras "
                f"{', '.join(names)}; name the file after its camera"
            )
        if cam in given:
            raise VideoError(f"camera {cam} given twice: {given[cam]} and {p}")
        given[cam] = p
    for cam, p in given.items():
        if p.is_dir():
            imgs = _images_in(p)
            if not imgs:
                raise VideoError(f"{p}: no images ({', '.join(IMAGE_SUFFIXES)})")
            out[cam] = ImageSource(imgs)
        else:
            out[cam] = VideoSource(p)
    return out


def parse_offsets(items: Sequence[str], names: Sequence[str]) -> dict[str, int]:
    """``["cam02=3", ...]`` -> {camera: frames to skip at its start} (camera names as
    :func:`match_camera` reads them)."""
    out: dict[str, int] = {}
    for item in items:
        cam, sep, n = item.partition("=")
        name = match_camera(cam.strip(), names) if sep else None
        try:
            value = int(n)
        except ValueError:
            value = -1
        if name is None or value < 0:
            raise VideoError(
                f"--offset {item!r}: want CAMERA=N with N >= 0 frames to skip, CAMERA one of "
                f"{', '.join(names)}"
            )
        out[name] = value
    return out


# --------------------------------------------------------------------------- masks, pictures


def fit_to_camera(mask: np.ndarray, width: int, height: int, camera: str = "") -> np.ndarray:
    """The mask at the calibrated size: zero-padded or cropped on the right/bottom when the
    decoded frame is within a few pixels of it; VideoError when it is another size."""
    h, w = mask.shape
    if (w, h) == (width, height):
        return mask
    for got, want in ((w, width), (h, height)):
        if abs(got - want) > max(SIZE_SLACK_PX, SIZE_SLACK_FRAC * want):
            raise VideoError(
                f"camera {camera}: frames are {w}x{h} but the rig's camera is {width}x{height} "
                "(a scaled video? segment the full-size one, or calibrate at this size)"
            )
    out = np.zeros((height, width), mask.dtype)
    out[: min(h, height), : min(w, width)] = mask[:height, :width]
    return out


def mask_png(mask: np.ndarray, bits: int = 8) -> bytes:
    """A grey PNG of the mask: 8-bit 0/255, or 1-bit (both read by hullskel.worker.io.png)."""
    if bits not in (1, 8):
        raise ValueError("bits must be 1 or 8")
    img = mask.astype(np.uint8) * np.uint8(255)
    params = [cv2.IMWRITE_PNG_BILEVEL, 1] if bits == 1 else []
    ok, buf = cv2.imencode(".png", img, params)
    if not ok:
        raise VideoError("PNG encoding failed")
    return buf.tobytes()


def overlay_picture(frame_bgr: np.ndarray, seg: Segmentation, max_side: int = 960) -> np.ndarray:
    """The frame with the mask tinted, its outline, the crop and the visible landmarks drawn;
    scaled down to at most max_side pixels (BGR, uint8)."""
    img = frame_bgr.copy()
    m = seg.mask[: img.shape[0], : img.shape[1]]
    tint = np.array([60, 200, 60], np.float32)
    img[m] = (0.55 * img[m] + 0.45 * tint).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, contours, -1, (40, 255, 40), 2, cv2.LINE_AA)
    if seg.roi is not None:
        box = cv2.boxPoints(
            (
                (seg.roi.cx, seg.roi.cy),
                (seg.roi.width, seg.roi.height),
                float(np.degrees(seg.roi.rotation)),
            )
        )
        cv2.polylines(img, [box.astype(np.int32)], True, (255, 160, 0), 2, cv2.LINE_AA)
    if seg.landmarks is not None:
        r = max(2, int(round(max(img.shape[:2]) / 300)))
        for x, y, _z, vis, _p in seg.landmarks:
            if vis >= 0.5 and np.isfinite(x) and np.isfinite(y):
                cv2.circle(img, (int(round(x)), int(round(y))), r, (0, 0, 255), -1, cv2.LINE_AA)
    s = max_side / max(img.shape[:2])
    if s < 1.0:
        img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    return img


# --------------------------------------------------------------------------- the loop


@dataclass
class FrameResult:
    index: int  # take frame index
    masks: dict[str, np.ndarray]  # camera -> bool mask at the camera's calibrated size
    segmentations: dict[str, Segmentation]
    frames: dict[str, np.ndarray]  # camera -> the decoded BGR frame


def take_length(sources: Mapping[str, object], offsets: Mapping[str, int]) -> int | None:
    """Frames the take will have, by the sources' own counts (None when a video's is unknown)."""
    counts = []
    for cam, src in sources.items():
        n = src.count()
        if n is None:
            return None
        counts.append(max(0, n - offsets.get(cam, 0)))
    return min(counts) if counts else 0


def segment_sources(
    sources: Mapping[str, object],
    sizes: Mapping[str, tuple[int, int]],
    *,
    offsets: Mapping[str, int] | None = None,
    max_frames: int | None = None,
    make_segmenter: Callable[[], PoseSegmenter] = PoseSegmenter,
) -> Iterator[FrameResult]:
    """Take frames in order, while every camera has one: each camera's frame segmented by its
    own tracker and fitted to ``sizes[camera]`` = (width, height)."""
    offsets = dict(offsets or {})
    segmenters = {cam: make_segmenter() for cam in sources}
    i = 0
    while max_frames is None or i < max_frames:
        frames = {}
        for cam, src in sources.items():
            f = src.read(i + offsets.get(cam, 0))
            if f is None:
                return
            frames[cam] = f
        segs, masks = {}, {}
        for cam, f in frames.items():
            segs[cam] = r = segmenters[cam](f, bgr=True)
            masks[cam] = fit_to_camera(r.mask, *sizes[cam], camera=cam)
        yield FrameResult(i, masks, segs, frames)
        i += 1


def frame_keypoints(segmentations: Mapping[str, Segmentation]) -> dict[str, dict[str, list]]:
    """``params.keypoints`` of one take frame: each camera's BlazePose landmarks mapped to our
    joints (``hullskel.worker.rigid.fit.keypoints.from_blazepose``), for the body fit's
    keypoint term; cameras where nobody was found are left out."""
    from hullskel.worker.rigid.fit.keypoints import from_blazepose

    out = {}
    for cam, seg in segmentations.items():
        joints = from_blazepose(seg.landmarks)
        if joints:
            out[cam] = joints
    return out


def frame_folder_name(index: int, total: int | None) -> str:
    """``f000``, ``f001``, ... (more digits when the take has 1000 frames or more)."""
    digits = max(3, len(str(max(0, (total or 0) - 1))))
    return f"f{index:0{digits}d}"
