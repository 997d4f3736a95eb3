"""Type stubs of the Rust extension (python/src/lib.rs)."""

import os
from typing import Any, List, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = [
    "Engine",
    "GpuError",
    "InputError",
    "Metrics",
    "Motion",
    "Odometry",
    "PosefmError",
    "Stats",
    "VideoFrames",
    "__version__",
    "_frame_rgba",
    "ate",
    "evaluate",
    "rpe",
    "video_frames",
]

_Path = Union[str, "os.PathLike[str]"]
#: HxWx3 uint8 (RGB, or BGR with bgr=True), HxW uint8 grey, or an image file (PNG, JPEG).
_ImageLike = Union[npt.NDArray[np.uint8], _Path]
#: (fx, fy, cx, cy[, k1, k2, p1, p2[, k3]]) in pixels of the original images, a 3x3 camera
#: matrix, or a one-line calibration file (as `posefm run --calib`).
_IntrinsicsLike = Union[Sequence[float], npt.NDArray[Any], _Path]
#: (n, 4, 4) or (n, 3, 4) camera poses, or a TUM / KITTI trajectory file.
_TrajectoryLike = Union[npt.NDArray[Any], _Path, "Odometry"]

class PosefmError(Exception):
    """Every error posefm raises; the message is the one the posefm command line prints."""

class InputError(PosefmError):
    """Bad input: files, weights, images, intrinsics, array shapes or dtypes, settings."""

class GpuError(PosefmError):
    """No adapter, no device, or an error the GPU reported."""

@final
class Motion:
    """One pair's estimate. Arrays are in the network's NED body frame (x forward, y right,
    z down), as motions.csv and samples.csv of `posefm run`; `*_camera` in the camera frame."""

    @property
    def mean(self) -> npt.NDArray[np.float64]:
        """(6,): tx, ty, tz, rx, ry, rz (translation, rotation vector)."""
    @property
    def std(self) -> npt.NDArray[np.float64]:
        """(6,): standard deviation of the samples (ddof 0)."""
    @property
    def samples(self) -> npt.NDArray[np.float64]:
        """(m, 6): every sample (one for TartanVO)."""
    @property
    def covariance(self) -> npt.NDArray[np.float64]:
        """(6, 6): covariance of the samples (ddof 0); zero for TartanVO."""
    @property
    def mean_camera(self) -> npt.NDArray[np.float64]:
        """(6,): the mean in the camera frame (x right, y down, z forward)."""
    @property
    def covariance_camera(self) -> npt.NDArray[np.float64]:
        """(6, 6): the covariance in the camera frame, as covariances.csv."""

@final
class Engine:
    """PoseFM or TartanVO on the GPU: weights loaded, buffers and pipelines built once.

    weights: a .safetensors file (PoseFM, TartanVO or flow-only). samples: m, samples per pair.
    num_t: points of the ODE time grid (num_t - 1 midpoint steps). seed: of the initial
    samples (each pair draws a fresh set from the seeded stream, as `posefm run --seed`).
    adapter: the adapter whose name contains this (default POSEFM_ADAPTER, else the
    high-performance one). kernels: auto, cpu, gpu or portable. half_weights: f16 conv weights.
    """

    def __new__(
        cls,
        weights: _Path,
        samples: int = 10,
        num_t: int = 5,
        seed: int = 0,
        adapter: Optional[str] = None,
        kernels: str = "auto",
        half_weights: bool = False,
    ) -> "Engine": ...
    @property
    def adapter(self) -> str: ...
    @property
    def kernels(self) -> str: ...
    @property
    def model(self) -> str: ...
    @property
    def samples(self) -> int: ...
    @property
    def num_t(self) -> int: ...
    def flow(
        self, img1: _ImageLike, img2: _ImageLike, *, bgr: bool = False
    ) -> npt.NDArray[np.float32]:
        """(112, 160, 2) float32: (u, v) in pixels of the 448x640 network crop."""
    def estimate(
        self, img1: _ImageLike, img2: _ImageLike, K: _IntrinsicsLike, *, bgr: bool = False
    ) -> Motion:
        """The motion from img1 to img2 (same size)."""
    def odometry(
        self,
        K: _IntrinsicsLike,
        *,
        recover: bool = True,
        max_rebuilds: int = 3,
        fallback_adapter: Optional[str] = None,
    ) -> "Odometry":
        """A stream of frames; it holds the engine until it is closed. recover: on a lost GPU
        device, rebuild (same adapter, else fallback_adapter) and go on from the last finished
        pair, up to max_rebuilds times in a row; False raises GpuError."""

@final
class Odometry:
    """Streaming odometry from Engine.odometry; a context manager (closes on exit)."""

    def push(
        self, img: _ImageLike, *, bgr: bool = False, stamp: Optional[float] = None
    ) -> Optional[Motion]:
        """The motion from the previous frame; None for the first frame. stamp: the frame's
        time in seconds (give every frame one, or none)."""
    @property
    def poses(self) -> npt.NDArray[np.float64]:
        """(n, 4, 4): one camera-frame pose per frame pushed, the first the identity."""
    @property
    def stamps(self) -> npt.NDArray[np.float64]:
        """(n,): each frame's stamp, else its index (as trajectory.tum has them)."""
    @property
    def motions(self) -> List[Motion]: ...
    @property
    def frames(self) -> int: ...
    @property
    def recoveries(self) -> List[Tuple[int, str, str]]:
        """(frame, reason, adapter) of each recovery from a lost GPU device."""
    def _inject_device_loss(self, at: str, times: int) -> None:
        """Tests only: destroys the real device at the next `times` pushes reaching `at`
        ("submit" or "readback")."""
    def close(self) -> None:
        """Gives the engine back; poses and motions stay readable."""
    def __enter__(self) -> "Odometry": ...
    def __exit__(self, *args: object) -> None: ...

@final
class Stats:
    """Error statistics as evo reports them."""

    @property
    def rmse(self) -> float: ...
    @property
    def mean(self) -> float: ...
    @property
    def median(self) -> float: ...
    @property
    def max(self) -> float: ...
    @property
    def min(self) -> float: ...
    @property
    def std(self) -> float: ...
    @property
    def errors(self) -> npt.NDArray[np.float64]: ...

@final
class Metrics:
    """Everything `posefm eval` reports."""

    @property
    def ate(self) -> Stats: ...
    @property
    def rpe_trans(self) -> Stats: ...
    @property
    def rpe_rot_deg(self) -> Stats: ...
    @property
    def scale(self) -> float: ...
    @property
    def alignment(self) -> npt.NDArray[np.float64]: ...
    @property
    def poses(self) -> int:
        """Number of associated poses."""
    def json(self) -> str:
        """What `posefm eval --json` prints."""

def evaluate(
    ref: _TrajectoryLike,
    est: _TrajectoryLike,
    align: str = "sim3",
    max_diff: float = 0.01,
    format: Optional[str] = None,
    *,
    stamps: Optional[Sequence[float]] = None,
) -> Metrics: ...
def ate(
    ref: _TrajectoryLike,
    est: _TrajectoryLike,
    align: str = "sim3",
    max_diff: float = 0.01,
    format: Optional[str] = None,
    *,
    stamps: Optional[Sequence[float]] = None,
) -> Stats: ...
def rpe(
    ref: _TrajectoryLike,
    est: _TrajectoryLike,
    align: str = "sim3",
    max_diff: float = 0.01,
    format: Optional[str] = None,
    *,
    stamps: Optional[Sequence[float]] = None,
) -> Tuple[Stats, Stats]: ...
def _frame_rgba(img: _ImageLike, *, bgr: bool = False) -> Tuple[int, int, bytes]: ...

@final
class VideoFrames:
    """A video's frames in presentation order: (seconds from the first frame, HxWx3 uint8 RGB)."""

    def __iter__(self) -> "VideoFrames": ...
    def __next__(self) -> Tuple[float, npt.NDArray[np.uint8]]: ...
    def __len__(self) -> int: ...
    @property
    def timestamps(self) -> List[float]: ...
    @property
    def size(self) -> Tuple[int, int]: ...
    @property
    def rotation(self) -> int: ...

def video_frames(
    path: _Path, *, ffmpeg: Optional[_Path] = None, coded_orientation: bool = False
) -> VideoFrames: ...
