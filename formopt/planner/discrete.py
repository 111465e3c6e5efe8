"""Discrete convergent dynamic window: sampled accelerations, vectorised exact check."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from formopt.exceptions import InfeasibleError
from formopt.planner.config import PlannerConfig
from formopt.planner.problem import Evaluation, Problem, braking_command

__all__ = ["PlanStep", "DiscretePlanner", "leader_state", "sample_window"]


@dataclass(frozen=True, eq=False)
class PlanStep:
    """The command of one control period and the checked plan it belongs to.

    Attributes
    ----------
    accel : float (2,)
        Leader acceleration, m/s², constant over the whole control period.
    accel_duration_s : float
        Always the control period (plans brake to rest exactly at a period's end).
    plan_positions : float (K, 2)
        Samples of the whole checked continuous path (arc, then braking to rest).
    stop_position : float (2,)
        Where the plan comes to rest.
    value : float
        ``V`` at rest of the applied plan, ``(kp/2)·NF(stop)``.
    discrete_value : float
        Best value among the sampled admissible candidates.
    continuous_value : float
        Value of the NLP's solution (before the fallback decision); NaN if none.
    solve_s : float
        Wall time of this step, s.
    fallback : bool
        The continuous planner applied the discrete best (solver failure, check
        failure, or a worse value); always False for the other kinds.
    candidates, admissible : int
        Candidates considered and how many were found admissible (the discrete search
        checks paths in order of value and stops at the first admissible one, so this
        is at least 1, not the full count; ``evaluate(best_only=False)`` gives that).
    fallback_reason : str
        ``""``, ``"solver"`` (NLP failed), ``"check"`` (exact check rejected the NLP's
        solution) or ``"worse"`` (its value exceeded the discrete best).
    nlp_s : float
        Wall time of the NLP solve alone (continuous planner), s; NaN otherwise.
    """

    accel: np.ndarray
    accel_duration_s: float
    plan_positions: np.ndarray
    stop_position: np.ndarray
    value: float
    discrete_value: float
    continuous_value: float
    solve_s: float
    fallback: bool
    candidates: int
    admissible: int
    fallback_reason: str = ""
    nlp_s: float = float("nan")

    def accel_at(self, t_s: float) -> np.ndarray:
        """Acceleration ``t_s`` seconds into the control period."""
        return self.accel if t_s < self.accel_duration_s else np.zeros(2)


def leader_state(position: Any, velocity: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(position, velocity)`` as finite float (2,) arrays, or InfeasibleError."""
    try:
        r = np.asarray(position, dtype=float).reshape(2)
        v = np.asarray(velocity, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise InfeasibleError(
            f"planner: expected the leader state as two (x, y) pairs, got "
            f"{position!r}, {velocity!r}"
        ) from None
    if not (np.isfinite(r).all() and np.isfinite(v).all()):
        raise InfeasibleError(
            f"planner: expected a finite leader state, got {r.tolist()}, {v.tolist()}"
        )
    return r, v


def sample_window(config: PlannerConfig) -> np.ndarray:
    """Polar samples of the disc ``‖u‖ ≤ a_max``: the origin, then ``radii × angles``.

    Radii grow quadratically so the small ``V̇ ≤ 0`` disc near rest (radius about
    ``(kp/4)·‖∇NF‖``) holds many samples.
    """
    radii = config.accel_max * (np.arange(1, config.radii + 1) / config.radii) ** 2
    angles = 2 * np.pi * np.arange(config.angles) / config.angles
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    disc = (radii[:, None, None] * ring[None, :, :]).reshape(-1, 2)
    return np.concatenate([np.zeros((1, 2)), disc])


class DiscretePlanner:
    """Choose, among sampled admissible candidates, the one with least ``V`` at rest.

    Built once from its config and maps; :meth:`step` needs nothing else. The only
    state is the previous plan (:attr:`previous`).
    """

    kind = "discrete"

    def __init__(
        self,
        config: PlannerConfig,
        flo: Any,
        nf: Any,
        *,
        problem: Problem | None = None,
        previous: PlanStep | None = None,
    ) -> None:
        self.config = config
        self.problem = Problem(config, flo, nf) if problem is None else problem
        self.window = sample_window(config)
        self.window.setflags(write=False)
        self.previous = previous
        # State the previous (checked) plan predicts for now; while the leader is there,
        # braking from it is the previous plan's own checked braking.
        self._expected: tuple[np.ndarray, np.ndarray] | None = None

    def with_maps(self, flo: Any, nf: Any) -> DiscretePlanner:
        """The same planner on changed maps, keeping the previous plan.

        The previous plan's braking stays trusted only if no cell became blocked.
        """
        out = type(self)(self.config, flo, nf, previous=self.previous)
        old = ~self.problem.cells.valid
        new = ~out.problem.cells.valid
        if old.shape == new.shape and not (new & ~old).any():
            out._expected = self._expected
        return out

    def _trusted(self, position: np.ndarray, velocity: np.ndarray, m: int) -> np.ndarray | None:
        if self._expected is None:
            return None
        r, v = self._expected
        # Rounding of the state update (a few ulps of O(10) m) is far inside the 1e-9-cell
        # growth of the boxes that checked the previous plan.
        tol = 1e-12 * (1.0 + float(np.abs(r).max()))
        if np.abs(position - r).max() > tol or np.abs(velocity - v).max() > tol:
            return None
        out = np.zeros(m, dtype=bool)
        out[-1] = True
        return out

    def _remember(self, plan: PlanStep, position: np.ndarray, velocity: np.ndarray) -> None:
        self.previous = plan
        if plan.admissible < 1:
            self._expected = None
            return
        tau = self.config.control_period_s
        r = position + velocity * tau + 0.5 * plan.accel * tau**2
        v = velocity + plan.accel * tau
        self._expected = (r, v)

    # --- one step ----------------------------------------------------------------
    def candidates(self, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The window samples plus the braking continuation (last), and durations."""
        cfg = self.config
        brake, duration = braking_command(velocity, cfg.accel_max, cfg.control_period_s)
        accel = np.concatenate([self.window, brake[None, :]])
        durations = np.full(accel.shape[0], cfg.control_period_s)
        durations[-1] = duration
        return accel, durations

    def evaluate(
        self, position: np.ndarray, velocity: np.ndarray, *, best_only: bool = True
    ) -> Evaluation:
        """Evaluate the candidates of this step (``best_only``: pruned exact check)."""
        accel, durations = self.candidates(velocity)
        trusted = self._trusted(position, velocity, accel.shape[0])
        return self.problem.evaluate(position, velocity, accel, durations,
                                     best_only=best_only, trusted=trusted)

    def _choose(self, ev: Evaluation, position: np.ndarray) -> int:
        value = np.where(ev.admissible, ev.value, np.inf)
        return int(np.argmin(value))

    def step(self, position: Any, velocity: Any) -> PlanStep:
        """Plan from the leader state; return the command for the next period."""
        start = time.perf_counter()
        position, velocity = leader_state(position, velocity)
        ev = self.evaluate(position, velocity)
        best = self._best(ev, position)
        plan = self._plan(ev, best, time.perf_counter() - start)
        self._remember(plan, position, velocity)
        return plan

    def _best(self, ev: Evaluation, position: np.ndarray) -> int:
        if not ev.admissible.any():
            # Only reachable if the state left the previous plan (e.g. a disturbed
            # leader): braking is then still the least harmful command.
            return ev.accel.shape[0] - 1
        return self._choose(ev, position)

    def _plan(
        self,
        ev: Evaluation,
        i: int,
        solve_s: float,
        *,
        continuous_value: float = float("nan"),
        fallback: bool = False,
        discrete_value: float | None = None,
    ) -> PlanStep:
        best_value = np.where(ev.admissible, ev.value, np.inf).min()
        return PlanStep(
            accel=ev.accel[i].copy(),
            accel_duration_s=float(ev.duration_s[i]),
            plan_positions=ev.nodes[i].copy(),
            stop_position=ev.stop[i].copy(),
            value=float(ev.value[i]),
            discrete_value=float(best_value if discrete_value is None else discrete_value),
            continuous_value=continuous_value,
            solve_s=solve_s,
            fallback=fallback,
            candidates=int(ev.accel.shape[0]),
            admissible=int(ev.admissible.sum()),
        )
