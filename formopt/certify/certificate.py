"""The :class:`Certificate` and its one builder, :func:`build_certificate`.

This module imports no method module: each method (``formopt.certify.paper`` ...) builds
its certificate here and owns its re-check; :mod:`formopt.certify` lists the methods in
one table and installs their re-checks with :func:`install_checks`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from formopt.exceptions import CertificationError, FormoptError, InfeasibleError
from formopt.formation import Formation, formation_from_mapping

__all__ = ["ACCEL_DEFINITION", "ACCEL_ASSUMPTION", "START_AT_REST", "Certificate", "Derived",
           "PairBound", "build_certificate", "pair_bounds", "require_separation",
           "install_checks", "evidence", "fail"]

ACCEL_DEFINITION = (
    "accel_bound[i] bounds the norm of robot i's total commanded acceleration u_i, "
    "disturbance w_i included; in broadcast mode it includes the feed-forward a_1 "
    "(<= leader_accel_max); the leader's is leader_accel_max + K_leader in both modes"
)
ACCEL_ASSUMPTION = (
    "the leader's planned acceleration satisfies ||a_1|| <= leader_accel_max and each "
    "disturbance satisfies ||w_i(t)|| <= K_i for all t (any measurable signal)"
)
START_AT_REST = "the formation starts in perfect formation at rest (all e_i = 0, de_i/dt = 0)"

# Relative agreement required between a stored number and its re-derivation: the
# re-derivation repeats the same floating-point steps, so only summation order differs.
RTOL = 1e-9


@dataclass(frozen=True)
class PairBound:
    """Certified separation of robots ``a`` and ``b`` (``a`` before ``b`` in the formation).

    ``radius`` bounds ``‖(r_a - r_b) - d_ab‖`` (``d_ab = D_a - D_b``, the nominal
    difference); ``min_distance_m = nominal_distance_m - radius - body_a - body_b`` is a
    lower bound on the distance between the two bodies, negative when contact cannot be
    excluded. ``lower_bound``: the deviation a concrete disturbance reaches (``exact``),
    else ``None``.
    """

    a: str
    b: str
    nominal_distance_m: float
    radius: float
    lower_bound: float | None
    min_distance_m: float

    def to_dict(self) -> dict[str, Any]:
        """The ``pairs`` entry of ``formopt certify --json``."""
        return {"a": self.a, "b": self.b, "nominal_distance_m": self.nominal_distance_m,
                "radius": self.radius, "lower_bound": self.lower_bound,
                "min_distance_m": self.min_distance_m}


PairMap = Mapping[tuple[int, int], tuple[float, float | None]]


class Derived(NamedTuple):
    """What a method's re-check derives from a certificate's data (see :meth:`Certificate.check`).

    Attributes
    ----------
    radius : ndarray (n,)
    v_bound : ndarray (n,)
        Per follower, the bound on ``‖v_i‖`` (acceleration without feed-forward).
    lower_bound : ndarray (n,) or None
    assumptions : (str, str)
        The method's initial-condition and radius lines (see :func:`build_certificate`).
    pairs : mapping or None
        ``(a, b) → (radius, lower_bound)`` of the pairs the method bounds itself; the
        others get the sum of the two radii.
    """

    radius: np.ndarray
    v_bound: np.ndarray
    lower_bound: np.ndarray | None
    assumptions: tuple[str, str]
    pairs: PairMap | None = None


Check = Callable[["Certificate", Formation], Derived]

# method name -> its re-check; installed once by formopt.certify from its METHODS table
_CHECKS: dict[str, Check] = {}


def install_checks(checks: Mapping[str, Check]) -> None:
    """Register each method's re-check (called once by :mod:`formopt.certify`)."""
    _CHECKS.clear()
    _CHECKS.update(checks)


def fail(cert: Certificate, what: str) -> None:
    """Raise the CertificationError of a failed re-check of ``cert``."""
    raise CertificationError(f"certificate ({cert.method}): {what}")


def evidence(cert: Certificate, key: str, kind: type = dict) -> Any:
    """``cert.data[key]``, failing the check when it is missing or not a ``kind``."""
    value = cert.data.get(key) if isinstance(cert.data, Mapping) else None
    if not isinstance(value, kind):
        fail(cert, f"re-check data {key!r} is missing or not a {kind.__name__}")
    return value


def _close(a, b, rtol: float = RTOL) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=rtol, atol=1e-300))


def _finite_tuple(values: Any, what: str, n: int, allow_none: bool = False) -> tuple:
    out = []
    for v in values:
        if v is None and allow_none:
            out.append(None)
            continue
        f = float(v)
        if not math.isfinite(f) or f < 0:
            raise CertificationError(f"certificate: {what} must be finite and >= 0, got {v!r}")
        out.append(f)
    if len(out) != n:
        raise CertificationError(f"certificate: expected {n} {what} values, got {len(out)}")
    return tuple(out)


@dataclass(frozen=True)
class Certificate:
    """Certified uncertainty regions of a formation (Def. 2.9): one disc per robot.

    Robot ``i`` stays within ``radius[i]`` of its perfect-formation position
    ``r_1 + offset_from_leader[i]`` (its body not included) for every admissible
    disturbance, under :attr:`assumptions`.

    Parameters
    ----------
    method : {"paper", "lemma", "ellipsoid", "exact"}
    mode : {"follow", "broadcast"}
    names : tuple of str
        Robots in formation order.
    radius : tuple of float
        Certified radius per robot, m; ``0.0`` for the leader (it is the reference).
    lower_bound : tuple of float or None
        Deviation reached by a concrete disturbance (the witness), m; ``None`` when the
        method gives no witness. The true worst case lies in ``[lower_bound, radius]``.
    accel_bound : tuple of float
        Bound on each robot's total commanded acceleration, m/s² (:data:`ACCEL_DEFINITION`).
    offset_from_leader : tuple of (float, float)
        ``D_i``, the perfect-formation position relative to the leader, m.
    body_radius : tuple of float
        Body radius per robot, m (not included in ``radius``).
    assumptions : tuple of str
        What the guarantee assumes (initial condition, disturbance model).
    pairs : tuple of PairBound
        Every pair of robots, in formation order (see :func:`pair_bounds`).
    data : mapping
        Method-specific, JSON-ready re-check data (gains, matrices, witnesses).
    """

    method: str
    mode: str
    names: tuple[str, ...]
    radius: tuple[float, ...]
    lower_bound: tuple[float | None, ...]
    accel_bound: tuple[float, ...]
    offset_from_leader: tuple[tuple[float, float], ...]
    body_radius: tuple[float, ...]
    assumptions: tuple[str, ...]
    pairs: tuple[PairBound, ...] = ()
    data: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.method not in _CHECKS:
            raise CertificationError(
                f"certificate: method must be one of {', '.join(_CHECKS)}, got {self.method!r}"
            )
        if self.mode not in ("follow", "broadcast"):
            raise CertificationError(
                f"certificate: mode must be 'follow' or 'broadcast', got {self.mode!r}"
            )
        names = tuple(str(x) for x in self.names)
        n = len(names)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "radius", _finite_tuple(self.radius, "radius", n))
        object.__setattr__(
            self, "lower_bound", _finite_tuple(self.lower_bound, "lower_bound", n, True)
        )
        object.__setattr__(self, "accel_bound", _finite_tuple(self.accel_bound, "accel_bound", n))
        object.__setattr__(self, "body_radius", _finite_tuple(self.body_radius, "body_radius", n))
        offsets = tuple((float(x), float(y)) for x, y in self.offset_from_leader)
        if len(offsets) != n:
            raise CertificationError(f"certificate: expected {n} offsets, got {len(offsets)}")
        object.__setattr__(self, "offset_from_leader", offsets)
        object.__setattr__(self, "assumptions", tuple(str(a) for a in self.assumptions))
        object.__setattr__(self, "pairs", tuple(self.pairs))

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.names)

    def to_dict(self) -> dict[str, Any]:
        """The ``formopt certify --json`` object of DESIGN.md."""
        robots = [
            {
                "name": self.names[i],
                "radius": self.radius[i],
                "lower_bound": self.lower_bound[i],
                "offset_from_leader": list(self.offset_from_leader[i]),
                "body_radius": self.body_radius[i],
                "accel_bound": self.accel_bound[i],
            }
            for i in range(self.n)
        ]
        certificate = {
            "assumptions": list(self.assumptions),
            "accel_bound_definition": ACCEL_DEFINITION,
            **dict(self.data),
        }
        return {"method": self.method, "mode": self.mode, "robots": robots,
                "pairs": [p.to_dict() for p in self.pairs], "certificate": certificate}

    def closest_pairs(self, count: int | None = None) -> list[PairBound]:
        """Pairs by increasing certified ``min_distance_m`` (the first ``count``)."""
        order = sorted(self.pairs, key=lambda p: p.min_distance_m)
        return order if count is None else order[:count]

    def check(self, against: Formation | None = None) -> None:
        """Re-derive every number of the certificate from its data; raise if one differs.

        The formation it certifies is rebuilt from ``data["formation"]``; the method's
        re-check (installed by :mod:`formopt.certify`) verifies its own evidence (Lyapunov
        equations, matrix inequalities, L1 bounds) and re-derives radii, acceleration
        bounds and witnesses from it. Missing data fails the check. Floating-point
        checks: the exact-arithmetic ones are in ``verification/certify_recheck.py``.

        Parameters
        ----------
        against : Formation, optional
            When given, the certificate must also be for exactly this formation.

        Raises
        ------
        CertificationError
            If any field disagrees with its re-derivation or the evidence is missing.
        """
        raw = evidence(self, "formation")
        if against is not None and against.to_dict() != raw:
            fail(self, "the certificate is for another formation")
        try:
            formation = formation_from_mapping(raw, "certificate data 'formation'")
        except FormoptError as exc:
            fail(self, f"re-check data 'formation' is not a valid formation ({exc})")
        if formation.names != self.names or formation.mode != self.mode:
            fail(self, "names or mode differ from the certified formation's")
        if not _close(formation.offsets_from_leader(), self.offset_from_leader, 1e-12):
            fail(self, "offset_from_leader differs from the certified formation's")
        if not _close(formation.body_radii(), self.body_radius, 0.0):
            fail(self, "body_radius differs from the certified formation's")
        derived = _CHECKS[self.method](self, formation)
        for i in range(self.n):
            lb = self.lower_bound[i]
            if lb is not None and lb > self.radius[i] * (1 + 1e-12) + 1e-15:
                fail(self, f"robot {self.names[i]!r} witness {lb!r} exceeds radius "
                     f"{self.radius[i]!r}")
        if not _close(derived.radius, self.radius):
            bad = int(np.argmax(np.abs(np.asarray(derived.radius) - self.radius)))
            fail(self, f"robot {self.names[bad]!r}: radius {self.radius[bad]!r} != "
                 f"{float(derived.radius[bad])!r} re-derived from the data")
        if derived.lower_bound is None:
            if any(lb is not None for lb in self.lower_bound):
                fail(self, "the method gives no witness, yet lower_bound is set")
        elif None in self.lower_bound or not _close(derived.lower_bound, self.lower_bound):
            fail(self, "lower_bound differs from the witness bounds in the data")
        accel = _accel_bounds(formation, derived.v_bound)
        if not _close(accel, self.accel_bound):
            fail(self, "accel_bound differs from its re-derivation")
        if self.assumptions != _assumptions(derived.assumptions):
            fail(self, "assumptions differ from the method's")
        expected = pair_bounds(formation, self.radius, derived.pairs)
        if len(expected) != len(self.pairs):
            fail(self, f"expected {len(expected)} robot pairs, got {len(self.pairs)}")

        def table(pairs):
            keys = [(p.a, p.b, p.lower_bound is None) for p in pairs]
            nums = [(p.nominal_distance_m, p.radius, p.min_distance_m,
                     0.0 if p.lower_bound is None else p.lower_bound) for p in pairs]
            return keys, np.array(nums, dtype=float).reshape(-1, 4)

        (got_keys, got), (want_keys, want) = table(self.pairs), table(expected)
        if got_keys != want_keys or not _close(got, want):
            bad = next(q for q in range(len(got_keys)) if got_keys[q] != want_keys[q]
                       or not _close(got[q], want[q]))
            fail(self, f"pair {want_keys[bad][0]!r}-{want_keys[bad][1]!r} differs from its "
                 "re-derivation")
        if np.any(got[:, 3] > got[:, 1] * (1 + 1e-12)):
            fail(self, "a pair's witness exceeds its radius")


def pair_bounds(formation: Formation, radius, own: PairMap | None = None
                ) -> tuple[PairBound, ...]:
    """Every pair's :class:`PairBound`: ``own[(a, b)]`` where given, else the radii's sum.

    Parameters
    ----------
    formation : Formation
    radius : sequence of float
        The certified radius per robot (the leader's 0: pairs with the leader get the
        other robot's radius, which bounds ``y_b`` itself).
    own : mapping, optional
        ``(a, b) → (radius, lower_bound)`` for the pairs a method bounds itself.
    """
    n = formation.n
    D = formation.offsets_from_leader()
    body = formation.body_radii()
    rad = np.asarray(radius, dtype=float)
    ia, ib = np.triu_indices(n, 1)
    nominal = np.hypot(*(D[ia] - D[ib]).T) if n > 1 else np.zeros(0)
    pr = rad[ia] + rad[ib]
    lb: list[float | None] = [None] * len(ia)
    if own:
        where = {(a, b): k for k, (a, b) in enumerate(zip(ia.tolist(), ib.tolist(),
                                                           strict=True))}
        for key, (r, low) in own.items():
            pr[where[key]] = r
            lb[where[key]] = low
    gap = nominal - pr - body[ia] - body[ib]
    names = formation.names
    return tuple(PairBound(names[a], names[b], d, r, low, g) for a, b, d, r, low, g in zip(
        ia.tolist(), ib.tolist(), nominal.tolist(), pr.tolist(), lb, gap.tolist(),
        strict=True))


def _accel_bounds(formation: Formation, v_bound) -> np.ndarray:
    a_ff = formation.leader_accel_max if formation.mode == "broadcast" else 0.0
    accel = np.asarray(v_bound, dtype=float) + a_ff
    lead = formation.leader_index
    accel[lead] = formation.leader_accel_max + formation.robots[lead].disturbance
    return accel


def _assumptions(lines: tuple[str, str]) -> tuple[str, str, str]:
    return (lines[0], ACCEL_ASSUMPTION, lines[1])


def build_certificate(formation: Formation, method: str, radius, v_bound, *,
                      assumptions: tuple[str, str], data: Mapping[str, Any],
                      lower_bound=None, pairs: PairMap | None = None) -> Certificate:
    """The one way the methods assemble a :class:`Certificate`.

    Parameters
    ----------
    formation : Formation
    method : str
    radius : array-like (n,)
        Certified radius per robot, m.
    v_bound : array-like (n,)
        Per follower, a bound on its commanded acceleration without the broadcast
        feed-forward (``‖v_i‖``); the leader's entry is ignored. The builder adds the
        feed-forward and sets the leader's bound (:data:`ACCEL_DEFINITION`).
    assumptions : (str, str)
        The initial condition the method needs and how its radius is formed; the
        disturbance model (:data:`ACCEL_ASSUMPTION`) is inserted between them.
    data : mapping
        The method's re-check data (JSON-ready).
    lower_bound : array-like (n,), optional
        Witness deviations; ``None`` for a method without a witness.
    pairs : mapping, optional
        ``(a, b) → (radius, lower_bound)`` for the pairs the method bounds itself
        (:func:`pair_bounds`); the others get the sum of the two radii.
    """
    n = formation.n
    accel = _accel_bounds(formation, v_bound)
    return Certificate(
        method=method,
        mode=formation.mode,
        names=formation.names,
        radius=tuple(float(x) for x in radius),
        lower_bound=(None,) * n if lower_bound is None else tuple(float(x) for x in lower_bound),
        accel_bound=tuple(accel.tolist()),
        offset_from_leader=tuple(map(tuple, formation.offsets_from_leader().tolist())),
        body_radius=tuple(formation.body_radii().tolist()),
        assumptions=_assumptions(assumptions),
        pairs=pair_bounds(formation, radius, pairs),
        data={**data, "formation": formation.to_dict()},
    )


def require_separation(cert: Certificate) -> None:
    """Refuse a formation whose certified pairs may touch.

    Raises
    ------
    InfeasibleError
        Naming the pair with the smallest certified ``min_distance_m`` when it is
        negative (contact cannot be excluded), with the numbers and how many pairs.
    """
    touching = [p for p in cert.closest_pairs() if p.min_distance_m < 0]
    if not touching:
        return
    p = touching[0]
    others = len(touching) - 1
    more = f" ({others} more pair{'s' if others > 1 else ''} too)" if others else ""
    hint = "" if cert.method == "exact" else "; method exact bounds pairs more tightly"
    raise InfeasibleError(
        f"formation: robots {p.a!r} and {p.b!r} may touch{more}: certified min distance "
        f"{p.min_distance_m:.3f} m = nominal {p.nominal_distance_m:.3f} m - deviation "
        f"bound {p.radius:.3f} m ({cert.method}) - bodies; widen the spacing or lower the "
        f"disturbance bounds{hint}")
