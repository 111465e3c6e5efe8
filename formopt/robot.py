"""Dynamic unicycle and the feedback linearisation of an off-axis point (paper Sec. II).

The dynamic unicycle (state ``x, y, θ, v, ω``; inputs force ``F`` and torque ``τ``)

.. math:: \\dot x = v\\cos θ,\\ \\dot y = v\\sin θ,\\ \\dot θ = ω,\\ \\dot v = F/m,\\ \\dot ω = τ/J

is driven through the point ``p = (x, y) + L (cos θ, sin θ)``, ``L = offset_m > 0`` ahead
of the wheel axis. Differentiating twice,

.. math:: \\ddot p = R(θ) \\begin{pmatrix} F/m - Lω^2 \\\\ vω + Lτ/J \\end{pmatrix},

so choosing ``F = m (a_1 + Lω²)`` and ``τ = J (a_2 − vω) / L`` with ``a = R(θ)ᵀ u``
gives exactly ``p̈ = u``: the double integrator the formation control is designed for.
The law is exact for any ``L > 0`` and singular at ``L = 0``.

**Safety margin.** The formation control (and its certificate) governs ``p``, while the
body is the disc of radius ``ρ`` around the wheel-axis centre ``(x, y)``, which lies at
distance ``L`` from ``p``. The body is therefore inside the disc of radius ``ρ + L``
around ``p``: the FLO is computed with body radius ``ρ + L``
(:func:`inflated_body_radii`), and the simulator checks the true body at ``(x, y)``.

Saturating ``F`` or ``τ`` at their limits breaks the exact linearisation; the simulator
counts every step where that happens (``actuator_violations``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formopt.exceptions import ScenarioError

__all__ = [
    "UnicycleParams",
    "linearizing_inputs",
    "unicycle_derivative",
    "point_state",
    "initial_unicycle_state",
    "inflated_body_radii",
]


def _positive(value: object, key: str, *, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"[robot] {key}: expected a number, got {value!r}")
    out = float(value)
    if math.isnan(out) or out <= 0 or (math.isinf(out) and not allow_inf):
        what = "a positive number" + (" (or inf)" if allow_inf else "")
        raise ScenarioError(f"[robot] {key}: expected {what}, got {value!r}")
    return out


@dataclass(frozen=True)
class UnicycleParams:
    """Parameters of the dynamic unicycle (the same for every robot of a formation).

    Parameters
    ----------
    offset_m : float
        ``L``: distance of the controlled point ahead of the wheel axis, m (> 0).
    mass : float
        ``m``, kg.
    inertia : float
        ``J`` about the vertical axis, kg·m².
    force_max : float
        Bound on ``|F|``, N (``inf``: unlimited).
    torque_max : float
        Bound on ``|τ|``, N·m (``inf``: unlimited).
    heading_rad : float
        Initial heading ``θ`` of every robot, rad.
    """

    offset_m: float
    mass: float = 1.0
    inertia: float = 0.05
    force_max: float = math.inf
    torque_max: float = math.inf
    heading_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_m", _positive(self.offset_m, "offset_m"))
        object.__setattr__(self, "mass", _positive(self.mass, "mass"))
        object.__setattr__(self, "inertia", _positive(self.inertia, "inertia"))
        for key in ("force_max", "torque_max"):
            object.__setattr__(self, key, _positive(getattr(self, key), key, allow_inf=True))
        h = self.heading_rad
        if isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h):
            raise ScenarioError(f"[robot] heading_rad: expected a finite number, got {h!r}")
        object.__setattr__(self, "heading_rad", float(h))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready parameters (``inf`` limits as ``None``)."""
        return {
            "model": "unicycle",
            "offset_m": self.offset_m,
            "mass": self.mass,
            "inertia": self.inertia,
            "force_max": None if math.isinf(self.force_max) else self.force_max,
            "torque_max": None if math.isinf(self.torque_max) else self.torque_max,
            "heading_rad": self.heading_rad,
        }


def point_state(state: np.ndarray, offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity of the off-axis points, each (n, 2), from states (n, 5)."""
    x, y, th, v, w = (state[:, k] for k in range(5))
    c, s = np.cos(th), np.sin(th)
    p = np.stack([x + offset_m * c, y + offset_m * s], axis=1)
    dp = np.stack([v * c - offset_m * w * s, v * s + offset_m * w * c], axis=1)
    return p, dp


def initial_unicycle_state(points: np.ndarray, params: UnicycleParams) -> np.ndarray:
    """States (n, 5) at rest whose off-axis points are ``points`` (n, 2)."""
    th = params.heading_rad
    n = points.shape[0]
    out = np.zeros((n, 5))
    out[:, 0] = points[:, 0] - params.offset_m * math.cos(th)
    out[:, 1] = points[:, 1] - params.offset_m * math.sin(th)
    out[:, 2] = th
    return out


def linearizing_inputs(
    state: np.ndarray, u: np.ndarray, params: UnicycleParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Force and torque giving ``p̈ = u`` exactly, then saturated at the limits.

    Parameters
    ----------
    state : (n, 5) array
        ``x, y, θ, v, ω`` per robot.
    u : (n, 2) array
        Desired acceleration of each off-axis point, m/s².
    params : UnicycleParams

    Returns
    -------
    force, torque : (n,) arrays
        The applied (saturated) inputs.
    saturated : (n,) bool array
        Where the exact input exceeded a limit.
    """
    th, v, w = state[:, 2], state[:, 3], state[:, 4]
    c, s = np.cos(th), np.sin(th)
    a1 = c * u[:, 0] + s * u[:, 1]
    a2 = -s * u[:, 0] + c * u[:, 1]
    L = params.offset_m
    force = params.mass * (a1 + L * w * w)
    torque = params.inertia * (a2 - v * w) / L
    saturated = (np.abs(force) > params.force_max) | (np.abs(torque) > params.torque_max)
    force = np.clip(force, -params.force_max, params.force_max)
    torque = np.clip(torque, -params.torque_max, params.torque_max)
    return force, torque, saturated


def unicycle_derivative(
    state: np.ndarray, force: np.ndarray, torque: np.ndarray, params: UnicycleParams
) -> np.ndarray:
    """Time derivative (n, 5) of the dynamic unicycle states."""
    th, v, w = state[:, 2], state[:, 3], state[:, 4]
    return np.stack(
        [v * np.cos(th), v * np.sin(th), w, force / params.mass, torque / params.inertia],
        axis=1,
    )


def inflated_body_radii(body_radius: np.ndarray, params: UnicycleParams | None) -> np.ndarray:
    """Body radii to certify and plan with: ``ρ + L`` for unicycles, ``ρ`` otherwise."""
    body = np.asarray(body_radius, dtype=float)
    return body if params is None else body + params.offset_m
