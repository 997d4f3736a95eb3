"""Trajectory metrics exactly as ``posefm eval`` (and evo) computes them.

``ref`` and ``est`` are (n, 4, 4) or (n, 3, 4) arrays of camera poses, one per frame (as
``Odometry.poses``), trajectory files (TUM, associated by timestamp; KITTI, one pose per
frame), or an ``Odometry`` stream itself. An array has no timestamps: against a TUM reference
give ``stamps=`` (the est poses' times in seconds, e.g. ``stream.stamps``). A stream brings
the stamps its frames were pushed with, else, against a TUM reference, the frames' indices
(as ``posefm run`` writes trajectory.tum). ``align`` is ``"sim3"`` (Umeyama with scale,
``evo_ape -a -s``), ``"se3"`` or ``"none"``.
"""

from ._posefm import Metrics, Stats, ate, evaluate, rpe

__all__ = ["Metrics", "Stats", "ate", "evaluate", "rpe"]
