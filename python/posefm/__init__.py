"""posefm: PoseFM and TartanVO visual odometry on the GPU (wgpu + WGSL), NumPy in and out.

The Rust library does all the work; this package only names it:

- :class:`Engine` -- weights loaded once; ``flow``, ``estimate`` and ``odometry``;
- :class:`Odometry` -- a stream of frames: ``push``, ``poses``, ``motions``;
- :class:`Motion` -- one pair's samples, mean, std and covariance;
- :func:`video_frames` -- a video's frames and their times, decoded by FFmpeg;
- :mod:`posefm.eval` -- ATE and RPE as ``posefm eval`` computes them;
- :mod:`posefm.ray` -- many sequences on a Ray cluster (the ``ray`` extra; not imported here);
- :class:`PosefmError`, with :class:`InputError` (bad input) and :class:`GpuError`.
"""

from ._posefm import (
    Engine,
    GpuError,
    InputError,
    Motion,
    Odometry,
    PosefmError,
    VideoFrames,
    __version__,
    video_frames,
)
from . import eval

__all__ = [
    "Engine",
    "GpuError",
    "InputError",
    "Motion",
    "Odometry",
    "PosefmError",
    "VideoFrames",
    "eval",
    "video_frames",
    "__version__",
]
