"""The :class:`Certificate`: certified uncertainty regions and what is needed to re-check them."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from formopt.exceptions import CertificationError

__all__ = ["METHODS", "ACCEL_DEFINITION", "Certificate"]

METHODS = ("paper", "lemma", "ellipsoid", "exact")

ACCEL_DEFINITION = (
    "accel_bound[i] bounds the norm of robot i's total commanded acceleration u_i, "
    "disturbance w_i included; in broadcast mode it includes the feed-forward a_1 "
    "(<= leader_accel_max); the leader's is leader_accel_max + K_leader in both modes"
)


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
    data: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise CertificationError(
                f"certificate: method must be one of {', '.join(METHODS)}, got {self.method!r}"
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
                "certificate": certificate}

    def check(self) -> None:
        """Re-check the certificate's internal evidence; raise CertificationError if it fails.

        Common checks: the leader's radius is 0 and every witness deviation is at most
        the radius. Method-specific checks are in :mod:`formopt.certify.checks`.
        """
        for i in range(self.n):
            lb = self.lower_bound[i]
            if lb is not None and lb > self.radius[i] * (1 + 1e-12) + 1e-15:
                raise CertificationError(
                    f"certificate: robot {self.names[i]!r} witness {lb!r} exceeds radius "
                    f"{self.radius[i]!r}"
                )
        from formopt.certify.checks import check_data

        check_data(self)
