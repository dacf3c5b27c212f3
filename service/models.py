"""Pydantic models of API.md, shared by the server (responses, OpenAPI) and the SDK (parsing).

Input validation of rigs and params is the pipeline's own (``hullskel.worker.hull.camera.parse_rig``,
``hullskel.worker.params.parse_params``) so the server, the CLI and the workers agree on one rule
set; the models here describe shapes for the OpenAPI document and give the SDK types.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
JobStage = Literal["queued", "started", "carving", "field", "skeleton", "rigid", "fit", "done"]
JobKind = Literal["full", "carve", "skeleton"]
TERMINAL = ("succeeded", "failed", "cancelled")
Vec3 = list[float]


class _Open(BaseModel):
    """Tolerant of fields a newer server adds (extend, don't break)."""

    model_config = ConfigDict(extra="allow")


class ErrorItem(_Open):
    loc: list[str | int] = []
    msg: str


class Problem(_Open):
    """RFC 9457 problem details; every 4xx/5xx body."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str = ""
    errors: list[ErrorItem] | None = None
    instance: str | None = None


class Camera(_Open):
    name: str
    width: int
    height: int
    K: list[list[float]] | None = Field(None, description="3x3 intrinsics, pixels")
    dist: list[float] | None = Field(None, description="OpenCV k1 k2 p1 p2[ k3[ k4 k5 k6]]")
    R: list[list[float]] | None = Field(None, description="3x3 world->camera rotation")
    rvec: list[float] | None = Field(None, description="Rodrigues vector standing for R")
    t: list[float] | None = Field(None, description="translation, rig units")
    P: list[list[float]] | None = Field(None, description="3x4 projection standing for K, R, t")


class Rig(_Open):
    units: Literal["mm", "cm", "dm", "m"] = "mm"
    up: Vec3 = [0.0, 0.0, 1.0]
    cameras: list[Camera]


class RigOut(Rig):
    id: str
    created_at: str


class Subject(_Open):
    height: float | None = None
    segment_lengths: dict[str, float] | None = None


class SegmentationParams(_Open):
    """``params.segmentation``: how the person is segmented in a job's images."""

    threshold: float = Field(0.5, gt=0, lt=1, description="mask probability threshold")
    raw: bool = Field(False, description="no clean-up (largest blobs, holes): threshold only")
    keypoints: bool = Field(
        True,
        description="the segmentation's 2-D landmarks join the body fit as params.keypoints "
        "(unless the job gives its own)",
    )


class Params(_Open):
    kind: JobKind = "full"
    resolution: int = Field(128, description="voxels along the longest side of the subject's box")
    force_order: int = 3
    subject: Subject | None = None
    facing_hint: Vec3 | None = None
    fit: bool = Field(
        True, description="fit the body model to the silhouettes after the rigid stage"
    )
    segmentation: bool | SegmentationParams | None = Field(
        None,
        description="jobs with images instead of silhouettes (the video extra): segment the "
        "person in each image first; true (the defaults) or options. Implied by images",
    )
    fit_start: dict[str, Vec3] | None = Field(
        None,
        description="an extra start for the body fit: all 15 joints (rig units), e.g. the "
        "previous frame's pose; a take's frames get it from the take",
    )
    keypoints: dict[str, dict[str, list[float]]] | None = Field(
        None,
        description="2-D keypoints for the body fit: camera name -> joint name (joint_names) "
        "-> [x, y, confidence], x and y in the camera's full-resolution pixels (OpenCV's "
        "convention, pixel centres at integers), confidence 0..1 (0: ignored); a robust "
        "reprojection term weighted by confidence. A take sent from videos "
        "(`hullskel take --videos`) carries the segmentation's BlazePose landmarks",
    )


class JobSubmit(BaseModel):
    """``application/json`` body of ``POST /v1/jobs`` (multipart carries the same fields)."""

    rig_id: str | None = None
    rig: Rig | None = None
    silhouettes: dict[str, str] = Field(
        default_factory=dict, description="camera name -> base64 PNG (8-bit grey or 1-bit)"
    )
    images: dict[str, str] = Field(
        default_factory=dict,
        description="instead of silhouettes (the video extra): camera name -> base64 JPEG/PNG "
        "frame, the person segmented in the worker (params.segmentation)",
    )
    params: Params | None = None
    volume: str | None = Field(None, description="skeleton jobs: base64 .npz volume")
    volume_job_id: str | None = Field(None, description="skeleton jobs: a succeeded carve job")


class VolumeSummary(_Open):
    origin: Vec3
    voxel_size: float
    shape: list[int]
    occupied_voxels: int
    removed_voxels: int = 0


class Confidence(_Open):
    left_right: float = 0.0
    joints: dict[str, float] = {}


class SkeletonGraph(_Open):
    nodes: list[Vec3] = []
    edges: list[list[int]] = []


class FitSummary(_Open):
    """The body fit's outcome: the labelling hypothesis that won, its energy (mean robust
    cost per residual, px^2), the solver's iterations, the stage's ms and the segment
    lengths of the fitted joints (rig units; measured from the silhouettes unless
    ``params.subject.segment_lengths`` gave them), how many 2-D keypoints
    (``params.keypoints``) joined its energy, and the limbs re-seeded after the winner's fit
    (limb -> "hanging", "raised" or "flipped": an arm let hang or raised, a bent limb's elbow
    or knee turned the other way, kept where that explains the silhouettes better)."""

    hypothesis: str
    energy: float
    iterations: int
    ms: float
    lengths: dict[str, float] | None = None
    keypoints: int = 0
    reseeded: dict[str, str] = {}


class Result(_Open):
    joint_names: list[str] = []
    joints: dict[str, Vec3] = {}
    bones: list[list[str]] = []
    curve_skeleton: list[list[Vec3]] = []
    curve_skeleton_graph: SkeletonGraph | None = Field(
        None, description="the curve skeleton as a graph: nodes (world) and edges (node indices)"
    )
    segments: dict[str, list[Vec3]] = {}
    confidence: Confidence | None = None
    volume: VolumeSummary | None = None
    fit: FitSummary | None = Field(None, description="the body fit (absent with params.fit false)")
    timings_ms: dict[str, float] = {}
    warnings: list[str] = []


class JobLinks(_Open):
    self: str
    result: str
    volume: str | None = None


class Job(_Open):
    id: str
    status: JobStatus
    stage: JobStage
    progress: float
    kind: JobKind = "full"
    created_at: str
    started_at: str | None = None
    finished_at: str | None = None
    error: Problem | None = None
    result: Result | None = None
    worker: str | None = Field(None, description="the process that ran the job (host:pid)")
    attempts: int = 0
    cancel_requested: bool = False
    links: JobLinks

    @property
    def done(self) -> bool:
        return self.status in TERMINAL


class JobList(_Open):
    jobs: list[Job]
    next_page_token: str | None = None


class Health(_Open):
    status: str
    workers: int | None = None
    executor: str | None = None
    queue_depth: int | None = None


# --------------------------------------------------------------------------- takes (SDK types)


class TakeFrameState(_Open):
    slot: int
    index: int | None = None
    timestamp: float | None = None
    time: float | None = Field(None, description="seconds from the take's start")
    job_id: str
    status: JobStatus
    stage: str | None = None
    progress: float = 0.0
    segment_lengths_held: bool = False


class TakeSegmentLengths(_Open):
    status: Literal["given", "held", "estimating", "off"]
    hold_after: int = 0
    values: dict[str, float] | None = None
    from_frames: list[int] | None = None


class Take(_Open):
    """``GET /v1/takes/{id}``: the take, its frames' jobs, its segment-length policy."""

    id: str
    rig_id: str | None = None
    params: dict = {}
    fps: float
    filter: dict | None = None
    segment_lengths: TakeSegmentLengths
    created_at: str
    frame_count: int = 0
    counts: dict[str, int] = {}
    done: bool = True
    frames: list[TakeFrameState] = []
    links: dict[str, str] = {}


class TakeFrame(Job):
    """``POST /v1/takes/{id}/frames``: the frame's job, and where it sits in the take."""

    take_id: str
    slot: int
    index: int | None = None
    timestamp: float | None = None
    segment_lengths_held: bool = False


class TrackFrame(_Open):
    slot: int
    time: float
    job_id: str | None = None
    status: str
    swapped: dict[str, bool] = {}
    joints: dict[str, Vec3] | None = Field(None, description="None: no joints for this slot")


class Tracks(_Open):
    """``GET /v1/takes/{id}/tracks``: joints per slot, first to last."""

    take_id: str
    fps: float
    units: str = "mm"
    up: Vec3 = [0.0, 0.0, 1.0]
    joint_names: list[str] = []
    bones: list[list[str]] = []
    left_right: str = "consistent"
    filter: dict | None = None
    frames: list[TrackFrame] = []
