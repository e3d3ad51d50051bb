"""The ATLAS message types, defined once. Arrays are ``NDArray`` (see ``atlas_flow.messages``).

Frames: ``world`` is the odometry frame (z up, metres). Poses are ``Pose`` (translation xyz and
quaternion xyzw). Camera frames follow the OpenCV convention (x right, y down, z forward).
"""
from __future__ import annotations

import msgspec

from atlas_flow.messages import Message, NDArray


class Pose(msgspec.Struct, kw_only=True):
    t: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    q: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])  # x, y, z, w


class Intrinsics(msgspec.Struct, kw_only=True):
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


# ---------------------------------------------------------------- sensors and the base

class RGBD(Message, kw_only=True):
    """One camera frame. ``pose`` is camera-to-world (T_wc) from odometry at capture time.
    ``labels``/``instances`` (int32, H×W) come only from the simulator (privileged)."""

    rgb: NDArray                  # H×W×3 uint8
    depth: NDArray                # H×W float32 metres, 0 = no depth
    intrinsics: Intrinsics
    pose: Pose
    labels: NDArray | None = None
    instances: NDArray | None = None
    classes: list[str] = []       # class id -> class name, for ``labels``


class Image(Message, kw_only=True):
    image: NDArray                # H×W×3 uint8


class Odometry(Message, kw_only=True):
    """Robot base pose in the world frame (as estimated: may drift) and its velocity."""

    pose: Pose
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    v: float = 0.0
    w: float = 0.0
    true_x: float | None = None   # simulator ground truth, for evaluation only
    true_y: float | None = None
    true_theta: float | None = None


class PoseCorrection(Message, kw_only=True):
    """A loop closure: left-multiply ``delta`` onto every pose estimated since ``since_stamp``."""

    since_stamp: int = 0
    delta: Pose = msgspec.field(default_factory=Pose)


class Twist(Message, kw_only=True):
    """A velocity command for a unicycle base: forward speed (m/s) and yaw rate (rad/s)."""

    v: float = 0.0
    w: float = 0.0


class EStop(Message, kw_only=True):
    engaged: bool = True
    reason: str = ""


class Collisions(Message, kw_only=True):
    count: int = 0                # total since start
    x: float = 0.0
    y: float = 0.0
    what: str = ""                # class of the last thing hit


# ---------------------------------------------------------------- language

class TaskPrompt(Message, kw_only=True):
    text: str = ""


class TaskEmbedding(Message, kw_only=True):
    """A task in the feature space of a backend, with everything needed to score compressed
    features against it: the PCA basis and the canonical negatives."""

    text: str = ""
    backend: str = ""
    embedding: NDArray            # D float32, unit norm
    negatives: NDArray            # K×D float32, unit norm
    pca_mean: NDArray             # D float32
    pca_components: NDArray       # d×D float32 (rows orthonormal)
    privileged: bool = False
    relevance_scale: float = 1.0  # how far this backend's features reach towards the task relative to
                                  # the sim-labels oracle's; the "calibrated" relevance divides by it
    vocabulary: NDArray | None = None   # V×D float32 unit: the encoder's vocabulary of things (one row per
                                        # class, the mean of its descriptions), for the judge's class check
    vocabulary_surface: list[bool] = []  # per vocabulary row: a surface (floor, wall, road, ...) rather than
                                         # a thing; [] unknown (the judge's flatness check then stays off)


class FeatureMap(Message, kw_only=True):
    """Dense compressed language features aligned with the RGB-D frame of the same stamp."""

    features: NDArray             # H'×W'×d float16
    backend: str = ""
    dim: int = 0                  # d (compressed)
    full_dim: int = 0             # D
    privileged: bool = False      # True for the sim-labels backend (uses ground-truth labels)


# ---------------------------------------------------------------- map

class LocalMap(Message, kw_only=True):
    """Gaussians of the submaps near the robot, in the world frame."""

    positions: NDArray            # N×3 float32
    sigma: NDArray                # N float32 (isotropic std, metres)
    opacity: NDArray              # N float32 in (0, 1)
    features: NDArray             # N×d float16
    colors: NDArray | None = None  # N×3 uint8
    submap_ids: list[int] = []
    robot: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])


class SubmapSummary(Message, kw_only=True):
    """Sent when a submap is offloaded: a sample of its Gaussians for clustering."""

    submap_id: int = 0
    anchor: Pose = msgspec.field(default_factory=Pose)
    positions: NDArray            # N×3 float32, world frame
    features: NDArray             # N×d float16
    sigma: NDArray | None = None
    opacity: NDArray | None = None
    num_gaussians: int = 0


COVERAGE_UNKNOWN, COVERAGE_FREE, COVERAGE_OCCUPIED = 0, 1, 2   # the values of Coverage.grid


class Coverage(Message, kw_only=True):
    """2-D explored grid from the mapper: 0 unknown, 1 free, 2 occupied."""

    origin: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0])   # world xy of cell (0, 0)
    resolution: float = 0.25
    grid: NDArray                      # H×W uint8, row = y, col = x


class MapStats(Message, kw_only=True):
    num_gaussians: int = 0
    submaps_total: int = 0
    submaps_local: int = 0
    submaps_host: int = 0
    submaps_disk: int = 0
    device_bytes: int = 0
    host_bytes: int = 0
    update_s: float = 0.0


# ---------------------------------------------------------------- hierarchy and planning

class RegionNode(msgspec.Struct, kw_only=True):
    id: int
    submap_id: int
    level: int                    # 0 root (the submap), 1 region, 2 object/leaf
    parent: int = -1
    children: list[int] = []
    position: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    extent: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    count: int = 0
    score: float = 0.0            # sum of the children's scores (leaf: relevance of its mean feature)
    mean_score: float = 0.0       # sample-count-weighted mean leaf relevance under the node
    max_score: float = 0.0        # best leaf relevance under the node
    feature: list[float] = []     # mean compressed feature


class SubmapNode(msgspec.Struct, kw_only=True):
    id: int
    anchor: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0, 0.0])
    score: float = 0.0
    mean_score: float = 0.0
    max_score: float = 0.0
    root: int = -1                # id of its level-0 RegionNode


class RegionGraph(Message, kw_only=True):
    submaps: list[SubmapNode] = []
    regions: list[RegionNode] = []
    adjacency: list[tuple[int, int]] = []   # submap id pairs
    task: str = ""


class LocalRelevance(Message, kw_only=True):
    """Relevance of the local map binned on a 2-D grid (same stamp as the LocalMap)."""

    origin: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0])
    resolution: float = 0.1
    score: NDArray                # H×W float32, NaN where empty
    task: str = ""


class Path(Message, kw_only=True):
    points: NDArray               # N×3 float32 world
    task: str = ""
    status: str = "ok"            # ok | explore | reached | none
    utility: float = 0.0
    kind: str = ""                # the global planner's plan kind (relevance | local | sighting | explore | scan | none)
    note: str = ""                # ... and why it chose it, for the reader of a recording


class LocalGoal(Message, kw_only=True):
    x: float = 0.0
    y: float = 0.0
    status: str = "ok"            # ok | explore | reached | none


class Trajectory(Message, kw_only=True):
    states: NDArray               # N×3 float32 (x, y, theta)
    times: NDArray                # N float32 seconds from header.stamp
    controls: NDArray             # N×2 float32 (v, w)
    status: str = "ok"            # ok | blocked | reached | idle


class Verdict(Message, kw_only=True):
    done: bool = False
    task: str = ""
    description: str = ""
    score: float = 0.0
    backend: str = ""
    evidence: NDArray | None = None   # H×W×3 uint8
    # where the frame's best match lies when it is hot but beyond the judge's range (world x, y, z
    # by the frame's odometry pose; None: nothing such): the planner takes the robot closer
    sighting: list[float] | None = None
    sighting_score: float = 0.0


class MissionSummary(Message, kw_only=True):
    task: str = ""
    success: bool = False
    reason: str = ""
    path_length_m: float = 0.0
    shortest_path_m: float = 0.0
    sp_pl: float = 0.0
    collisions: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    gaussians: int = 0
    submaps: int = 0
    peak_rss_mb: float = 0.0
