"""Scenario files (TOML) <-> validated, frozen :class:`Scenario`.

Schema (DESIGN.md "Files users write"; paths are relative to the scenario file; every
unknown key is rejected by name)::

    map = "maps/u_trap.npz"       # any map formopt.grid.load_map reads
    map_resolution_m = 0.05       # optional: cell size for a plain PNG/PGM map
    start = [1.0, 3.0]            # leader start; robots start in perfect formation at rest
    goal = [13.0, 5.0]            # leader goal
    formation = "triangle.toml"   # or an inline [formation] table with the same keys
    duration_s = 120.0
    dt_s = 0.01
    goal_tolerance_m = 0.1        # optional: reached when |ṙ| <= tol/s and the leader is
                                  # within tol of the goal or in the goal's cell

    [planner]   kind, control_period_s, speed_max, kp (+ extra PlannerConfig fields)
    [disturbance]  model = "none" | "random" | "worst", seed = 0
    [sensor]    range_m                       # omit for a fully known map
    [robot]     model = "unicycle", offset_m, mass, inertia, force_max, torque_max,
                heading_rad                   # omit for double integrators
    [certify]   method = "exact"              # certification method of the regions
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formopt import limits
from formopt.exceptions import FormationError, FormoptError, ScenarioError
from formopt.formation import Formation, formation_from_mapping, load_formation, read_toml
from formopt.grid import OccupancyGrid
from formopt.planner.config import KINDS as PLANNER_KINDS
from formopt.robot import UnicycleParams

__all__ = [
    "PLANNER_KINDS",
    "DISTURBANCE_MODELS",
    "CERTIFY_METHODS",
    "PlannerSettings",
    "DisturbanceSettings",
    "SensorSettings",
    "Scenario",
    "load_scenario",
    "scenario_from_mapping",
]

DISTURBANCE_MODELS = ("none", "random", "worst")
CERTIFY_METHODS = ("paper", "lemma", "ellipsoid", "exact")
_TOP_KEYS = (
    "map", "map_resolution_m", "start", "goal", "formation", "duration_s", "dt_s",
    "goal_tolerance_m", "planner", "disturbance", "sensor", "robot", "certify",
    "formation_motion",
)
_REQUIRED = ("map", "start", "goal", "formation", "duration_s", "dt_s")
_PLANNER_KEYS = ("kind", "control_period_s", "speed_max", "kp")
_DISTURBANCE_KEYS = ("model", "seed")
_SENSOR_KEYS = ("range_m",)
_ROBOT_KEYS = ("model", "offset_m", "mass", "inertia", "force_max", "torque_max", "heading_rad")
_CERTIFY_KEYS = ("method",)
# goal_tolerance_m may not exceed this share of the map's diagonal (or the default).
GOAL_TOLERANCE_MAP_SHARE = 0.1
GOAL_TOLERANCE_DEFAULT_M = 0.1
# A control period must be a whole number of simulation steps, up to rounding.
_PERIOD_RATIO_TOL = 1e-9


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _num(value: Any, where: str, *, positive: bool = False,
         bound: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{where}: expected a number, got {_show(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise ScenarioError(f"{where}: expected a finite number, got an integer too large "
                            f"for a float") from None
    if not math.isfinite(out):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    if positive and out <= 0:
        raise ScenarioError(f"{where}: expected a number > 0, got {value!r}")
    if bound is not None and abs(out) > bound:
        raise ScenarioError(f"{where}: expected at most {bound:g} in magnitude "
                            f"(docs/limits.md), got {out:g}")
    return out


def _point(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ScenarioError(f"{where}: expected a point [x, y], got {value!r}")
    return (_num(value[0], f"{where}[0]", bound=limits.MAX_COORDINATE_M),
            _num(value[1], f"{where}[1]", bound=limits.MAX_COORDINATE_M))


def _choice(value: Any, where: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ScenarioError(f"{where}: expected one of {', '.join(options)}, got "
                            f"{_show(value)}")
    return str(value)


def _check_keys(table: Any, allowed: tuple[str, ...], where: str) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where}: expected a table, got {_show(table)}")
    for key in table:
        if key not in allowed:
            raise ScenarioError(
                f"{where}: unknown key {key!r} (expected one of {', '.join(allowed)})"
            )
    return table


def _planner_extra_keys() -> tuple[str, ...]:
    """Fields of ``formopt.planner.PlannerConfig`` a scenario may set beyond the base four."""
    try:
        from formopt.planner import PlannerConfig
    except ImportError:  # the planner is optional for loading; extra keys then unknown
        return ()
    # accel_max is the formation's leader_accel_max: one source of truth.
    taken = set(_PLANNER_KEYS) | {"accel_max"}
    return tuple(f.name for f in dataclasses.fields(PlannerConfig) if f.name not in taken)


def _validate_planner(planner: PlannerSettings, formation: Formation) -> None:
    """Build the planner's own config once so bad planner options fail at load time."""
    from formopt.planner import PlannerConfig

    try:
        PlannerConfig.from_settings(planner, formation.leader_accel_max)
    except FormoptError as exc:
        msg = str(exc)
        msg = msg[len("planner:"):].lstrip() if msg.startswith("planner:") else msg
        raise ScenarioError(f"[planner] {msg}") from None
    except TypeError as exc:  # a value of the wrong kind the config did not anticipate
        raise ScenarioError(f"[planner]: invalid option ({exc})") from None


def _planner_candidates(planner: PlannerSettings) -> int:
    """Sampled accelerations of the planner's window (PlannerConfig's defaults if unset)."""
    try:
        from formopt.planner import PlannerConfig
    except ImportError:
        return 1
    fields = {f.name: f.default for f in dataclasses.fields(PlannerConfig)}
    opts = dict(planner.options)
    angles, radii = opts.get("angles", fields.get("angles")), opts.get("radii", fields.get("radii"))
    if not isinstance(angles, int) or not isinstance(radii, int):
        return 1
    return max(1, angles * radii + 1)


@dataclass(frozen=True)
class PlannerSettings:
    """The ``[planner]`` table: what the simulator passes on to ``PlannerConfig``."""

    kind: str = "discrete"
    control_period_s: float = 0.1
    speed_max: float = 1.0
    kp: float = 1.0
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        _choice(self.kind, "[planner] kind", PLANNER_KINDS)
        bounds = {"control_period_s": limits.MAX_DURATION_S, "speed_max": limits.MAX_LENGTH_M,
                  "kp": limits.MAX_GAIN}
        for key in ("control_period_s", "speed_max", "kp"):
            object.__setattr__(self, key, _num(getattr(self, key), f"[planner] {key}",
                                               positive=True, bound=bounds[key]))
        if self.kp < limits.MIN_GAIN:
            raise ScenarioError(f"[planner] kp: expected at least {limits.MIN_GAIN:g} "
                                f"(docs/limits.md), got {self.kp:g}")
        object.__setattr__(self, "options", tuple((str(k), v) for k, v in self.options))


@dataclass(frozen=True)
class DisturbanceSettings:
    """The ``[disturbance]`` table."""

    model: str = "none"
    seed: int = 0

    def __post_init__(self) -> None:
        _choice(self.model, "[disturbance] model", DISTURBANCE_MODELS)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError(
                f"[disturbance] seed: expected an integer >= 0, got {self.seed!r}"
            )


@dataclass(frozen=True)
class SensorSettings:
    """The ``[sensor]`` table: a 360° range sensor on every robot."""

    range_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "range_m", _num(self.range_m, "[sensor] range_m",
                                                 positive=True, bound=limits.MAX_LENGTH_M))


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario: the true map, the formation, the task and the simulation.

    Parameters
    ----------
    grid : OccupancyGrid
        The **true** map. With a sensor the robots start knowing none of it.
    start, goal : tuple of float
        Leader start and goal, m.
    formation : Formation
    duration_s, dt_s : float
        Simulated time limit and integration step, s.
    planner : PlannerSettings
    disturbance : DisturbanceSettings
    sensor : SensorSettings or None
        ``None``: the map is known from the start.
    robot : UnicycleParams or None
        ``None``: every robot is a double integrator.
    certify_method : str
        Method of :func:`formopt.certify.certify` for the uncertainty regions.
    goal_tolerance_m : float
        The goal counts as reached when ``|ṙ| <= tol / 1 s`` and the leader is within
        ``tol`` of the goal or inside the goal's cell (where the NF has its minimum, so
        the planner may stop anywhere in it).
    source : Path or None
        The scenario file, for messages.
    map_path : Path or None
    """

    grid: OccupancyGrid
    start: tuple[float, float]
    goal: tuple[float, float]
    formation: Formation
    duration_s: float
    dt_s: float
    planner: PlannerSettings = PlannerSettings()
    disturbance: DisturbanceSettings = DisturbanceSettings()
    sensor: SensorSettings | None = None
    robot: UnicycleParams | None = None
    certify_method: str = "exact"
    goal_tolerance_m: float = 0.1
    source: Path | None = None
    map_path: Path | None = None
    formation_motion: Any = None  # formopt.rotation.FormationMotion (issue 12) or None

    def __post_init__(self) -> None:
        if not isinstance(self.grid, OccupancyGrid):
            raise ScenarioError(f"scenario: grid must be an OccupancyGrid, got {self.grid!r}")
        if not isinstance(self.formation, Formation):
            raise ScenarioError(f"scenario: formation must be a Formation, got "
                                f"{self.formation!r}")
        for name, kind in (("planner", PlannerSettings), ("disturbance", DisturbanceSettings),
                           ("sensor", SensorSettings), ("robot", UnicycleParams)):
            value = getattr(self, name)
            if not isinstance(value, kind) and not (value is None and name in ("sensor",
                                                                                "robot")):
                raise ScenarioError(
                    f"scenario: {name} must be a {kind.__name__}, got {value!r}"
                )
        object.__setattr__(self, "start", _point(self.start, "start"))
        object.__setattr__(self, "goal", _point(self.goal, "goal"))
        object.__setattr__(self, "duration_s", _num(self.duration_s, "duration_s",
                                                    positive=True,
                                                    bound=limits.MAX_DURATION_S))
        object.__setattr__(self, "dt_s", _num(self.dt_s, "dt_s", positive=True,
                                              bound=limits.MAX_DURATION_S))
        object.__setattr__(self, "goal_tolerance_m", _num(self.goal_tolerance_m,
                                                          "goal_tolerance_m", positive=True))
        self._check_sizes()
        _choice(self.certify_method, "[certify] method", CERTIFY_METHODS)
        ratio = self.planner.control_period_s / self.dt_s
        if ratio < 1 - _PERIOD_RATIO_TOL or abs(ratio - round(ratio)) > _PERIOD_RATIO_TOL * ratio:
            raise ScenarioError(
                f"[planner] control_period_s: expected a whole multiple of dt_s = {self.dt_s}, "
                f"got {self.planner.control_period_s}"
            )
        if self.duration_s < self.planner.control_period_s:
            raise ScenarioError(
                f"duration_s: expected at least one control period "
                f"({self.planner.control_period_s} s), got {self.duration_s}"
            )
        for name, xy in (("start", self.start), ("goal", self.goal)):
            if not bool(self.grid.contains(xy)):
                x0, x1, y0, y1 = self.grid.extent
                raise ScenarioError(
                    f"{name}: expected a point inside the map [{x0:g}, {x1:g}] x "
                    f"[{y0:g}, {y1:g}], got {list(xy)}"
                )

    def _check_sizes(self) -> None:
        """Refuse, before any allocation, runs beyond docs/limits.md; and a goal
        tolerance that would count the goal as reached without moving."""
        steps = math.ceil(self.duration_s / self.dt_s)
        if steps > limits.MAX_STEPS:
            raise ScenarioError(
                f"dt_s: expected at most {limits.MAX_STEPS} simulation steps "
                f"(duration_s / dt_s, docs/limits.md), got {self.duration_s:g} / "
                f"{self.dt_s:g} = {steps}"
            )
        n = self.formation.n
        if steps * n > limits.MAX_ROBOT_STEPS:
            raise ScenarioError(
                f"duration_s: expected at most {limits.MAX_ROBOT_STEPS} robot-steps "
                f"(steps x robots, docs/limits.md), got {steps} x {n} = {steps * n}"
            )
        h = self.grid.resolution_m
        if self.sensor is not None:
            samples = 6 * math.pi * (self.sensor.range_m / h) ** 2
            if samples > limits.MAX_SENSOR_SAMPLES:
                raise ScenarioError(
                    f"[sensor] range_m: expected at most {limits.MAX_SENSOR_SAMPLES} samples per "
                    f"scan (~6 pi (range / cell)^2, docs/limits.md), got {samples:.3g} for "
                    f"{self.sensor.range_m:g} m on {h:g} m cells"
                )
        v, a = self.planner.speed_max, self.formation.leader_accel_max
        pieces = v * (v + a * self.planner.control_period_s) / (2 * a) / (0.9 * h)
        candidates = _planner_candidates(self.planner)
        if candidates * pieces > limits.MAX_PATH_SAMPLES:
            raise ScenarioError(
                f"[planner] speed_max: expected at most {limits.MAX_PATH_SAMPLES} braking-path "
                f"samples per control step (candidates x braking distance / cell, "
                f"docs/limits.md), got {candidates} x {pieces:.3g} for speed_max {v:g} m/s, "
                f"leader_accel_max {a:g} m/s², {h:g} m cells"
            )
        x0, x1, y0, y1 = self.grid.extent
        cap = max(GOAL_TOLERANCE_DEFAULT_M, GOAL_TOLERANCE_MAP_SHARE * math.hypot(x1 - x0, y1 - y0))
        if self.goal_tolerance_m > cap:
            raise ScenarioError(
                f"goal_tolerance_m: expected at most {cap:g} m ({GOAL_TOLERANCE_MAP_SHARE:g} "
                f"of the map's diagonal, docs/limits.md), got {self.goal_tolerance_m:g}"
            )
        gap = math.dist(self.start, self.goal)
        if self.goal_tolerance_m >= gap > 0:
            raise ScenarioError(
                f"goal_tolerance_m: expected less than the start-goal distance {gap:g} m "
                f"(the goal would count as reached at the start), got {self.goal_tolerance_m:g}"
            )

    @property
    def steps_per_control(self) -> int:
        """Simulation steps in one control period."""
        return int(round(self.planner.control_period_s / self.dt_s))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (for ``summary.json`` and reports)."""
        return {
            "source": None if self.source is None else str(self.source),
            "map": None if self.map_path is None else str(self.map_path),
            "start": list(self.start),
            "goal": list(self.goal),
            "formation": self.formation.to_dict(),
            "duration_s": self.duration_s,
            "dt_s": self.dt_s,
            "goal_tolerance_m": self.goal_tolerance_m,
            "planner": {
                "kind": self.planner.kind,
                "control_period_s": self.planner.control_period_s,
                "speed_max": self.planner.speed_max,
                "kp": self.planner.kp,
                **dict(self.planner.options),
            },
            "disturbance": {"model": self.disturbance.model, "seed": self.disturbance.seed},
            "sensor": None if self.sensor is None else {"range_m": self.sensor.range_m},
            "robot": None if self.robot is None else self.robot.to_dict(),
            "certify": {"method": self.certify_method},
        }


def _load_grid(path: Path, resolution: float | None) -> OccupancyGrid:
    from formopt.grid import load_map  # lands with the grid loaders (api-contract)

    if not path.exists():
        raise ScenarioError(f"map: no such map file {path}")
    if resolution is None and path.suffix.lower() in (".png", ".pgm", ".bmp", ".jpg", ".jpeg",
                                                      ".tif", ".tiff", ".gif"):
        raise ScenarioError(
            f"map_resolution_m: a plain image map ({path.name}) needs a cell size in m, "
            f"got none"
        )
    return load_map(path, resolution_m=resolution)


def scenario_from_mapping(
    data: Mapping[str, Any], base_dir: Path, source: Path | None = None,
    *, grid: OccupancyGrid | None = None,
) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML; relative paths resolve in ``base_dir``.

    ``grid`` replaces the ``map`` file (for callers that already hold a grid).
    """
    _check_keys(data, _TOP_KEYS, "scenario")
    for key in _REQUIRED:
        if key not in data and not (key == "map" and grid is not None):
            raise ScenarioError(f"scenario: missing key {key!r}")

    map_path = None
    if grid is None:
        if not isinstance(data["map"], str) or not data["map"]:
            raise ScenarioError(f"map: expected a file path, got {data['map']!r}")
        map_path = (base_dir / data["map"]).resolve()
        res = data.get("map_resolution_m")
        res = None if res is None else _num(res, "map_resolution_m", positive=True)
        grid = _load_grid(map_path, res)

    raw_form = data["formation"]
    try:
        if isinstance(raw_form, str):
            formation = load_formation(base_dir / raw_form)
        elif isinstance(raw_form, Mapping):
            formation = formation_from_mapping(raw_form, source="[formation]")
        else:
            raise ScenarioError(
                f"formation: expected a file path or a [formation] table, got {raw_form!r}"
            )
    except FormationError as exc:
        raise ScenarioError(f"formation: {exc}") from None

    extra = _planner_extra_keys()
    ptab = _check_keys(data.get("planner", {}), _PLANNER_KEYS + extra, "[planner]")
    planner = PlannerSettings(
        **{k: ptab[k] for k in _PLANNER_KEYS if k in ptab},
        options=tuple((k, ptab[k]) for k in extra if k in ptab),
    )
    dtab = _check_keys(data.get("disturbance", {}), _DISTURBANCE_KEYS, "[disturbance]")
    disturbance = DisturbanceSettings(**dtab)
    sensor = None
    if "sensor" in data:
        stab = _check_keys(data["sensor"], _SENSOR_KEYS, "[sensor]")
        if "range_m" not in stab:
            raise ScenarioError("[sensor]: missing key 'range_m'")
        sensor = SensorSettings(stab["range_m"])
    robot = None
    if "robot" in data:
        rtab = dict(_check_keys(data["robot"], _ROBOT_KEYS, "[robot]"))
        model = rtab.pop("model", "unicycle")
        _choice(model, "[robot] model", ("unicycle",))
        if "offset_m" not in rtab:
            raise ScenarioError("[robot]: missing key 'offset_m'")
        robot = UnicycleParams(**rtab)
    ctab = _check_keys(data.get("certify", {}), _CERTIFY_KEYS, "[certify]")
    motion = None
    if "formation_motion" in data:
        from formopt.rotation.motion import motion_from_mapping

        motion = motion_from_mapping(data["formation_motion"])
    if extra:
        _validate_planner(planner, formation)

    return Scenario(
        grid=grid,
        start=data["start"],
        goal=data["goal"],
        formation=formation,
        duration_s=data["duration_s"],
        dt_s=data["dt_s"],
        planner=planner,
        disturbance=disturbance,
        sensor=sensor,
        robot=robot,
        certify_method=ctab.get("method", "exact"),
        goal_tolerance_m=data.get("goal_tolerance_m", 0.1),
        source=source,
        map_path=map_path,
        formation_motion=motion,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        Missing or unreadable file, invalid TOML, unknown key, wrong type or value.
    MapError, FormationError
        Via the map loader and the formation (formation errors are re-raised as
        :class:`ScenarioError` naming the formation).
    """
    path = Path(path)
    data = read_toml(path, ScenarioError, "scenario")
    try:
        return scenario_from_mapping(data, path.resolve().parent, source=path)
    except FormoptError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise type(exc)(f"{path}: {exc}") from None
