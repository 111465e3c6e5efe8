"""Formation builders shared by verification scripts, tests and benchmarks."""

from __future__ import annotations

import numpy as np

from formopt.formation import Formation, Robot

__all__ = ["chain", "random_tree", "single_edge"]


def single_edge(kp: float, kd: float, disturbance: float = 1.0, *, mode: str = "broadcast",
                leader_disturbance: float = 0.0, accel_max: float = 0.5) -> Formation:
    """A leader and one follower."""
    return Formation(
        robots=(Robot("lead", disturbance=leader_disturbance),
                Robot("f", parent="lead", offset=(-1.0, 0.0), kp=kp, kd=kd,
                      disturbance=disturbance)),
        mode=mode, leader_accel_max=accel_max,
    )


def chain(n: int, kp: float = 4.0, kd: float = 4.0, disturbance: float = 0.05, *,
          mode: str = "follow", accel_max: float = 0.3) -> Formation:
    """``n`` robots, each following the one ahead, 1 m behind."""
    robots = [Robot("r0", disturbance=0.0)]
    for i in range(1, n):
        robots.append(Robot(f"r{i}", parent=f"r{i - 1}", offset=(-1.0, 0.0), kp=kp, kd=kd,
                            disturbance=disturbance))
    return Formation(tuple(robots), mode=mode, leader_accel_max=accel_max)


def random_tree(n: int, seed: int, *, mode: str | None = None, max_children: int = 3,
                gain_range: tuple[float, float] = (0.5, 6.0)) -> Formation:
    """A random tree of ``n`` robots with random gains and disturbance bounds.

    Parents are drawn uniformly among robots with fewer than ``max_children`` children.
    """
    rng = np.random.default_rng(seed)
    mode = mode or ("follow" if rng.random() < 0.5 else "broadcast")
    robots = [Robot("r0", disturbance=float(rng.uniform(0.0, 0.1)))]
    nchild = [0]
    for i in range(1, n):
        candidates = [j for j in range(i) if nchild[j] < max_children]
        p = int(rng.choice(candidates))
        nchild[p] += 1
        nchild.append(0)
        kp = float(rng.uniform(*gain_range))
        kd = float(rng.uniform(0.3, 2.5) * np.sqrt(kp))
        robots.append(Robot(f"r{i}", parent=f"r{p}",
                            offset=(float(rng.uniform(-2, -0.5)), float(rng.uniform(-1, 1))),
                            kp=kp, kd=kd, disturbance=float(rng.uniform(0.0, 0.1))))
    return Formation(tuple(robots), mode=mode, leader_accel_max=float(rng.uniform(0.1, 1.0)))
