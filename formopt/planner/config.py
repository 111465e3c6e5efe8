"""Planner configuration: one frozen, validated dataclass shared by all planner kinds."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from formopt.exceptions import ScenarioError

__all__ = ["FALLBACK_WARN_FRACTION", "KINDS", "SOLVERS", "PlannerConfig", "fallback_warning"]

KINDS = ("discrete", "continuous", "classic")
SOLVERS = ("sqpmethod", "ipopt")
_MAX_HORIZON = 100  # control periods; N = 10 builds in ~0.1 s
# run and compare warn when more than this fraction of control steps fell back.
FALLBACK_WARN_FRACTION = 0.10


def fallback_warning(planner: str, fallbacks: int, steps: int) -> str | None:
    """The warning ``run``/``compare`` print when a run fell back too often, else None."""
    if steps <= 0 or fallbacks <= FALLBACK_WARN_FRACTION * steps:
        return None
    return (f"{planner} planner: {fallbacks} of {steps} control steps "
            f"({100 * fallbacks / steps:.0f} %) did not apply its NLP's solution "
            f"(more than {100 * FALLBACK_WARN_FRACTION:.0f} %)")


def _positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"planner: {name} must be a number, got {value!r}")
    try:
        out = float(value)
    except OverflowError:  # an integer with hundreds of digits
        out = math.inf
    if not (math.isfinite(out) and out > 0):
        raise ScenarioError(f"planner: {name} must be a finite number > 0, got {value!r}")
    return out


def _count(value: Any, name: str, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ScenarioError(f"planner: {name} must be an integer >= {least}, got {value!r}")
    return int(value)


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Settings of the convergent dynamic window planner (DESIGN.md ``[planner]``).

    Parameters
    ----------
    kind : {"discrete", "continuous", "classic"}
        Which solver chooses the command.
    control_period_s : float
        ``Δt``: each candidate applies its acceleration this long, then brakes.
    speed_max : float
        ``v_max``, m/s.
    kp : float
        Weight of the navigation function in ``V = ½‖ṙ‖² + (kp/2)·NF(r)``.
    accel_max : float
        ``a_max``, the formation's ``leader_accel_max``, m/s².
    angles, radii : int
        Polar sampling of the acceleration disc (``angles·radii + 1`` samples; radii
        are spaced quadratically so the small ``V̇ ≤ 0`` disc near rest is dense).
    arc_pieces : int
        Chords bounding the accelerating parabola in the exact path check.
    solver : {"sqpmethod", "ipopt"}
        CasADi ``nlpsol`` plugin of the continuous planner (``sqpmethod`` solves its QPs
        with DAQP; ``solver_options = {qpsol = "osqp"}`` selects OSQP instead).
    max_iter : int, optional
        Iteration limit passed to the NLP solver; default 4 for ``sqpmethod`` (warm
        started from the shifted plan it needs few; any iterate that passes the exact
        check may be applied) and 30 for the others.
    horizon : int
        ``N``: control periods of the continuous planner's receding horizon (>= 1).
    running_weight : float
        Weight of the running cost ``Σ_j [(kp/2)·NF(r_j) + w_kin·½‖v_j‖²]/N``
        (progress along the NF; docs/theory/receding-horizon.md).
    kinetic_weight : float
        ``w_kin``: small, so that the plan comes to rest where the NF is flat.
    smooth_weight : float
        Weight of ``Σ_j ‖u_j − u_{j−1}‖²`` (smoothness; ``u_{−1}`` the previous command).
    solver_options : mapping
        Extra options merged into the CasADi ``nlpsol`` options (after the defaults).
    heading_weight, clearance_weight, velocity_weight : float
        Gains of the classic DWA's cost (PythonRobotics' ``to_goal_cost_gain``,
        ``obstacle_cost_gain``, ``speed_cost_gain``): heading error (rad), 1/clearance
        (1/m) and ``v_max − speed`` (m/s); defaults 0.15, 1, 1.
    predict_time_s : float
        How far the classic DWA predicts each candidate at constant velocity, s.
    """

    kind: str = "discrete"
    control_period_s: float = 0.1
    speed_max: float = 1.0
    kp: float = 1.0
    accel_max: float = 1.0
    angles: int = 48
    radii: int = 24
    arc_pieces: int = 4
    solver: str = "sqpmethod"
    max_iter: int | None = None
    horizon: int = 10
    running_weight: float = 1.0
    kinetic_weight: float = 0.1
    smooth_weight: float = 0.01
    solver_options: Mapping[str, Any] = field(default_factory=dict)
    heading_weight: float = 0.15
    clearance_weight: float = 1.0
    velocity_weight: float = 1.0
    predict_time_s: float = 3.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ScenarioError(
                f"planner: kind must be one of {', '.join(KINDS)}, got {self.kind!r}"
            )
        if self.solver not in SOLVERS:
            raise ScenarioError(
                f"planner: solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}"
            )
        for name in (
            "control_period_s",
            "speed_max",
            "kp",
            "accel_max",
            "heading_weight",
            "clearance_weight",
            "velocity_weight",
            "predict_time_s",
        ):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        object.__setattr__(self, "angles", _count(self.angles, "angles", 3))
        object.__setattr__(self, "radii", _count(self.radii, "radii", 1))
        object.__setattr__(self, "arc_pieces", _count(self.arc_pieces, "arc_pieces", 1))
        object.__setattr__(self, "horizon", _count(self.horizon, "horizon", 1))
        if self.horizon > _MAX_HORIZON:  # the NLP's graph grows with it, built at once
            raise ScenarioError(f"planner: expected horizon <= {_MAX_HORIZON}, got "
                                f"{self.horizon}")
        for name in ("running_weight", "kinetic_weight", "smooth_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not (
                    math.isfinite(value) and value >= 0):
                raise ScenarioError(f"planner: {name} must be a finite number >= 0, got "
                                    f"{value!r}")
            object.__setattr__(self, name, float(value))
        from formopt import limits  # sizes refused before any allocation (docs/limits.md)

        if self.candidates > limits.MAX_CANDIDATES or self.arc_pieces > limits.MAX_ARC_PIECES:
            raise ScenarioError(
                f"planner: expected angles x radii + 1 <= {limits.MAX_CANDIDATES} and "
                f"arc_pieces <= {limits.MAX_ARC_PIECES} (docs/limits.md), got "
                f"{self.angles} x {self.radii} + 1 = {self.candidates} and {self.arc_pieces}"
            )
        if self.max_iter is not None:
            object.__setattr__(self, "max_iter", _count(self.max_iter, "max_iter", 1))
        if not isinstance(self.solver_options, Mapping):
            raise ScenarioError(
                f"planner: solver_options must be a table, got {self.solver_options!r}"
            )
        object.__setattr__(self, "solver_options", MappingProxyType(dict(self.solver_options)))

    @classmethod
    def from_settings(cls, settings: Any, accel_max: float, *,
                      kind: str | None = None) -> PlannerConfig:
        """The config of a scenario's ``[planner]`` table (``formopt.scenario.PlannerSettings``).

        ``accel_max`` is the formation's ``leader_accel_max``; ``kind`` overrides the
        table's kind (``--planner``).
        """
        return cls(kind=settings.kind if kind is None else kind,
                   control_period_s=settings.control_period_s, speed_max=settings.speed_max,
                   kp=settings.kp, accel_max=accel_max, **dict(settings.options))

    @property
    def solver_max_iter(self) -> int:
        """The iteration limit in effect (``max_iter`` or the solver's default)."""
        if self.max_iter is not None:
            return self.max_iter
        return 4 if self.solver == "sqpmethod" else 30

    @property
    def candidates(self) -> int:
        """Number of sampled accelerations of the dynamic window (the origin included)."""
        return self.angles * self.radii + 1
