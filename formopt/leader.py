"""Certified regions around the reference of a leader that tracks it.

A disturbed leader tracks a reference (virtual leader) the planner steers
(:mod:`formopt.certify.tracking` for the tube; ``docs/theory/disturbed-leader.md``).
This module composes the formation's certificate around that reference from the
certifiers of :mod:`formopt.certify` (outside the package: its modules never import
the package itself).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from formopt.certify import certify
from formopt.certify.certificate import Certificate, pair_bounds
from formopt.certify.tracking import TrackingBounds
from formopt.formation import Formation, Robot

__all__ = ["reference_formation", "certify_tracked", "tracked_speed_bounds"]


def _reference_name(formation: Formation) -> str:
    k, names = 0, set(formation.names)
    while f"reference{k}" in names:
        k += 1
    return f"reference{k}"


def reference_formation(formation: Formation, tracking: TrackingBounds) -> Formation:
    """The formation with the reference as its root and the leader as a tracking edge.

    The leader's law ``u_1 = a − kp_1 e_1 − kd_1 ė_1 + w_1`` is that of a broadcast-mode
    follower of the reference (its place is the reference): so in ``broadcast`` mode
    this tree *is* the closed loop, and in ``follow`` mode it is the closed loop without the plan's
    acceleration entering the leader's children (:func:`certify_tracked`).
    """
    ref = _reference_name(formation)
    # The leader's place is the reference itself (offset 0). Offsets do not enter the
    # error dynamics (nor any radius), so the reference root is put at a distance
    # 1 m beyond the formation's reach: every robot keeps a place of its own, as a
    # formation requires; the certificate's offsets are the real formation's.
    reach = float(np.linalg.norm(formation.offsets_from_leader(), axis=1).max())
    robots = []
    for r in formation.robots:
        if r.is_leader:
            r = dataclasses.replace(r, parent=ref, offset=(1.0 + reach, 0.0), kp=tracking.kp,
                                    kd=tracking.kd, disturbance=tracking.disturbance)
        robots.append(r)
    return Formation(robots=(Robot(name=ref), *robots), mode="broadcast",
                     leader_accel_max=formation.leader_accel_max)


def certify_tracked(formation: Formation, method: str, tracking: TrackingBounds
                    ) -> Certificate:
    """Certified regions around the **reference** of a formation whose leader tracks it.

    Robot ``i`` stays within ``radius[i]`` of ``r_ref + D_i``; the leader's radius is its
    tube radius ρ₁. By linearity the deviation splits over the inputs: the robots'
    disturbances act through :func:`reference_formation` (the plan's acceleration
    cancels there), and in ``follow`` mode the plan's acceleration ``‖a‖ ≤ a_max`` also
    drives the leader's children exactly as in the formation without tracking and
    without disturbances. Each part is certified by ``method``; the radii (and the
    witnesses' deviations, reached together by aligning the two worst-case inputs) add.
    See ``docs/theory/disturbed-leader.md``.
    """
    ref = certify(reference_formation(formation, tracking), method)
    n, ld = formation.n, formation.leader_index
    radius = list(ref.radius[1:])
    lower = list(ref.lower_bound[1:])
    accel = list(ref.accel_bound[1:])
    data: dict = {"tracking": tracking.to_dict(), "reference_tree": ref.to_dict()["certificate"]}
    if formation.mode == "follow":
        quiet = tuple(dataclasses.replace(r, disturbance=0.0) for r in formation.robots)
        plan = certify(dataclasses.replace(formation, robots=quiet), method)
        a_max = formation.leader_accel_max
        for i in range(n):
            if i == ld:
                continue  # the leader's a_plan is already in its tracking edge's bound
            radius[i] += plan.radius[i]
            lo, pl = lower[i], plan.lower_bound[i]
            lower[i] = None if lo is None or pl is None else lo + pl
            # No feed-forward in follow mode: the reference tree's a_max term goes.
            accel[i] += plan.accel_bound[i] - a_max
        data["plan_channel"] = plan.to_dict()["certificate"]
    own = _pair_parts(formation, ref, plan if formation.mode == "follow" else None)
    return Certificate(
        method=ref.method, mode=formation.mode, names=formation.names,
        radius=tuple(radius), lower_bound=tuple(lower), accel_bound=tuple(accel),
        offset_from_leader=tuple(map(tuple, formation.offsets_from_leader().tolist())),
        body_radius=tuple(formation.body_radii().tolist()),
        pairs=pair_bounds(formation, radius, own),
        assumptions=(
            f"the leader tracks a reference integrated exactly with the planner's "
            f"acceleration, u_1 = a - kp_1 (r_1 - r_ref) - kd_1 (dr_1 - dr_ref) + w_1 "
            f"(kp_1 = {tracking.kp:g}, kd_1 = {tracking.kd:g}); radii are around r_ref + D_i",
            *ref.assumptions,
        ),
        data=data,
    )


def _pair_parts(formation: Formation, ref: Certificate, plan: Certificate | None) -> dict:
    """Each pair's deviation bound: the reference tree's plus (follow) the plan channel's.

    ``(r_a − r_b) − d_ab = ŷ_a − ŷ_b`` splits over the same inputs as the radii; each part
    is the method's own pair bound (for ``exact`` the ℓ1 norm of the difference
    response), so the sum bounds the pair, and is never above the sum of the radii.
    """
    index = {name: i for i, name in enumerate(formation.names)}
    parts: dict[tuple[int, int], list] = {}
    for cert in (ref, plan):
        if cert is None:
            continue
        for p in cert.pairs:
            if p.a not in index or p.b not in index:
                continue  # a pair with the virtual reference
            key = tuple(sorted((index[p.a], index[p.b])))
            r, lo = parts.get(key, [0.0, 0.0])
            parts[key] = [r + p.radius, None if lo is None or p.lower_bound is None
                          else lo + p.lower_bound]
    return {k: (r, lo) for k, (r, lo) in parts.items()}


def tracked_speed_bounds(formation: Formation, tracking: TrackingBounds,
                         speed_max: float) -> np.ndarray:
    """Each robot's speed bound with a tracking leader, (n,), m/s.

    ``‖ṙ_i‖ ≤ ‖ṙ_ref‖ + ‖d/dt ŷ_i‖`` with ``‖ṙ_ref‖ ≤ speed_max``; ``d/dt ŷ_i`` splits over
    the same inputs as the radii (:func:`certify_tracked`), each part bounded by
    :func:`formopt.certify.limits.deviation_speed_bounds`.
    """
    from formopt.certify.limits import deviation_speed_bounds

    out = speed_max + deviation_speed_bounds(reference_formation(formation, tracking))[1:]
    if formation.mode == "follow":
        quiet = tuple(dataclasses.replace(r, disturbance=0.0) for r in formation.robots)
        plan = deviation_speed_bounds(dataclasses.replace(formation, robots=quiet))
        plan[formation.leader_index] = 0.0  # a_plan is inside the tracking edge
        out = out + plan
    return out
