"""Formations: a tree of robots rooted at the leader, with offsets, PD gains and bounds.

A :class:`Formation` is the validated, frozen form of a formation TOML file
(``docs/conventions.md``; DESIGN.md "Files users write"). Every violation raises
:class:`~formopt.exceptions.FormationError` naming the robot and the field.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formopt.exceptions import FormationError

__all__ = ["MODES", "Robot", "Formation", "load_formation", "formation_from_mapping"]

MODES = ("follow", "broadcast")
_TOP_KEYS = ("mode", "leader_accel_max", "robots")
_ROBOT_KEYS = ("name", "parent", "offset", "kp", "kd", "disturbance", "body_radius", "accel_max")


def _number(value: Any, where: str, what: str) -> float:
    """Return ``value`` as a finite float or raise naming ``where`` and ``what``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FormationError(f"{where}: {what} must be a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise FormationError(f"{where}: {what} must be finite, got {value!r}")
    return out


@dataclass(frozen=True)
class Robot:
    """One robot of a formation.

    Parameters
    ----------
    name : str
        Unique name.
    parent : str or None
        Name of the robot it follows; ``None`` for the leader.
    offset : tuple of float
        ``d_i = r_i - r_parent`` in perfect formation, m; ``(0, 0)`` for the leader.
    kp, kd : float
        PD gains of the edge controller (Example 2.3); ``nan`` for the leader.
    disturbance : float
        Bound ``K_i`` on the disturbance ``‖w_i‖``, m/s².
    body_radius : float
        Radius of the robot's body, m.
    accel_max : float or None
        Optional actuator limit on ``‖u_i‖``, m/s²: ``formopt.certify.limits`` refuses a
        formation whose certified acceleration bound exceeds it. ``None``: unlimited.
    """

    name: str
    parent: str | None = None
    offset: tuple[float, float] = (0.0, 0.0)
    kp: float = math.nan
    kd: float = math.nan
    disturbance: float = 0.0
    body_radius: float = 0.0
    accel_max: float | None = None

    def __post_init__(self) -> None:
        where = f"robot {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise FormationError(f"robot name must be a non-empty string, got {self.name!r}")
        if self.parent is not None and not isinstance(self.parent, str):
            raise FormationError(f"{where}: parent must be a robot name, got {self.parent!r}")
        if self.parent == self.name:
            raise FormationError(f"{where}: parent is the robot itself (a cycle)")
        off = self.offset
        if isinstance(off, str) or not hasattr(off, "__len__") or len(off) != 2:
            raise FormationError(f"{where}: offset must be a 2-vector [x, y], got {off!r}")
        offset = (_number(off[0], where, "offset[0]"), _number(off[1], where, "offset[1]"))
        object.__setattr__(self, "offset", offset)
        for key in ("disturbance", "body_radius"):
            value = _number(getattr(self, key), where, key)
            if value < 0:
                raise FormationError(f"{where}: {key} must be >= 0, got {value!r}")
            object.__setattr__(self, key, value)
        if self.accel_max is not None:
            value = _number(self.accel_max, where, "accel_max")
            if value <= 0:
                raise FormationError(f"{where}: accel_max must be > 0, got {value!r}")
            object.__setattr__(self, "accel_max", value)
        if self.parent is None:
            if offset != (0.0, 0.0):
                raise FormationError(
                    f"{where}: the leader has no parent, so its offset must be [0, 0], "
                    f"got {list(offset)}"
                )
            return
        for key in ("kp", "kd"):
            value = getattr(self, key)
            if isinstance(value, float) and math.isnan(value):
                raise FormationError(f"{where}: {key} is required for a follower")
            value = _number(value, where, key)
            if value <= 0:
                raise FormationError(f"{where}: {key} must be > 0, got {value!r}")
            object.__setattr__(self, key, value)

    @property
    def is_leader(self) -> bool:
        """Whether this robot is the root of the tree."""
        return self.parent is None


@dataclass(frozen=True)
class Formation:
    """A validated formation: robots in a tree rooted at the single leader.

    Parameters
    ----------
    robots : tuple of Robot
        In file order; exactly one has ``parent=None``.
    mode : {"follow", "broadcast"}
        Paper Remark 2.6: in ``follow`` mode the leader's acceleration disturbs its
        children; in ``broadcast`` mode it is fed forward to every robot and cancels.
    leader_accel_max : float
        ``a_max``, the bound on the planner's leader acceleration, m/s².
    """

    robots: tuple[Robot, ...]
    mode: str = "follow"
    leader_accel_max: float = 1.0
    _index: dict[str, int] = field(init=False, repr=False, compare=False)
    _parents: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        robots = tuple(self.robots)
        object.__setattr__(self, "robots", robots)
        if not robots:
            raise FormationError("formation: expected at least one robot, got none")
        for r in robots:
            if not isinstance(r, Robot):
                raise FormationError(f"formation: robots must be Robot objects, got {r!r}")
        if self.mode not in MODES:
            raise FormationError(
                f"formation: mode must be 'follow' or 'broadcast', got {self.mode!r}"
            )
        a_max = _number(self.leader_accel_max, "formation", "leader_accel_max")
        if a_max <= 0:
            raise FormationError(f"formation: leader_accel_max must be > 0, got {a_max!r}")
        object.__setattr__(self, "leader_accel_max", a_max)

        index: dict[str, int] = {}
        for i, r in enumerate(robots):
            if r.name in index:
                raise FormationError(f"robot {r.name!r}: name is not unique")
            index[r.name] = i
        leaders = [r.name for r in robots if r.parent is None]
        if len(leaders) != 1:
            raise FormationError(
                f"formation: expected exactly one leader (a robot without parent), "
                f"got {len(leaders)}" + (f": {', '.join(leaders)}" if leaders else "")
            )
        parents = []
        for r in robots:
            if r.parent is not None and r.parent not in index:
                raise FormationError(f"robot {r.name!r}: parent {r.parent!r} is not a robot")
            parents.append(-1 if r.parent is None else index[r.parent])
        # Walking up from every robot must reach the leader within n steps.
        for i, r in enumerate(robots):
            j, steps = i, 0
            while parents[j] != -1:
                j = parents[j]
                steps += 1
                if steps > len(robots):
                    raise FormationError(
                        f"robot {r.name!r}: parent links form a cycle, not a tree"
                    )
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_parents", tuple(parents))

    # --- structure -------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of robots, the leader included."""
        return len(self.robots)

    @property
    def names(self) -> tuple[str, ...]:
        """Robot names in file order."""
        return tuple(r.name for r in self.robots)

    @property
    def leader_index(self) -> int:
        """Index of the leader in :attr:`robots`."""
        return self._parents.index(-1)

    @property
    def leader(self) -> Robot:
        """The leader robot."""
        return self.robots[self.leader_index]

    @property
    def parent_indices(self) -> tuple[int, ...]:
        """Index of each robot's parent, ``-1`` for the leader."""
        return self._parents

    def index(self, name: str) -> int:
        """Index of the robot called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise FormationError(f"formation: no robot named {name!r}") from None

    def path_to_leader(self, i: int) -> tuple[int, ...]:
        """Robots on the path from ``i`` up to the leader: ``(i, p(i), ...)``, leader excluded.

        These are the edges ``e_1..e_N`` of Lemma 2.11 (each edge named by its child).
        """
        out = []
        while self._parents[i] != -1:
            out.append(i)
            i = self._parents[i]
        return tuple(out)

    def depth(self, i: int) -> int:
        """Number of edges between robot ``i`` and the leader."""
        return len(self.path_to_leader(i))

    def children(self, i: int) -> tuple[int, ...]:
        """Indices of the robots whose parent is ``i``."""
        return tuple(j for j, p in enumerate(self._parents) if p == i)

    def topological_order(self) -> tuple[int, ...]:
        """Robot indices with every parent before its children (leader first)."""
        order, frontier = [], [self.leader_index]
        while frontier:
            i = frontier.pop(0)
            order.append(i)
            frontier.extend(self.children(i))
        return tuple(order)

    def offsets_from_leader(self) -> np.ndarray:
        """``D_i``: perfect-formation position of each robot relative to the leader, (n, 2)."""
        out = np.zeros((self.n, 2))
        for i in range(self.n):
            for k in self.path_to_leader(i):
                out[i] += self.robots[k].offset
        return out

    def body_radii(self) -> np.ndarray:
        """Body radius of each robot, (n,), m."""
        return np.array([r.body_radius for r in self.robots])

    def to_dict(self) -> dict[str, Any]:
        """The formation as a TOML-ready mapping (the inverse of :func:`formation_from_mapping`)."""
        robots = []
        for r in self.robots:
            d: dict[str, Any] = {"name": r.name}
            if r.parent is not None:
                d.update(parent=r.parent, offset=list(r.offset), kp=r.kp, kd=r.kd)
            d.update(disturbance=r.disturbance, body_radius=r.body_radius)
            if r.accel_max is not None:
                d["accel_max"] = r.accel_max
            robots.append(d)
        return {"mode": self.mode, "leader_accel_max": self.leader_accel_max, "robots": robots}


def formation_from_mapping(data: Mapping[str, Any], source: str = "formation") -> Formation:
    """Build a :class:`Formation` from parsed TOML, rejecting unknown keys by name.

    Parameters
    ----------
    data : mapping
        Top-level keys ``mode``, ``leader_accel_max`` and the ``robots`` array of tables.
    source : str
        Name used in error messages (usually the file name).
    """
    if not isinstance(data, Mapping):
        raise FormationError(f"{source}: expected a table of formation keys, got {data!r}")
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise FormationError(
            f"{source}: unknown key {unknown[0]!r} (expected one of {', '.join(_TOP_KEYS)})"
        )
    if "leader_accel_max" not in data:
        raise FormationError(f"{source}: missing key 'leader_accel_max'")
    raw = data.get("robots")
    if not isinstance(raw, list) or not raw:
        raise FormationError(f"{source}: expected a non-empty [[robots]] array, got {raw!r}")
    robots = []
    for k, entry in enumerate(raw):
        if not isinstance(entry, Mapping):
            raise FormationError(f"{source}: robots[{k}] must be a table, got {entry!r}")
        name = entry.get("name")
        where = f"robot {name!r}" if isinstance(name, str) else f"{source}: robots[{k}]"
        if "name" not in entry:
            raise FormationError(f"{where}: missing key 'name'")
        bad = [key for key in entry if key not in _ROBOT_KEYS]
        if bad:
            raise FormationError(
                f"{where}: unknown key {bad[0]!r} (expected one of {', '.join(_ROBOT_KEYS)})"
            )
        parent = entry.get("parent")
        if parent is not None and "offset" not in entry:
            raise FormationError(f"{where}: missing key 'offset' (required for a follower)")
        kwargs = {key: entry[key] for key in _ROBOT_KEYS if key in entry}
        if parent is None:
            # Gains have no meaning for the leader; accept them if valid, then drop them.
            for key in ("kp", "kd"):
                if key in kwargs:
                    value = _number(kwargs.pop(key), where, key)
                    if value <= 0:
                        raise FormationError(f"{where}: {key} must be > 0, got {value!r}")
        robots.append(Robot(**kwargs))
    return Formation(
        robots=tuple(robots),
        mode=data.get("mode", "follow"),
        leader_accel_max=data["leader_accel_max"],
    )


def load_formation(path: str | Path) -> Formation:
    """Read and validate a formation TOML file.

    Raises
    ------
    FormationError
        If the file is missing, is not valid TOML, or describes an invalid formation.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormationError(f"{path}: no such formation file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormationError(f"{path}: cannot read formation file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FormationError(f"{path}: not valid TOML ({exc})") from None
    return formation_from_mapping(data, source=str(path))
