"""Actuator limits certified at load time: the inputs the controllers can ask for.

Double integrators: the certificate's ``accel_bound[i]`` bounds robot ``i``'s commanded
acceleration ``‖u_i‖`` for every admissible disturbance (:data:`.ACCEL_DEFINITION`), so
``accel_bound[i] ≤ accel_max[i]`` (the formation file's optional per-robot key) proves the
command is never clipped.

Unicycles (:mod:`formopt.robot`): the linearisation asks for
``F = m (a₁ + Lω²)`` and ``τ = J (a₂ − vω) / L`` with ``‖a‖ = ‖u‖ ≤ A`` (the accel
bound). The controlled point moves at ``ṗ = R(θ)(v, Lω)``, so ``v² + L²ω² = ‖ṗ‖² ≤ S²``
gives ``Lω² ≤ S²/L`` and ``|vω| ≤ S²/(2L)``, hence

    |F| ≤ m (A + S²/L),    |τ| ≤ J (A + S²/(2L)) / L.

``S``, a bound on the point's speed: the leader's (the planner's ``speed_max``; the
leader undisturbed or its speed bound given) plus a certified bound on ``‖ẏ_i‖``, the
speed of the deviation from perfect formation: ``Σ_j K_j ‖ẏ_ij‖₁`` (exact, dense, up to
:data:`.PAIR_L1_MAX_ROBOTS` robots) or else ``Σ_{k∈path} γ_k U_k`` (the ``paper``
invariant set bounds ``‖(e_k, ė_k)‖`` on each edge).
"""

from __future__ import annotations

import numpy as np

from formopt.certify.certificate import Certificate
from formopt.certify.dynamics import error_model
from formopt.certify.pairs import PAIR_L1_MAX_ROBOTS, output_l1
from formopt.certify.paper import edge_gain, edge_inputs
from formopt.exceptions import InfeasibleError
from formopt.formation import Formation

__all__ = ["require_accel_limits", "deviation_speed_bounds", "unicycle_input_bounds",
           "require_unicycle_limits"]


def require_accel_limits(cert: Certificate, formation: Formation) -> None:
    """Refuse a formation whose certified acceleration may exceed a robot's ``accel_max``.

    Raises
    ------
    InfeasibleError
        Naming the first robot with ``accel_bound > accel_max``, with both numbers.
    """
    for i, r in enumerate(formation.robots):
        if r.accel_max is not None and cert.accel_bound[i] > r.accel_max:
            raise InfeasibleError(
                f"robot {r.name!r}: the controllers may command {cert.accel_bound[i]:.4g} "
                f"m/s^2 (certified accel_bound, {cert.method}), above its accel_max "
                f"{r.accel_max:.4g} m/s^2; lower the gains or the disturbance bounds, or "
                "raise accel_max")


def deviation_speed_bounds(formation: Formation) -> np.ndarray:
    """Certified bound on ``‖ẏ_i‖`` per robot (0 for the leader), m/s (see module doc)."""
    model = error_model(formation)
    n, f = formation.n, model.followers
    out = np.zeros(n)
    if not f:
        return out
    pos = {i: q for q, i in enumerate(f)}
    if n <= PAIR_L1_MAX_ROBOTS:
        C = np.zeros((len(f), 2 * len(f)))
        active = np.zeros((len(f), n), dtype=bool)
        lead = formation.leader_index
        for q, i in enumerate(f):
            path = formation.path_to_leader(i)
            C[q, [2 * pos[k] + 1 for k in path]] = 1.0  # ẏ_i = Σ_path ė_k
            active[q, [j for j in (*path, lead) if model.bounds[j] > 0]] = True
        res = output_l1(model, C, active)
        if res is not None:
            out[list(f)] = res["upper"] @ model.bounds
            return out
    gains = {i: edge_gain(r.kp, r.kd) for i, r in enumerate(formation.robots)
             if r.parent is not None}
    U, _ = edge_inputs(formation, gains.__getitem__)
    for i in f:
        out[i] = sum(gains[k].gain * U[k] for k in formation.path_to_leader(i))
    return out


def unicycle_input_bounds(accel_bound, speed_bound, *, offset_m: float, mass: float,
                          inertia: float) -> tuple[np.ndarray, np.ndarray]:
    """Largest ``|F|`` and ``|τ|`` the linearisation can ask for (see module doc)."""
    A = np.asarray(accel_bound, dtype=float)
    S = np.asarray(speed_bound, dtype=float)
    L = float(offset_m)
    force = mass * (A + S * S / L)
    torque = inertia * (A + S * S / (2 * L)) / L
    return force, torque


def require_unicycle_limits(cert: Certificate, formation: Formation, params,
                            leader_speed_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Refuse unicycles whose force or torque limit the linearisation may exceed.

    Parameters
    ----------
    cert : Certificate
        Of the planning formation (the controlled points).
    formation : Formation
        The same planning formation.
    params : formopt.robot.UnicycleParams
    leader_speed_max : float
        Bound on the leader's speed, m/s (the planner's ``speed_max``).

    Returns
    -------
    force, torque : ndarray (n,)
        The certified bounds, when within the limits.

    Raises
    ------
    InfeasibleError
        Naming the robot and the numbers (needed bound, limit, accel and speed bounds).
    """
    speed = leader_speed_max + deviation_speed_bounds(formation)
    force, torque = unicycle_input_bounds(cert.accel_bound, speed, offset_m=params.offset_m,
                                          mass=params.mass, inertia=params.inertia)
    for i, name in enumerate(formation.names):
        for what, need, limit, unit in (("force", force[i], params.force_max, "N"),
                                        ("torque", torque[i], params.torque_max, "N m")):
            if need > limit:
                raise InfeasibleError(
                    f"robot {name!r}: the feedback linearisation may ask for {what} "
                    f"{need:.4g} {unit}, above {what}_max {limit:.4g} {unit} (accel bound "
                    f"{cert.accel_bound[i]:.4g} m/s^2, speed bound {speed[i]:.4g} m/s, "
                    f"offset {params.offset_m:g} m)")
    if not (np.isfinite(force).all() and np.isfinite(torque).all()):
        raise InfeasibleError("unicycle: the force/torque bounds are not finite")
    return force, torque
