"""Documented size limits (docs/limits.md), and a reader that only reads regular files.

Small inputs can ask for huge work: a cell size of 10 µm, a million sampled angles, a
step of 0.1 µs, ten thousand robots. formopt refuses such inputs before allocating
anything, with the limit in the message, instead of exhausting memory or hanging. The
limits are far above every example and test map (the largest, nav2's depot, has 1.1 M
cells; the longest example run 12,000 steps).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = [
    "MAX_CELLS",
    "MAX_KERNEL_CELLS",
    "MIN_RESOLUTION_M",
    "MAX_RESOLUTION_M",
    "MAX_COORDINATE_M",
    "MAX_LENGTH_M",
    "MAX_ACCEL",
    "MIN_GAIN",
    "MAX_GAIN",
    "MIN_DAMPING_RATIO",
    "MAX_DAMPING_RATIO",
    "MAX_DURATION_S",
    "MAX_STEPS",
    "MAX_ROBOT_STEPS",
    "MAX_ROBOTS",
    "MAX_CANDIDATES",
    "MAX_ARC_PIECES",
    "MAX_SENSOR_SAMPLES",
    "MAX_PATH_SAMPLES",
    "MAX_TEXT_BYTES",
    "MAX_MAP_BYTES",
    "NAME_PATTERN",
    "read_regular",
    "check_regular",
]

# Grid cells of a map (16 M = 4000 x 4000: ~1 GB for the FLO, NF and plots together).
MAX_CELLS = 16_000_000
# Cells of one robot's disc in the FLO (its region plus body, in cells of the map).
MAX_KERNEL_CELLS = 4_000_000
# Cell size, m: 0.1 mm to 10 km.
MIN_RESOLUTION_M = 1e-4
MAX_RESOLUTION_M = 1e4
# |x|, |y| of a map origin, start, goal, m.
MAX_COORDINATE_M = 1e7
# Offsets, body radii, sensor range, tolerances, m.
MAX_LENGTH_M = 1e5
# Acceleration bounds (leader_accel_max, disturbance), m/s².
MAX_ACCEL = 1e4
# PD gains kp, kd (1/s², 1/s) and the planner's kp; the damping ratio kd / (2 sqrt(kp))
# of every edge. The exact certificate's cost grows with the spread of the edge's time
# scales: measured with the paper triangle, ratio 100 takes 30-47 s, kp = 1e-3 with
# kd = 1e3 over 100 s; inside these limits a few seconds.
MIN_GAIN = 1e-3
MAX_GAIN = 1e3
MIN_DAMPING_RATIO = 0.01
MAX_DAMPING_RATIO = 20.0
# Simulated time, s, and simulation steps (duration_s / dt_s).
MAX_DURATION_S = 1e6
MAX_STEPS = 2_000_000
# Steps x robots: the trajectory arrays hold ~20 floats per robot and step (~3 GB).
MAX_ROBOT_STEPS = 20_000_000
# Robots in a formation file (loading; 10,000 took > 8 GB on the way to certify).
# Certification itself stops at formopt.certify.MAX_ROBOTS (500, measured there).
MAX_ROBOTS = 2_000
# Sampled accelerations (angles x radii + 1) and braking arc pieces of the planner.
MAX_CANDIDATES = 100_000
MAX_ARC_PIECES = 1_000
# Range-sensor samples per scan (rays x samples per ray ~ 6 pi (range / cell)^2), and
# braking-path samples per control step (candidates x pieces ~ v (v + a T) / (2 a) / h).
MAX_SENSOR_SAMPLES = 20_000_000
MAX_PATH_SAMPLES = 20_000_000
# Bytes of a TOML / YAML file, and of a map file (image, npz, Moving AI).
MAX_TEXT_BYTES = 1 << 20
MAX_MAP_BYTES = 512 << 20
# Robot names: an identifier, so messages and figures show exactly what was written.
NAME_PATTERN = r"[A-Za-z_][A-Za-z0-9_.-]{0,63}"


def check_regular(path: Path, max_bytes: int, what: str) -> int:
    """The size of ``path`` if it is a regular file of at most ``max_bytes``.

    Raises :class:`OSError` (missing, unreadable) or :class:`ValueError` with a message
    naming ``what`` (a FIFO, a device such as /dev/zero, a directory, too large).
    Symbolic links are followed: a link to a regular file is fine.
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else
                "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise ValueError(f"expected a regular {what}, got {kind}")
    if st.st_size > max_bytes:
        raise ValueError(f"expected a {what} of at most {max_bytes} bytes, got {st.st_size}")
    return st.st_size


def read_regular(path: Path, max_bytes: int, what: str) -> bytes:
    """Read a regular file of at most ``max_bytes`` (see :func:`check_regular`).

    Never blocks on a FIFO (checked before opening, opened non-blocking) and never reads
    past the limit, even if the file grows meanwhile.
    """
    check_regular(path, max_bytes, what)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # swapped after the check
            raise ValueError(f"expected a regular {what}, got not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise ValueError(f"expected a {what} of at most {max_bytes} bytes, got more")
    return data
