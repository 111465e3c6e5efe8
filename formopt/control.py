"""The controllers as simulated: a leader tracking its reference, and sampled-data PD.

Two extensions of :mod:`formopt.dynamics`, each used only when a scenario asks for it
(otherwise the simulator runs exactly as before, bit for bit):

- **A disturbed leader** (``K_1 > 0`` under ``random``/``worst``) tracks a reference
  ``(r_ref, ṙ_ref)``, the virtual leader the planner steers, integrated exactly with the
  planner's acceleration: ``u_1 = a − kp_1 (r_1 − r_ref) − kd_1 (ṙ_1 − ṙ_ref) + w_1``
  (``docs/theory/disturbed-leader.md``).
- **Sampled-data control** (``[controller] period_s``): every robot's feedback (the
  followers' PD, the leader's tracking PD, the feed-forward) is computed at the
  controller instants from the sampled state and held until the next one; the
  disturbance keeps acting in continuous time (``docs/theory/sampled-data.md``).

Double integrators are integrated exactly (matrix exponential, or the exact
constant-acceleration step when the input is held); unicycles with RK4 evaluating the
feedback linearisation at every stage, as in :class:`formopt.dynamics.UnicycleFormation`.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from formopt.dynamics import FormationLaw
from formopt.robot import UnicycleParams, linearizing_inputs, point_state, unicycle_derivative

__all__ = ["Reference", "ControlLoop", "ControlledPlant"]


class Reference:
    """The virtual leader: a double integrator driven exactly by the planner's ``a``."""

    def __init__(self, r: np.ndarray) -> None:
        self.r = np.array(r, dtype=float).reshape(2)
        self.v = np.zeros(2)

    def advance(self, a: np.ndarray, h: float) -> None:
        """Move ``h`` seconds with ``a`` held (exact)."""
        self.r = self.r + self.v * h + 0.5 * h * h * a
        self.v = self.v + h * a

    def at(self, a: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity ``tau`` seconds ahead with ``a`` held (not stored)."""
        return self.r + self.v * tau + 0.5 * tau * tau * a, self.v + tau * a


class ControlLoop:
    """One simulation step of the formation with leader tracking and/or sampled control.

    Parameters
    ----------
    law : FormationLaw
    dt_s : float
        Simulation step.
    start : ndarray (2,)
        The reference's initial position (the leader's start).
    tracking : (kp, kd) or None
        The leader's tracking gains; ``None``: the leader is driven open loop as before
        (``u_1 = a + w_1``) and the reference is the leader itself.
    period_steps : int or None
        Controller period in simulation steps; ``None``: continuous-time feedback.
    unicycle : UnicycleParams or None
    """

    def __init__(self, law: FormationLaw, dt_s: float, start: np.ndarray,
                 tracking: tuple[float, float] | None, period_steps: int | None,
                 unicycle: UnicycleParams | None = None) -> None:
        self.law, self.dt, self.uni = law, dt_s, unicycle
        self.tracking, self.period = tracking, period_steps
        self.ref = Reference(start)
        self._held: np.ndarray | None = None  # sampled-data: the held feedback (n, 2)
        self._Phi = self._Gamma = None
        if unicycle is None and period_steps is None and tracking is not None:
            self._build_tracked_expm()

    # --- the controller ------------------------------------------------------------
    def _track(self, P: np.ndarray, V: np.ndarray, r: np.ndarray, v: np.ndarray
               ) -> np.ndarray:
        """The leader's tracking feedback ``−kp (r_1 − r_ref) − kd (ṙ_1 − ṙ_ref)``."""
        kp, kd = self.tracking  # type: ignore[misc]
        ld = self.law.leader
        return -kp * (P[ld] - r) - kd * (V[ld] - v)

    def feedback(self, P: np.ndarray, V: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The controller's output (n, 2) at state ``(P, V)``, disturbance excluded."""
        u = self.law.accel(P, V, a, np.zeros((self.law.n, 2)))
        if self.tracking is not None:
            u[self.law.leader] += self._track(P, V, self.ref.r, self.ref.v)
        return u

    def accel(self, k: int, P: np.ndarray, V: np.ndarray, a: np.ndarray, w: np.ndarray
              ) -> np.ndarray:
        """The acceleration (n, 2) the points get at step ``k`` (held feedback + ``w``).

        Call once per step, before :meth:`step`: it samples the controller at its
        instants.
        """
        if self.period is not None:
            if self._held is None or k % self.period == 0:
                self._held = self.feedback(P, V, a)
            return self._held + w
        return self.feedback(P, V, a) + w

    def error_velocity(self, V: np.ndarray) -> np.ndarray:
        """``ṙ_1 − ṙ_ref``, the tracking error's velocity (for the worst-case model)."""
        return V[self.law.leader] - self.ref.v

    def tube_error(self, P: np.ndarray) -> float:
        """``‖r_1 − r_ref‖``."""
        return float(np.linalg.norm(P[self.law.leader] - self.ref.r))

    # --- double integrators ----------------------------------------------------------
    def _build_tracked_expm(self) -> None:
        """Exact ZOH of the formation plus the reference, with continuous tracking PD."""
        law, n = self.law, self.law.n
        kp, kd = self.tracking  # type: ignore[misc]
        Au, Bu = law.matrices()
        nz, nq = 4 * n + 4, Bu.shape[1]
        M = np.zeros((nz + nq, nz + nq))
        P, V, R, W = slice(0, 2 * n), slice(2 * n, 4 * n), 4 * n, 4 * n + 2
        M[P, V] = np.eye(2 * n)
        M[V, : 4 * n] = Au
        M[V, nz:] = Bu
        lv = 2 * n + 2 * law.leader  # the leader's velocity rows
        for ax in range(2):
            row = lv + ax
            M[row, 2 * law.leader + ax] -= kp
            M[row, R + ax] += kp
            M[row, lv + ax] -= kd
            M[row, W + ax] += kd
            M[R + ax, W + ax] = 1.0
            M[W + ax, nz + ax] = 1.0  # q starts with a
        E = expm(M * self.dt)
        self._Phi, self._Gamma = E[:nz, :nz], E[:nz, nz:]

    def step_linear(self, z: np.ndarray, k: int, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Double-integrator state ``z = (P, V)`` after step ``k``; advances the reference."""
        n = self.law.n
        P, V = z[: 2 * n].reshape(n, 2), z[2 * n :].reshape(n, 2)
        if self._Phi is not None:
            Z = np.concatenate([z, self.ref.r, self.ref.v])
            q = np.concatenate([a, w.ravel(), [1.0]])
            Z = self._Phi @ Z + self._Gamma @ q
            self.ref.r, self.ref.v = Z[4 * n : 4 * n + 2].copy(), Z[4 * n + 2 :].copy()
            return Z[: 4 * n]
        u = self.accel(k, P, V, a, w)  # held over the step: exact constant-acceleration step
        h = self.dt
        self.ref.advance(a, h)
        return np.concatenate([(P + h * V + 0.5 * h * h * u).ravel(), (V + h * u).ravel()])

    # --- unicycles -------------------------------------------------------------------
    def step_unicycle(self, S: np.ndarray, k: int, a: np.ndarray, w: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """RK4 step of the unicycles; returns the new state and saturation flags."""
        params, h = self.uni, self.dt
        assert params is not None
        held = None
        if self.period is not None:
            P, V = point_state(S, params.offset_m)
            held = self.accel(k, P, V, a, w)

        def f(X: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
            if held is not None:
                u = held
            else:
                P, V = point_state(X, params.offset_m)
                u = self.law.accel(P, V, a, w)
                if self.tracking is not None:
                    u[self.law.leader] += self._track(P, V, *self.ref.at(a, tau))
            F, tau_, sat = linearizing_inputs(X, u, params)
            return unicycle_derivative(X, F, tau_, params), sat

        k1, s1 = f(S, 0.0)
        k2, s2 = f(S + 0.5 * h * k1, 0.5 * h)
        k3, s3 = f(S + 0.5 * h * k2, 0.5 * h)
        k4, s4 = f(S + h * k3, h)
        self.ref.advance(a, h)
        return S + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4), s1 | s2 | s3 | s4


class ControlledPlant:
    """A :class:`formopt.dynamics.Plant` whose controller is a :class:`ControlLoop`.

    Besides the plant interface: :meth:`accel` (the acceleration the points get this
    step), :meth:`reference` (the planner's reference, ``None`` without tracking) and
    :meth:`error_velocity`. Call :meth:`accel` before :meth:`step` at every step.
    """

    def __init__(self, law: FormationLaw, robot: UnicycleParams | None, dt_s: float,
                 points: np.ndarray, tracking: tuple[float, float] | None,
                 period_steps: int | None) -> None:
        P0 = np.asarray(points, dtype=float)
        self.loop = ControlLoop(law, dt_s, P0[law.leader], tracking, period_steps, robot)
        self._n, self._robot, self.k = law.n, robot, 0
        self._none = np.zeros(law.n, dtype=bool)
        if robot is None:
            self._z = np.concatenate([P0.ravel(), np.zeros(2 * law.n)])
        else:
            from formopt.robot import initial_unicycle_state

            self._S = initial_unicycle_state(P0, robot)

    @property
    def tracked(self) -> bool:
        """Whether the leader tracks a reference."""
        return self.loop.tracking is not None

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of the controlled points, each (n, 2)."""
        if self._robot is None:
            n = self._n
            return self._z[: 2 * n].reshape(n, 2), self._z[2 * n :].reshape(n, 2)
        return point_state(self._S, self._robot.offset_m)

    def bodies(self) -> np.ndarray:
        """Body centres (n, 2)."""
        return self.points()[0] if self._robot is None else self._S[:, :2]

    def headings(self) -> np.ndarray | None:
        """Headings (n,) of unicycles, ``None`` for point robots."""
        return None if self._robot is None else self._S[:, 2]

    def accel(self, P: np.ndarray, V: np.ndarray, a: np.ndarray, w: np.ndarray
              ) -> np.ndarray:
        """The acceleration (n, 2) the points get at the current step."""
        return self.loop.accel(self.k, P, V, a, w)

    def reference(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The reference's position and velocity, or ``None`` without tracking."""
        return (self.loop.ref.r, self.loop.ref.v) if self.tracked else None

    def error_velocity(self, V: np.ndarray) -> np.ndarray | None:
        """``ṙ_1 − ṙ_ref`` with tracking, else ``None``."""
        return self.loop.error_velocity(V) if self.tracked else None

    def step(self, a: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Advance one step; return actuator saturation (n,)."""
        if self._robot is None:
            self._z = self.loop.step_linear(self._z, self.k, a, w)
            sat = self._none
        else:
            self._S, sat = self.loop.step_unicycle(self._S, self.k, a, w)
        self.k += 1
        return sat
