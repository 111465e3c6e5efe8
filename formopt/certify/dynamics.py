"""Error dynamics of a formation tree, per axis (paper Example 2.3, Remark 2.6).

Each follower ``i`` with parent ``p`` has the edge error ``e_i = r_i - r_p - d_i``.
With the PD edge controller ``u_i = -kp_i e_i - kd_i ė_i + w_i`` (plus the leader's
command ``a_1`` as feed-forward in broadcast mode),

    ë_i = -kp_i e_i - kd_i ė_i + w_i - v_p,

where ``v_p`` is the parent's acceleration *without* the feed-forward: for a follower
``v_p = -kp_p e_p - kd_p ė_p + w_p``; for the leader ``v_1 = a_1 + w_1`` in follow mode
and ``v_1 = w_1`` in broadcast mode (``a_1`` cancels in every edge). So there is one
disturbance channel per robot: the follower's ``w_i`` (bound ``K_i``) and the
leader's ``v_1`` (bound ``a_max + K_1`` in follow mode, ``K_1`` in broadcast mode).

The two axes obey the same scalar system with their own inputs, so the 2-D system is
``A ⊗ I₂``. That is why every certificate is computed on the scalar model: for any unit
direction ``n``, ``nᵀy`` is the scalar output driven by ``nᵀw_j`` with
``|nᵀw_j| ≤ ‖w_j‖ ≤ K_j``, and the scalar worst case is reached in 2-D by
``w_j = K_j σ_j(t) n``; hence the 2-D reachable set of ``y_i`` is a disc whose radius
is the scalar worst case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formopt.formation import Formation

__all__ = ["ErrorModel", "error_model", "error_dynamics", "channel_bounds"]


@dataclass(frozen=True)
class ErrorModel:
    """Scalar (per-axis) error dynamics ``ẋ = A x + B w``, ``z = C x + D w`` of a tree.

    Attributes
    ----------
    A, B : ndarray
        ``(2m, 2m)`` and ``(2m, n)``; states ``(e_k, ė_k)`` of the ``m`` followers in
        formation order; inputs: one channel per robot, in formation order.
    C, D : ndarray
        ``(2n, 2m)`` and ``(2n, n)``; rows ``0..n-1`` are the deviations ``y_i`` from the
        perfect-formation position relative to the leader (leader row zero), rows
        ``n..2n-1`` the accelerations ``v_i`` without the broadcast feed-forward.
    followers : tuple of int
        Robot index of each follower, in state order (state ``2q`` is ``e`` of follower q).
    bounds : ndarray
        ``(n,)`` bound of each input channel (m/s²).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    followers: tuple[int, ...]
    bounds: np.ndarray


def channel_bounds(formation: Formation) -> np.ndarray:
    """Bound on each robot's disturbance channel, ``(n,)``, m/s².

    The leader's channel is its acceleration ``v_1`` as seen by its children:
    ``a_max + K_1`` in follow mode, ``K_1`` in broadcast mode.
    """
    out = np.array([r.disturbance for r in formation.robots], dtype=float)
    if formation.mode == "follow":
        out[formation.leader_index] += formation.leader_accel_max
    return out


def error_model(formation: Formation) -> ErrorModel:
    """The scalar error dynamics of ``formation`` as NumPy matrices (see module doc)."""
    n = formation.n
    parents = formation.parent_indices
    followers = tuple(i for i in range(n) if parents[i] != -1)
    pos = {i: q for q, i in enumerate(followers)}
    m = len(followers)
    A = np.zeros((2 * m, 2 * m))
    B = np.zeros((2 * m, n))
    C = np.zeros((2 * n, 2 * m))
    D = np.zeros((2 * n, n))
    for q, i in enumerate(followers):
        r = formation.robots[i]
        A[2 * q, 2 * q + 1] = 1.0
        A[2 * q + 1, 2 * q] = -r.kp
        A[2 * q + 1, 2 * q + 1] = -r.kd
        B[2 * q + 1, i] += 1.0
        p = parents[i]
        B[2 * q + 1, p] -= 1.0  # the parent's channel enters through -v_p
        if parents[p] != -1:
            rp = formation.robots[p]
            qp = pos[p]
            # -v_p = kp_p e_p + kd_p ė_p - w_p (w_p already counted through B above)
            A[2 * q + 1, 2 * qp] += rp.kp
            A[2 * q + 1, 2 * qp + 1] += rp.kd
        for k in formation.path_to_leader(i):
            C[i, 2 * pos[k]] = 1.0
        C[n + i, 2 * q] = -r.kp
        C[n + i, 2 * q + 1] = -r.kd
        D[n + i, i] = 1.0
    D[n + formation.leader_index, formation.leader_index] = 1.0
    return ErrorModel(A, B, C, D, followers, channel_bounds(formation))


def error_dynamics(formation: Formation):
    """The formation's scalar error dynamics as a python-control ``StateSpace``.

    States ``e[name]``, ``edot[name]`` per follower; inputs ``w[name]`` per robot (the
    leader's is its acceleration channel, see :func:`channel_bounds`); outputs
    ``y[name]`` (deviation from the perfect-formation position relative to the leader)
    and ``v[name]`` (commanded acceleration without the broadcast feed-forward ``a_1``;
    in follow mode this is the whole commanded acceleration). The 2-D system is this
    one on each axis.
    """
    import control

    model = error_model(formation)
    names = formation.names
    states = [f"{s}[{names[i]}]" for i in model.followers for s in ("e", "edot")]
    return control.ss(
        model.A, model.B, model.C, model.D,
        inputs=[f"w[{x}]" for x in names],
        outputs=[f"y[{x}]" for x in names] + [f"v[{x}]" for x in names],
        states=states,
        name="formation_error",
    )
