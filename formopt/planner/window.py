"""The sampled dynamic window every planner kind evaluates (composition, not a base class).

:class:`Window` holds the problem on the current maps, the acceleration samples, and
the one piece of memory the guarantees need: the state the previous (checked) plan
predicts for now, so that its braking continuation is trusted rather than re-boxed.
"""

from __future__ import annotations

import numpy as np

from formopt.planner.config import PlannerConfig
from formopt.planner.interface import FreeMap, NavField, PlanStep
from formopt.planner.problem import (
    BOX_EPS_CELLS,
    Evaluation,
    Problem,
    braking_command,
    braking_periods,
)

__all__ = ["Window", "least_value", "sample_window"]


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


def least_value(ev: Evaluation) -> int:
    """Index of the admissible candidate of least ``V`` at rest (braking if none is)."""
    if not ev.admissible.any():
        # Only reachable if the state left the previous plan (e.g. a disturbed
        # leader): braking is then still the least harmful command.
        return ev.accel.shape[0] - 1
    return int(np.argmin(np.where(ev.admissible, ev.value, np.inf)))


class Window:
    """Samples of the acceleration disc plus the braking continuation, on fixed maps.

    Parameters
    ----------
    config : PlannerConfig
    flo, nf : the maps (see :class:`~formopt.planner.problem.Problem`)
    problem : Problem, optional
        Reuse an already built problem on these maps.
    """

    def __init__(self, config: PlannerConfig, flo: FreeMap, nf: NavField, *,
                 problem: Problem | None = None) -> None:
        self.config = config
        self.problem = Problem(config, flo, nf) if problem is None else problem
        self.samples = sample_window(config)
        self.samples.setflags(write=False)
        # State the previous (checked) plan predicts for now; while the leader is there,
        # braking from it is the previous plan's own checked braking.
        self.expected: tuple[np.ndarray, np.ndarray] | None = None

    def rebased(self, flo: FreeMap, nf: NavField) -> Window:
        """The window on changed maps; the previous plan's braking stays trusted only if
        no cell became blocked."""
        out = Window(self.config, flo, nf)
        old = ~self.problem.cells.valid
        new = ~out.problem.cells.valid
        if old.shape == new.shape and not (new & ~old).any():
            out.expected = self.expected
        return out

    def trusted(self, position: np.ndarray, velocity: np.ndarray, m: int) -> np.ndarray | None:
        """Mask of the ``m`` candidates whose path the previous plan already checked.

        The braking continuation (last candidate) is trusted when the state is within a
        proven margin of the one the previous plan predicted: uniform braking over the
        same ``k`` periods is ``r(t) = r₀ + v₀·(t − t²/(2kΔt))``, linear in the state, so
        the new braking path lies within ``δ = ‖δr‖ + ‖δv‖·kΔt/2`` of the checked one at
        every ``t``. The checked path's boxes were grown by ``BOX_EPS_CELLS`` cells on
        every side, so ``δ`` below half of that keeps the new path inside them (and in
        the same cells, which is what its ``V̇`` bound used). A unicycle's tracked point
        deviates by ~1e-11 m per period (integration of its feedback linearisation):
        well inside; an exact double integrator by rounding only.
        """
        if self.expected is None:
            return None
        r, v = self.expected
        cfg = self.config
        tau, a = cfg.control_period_s, cfg.accel_max
        k_old = braking_periods(np.array(float(np.hypot(*v))), a, tau)
        k_new = braking_periods(np.array(float(np.hypot(*velocity))), a, tau)
        if k_old != k_new:
            return None
        delta = (float(np.hypot(*(position - r)))
                 + float(np.hypot(*(velocity - v))) * float(k_old) * tau / 2)
        if delta > 0.5 * BOX_EPS_CELLS * self.problem.resolution_m:
            return None
        out = np.zeros(m, dtype=bool)
        out[-1] = True
        return out

    def remember(self, plan: PlanStep, position: np.ndarray, velocity: np.ndarray) -> None:
        """Record the state ``plan`` leads to after one period (for :meth:`trusted`)."""
        if plan.admissible < 1:
            self.expected = None
            return
        tau = self.config.control_period_s
        r = position + velocity * tau + 0.5 * plan.accel * tau**2
        v = velocity + plan.accel * tau
        self.expected = (r, v)

    def candidates(self, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The window samples plus the braking continuation (last), and durations."""
        cfg = self.config
        brake, duration = braking_command(velocity, cfg.accel_max, cfg.control_period_s)
        accel = np.concatenate([self.samples, brake[None, :]])
        durations = np.full(accel.shape[0], cfg.control_period_s)
        durations[-1] = duration
        return accel, durations

    def evaluate(self, position: np.ndarray, velocity: np.ndarray, *,
                 best_only: bool = True) -> Evaluation:
        """Evaluate the candidates of this step (``best_only``: pruned exact check)."""
        accel, durations = self.candidates(velocity)
        trusted = self.trusted(position, velocity, accel.shape[0])
        return self.problem.evaluate(position, velocity, accel, durations,
                                     best_only=best_only, trusted=trusted)

    @staticmethod
    def plan_step(
        ev: Evaluation,
        i: int,
        solve_s: float,
        *,
        continuous_value: float = float("nan"),
        fallback: bool = False,
        discrete_value: float | None = None,
    ) -> PlanStep:
        """The :class:`PlanStep` applying candidate ``i`` of ``ev``."""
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
