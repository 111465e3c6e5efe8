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

from formopt.exceptions import CertificationError
from formopt.formation import Formation

__all__ = ["ErrorModel", "error_model", "error_dynamics", "channel_bounds", "EdgeForest",
           "tree_edges", "signature_trie"]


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


@dataclass(frozen=True)
class EdgeForest:
    """A forest of PD edges driven by input columns: the real tree or its signature trie.

    Edge ``q`` has gains ``(kp[q], kd[q])`` and parent edge ``parent[q]`` (``-1``: its
    parent is the leader, or the trie's virtual root). ``B`` is ``(2M, C)``; ``reach[q, c]``
    says column ``c`` drives edge ``q``. Outputs: ``y`` of an edge sums ``e`` over its
    path to a root, ``v`` is ``-kp e - kd ė`` (feed-through excluded).
    """

    kp: np.ndarray
    kd: np.ndarray
    parent: np.ndarray
    B: np.ndarray
    reach: np.ndarray

    def __post_init__(self) -> None:
        M = len(self.kp)
        ok = (len(self.kd) == M and len(self.parent) == M and self.B.shape[0] == 2 * M
              and self.reach.shape == (M, self.B.shape[1])
              and all(-1 <= int(p) < M and p != q for q, p in enumerate(self.parent)))
        if not ok:
            raise CertificationError(
                f"EdgeForest: expected {M} edges with parents in -1..{M - 1}, B of "
                f"{2 * M} rows and reach of shape ({M}, columns); got parents "
                f"{list(self.parent)[:8]}..., B {self.B.shape}, reach {self.reach.shape}")

    @property
    def size(self) -> int:
        """Number of edges ``M``."""
        return len(self.kp)

    def path(self) -> np.ndarray:
        """``path[a, q]``: edge ``q`` is edge ``a`` or one of its ancestors."""
        M = self.size
        out = np.zeros((M, M))
        for a in range(M):
            q = a
            while q != -1:
                out[a, q] = 1.0
                q = int(self.parent[q])
        return out

    def matrix(self) -> np.ndarray:
        """The ``(2M, 2M)`` state matrix (states ``(e, ė)`` per edge)."""
        M = self.size
        A = np.zeros((2 * M, 2 * M))
        for q in range(M):
            A[2 * q, 2 * q + 1] = 1.0
            A[2 * q + 1, 2 * q] = -self.kp[q]
            A[2 * q + 1, 2 * q + 1] = -self.kd[q]
            p = int(self.parent[q])
            if p != -1:
                # -v_p = kp_p e_p + kd_p ė_p - w_p (w_p is in B)
                A[2 * q + 1, 2 * p] += self.kp[p]
                A[2 * q + 1, 2 * p + 1] += self.kd[p]
        return A

    def rows(self, path: np.ndarray) -> np.ndarray:
        """Output rows: ``y`` of every edge, then ``v`` of every edge, ``(2M, 2M)``."""
        M = self.size
        y = np.zeros((M, 2 * M))
        y[:, 0::2] = path
        v = np.zeros((M, 2 * M))
        v[np.arange(M), 2 * np.arange(M)] = -self.kp
        v[np.arange(M), 2 * np.arange(M) + 1] = -self.kd
        return np.concatenate([y, v])


def tree_edges(formation: Formation, model: ErrorModel) -> EdgeForest:
    """The formation's followers as edges, one input column per robot."""
    f = model.followers
    pos = {i: q for q, i in enumerate(f)}
    parents = formation.parent_indices
    parent = np.array([pos.get(parents[i], -1) for i in f], dtype=int)
    reach = np.zeros((len(f), formation.n))  # robot j is follower q or an ancestor
    for q, i in enumerate(f):
        j = i
        while j != -1:
            reach[q, j] = 1.0
            j = parents[j]
    kp = np.array([formation.robots[i].kp for i in f], dtype=float)
    kd = np.array([formation.robots[i].kd for i in f], dtype=float)
    return EdgeForest(kp, kd, parent, model.B, reach)


def signature_trie(formation: Formation, model: ErrorModel):
    """The trie of gain signatures and the signature of every (follower, channel) pair.

    With only channel ``j`` active, ``y_j = G_j w_j`` and below ``j`` each child ``c``
    obeys ``y_c = H_c y_p`` (``G = 1/(s² + kd s + kp)``, ``H = (kd s + kp) G``): the
    response of ``y_i`` depends only on the gains from ``j``'s edge down to ``i``. The
    leader's channel enters ``-G_c`` at each child ``c`` of the leader, then the same
    recursion. So the signature is (kind, ordered gains from the entry edge to ``i``),
    compared with exact float equality; signatures sharing a prefix share the prefix's
    states, which makes them a trie. All tries are driven by ONE input column (their
    states are disjoint), so the whole computation is one impulse response.

    Returns
    -------
    edges : EdgeForest
        The trie, one column.
    sig : ndarray, (m, n) int
        Trie node of each (follower q, channel j) pair, ``-1`` if ``j`` does not reach q.
    """
    f = model.followers
    pos = {i: q for q, i in enumerate(f)}
    parents = formation.parent_indices
    leader = formation.leader_index
    n, m = formation.n, len(f)
    sig = -np.ones((m, n), dtype=int)
    nodes: dict[tuple, int] = {}
    kp: list[float] = []
    kd: list[float] = []
    parent: list[int] = []
    entry: list[str] = []

    def node(key: tuple, par: int, gains: tuple[float, float], kind: str) -> int:
        s = nodes.get(key)
        if s is None:
            s = nodes[key] = len(kp)
            kp.append(gains[0])
            kd.append(gains[1])
            parent.append(par)
            entry.append(kind)
        return s

    for i in formation.topological_order():
        p = parents[i]
        if p == -1:
            continue
        q = pos[i]
        r = formation.robots[i]
        gains = (float(r.kp), float(r.kd))
        j = i
        while j != -1:
            if j == i:
                s = node(("F", gains), -1, gains, "F")
            elif j == leader and p == leader:
                s = node(("L", gains), -1, gains, "L")
            else:
                ps = int(sig[pos[p], j])
                s = node((ps, gains), ps, gains, "")
            sig[q, j] = s
            j = parents[j]
    M = len(kp)
    B = np.zeros((2 * M, 1))
    par = np.array(parent, dtype=int)
    for s in range(M):
        if entry[s] == "F":
            B[2 * s + 1, 0] += 1.0
        elif entry[s] == "L":
            B[2 * s + 1, 0] -= 1.0
        if par[s] != -1 and entry[par[s]] == "F":
            B[2 * s + 1, 0] -= 1.0  # the entry robot's w_j reaches its children via -v_j
    edges = EdgeForest(np.array(kp), np.array(kd), par, B, np.ones((M, 1)))
    return edges, sig
