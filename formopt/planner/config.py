"""Planner configuration: one frozen, validated dataclass shared by all planner kinds."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from formopt.exceptions import ScenarioError

__all__ = ["KINDS", "SOLVERS", "PlannerConfig"]

KINDS = ("discrete", "continuous", "classic")
SOLVERS = ("ipopt", "sqpmethod")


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
    solver : {"ipopt", "sqpmethod"}
        NLP solver of the continuous planner (``sqpmethod`` uses OSQP for its QPs).
    max_iter : int, optional
        Iteration limit passed to the NLP solver; default 10 for ``sqpmethod`` (it
        converges in ~3 or not at all) and 30 for ``ipopt``.
    solver_options : mapping
        Extra options merged into the CasADi ``nlpsol`` options (after the defaults).
    heading_weight, clearance_weight, velocity_weight : float
        Weights ``α, β, γ`` of the classic Fox–Burgard–Thrun objective.
    clearance_cap_m : float
        Clearance above this counts as this (classic objective).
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
    solver_options: Mapping[str, Any] = field(default_factory=dict)
    heading_weight: float = 2.0
    clearance_weight: float = 0.2
    velocity_weight: float = 0.2
    clearance_cap_m: float = 1.0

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
            "clearance_cap_m",
        ):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        object.__setattr__(self, "angles", _count(self.angles, "angles", 3))
        object.__setattr__(self, "radii", _count(self.radii, "radii", 1))
        object.__setattr__(self, "arc_pieces", _count(self.arc_pieces, "arc_pieces", 1))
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

    @property
    def solver_max_iter(self) -> int:
        """The iteration limit in effect (``max_iter`` or the solver's default)."""
        if self.max_iter is not None:
            return self.max_iter
        return 30 if self.solver == "ipopt" else 10

    @property
    def candidates(self) -> int:
        """Number of sampled accelerations of the dynamic window (the origin included)."""
        return self.angles * self.radii + 1
