"""Formations: a tree of robots rooted at the leader, with offsets, PD gains and bounds.

A :class:`Formation` is the validated, frozen form of a formation TOML file
(``docs/conventions.md``; DESIGN.md "Files users write"). Every violation raises
:class:`~formopt.exceptions.FormationError` naming the robot and the field.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formopt import limits
from formopt.exceptions import FormationError

__all__ = ["MODES", "Robot", "Formation", "load_formation", "formation_from_mapping"]

MODES = ("follow", "broadcast")
_TOP_KEYS = ("mode", "leader_accel_max", "robots")
_ROBOT_KEYS = ("name", "parent", "offset", "kp", "kd", "disturbance", "body_radius", "accel_max")
_NAME = re.compile(limits.NAME_PATTERN)
# Perfect-formation positions closer than this are the same place (two robots at once).
_SAME_POSITION_M = 1e-9


def _show(value: Any) -> str:
    """A value for a message, short: no file content beyond a few characters."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _name(value: Any) -> str:
    """A robot name for a message: quoted and escaped (newlines, ANSI codes), short."""
    return _show(value) if isinstance(value, str) else f"of type {type(value).__name__}"


def _number(value: Any, where: str, what: str, bound: float | None = None) -> float:
    """Return ``value`` as a finite float (``|value| <= bound``) or raise naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FormationError(f"{where}: {what} must be a number, got {_show(value)}")
    try:
        out = float(value)
    except OverflowError:
        raise FormationError(f"{where}: {what} must be finite, got an integer too large "
                             f"for a float") from None
    if not math.isfinite(out):
        raise FormationError(f"{where}: {what} must be finite, got {value!r}")
    if bound is not None and abs(out) > bound:
        raise FormationError(f"{where}: {what} must be at most {bound:g} in magnitude "
                             f"(docs/limits.md), got {out:g}")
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
        if not isinstance(self.name, str) or _NAME.fullmatch(self.name) is None:
            raise FormationError(
                f"robot name {_name(self.name)}: expected an identifier "
                f"{limits.NAME_PATTERN} (letters, digits, _ . -; at most 64 characters)"
            )
        where = f"robot {self.name!r}"
        if self.parent is not None and not isinstance(self.parent, str):
            raise FormationError(f"{where}: parent must be a robot name, got "
                                 f"{_name(self.parent)}")
        if self.parent == self.name:
            raise FormationError(f"{where}: parent is the robot itself (a cycle)")
        off = self.offset
        if not isinstance(off, list | tuple | np.ndarray) or len(off) != 2:
            raise FormationError(f"{where}: offset must be a 2-vector [x, y], got "
                                 f"{_show(off)}")
        offset = (_number(off[0], where, "offset[0]", limits.MAX_LENGTH_M),
                  _number(off[1], where, "offset[1]", limits.MAX_LENGTH_M))
        object.__setattr__(self, "offset", offset)
        bounds = {"disturbance": limits.MAX_ACCEL, "body_radius": limits.MAX_LENGTH_M}
        for key in ("disturbance", "body_radius"):
            value = _number(getattr(self, key), where, key, bounds[key])
            if value < 0:
                raise FormationError(f"{where}: {key} must be >= 0, got {value!r}")
            object.__setattr__(self, key, value)
        if self.accel_max is not None:
            value = _number(self.accel_max, where, "accel_max", limits.MAX_ACCEL)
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
            if not limits.MIN_GAIN <= value <= limits.MAX_GAIN:
                raise FormationError(f"{where}: {key} must be in [{limits.MIN_GAIN:g}, "
                                     f"{limits.MAX_GAIN:g}] (docs/limits.md), got {value:g}")
            object.__setattr__(self, key, value)
        zeta = self.kd / (2.0 * math.sqrt(self.kp))
        if not limits.MIN_DAMPING_RATIO <= zeta <= limits.MAX_DAMPING_RATIO:
            raise FormationError(
                f"{where}: expected a damping ratio kd / (2 sqrt(kp)) in "
                f"[{limits.MIN_DAMPING_RATIO:g}, {limits.MAX_DAMPING_RATIO:g}] "
                f"(docs/limits.md), got {zeta:.3g} (kp = {self.kp:g}, kd = {self.kd:g})"
            )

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
        if len(robots) > limits.MAX_ROBOTS:
            raise FormationError(f"formation: expected at most {limits.MAX_ROBOTS} robots "
                                 f"(docs/limits.md), got {len(robots)}")
        for r in robots:
            if not isinstance(r, Robot):
                raise FormationError(f"formation: robots must be Robot objects, got {r!r}")
        if self.mode not in MODES:
            raise FormationError(
                f"formation: mode must be 'follow' or 'broadcast', got {self.mode!r}"
            )
        a_max = _number(self.leader_accel_max, "formation", "leader_accel_max", limits.MAX_ACCEL)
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
                raise FormationError(f"robot {r.name!r}: parent {_name(r.parent)} is not a robot")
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
        self._check_distinct_positions()

    def _check_distinct_positions(self) -> None:
        """Two robots cannot hold the same place in perfect formation."""
        pos = self.offsets_from_leader()
        order = np.lexsort((pos[:, 1], pos[:, 0]))
        for a, b in zip(order[:-1], order[1:], strict=True):
            if np.abs(pos[a] - pos[b]).max() <= _SAME_POSITION_M:
                i, j = sorted((int(a), int(b)))
                raise FormationError(
                    f"robot {self.robots[j].name!r}: expected a place of its own in the "
                    f"formation, got the same position as robot {self.robots[i].name!r} "
                    f"({pos[i][0]:g}, {pos[i][1]:g}) m from the leader"
                )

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
        raise FormationError(f"{source}: expected a non-empty [[robots]] array, got "
                             f"{_show(raw)}")
    if len(raw) > limits.MAX_ROBOTS:
        raise FormationError(f"{source}: expected at most {limits.MAX_ROBOTS} robots "
                             f"(docs/limits.md), got {len(raw)}")
    robots = []
    for k, entry in enumerate(raw):
        if not isinstance(entry, Mapping):
            raise FormationError(f"{source}: robots[{k}] must be a table, got {_show(entry)}")
        name = entry.get("name")
        where = (f"robot {name!r}" if isinstance(name, str) and _NAME.fullmatch(name)
                 else f"{source}: robots[{k}]")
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
    return formation_from_mapping(read_toml(path, FormationError, "formation"),
                                  source=str(path))


def read_toml(path: Path, error: type[Exception], what: str) -> dict[str, Any]:
    """Parse a TOML file that is a regular file of at most ``limits.MAX_TEXT_BYTES``.

    Errors (missing, a FIFO or device, too large, not UTF-8, not TOML, nested too
    deep) raise ``error`` with one line naming the file and the position, never the
    offending text.
    """
    try:
        raw = limits.read_regular(path, limits.MAX_TEXT_BYTES, f"{what} file")
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read {what} file ({exc.strerror})") from None
    except ValueError as exc:
        raise error(f"{path}: {exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: expected a UTF-8 {what} file, got a byte that is not UTF-8 "
                    f"at offset {exc.start}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message is "<problem> (at line L, column C)", without the text.
        raise error(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise error(f"{path}: not valid TOML (nested too deep)") from None
    bad = _oversized_int(data, "")
    if bad is not None:
        # TOML integers are 64-bit (toml.io v1.0.0); tomllib accepts more.
        raise error(f"{path}: {bad}: expected a TOML integer (64-bit), got an integer with "
                    f"more digits")
    return data


def _oversized_int(value: Any, key: str) -> str | None:
    """The key of the first integer outside the 64-bit TOML range, or None.

    Iterative: a deeply nested document must not exhaust the interpreter's stack.
    """
    stack = [(key, value)]
    while stack:
        key, value = stack.pop()
        if isinstance(value, int) and not isinstance(value, bool):
            if not -(2**63) <= value < 2**63:
                return key
        elif isinstance(value, dict):
            stack.extend((f"{key}.{k}" if key else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((f"{key}[{i}]", v) for i, v in enumerate(value))
    return None
