"""The ``lemma`` method: Lemma 2.11's ``√N · M`` composition along each robot's path.

Lemma 2.11 bounds ``‖y_i‖ = ‖Σ_{k∈P_i} e_k‖ ≤ √N ‖x_P‖ ≤ √N · M`` where ``P_i`` is the
path of ``N`` edges from robot ``i`` to the leader and ``M`` an ISS bound on the stacked
edge states. We take ``M`` from the per-edge Example 2.10 argument (unrounded gains,
:func:`formopt.certify.paper.edge_gain`): ``‖x_k‖ ≤ γ_k U_k`` on every edge, so
``‖x_P‖ ≤ M = √(Σ_{k∈P_i} (γ_k U_k)²)``. The lemma's proof only needs ``M ≥ ‖x_P‖``, so
restricting ``M`` to the path (rather than the whole tree) is still Lemma 2.11.
"""

from __future__ import annotations

import math

import numpy as np

from formopt.certify.certificate import RTOL, Certificate, Derived, build_certificate, fail
from formopt.certify.paper import START_IN_LEVEL_SET, _gains, check_edges, edge_inputs
from formopt.formation import Formation

__all__ = ["certify_lemma", "check_lemma"]

_HOW = ("||y_i|| <= sqrt(N) * M with M = sqrt(sum over the path of "
        "(gain_unrounded * input_bound)^2), an ISS bound on the path's edge states")


def certify_lemma(formation: Formation) -> Certificate:
    """Radius ``√N_i · √(Σ_{k∈P_i} (γ_k U_k)²)`` per robot (Lemma 2.11)."""
    gains = _gains(formation)
    U, Bv = edge_inputs(formation, gains.__getitem__)
    iss = {i: g.gain * U[i] for i, g in gains.items()}
    radius = []
    per_robot = {}
    for i in range(formation.n):
        path = formation.path_to_leader(i)
        M = math.sqrt(sum(iss[k] ** 2 for k in path))
        radius.append(math.sqrt(len(path)) * M)
        if path:
            per_robot[formation.names[i]] = {"N": len(path), "M": M}
    data = {
        "edges": {formation.names[i]: {**g.to_dict(), "input_bound": float(U[i]),
                                       "iss_bound": float(iss[i])}
                  for i, g in gains.items()},
        "paths": per_robot,
    }
    return build_certificate(formation, "lemma", radius, Bv,
                             assumptions=(START_IN_LEVEL_SET, _HOW), data=data)


def check_lemma(cert: Certificate, formation: Formation) -> Derived:
    """Re-derive a ``lemma`` certificate's radii from its data (paper's edge checks + paths)."""
    entries, Bv = check_edges(cert, formation)
    iss = {i: float(e["gain_unrounded"]) * float(e["input_bound"]) for i, e in entries.items()}
    for i, e in entries.items():
        if not np.isclose(e.get("iss_bound", math.nan), iss[i], rtol=RTOL, atol=0):
            fail(cert, f"edge {formation.names[i]!r}: iss_bound != gain * input_bound")
    radius = []
    for i in range(formation.n):
        path = formation.path_to_leader(i)
        radius.append(math.sqrt(len(path)) * math.sqrt(sum(iss[k] ** 2 for k in path)))
    return Derived(np.array(radius), Bv, None, (START_IN_LEVEL_SET, _HOW))
