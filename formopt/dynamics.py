"""Closed-loop formation dynamics: PD formation control, disturbances, integrators.

Every robot's controlled point obeys ``r̈_i = u_i`` with (Example 2.3, Remark 2.6)

- leader: ``u_1 = a_1 + w_1`` (``a_1`` from the planner),
- follower ``i`` of parent ``p``: ``u_i = −kp_i (r_i − r_p − d_i) − kd_i (ṙ_i − ṙ_p) + w_i``,
  plus ``a_1`` in ``broadcast`` mode.

The law is affine in the state ``z = (r, ṙ)`` and the held inputs ``q = (a_1, w, 1)``;
:class:`LinearFormation` integrates it exactly over a step with ``a_1, w`` held
constant (zero-order hold), via the matrix exponential of the augmented system.
:class:`UnicycleFormation` integrates the dynamic unicycles with RK4, evaluating the
same control law and the exact feedback linearisation at every RK4 stage.

:class:`Plant` is the one interface the simulator drives: the formation's state, its
controlled points, its bodies, and a step with the leader's command and the
disturbance held. :func:`make_plant` builds the double-integrator
(:class:`DoubleIntegratorPlant`) or unicycle (:class:`UnicyclePlant`) formation.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from scipy.linalg import expm

from formopt.formation import Formation
from formopt.robot import (
    UnicycleParams,
    initial_unicycle_state,
    linearizing_inputs,
    point_state,
    unicycle_derivative,
)

__all__ = [
    "FormationLaw",
    "LinearFormation",
    "UnicycleFormation",
    "Disturbance",
    "Plant",
    "DoubleIntegratorPlant",
    "UnicyclePlant",
    "make_plant",
]


class FormationLaw:
    """The affine control law ``u(r, ṙ, a_1, w)`` of a formation, vectorised."""

    def __init__(self, formation: Formation) -> None:
        self.n = formation.n
        self.leader = formation.leader_index
        par = np.array(formation.parent_indices)
        self.followers = np.nonzero(par >= 0)[0]
        self.parents = par[self.followers]
        robots = formation.robots
        self.kp = np.array([robots[i].kp for i in self.followers])[:, None]
        self.kd = np.array([robots[i].kd for i in self.followers])[:, None]
        self.d = np.array([robots[i].offset for i in self.followers]).reshape(-1, 2)
        self.broadcast = formation.mode == "broadcast"
        self.bounds = np.array([r.disturbance for r in robots])

    def accel(self, P: np.ndarray, V: np.ndarray, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Accelerations (..., n, 2) of the controlled points."""
        u = np.array(w, dtype=float, copy=True)
        f, p = self.followers, self.parents
        u[..., f, :] += (-self.kp * (P[..., f, :] - P[..., p, :] - self.d)
                         - self.kd * (V[..., f, :] - V[..., p, :]))
        if self.broadcast:
            u[..., f, :] += a[..., None, :]
        u[..., self.leader, :] += a
        return u

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Au, Bu)`` with ``u.ravel() = Au z + Bu q``, ``z = (P, V)``, ``q = (a, w, 1)``."""
        n = self.n
        nz, nq = 4 * n, 2 + 2 * n + 1

        def u_of(z: np.ndarray, q: np.ndarray) -> np.ndarray:
            P, V = z[: 2 * n].reshape(n, 2), z[2 * n :].reshape(n, 2)
            a, w = q[:2], q[2 : 2 + 2 * n].reshape(n, 2)
            u = self.accel(P, V, a, w)
            if q[-1] == 0.0:  # the constant d-terms belong to the "1" input only
                u[self.followers] -= self.kp * self.d
            return u.ravel()

        z0, q0 = np.zeros(nz), np.zeros(nq)
        Au = np.stack([u_of(np.eye(nz)[j], q0) for j in range(nz)], axis=1)
        Bu = np.stack([u_of(z0, np.eye(nq)[j]) for j in range(nq)], axis=1)
        return Au, Bu


class LinearFormation:
    """Exact zero-order-hold discretisation of the double-integrator formation."""

    def __init__(self, law: FormationLaw, dt_s: float) -> None:
        n = law.n
        Au, Bu = law.matrices()
        nz, nq = 4 * n, Bu.shape[1]
        M = np.zeros((nz + nq, nz + nq))
        M[: 2 * n, 2 * n : nz] = np.eye(2 * n)
        M[2 * n : nz, :nz] = Au
        M[2 * n : nz, nz:] = Bu
        E = expm(M * dt_s)
        self.Phi, self.Gamma = E[:nz, :nz], E[:nz, nz:]
        self.Au, self.Bu, self.n = Au, Bu, n

    @staticmethod
    def inputs(a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The held-input vector ``q = (a, w, 1)``."""
        return np.concatenate([a, w.ravel(), [1.0]])

    def step(self, z: np.ndarray, q: np.ndarray) -> np.ndarray:
        """State after one step with inputs ``q`` held."""
        return self.Phi @ z + self.Gamma @ q


class UnicycleFormation:
    """Dynamic unicycles driven through their off-axis points; RK4 with a held ``a_1, w``."""

    def __init__(self, law: FormationLaw, params: UnicycleParams, dt_s: float) -> None:
        self.law, self.params, self.dt = law, params, dt_s

    def initial(self, points: np.ndarray) -> np.ndarray:
        """Unicycle states (n, 5) at rest with their points at ``points``."""
        return initial_unicycle_state(points, self.params)

    def _f(self, S: np.ndarray, a: np.ndarray, w: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        P, V = point_state(S, self.params.offset_m)
        u = self.law.accel(P, V, a, w)
        F, tau, sat = linearizing_inputs(S, u, self.params)
        return unicycle_derivative(S, F, tau, self.params), sat, F, tau

    def step(self, S: np.ndarray, a: np.ndarray, w: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """RK4 step; returns the new state, saturation flags and the first-stage F, τ."""
        h = self.dt
        k1, s1, F, tau = self._f(S, a, w)
        k2, s2, _, _ = self._f(S + 0.5 * h * k1, a, w)
        k3, s3, _, _ = self._f(S + 0.5 * h * k2, a, w)
        k4, s4, _, _ = self._f(S + h * k3, a, w)
        return S + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4), s1 | s2 | s3 | s4, F, tau


class Disturbance:
    """The disturbance model: ``none``, ``random`` (bounded, seeded) or ``worst``.

    ``random``: ``w_i`` uniform in the disc ``‖w_i‖ ≤ K_i``, redrawn every ``hold`` steps.
    ``worst``: bang-bang at the bound, ``w_i = K_i ẏ_i/‖ẏ_i‖`` — along the velocity of
    the robot's deviation ``y_i`` from its perfect-formation place, the direction that
    injects energy fastest into its error dynamics (a relay that drives the error to a
    resonant limit cycle, the shape of the worst-case input of a damped oscillator).
    From rest it pushes radially outward from the leader (``D_i/‖D_i‖``). The leader's
    own ``w_1`` pushes along its velocity (lengthening its braking).
    """

    def __init__(self, model: str, law: FormationLaw, offsets: np.ndarray, seed: int,
                 hold: int) -> None:
        self.model, self.law, self.hold = model, law, max(1, hold)
        self.K = law.bounds
        self.rng = np.random.default_rng(seed)
        norm = np.linalg.norm(offsets, axis=1, keepdims=True)
        out = np.where(norm > 0, offsets / np.where(norm > 0, norm, 1.0), 0.0)
        out[norm[:, 0] == 0] = (1.0, 0.0)
        self.outward = out
        self.offsets = offsets
        self._w = np.zeros((law.n, 2))

    def __call__(self, k: int, P: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Disturbance (n, 2) for step ``k`` at points ``P`` with velocities ``V``."""
        n = self.law.n
        if self.model == "none" or not np.any(self.K > 0):
            return np.zeros((n, 2))
        if self.model == "random":
            if k % self.hold == 0:
                r = self.K * np.sqrt(self.rng.random(n))
                phi = self.rng.random(n) * 2 * math.pi
                self._w = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
            return self._w
        ld = self.law.leader
        dy = V - V[ld]
        speed = np.linalg.norm(dy, axis=1, keepdims=True)
        # Below this relative speed (m/s) the direction of ẏ is rounding noise.
        tiny = 1e-12
        direction = np.where(speed > tiny, dy / np.maximum(speed, tiny), self.outward)
        vl = np.linalg.norm(V[ld])
        direction[ld] = V[ld] / vl if vl > tiny else 0.0
        return self.K[:, None] * direction


class Plant(Protocol):
    """A formation in closed loop with its PD law, advanced one simulation step at a time.

    ``points()`` are the controlled points the law and the certificate govern;
    ``bodies()`` the centres of the discs that must avoid obstacles (the same points
    for double integrators, the wheel-axis centres for unicycles).
    """

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the controlled points, each (n, 2)."""
        ...  # pragma: no cover - protocol

    def bodies(self) -> np.ndarray:
        """Body centres (n, 2)."""
        ...  # pragma: no cover - protocol

    def headings(self) -> np.ndarray | None:
        """Headings (n,), rad, or ``None`` for point robots."""
        ...  # pragma: no cover - protocol

    def step(self, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Advance one step with ``a_1`` and ``w`` held; return actuator saturation (n,)."""
        ...  # pragma: no cover - protocol


class DoubleIntegratorPlant:
    """Point robots ``r̈_i = u_i``, integrated exactly (:class:`LinearFormation`)."""

    def __init__(self, law: FormationLaw, dt_s: float, points: np.ndarray) -> None:
        self._lin = LinearFormation(law, dt_s)
        self._n = law.n
        self._z = np.concatenate([np.asarray(points, dtype=float).ravel(),
                                  np.zeros(2 * law.n)])
        self._none = np.zeros(law.n, dtype=bool)

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (views of the state), each (n, 2)."""
        n = self._n
        return self._z[: 2 * n].reshape(n, 2), self._z[2 * n :].reshape(n, 2)

    def bodies(self) -> np.ndarray:
        """The points themselves (n, 2)."""
        return self.points()[0]

    def headings(self) -> None:
        """Point robots have no heading."""
        return None

    def step(self, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Exact zero-order-hold step; point robots never saturate."""
        self._z = self._lin.step(self._z, self._lin.inputs(a, w))
        return self._none


class UnicyclePlant:
    """Dynamic unicycles driven through their off-axis points (:class:`UnicycleFormation`)."""

    def __init__(self, law: FormationLaw, params: UnicycleParams, dt_s: float,
                 points: np.ndarray) -> None:
        self._rk = UnicycleFormation(law, params, dt_s)
        self._offset = params.offset_m
        self._S = self._rk.initial(np.asarray(points, dtype=float))

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the off-axis points, each (n, 2)."""
        return point_state(self._S, self._offset)

    def bodies(self) -> np.ndarray:
        """Wheel-axis centres (n, 2)."""
        return self._S[:, :2]

    def headings(self) -> np.ndarray:
        """Headings (n,), rad."""
        return self._S[:, 2]

    def step(self, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """RK4 step; where force or torque saturated (the linearisation then breaks)."""
        self._S, saturated, _, _ = self._rk.step(self._S, a, w)
        return saturated


def make_plant(law: FormationLaw, robot: UnicycleParams | None, dt_s: float,
               points: np.ndarray) -> DoubleIntegratorPlant | UnicyclePlant:
    """The formation at rest with its controlled points at ``points`` (n, 2)."""
    if robot is None:
        return DoubleIntegratorPlant(law, dt_s, points)
    return UnicyclePlant(law, robot, dt_s, points)
