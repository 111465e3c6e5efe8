"""Certified uncertainty regions when the offsets turn and scale: ``d_i = s R(θ) d_i⁰``.

The follower law of :mod:`formopt.dynamics` is
``u_i = -kp_i (r_i - r_p - d_i) - kd_i (ṙ_i - ṙ_p) + w_i`` (+ ``a_1`` in broadcast
mode): the damping acts on the raw relative velocity. With a time-varying ``d_i`` the
edge error ``e_i = r_i - r_p - d_i`` obeys

    ë_i = -kp_i e_i - kd_i ė_i + (w_i - kd_i ḋ_i) - v_p - d̈_i,
    v_i = -kp_i e_i - kd_i ė_i + (w_i - kd_i ḋ_i),

so ``ḋ_i`` enters exactly where ``w_i`` does (channel bound ``K_i + kd_i Ḋ_i``) and
``d̈_i`` is a new input on edge ``i`` alone, without feed-through into ``v_i``
(bound ``D̈_i``). :func:`offset_rate_bounds` bounds both from the heading and scale
limits; the ``exact`` method's proven L1 machinery (:mod:`formopt.certify.exact`) then
bounds ``y_i = Σ_path e_k`` — the deviation from the rotated, scaled perfect position —
over both sets of inputs. Only ``exact`` is supported: the other methods'
Lyapunov arguments assume one channel per robot with feed-through; they are refused
with a clear message rather than stretched. Theory: ``docs/theory/rotation.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse

from formopt.certify import certify
from formopt.certify.certificate import Certificate
from formopt.certify.dynamics import EdgeForest, channel_bounds, error_model, tree_edges
from formopt.certify.exact import _STEP, _TAIL_RTOL, _l1_core, edge_l1
from formopt.exceptions import CertificationError, InfeasibleError
from formopt.flo import Disc
from formopt.formation import Formation, formation_from_mapping
from formopt.rotation.motion import FormationMotion

__all__ = ["offset_rate_bounds", "RotatingCertificate", "certify_rotating",
           "rotation_matrix", "HOW"]

HOW = ("radius = sum over channels of (channel bound) * (proven upper bound on the L1 "
       "norm of its impulse response to y_i); channels: w_j - kd_j*ddot_j (bound "
       "K_j + kd_j*|ddot_j|max) and the edge-local offset acceleration d2dot_j (bound "
       "|d2dot_j|max), bounded from the heading and scale limits")
ASSUMES = ("the formation starts in perfect formation at rest (e_i = 0, de_i/dt = 0); "
           "heading and scale obey the [formation_motion] limits; ||a_1|| <= "
           "leader_accel_max and ||w_i(t)|| <= K_i")


def rotation_matrix(theta: float) -> np.ndarray:
    """``R(θ)``, counter-clockwise."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def offset_rate_bounds(norm_d0: float, motion: FormationMotion) -> tuple[float, float]:
    """Bounds on ``‖ḋ‖`` and ``‖d̈‖`` for ``d = s R(θ) d⁰`` under ``motion``'s limits.

    ``ḋ = R (ṡ I + s ω J) d⁰`` and ``d̈ = R ((s̈ - s ω²) I + (2 ṡ ω + s α) J) d⁰``
    (``J`` the quarter turn, ``Jd ⊥ d``), hence
    ``‖ḋ‖ = √(ṡ² + s²ω²) ‖d⁰‖`` and ``‖d̈‖ = √((s̈ - sω²)² + (2ṡω + sα)²) ‖d⁰‖``,
    each bounded by its value at the limits (``|s̈ - sω²| <= s̈_max + s_max ω_max²``).
    """
    w, a = motion.heading_rate_max, motion.heading_accel_max
    sd, sdd, smax = motion.scale_rate_max, motion.scale_accel_max, motion.scale[1]
    d1 = math.hypot(sd, smax * w) * norm_d0
    d2 = math.hypot(sdd + smax * w * w, 2 * sd * w + smax * a) * norm_d0
    return d1, d2


def _extended(formation: Formation, motion: FormationMotion):
    """The tree with one extra input column per follower (its ``d̈``) and all bounds."""
    model = error_model(formation)
    tree = tree_edges(formation, model)
    f = model.followers
    m = len(f)
    K = channel_bounds(formation)
    d1 = np.zeros(formation.n)
    d2 = np.zeros(m)
    for q, i in enumerate(f):
        r = formation.robots[i]
        a, b = offset_rate_bounds(math.hypot(*r.offset), motion)
        d1[i], d2[q] = a, b
        K[i] += r.kd * a
    Bdd = np.zeros((2 * m, m))
    Bdd[2 * np.arange(m) + 1, np.arange(m)] = -1.0  # ë_q gets -d̈_q, nothing else
    # column q drives edge q and its descendants: path[a, q] = q is a or an ancestor
    reach = np.hstack([tree.reach, tree.path()])
    edges = EdgeForest(tree.kp, tree.kd, tree.parent, np.hstack([tree.B, Bdd]), reach)
    return model, edges, np.concatenate([K, d2]), d1, d2


@dataclass(frozen=True)
class RotatingCertificate:
    """Certified regions of a formation whose offsets turn and scale (``exact`` method).

    The region of robot ``i`` at heading ``θ`` and scale ``s`` is the closed disc of
    radius ``radius[i]`` (+ body) centred at ``leader + s R(θ) D_i⁰``.

    Attributes
    ----------
    names, mode : as in :class:`~formopt.certify.Certificate`
    radius, lower_bound, accel_bound, body_radius : tuple of float
        ``lower_bound``: the fixed-shape witness (holding the heading still is admissible).
    offset_from_leader : tuple of (float, float)
        ``D_i⁰`` (heading 0, scale 1).
    offset_rate, offset_accel : tuple of float
        Bounds on ``‖Ḋ‖`` of each edge offset and on ``‖d̈‖`` (0 for the leader).
    motion : FormationMotion
    fixed : Certificate
        The ``exact`` certificate of the same formation with fixed offsets.
    data : dict
        Re-check data: formation, L1 tables of both input sets.
    """

    names: tuple[str, ...]
    mode: str
    radius: tuple[float, ...]
    lower_bound: tuple[float, ...]
    accel_bound: tuple[float, ...]
    offset_from_leader: tuple[tuple[float, float], ...]
    body_radius: tuple[float, ...]
    offset_rate: tuple[float, ...]
    offset_accel: tuple[float, ...]
    motion: FormationMotion
    fixed: Certificate
    method: str = "exact"
    assumptions: tuple[str, ...] = (ASSUMES, HOW)
    data: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.names)

    def regions(self, heading: float = 0.0, scale: float = 1.0) -> tuple[Disc, ...]:
        """Discs (UR radius + body) relative to the leader at ``heading`` (rad), ``scale``."""
        R = scale * rotation_matrix(heading)
        return tuple(Disc(tuple((R @ np.asarray(o)).tolist()), r + b) for o, r, b in
                     zip(self.offset_from_leader, self.radius, self.body_radius, strict=True))

    def min_pair_distance(self) -> tuple[float, str, str]:
        """Smallest certified body distance over all pairs, all headings, all scales.

        Rotation keeps ``‖D_a - D_b‖``; scale multiplies it by at least ``s_min``.
        """
        D = np.asarray(self.offset_from_leader)
        rad, body = np.asarray(self.radius), np.asarray(self.body_radius)
        best = (math.inf, "", "")
        for a in range(self.n):
            for b in range(a + 1, self.n):
                d = (self.motion.scale[0] * float(np.hypot(*(D[a] - D[b])))
                     - rad[a] - rad[b] - body[a] - body[b])
                best = min(best, (d, self.names[a], self.names[b]))
        return best

    def require_separation(self) -> None:
        """Refuse a formation whose robots may touch at some heading or scale.

        Raises
        ------
        InfeasibleError
        """
        d, a, b = self.min_pair_distance()
        if d < 0:
            raise InfeasibleError(
                f"formation: robots {a!r} and {b!r} may touch while turning/scaling: "
                f"certified min distance {d:.3f} m at scale {self.motion.scale[0]}; lower "
                "the heading/scale limits, raise s_min or widen the spacing")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the ``formopt certify --json`` shape plus the motion)."""
        robots = [{"name": self.names[i], "radius": self.radius[i],
                   "fixed_radius": self.fixed.radius[i], "lower_bound": self.lower_bound[i],
                   "offset_from_leader": list(self.offset_from_leader[i]),
                   "body_radius": self.body_radius[i], "accel_bound": self.accel_bound[i],
                   "offset_rate_bound": self.offset_rate[i],
                   "offset_accel_bound": self.offset_accel[i]} for i in range(self.n)]
        return {"method": "exact", "mode": self.mode, "motion": self.motion.to_dict(),
                "robots": robots, "certificate": {"assumptions": list(self.assumptions),
                                                  **self.data}}

    def check(self) -> None:
        """Re-derive radii and acceleration bounds from the stored L1 tables.

        Channel bounds are recomputed from the formation and the motion limits; each
        table entry must be ``0 <= lower <= upper``; the own-``d̈`` response of each
        follower (``1/(s² + kd s + kp)``) must bracket its closed form.

        Raises
        ------
        CertificationError
        """
        formation = formation_from_mapping(self.data["formation"], "certificate formation")
        model, edges, bounds, d1, d2 = _extended(formation, self.motion)
        f = model.followers
        m, n = len(f), formation.n
        tables = self.data["l1_bounds"], self.data["accel_l1_bounds"]
        lead = formation.leader_index
        for q, i in enumerate(f):
            name = formation.names[i]
            ys = []
            for table in tables:
                per = table.get(name)
                if per is None:
                    raise CertificationError(f"rotating certificate: no L1 bounds for {name!r}")
                up = 0.0
                for c in range(n + m):
                    reaches = edges.reach[q, c] > 0
                    key = _column_name(formation, f, c)
                    got = per.get(key)
                    if not reaches:
                        if got is not None:
                            raise CertificationError(f"rotating certificate: {name!r} lists "
                                                     f"channel {key!r}, which cannot reach it")
                        continue
                    if c == lead and bounds[c] == 0 and got is None:
                        continue
                    if got is None or not 0 <= got[0] <= got[1]:
                        raise CertificationError(f"rotating certificate: {name!r} channel "
                                                 f"{key!r}: bad L1 bounds {got!r}")
                    up += bounds[c] * got[1]
                ys.append(up)
            own = tables[0][name][f"ddot[{name}]"]
            true = edge_l1(formation.robots[i].kp, formation.robots[i].kd)
            if not own[0] * (1 - 1e-9) <= true <= own[1] * (1 + 1e-9):
                raise CertificationError(f"rotating certificate: {name!r} own d2dot bounds "
                                         f"{own} miss the closed form {true!r}")
            if not math.isclose(ys[0], self.radius[i], rel_tol=1e-9, abs_tol=1e-15):
                raise CertificationError(f"rotating certificate: {name!r} radius "
                                         f"{self.radius[i]!r} != re-derived {ys[0]!r}")
            accel = ys[1] + bounds[i] + (formation.leader_accel_max
                                         if formation.mode == "broadcast" else 0.0)
            if not math.isclose(accel, self.accel_bound[i], rel_tol=1e-9, abs_tol=1e-15):
                raise CertificationError(f"rotating certificate: {name!r} accel_bound "
                                         f"{self.accel_bound[i]!r} != re-derived {accel!r}")
            if self.lower_bound[i] > self.radius[i] * (1 + 1e-9):
                raise CertificationError(f"rotating certificate: {name!r} witness exceeds "
                                         "its radius")
        if not np.allclose(d1, self.offset_rate) or not np.allclose(
                _per_robot(formation, f, d2), self.offset_accel):
            raise CertificationError("rotating certificate: offset rate bounds differ from "
                                     "their re-derivation")


def _column_name(formation: Formation, f: tuple[int, ...], c: int) -> str:
    n = formation.n
    return formation.names[c] if c < n else f"ddot[{formation.names[f[c - n]]}]"


def _per_robot(formation: Formation, f: tuple[int, ...], vals: np.ndarray) -> np.ndarray:
    out = np.zeros(formation.n)
    out[list(f)] = vals
    return out


def certify_rotating(formation: Formation, motion: FormationMotion, method: str = "exact",
                     *, rtol: float = 1e-3) -> RotatingCertificate:
    """Certified regions of ``formation`` while it turns and scales within ``motion``.

    Parameters
    ----------
    formation : Formation
    motion : FormationMotion
    method : str
        Only ``"exact"`` can bound the offset-acceleration inputs; any other method is
        refused when the offsets move.
    rtol : float
        Step refinement target for the fixed-shape part (the upper bounds are proven
        for any step).

    Raises
    ------
    CertificationError
        A method other than ``exact`` for moving offsets, or the exact method failing.
    """
    if method != "exact":
        raise CertificationError(
            f"certify: method {method!r} cannot certify a rotating or scaling formation "
            "(the offset acceleration d2dot_i enters each edge without feed-through, which "
            "only the exact method bounds); use method = \"exact\"")
    fixed = certify(formation, "exact")
    model, edges, bounds, d1, d2 = _extended(formation, motion)
    f = model.followers
    n, m = formation.n, len(f)
    names = formation.names
    radius = np.zeros(n)
    accel = np.array(fixed.accel_bound, dtype=float)
    data: dict[str, Any] = {"formation": formation.to_dict(), "motion": motion.to_dict()}
    if m:
        ridx, cidx = np.nonzero(np.concatenate([edges.reach, edges.reach]) > 0)
        group = scipy.sparse.csr_matrix((bounds[cidx], (ridx, np.arange(len(ridx)))),
                                        shape=(2 * m, len(ridx)))
        step = _STEP
        for _ in range(4):
            core = _l1_core(edges, group, step=step, tail_rtol=_TAIL_RTOL, horizon_max_s=None)
            lo = np.zeros((2 * m, n + m))
            up = np.zeros((2 * m, n + m))
            lo[ridx, cidx], up[ridx, cidx] = core["lower"], core["upper"]
            up_y, lo_y = up[:m] @ bounds, lo[:m] @ bounds
            if np.all(up_y - lo_y <= rtol * lo_y + 1e-300):
                break
            step /= 2
        fi = list(f)
        radius[fi] = up_y
        ff = formation.leader_accel_max if formation.mode == "broadcast" else 0.0
        accel[fi] = up[m:] @ bounds + bounds[fi] + ff
        tables = []
        for rows in (slice(0, m), slice(m, 2 * m)):
            lo_l, up_l = lo[rows].tolist(), up[rows].tolist()
            tables.append({names[i]: {_column_name(formation, f, c): [lo_l[q][c], up_l[q][c]]
                                      for c in range(n + m) if edges.reach[q, c] > 0
                                      and not (c == formation.leader_index and bounds[c] == 0)}
                           for q, i in enumerate(f)})
        data.update(l1_bounds=tables[0], accel_l1_bounds=tables[1],
                    channel_bounds={_column_name(formation, f, c): float(bounds[c])
                                    for c in range(n + m)},
                    dt_s=core["dt"], horizon_s=core["horizon"])
    # the fixed-shape witness stays admissible: holding heading and scale is allowed
    lower = tuple(float(x) if x is not None else 0.0 for x in fixed.lower_bound)
    return RotatingCertificate(
        names=names, mode=formation.mode, radius=tuple(radius.tolist()), lower_bound=lower,
        accel_bound=tuple(accel.tolist()),
        offset_from_leader=fixed.offset_from_leader, body_radius=fixed.body_radius,
        offset_rate=tuple(d1.tolist()), offset_accel=tuple(_per_robot(formation, f, d2).tolist()),
        motion=motion, fixed=fixed, data=data)
