"""``[formation_motion]``: how the perfect formation may turn and scale, validated.

Heading ``θ`` (rad internally; degrees in files) and scale ``s`` are planned by the
leader with ``|θ̇| <= heading_rate_max``, ``|θ̈| <= heading_accel_max`` and, when
scaling is enabled, ``s_min <= s <= s_max``, ``|ṡ| <= scale_rate_max``,
``|s̈| <= scale_accel_max``. Every violation raises :class:`ScenarioError` (exit 2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from formopt.exceptions import ScenarioError

__all__ = ["FormationMotion", "motion_from_mapping", "KEYS", "DEFAULT_HEADING_BINS"]

DEFAULT_HEADING_BINS = 36
KEYS = ("rotate", "heading_rate_max", "heading_accel_max", "scale", "scale_rate_max",
        "scale_accel_max", "heading_bins", "scale_levels", "start_heading", "goal_heading",
        "start_scale")


@dataclass(frozen=True)
class FormationMotion:
    """Limits on the formation's heading and scale (rates in rad/s, rad/s², 1/s, 1/s²).

    Parameters
    ----------
    rotate : bool
        Whether the heading may change (``False``: it stays ``start_heading``).
    heading_rate_max, heading_accel_max : float
        Bounds on ``|θ̇|`` and ``|θ̈|``; both 0 when ``rotate`` is false.
    scale : (float, float)
        ``(s_min, s_max)``; ``(1, 1)`` when scaling is disabled.
    scale_rate_max, scale_accel_max : float
        Bounds on ``|ṡ|`` and ``|s̈|``; 0 when scaling is disabled.
    heading_bins : int
        Number of heading bins of the lifted FLO over a full turn.
    scale_levels : int
        Number of scale bins over ``[s_min, s_max]`` (1 when scaling is disabled).
    start_heading, goal_heading : float or None
        Radians; ``goal_heading`` ``None``: free.
    start_scale : float
    """

    rotate: bool = False
    heading_rate_max: float = 0.0
    heading_accel_max: float = 0.0
    scale: tuple[float, float] = (1.0, 1.0)
    scale_rate_max: float = 0.0
    scale_accel_max: float = 0.0
    heading_bins: int = DEFAULT_HEADING_BINS
    scale_levels: int = 1
    start_heading: float = 0.0
    goal_heading: float | None = None
    start_scale: float = 1.0

    def __post_init__(self) -> None:
        where = "[formation_motion]"
        for name in ("heading_rate_max", "heading_accel_max", "scale_rate_max",
                     "scale_accel_max", "start_heading", "start_scale"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ScenarioError(f"{where}: {name} must be a finite number, got {v!r}")
            if name.endswith("_max") and v < 0:
                raise ScenarioError(f"{where}: {name} must be >= 0, got {v!r}")
        s_min, s_max = (float(x) for x in self.scale)
        if not (0 < s_min <= s_max and math.isfinite(s_max)):
            raise ScenarioError(f"{where}: scale must be [s_min, s_max] with 0 < s_min <= "
                                f"s_max, got {list(self.scale)}")
        object.__setattr__(self, "scale", (s_min, s_max))
        if self.rotate and (self.heading_rate_max <= 0 or self.heading_accel_max <= 0):
            raise ScenarioError(f"{where}: rotate = true needs heading_rate_max > 0 and "
                                f"heading_accel_max > 0, got {self.heading_rate_max} and "
                                f"{self.heading_accel_max}")
        if not self.rotate and (self.heading_rate_max or self.heading_accel_max):
            raise ScenarioError(f"{where}: heading_rate_max/heading_accel_max given but "
                                "rotate = false")
        if self.scaling and (self.scale_rate_max <= 0 or self.scale_accel_max <= 0):
            raise ScenarioError(f"{where}: scale = [{s_min}, {s_max}] needs scale_rate_max "
                                "> 0 and scale_accel_max > 0")
        if not self.scaling and (self.scale_rate_max or self.scale_accel_max):
            raise ScenarioError(f"{where}: scale_rate_max/scale_accel_max given without a "
                                "scale range s_min < s_max")
        if not s_min <= self.start_scale <= s_max:
            raise ScenarioError(f"{where}: start_scale {self.start_scale} is outside scale "
                                f"[{s_min}, {s_max}]")
        for name, lo in (("heading_bins", 1), ("scale_levels", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= 720:
                raise ScenarioError(f"{where}: {name} must be an integer in 1..720, got {v!r}")
        if self.scaling is False and self.scale_levels != 1:
            raise ScenarioError(f"{where}: scale_levels needs a scale range s_min < s_max")
        if self.goal_heading is not None and not math.isfinite(self.goal_heading):
            raise ScenarioError(f"{where}: goal_heading must be finite, got "
                                f"{self.goal_heading!r}")

    @property
    def scaling(self) -> bool:
        """Whether the scale may change (``s_min < s_max``)."""
        return self.scale[0] < self.scale[1]

    @property
    def moving(self) -> bool:
        """Whether the offsets can change at all."""
        return self.rotate or self.scaling

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (angles in degrees, as in files)."""
        return {"rotate": self.rotate,
                "heading_rate_max": math.degrees(self.heading_rate_max),
                "heading_accel_max": math.degrees(self.heading_accel_max),
                "scale": list(self.scale), "scale_rate_max": self.scale_rate_max,
                "scale_accel_max": self.scale_accel_max, "heading_bins": self.heading_bins,
                "scale_levels": self.scale_levels,
                "start_heading": math.degrees(self.start_heading),
                "goal_heading": (None if self.goal_heading is None
                                 else math.degrees(self.goal_heading)),
                "start_scale": self.start_scale}


def motion_from_mapping(data: Mapping[str, Any], where: str = "[formation_motion]"
                        ) -> FormationMotion:
    """Validate a ``[formation_motion]`` table (angles in degrees, rates in deg/s, deg/s²).

    Raises
    ------
    ScenarioError
        Unknown key, wrong type, or inconsistent limits.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{where}: expected a table, got {type(data).__name__}")
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {', '.join(unknown)}; expected "
                            f"{', '.join(KEYS)}")

    def num(key: str, default: float) -> float:
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ScenarioError(f"{where}: {key} must be a finite number, got {v!r}")
        return float(v)

    rotate = data.get("rotate", False)
    if not isinstance(rotate, bool):
        raise ScenarioError(f"{where}: rotate must be true or false, got {rotate!r}")
    scale = data.get("scale", [1.0, 1.0])
    if (not isinstance(scale, list | tuple) or len(scale) != 2
            or any(isinstance(x, bool) or not isinstance(x, int | float) for x in scale)):
        raise ScenarioError(f"{where}: scale must be [s_min, s_max], got {scale!r}")
    goal = data.get("goal_heading")
    goal_rad = None if goal is None else math.radians(num("goal_heading", 0.0))
    return FormationMotion(
        rotate=rotate,
        heading_rate_max=math.radians(num("heading_rate_max", 0.0)),
        heading_accel_max=math.radians(num("heading_accel_max", 0.0)),
        scale=(float(scale[0]), float(scale[1])),
        scale_rate_max=num("scale_rate_max", 0.0),
        scale_accel_max=num("scale_accel_max", 0.0),
        heading_bins=data.get("heading_bins", DEFAULT_HEADING_BINS),
        scale_levels=data.get("scale_levels", 3 if scale[0] < scale[1] else 1),
        start_heading=math.radians(num("start_heading", 0.0)),
        goal_heading=goal_rad,
        start_scale=num("start_scale", 1.0),
    )
