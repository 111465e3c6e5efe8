"""Adversarial falsification of certificates by closed-loop simulation.

The closed loop is simulated in absolute coordinates, straight from the control law of
DESIGN.md (``r̈_1 = a_1 + w_1``; ``r̈_i = -kp_i(r_i - r_p - d_i) - kd_i(ṙ_i - ṙ_p) + w_i``,
``+ a_1`` in broadcast mode), exactly for piecewise-constant inputs (matrix exponential
of the closed loop), sharing no code with :mod:`formopt.certify`. Disturbances:

* ``witness``: the ``exact`` certificate's bang-bang witness for one robot; its final
  deviation must equal the certificate's ``lower_bound``;
* ``bang-bang``: every channel at its bound, random direction, random switching times;
* ``random``: random magnitude ≤ bound and direction, piecewise constant.

Every run records ``max_t ‖y_i(t)‖ / radius_i``, ``max_t ‖y_a - y_b‖ / pair radius`` (the
pairs' own witnesses of ``exact`` too) and ``max_t ‖u_i(t)‖ / accel_bound_i``
per method; a ratio above 1 is a bug. Run ``python -m verification.falsify``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from formopt.certify import METHODS, Certificate, certify
from formopt.formation import Formation
from verification.cases import random_tree

__all__ = ["ClosedLoop", "witness_inputs", "pair_witness_inputs", "random_inputs", "falsify",
           "main"]


@dataclass
class ClosedLoop:
    """Per-axis closed loop ``ż = M z + N u``; ``z = (r̃, ṙ)``, ``r̃_i = r_i - D_i``.

    Inputs ``u = (a_1, w_1, ..., w_n)`` per axis.
    """

    formation: Formation

    def __post_init__(self) -> None:
        F = self.formation
        n = F.n
        M = np.zeros((2 * n, 2 * n))
        N = np.zeros((2 * n, n + 1))
        M[:n, n:] = np.eye(n)
        for i, r in enumerate(F.robots):
            N[n + i, 1 + i] = 1.0
            if r.parent is None:
                N[n + i, 0] = 1.0
                continue
            p = F.index(r.parent)
            M[n + i, i] -= r.kp
            M[n + i, p] += r.kp
            M[n + i, n + i] -= r.kd
            M[n + i, n + p] += r.kd
            if F.mode == "broadcast":
                N[n + i, 0] = 1.0
        self.M, self.N = M, N
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def _maps(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(dt, 12)
        if key not in self._cache:
            s, k = self.M.shape[0], self.N.shape[1]
            big = np.zeros((s + k, s + k))
            big[:s, :s], big[:s, s:] = self.M, self.N
            E = scipy.linalg.expm(big * dt)
            self._cache[key] = (E[:s, :s], E[:s, s:])
        return self._cache[key]

    def run(self, times: np.ndarray, inputs: np.ndarray, sample_dt: float = 0.02,
            pairs: bool = False):
        """Simulate from perfect formation at rest.

        ``inputs[k]`` (shape ``(n+1, 2)``) holds on ``[times[k], times[k+1]]``.
        Returns ``‖y_i‖`` and ``‖u_i‖`` (total acceleration) per sample, ``(steps, n)``
        each; with ``pairs`` also ``‖y_a - y_b‖`` per sample and pair ``a < b`` (triu
        order).
        """
        n = self.formation.n
        lead = self.formation.leader_index
        ia, ib = np.triu_indices(n, 1)
        z = np.zeros((2 * n, 2))
        ys, us, ps = [], [], []
        for k in range(len(times) - 1):
            span = times[k + 1] - times[k]
            if span <= 0:
                continue
            steps = max(1, int(np.ceil(span / sample_dt)))
            E, G = self._maps(span / steps)
            u = inputs[k]
            for _ in range(steps):
                acc = self.M[n:] @ z + self.N[n:] @ u
                us.append(np.linalg.norm(acc, axis=1))
                z = E @ z + G @ u
                y = z[:n] - z[lead]
                ys.append(np.linalg.norm(y, axis=1))
                if pairs:
                    ps.append(np.linalg.norm(y[ia] - y[ib], axis=1))
        if pairs:
            return np.array(ys), np.array(us), np.array(ps).reshape(len(ys), len(ia))
        return np.array(ys), np.array(us)

    def final_deviation(self, times: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """``y_i(T)`` (2-D vectors) at the last time, exact."""
        n = self.formation.n
        z = np.zeros((2 * n, 2))
        for k in range(len(times) - 1):
            span = times[k + 1] - times[k]
            if span > 0:
                E, G = self._maps(span)
                z = E @ z + G @ inputs[k]
        return z[:n] - z[self.formation.leader_index]


def witness_inputs(formation: Formation, cert: Certificate, robot: str,
                   rng: np.random.Generator):
    """Piecewise-constant inputs realising an ``exact`` certificate's witness for ``robot``."""
    wit = cert.data["witness"]
    return _entry_inputs(formation, float(wit["horizon_s"]), wit["robots"][robot], rng)


def pair_witness_inputs(formation: Formation, cert: Certificate, a: str, b: str,
                        rng: np.random.Generator):
    """Inputs realising an ``exact`` certificate's witness for the pair ``(a, b)``.

    Applied from perfect formation at rest, ``(y_a - y_b)(T)`` in the witness direction
    must equal the pair's ``lower_bound``.
    """
    wit = cert.data["pair_witness"]
    entry = next(e for e in wit["pairs"] if (e["a"], e["b"]) == (a, b))
    return _entry_inputs(formation, float(wit["horizon_s"]), entry, rng)


def _entry_inputs(formation: Formation, T: float, entry: dict, rng: np.random.Generator):
    direction = np.asarray(entry["direction"], dtype=float)
    cuts = {0.0, T}
    for ch in entry["channels"]:
        for t0, t1, _ in ch["segments"]:
            cuts.update((float(t0), float(t1)))
    times = np.array(sorted(cuts))
    n = formation.n
    lead = formation.leader_index
    a_max = formation.leader_accel_max
    K_lead = formation.robots[lead].disturbance
    inputs = np.zeros((len(times) - 1, n + 1, 2))
    mids = 0.5 * (times[1:] + times[:-1])
    if formation.mode == "broadcast":
        # a_1 cancels in every edge: drive it arbitrarily to exercise the feed-forward
        ang = rng.uniform(0, 2 * np.pi, len(mids))
        inputs[:, 0] = a_max * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for ch in entry["channels"]:
        j = formation.index(ch["robot"])
        for t0, t1, s in ch["segments"]:
            sel = (mids > t0) & (mids < t1)
            if j == lead and formation.mode == "follow":
                inputs[sel, 0] = s * a_max * direction
                inputs[sel, 1 + j] = s * K_lead * direction
            else:
                inputs[sel, 1 + j] = s * ch["bound"] * direction
    return times, inputs


def random_inputs(formation: Formation, rng: np.random.Generator, *, duration: float,
                  kind: str, switch_s: float):
    """Bang-bang (at the bounds) or random bounded piecewise-constant disturbances."""
    count = int(duration / switch_s) + 1
    times = np.concatenate([[0.0], np.sort(rng.uniform(0, duration, count - 1)), [duration]])
    n = formation.n
    bounds = np.array([formation.leader_accel_max] + [r.disturbance for r in formation.robots])
    ang = rng.uniform(0, 2 * np.pi, (count, n + 1))
    if kind == "bang-bang":
        # a few fixed directions flipped in sign: the extreme points that matter most
        base = rng.uniform(0, 2 * np.pi, n + 1)
        ang = base[None, :] + np.pi * rng.integers(0, 2, (count, n + 1))
        mag = np.ones((count, n + 1))
    else:
        mag = rng.uniform(0, 1, (count, n + 1)) ** 0.5
    vec = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * (mag * bounds)[..., None]
    return times, vec


def falsify(formation: Formation, rng: np.random.Generator, *, runs: int = 3,
            duration: float = 40.0, methods=METHODS) -> dict:
    """Largest ``deviation / radius``, ``accel / accel_bound`` and pair ``‖y_a - y_b‖ /
    pair radius`` per method, over all runs.

    Also checks that every witness (robots' and pairs') reaches its ``lower_bound``
    (``witness_error``, the largest relative mismatch).
    """
    loop = ClosedLoop(formation)
    certs = {m: certify(formation, m) for m in methods}
    exact = certs.get("exact") or certify(formation, "exact")
    followers = [i for i in range(formation.n) if formation.parent_indices[i] != -1]
    dev = np.zeros(formation.n)
    acc = np.zeros(formation.n)
    pair_dev = np.zeros(len(exact.pairs))
    witness_error = 0.0
    idx = {x: i for i, x in enumerate(formation.names)}
    slow = min(min(formation.robots[i].kd, np.sqrt(formation.robots[i].kp)) for i in followers)
    for i in followers:
        name = formation.names[i]
        times, inputs = witness_inputs(formation, exact, name, rng)
        y, u, pd = loop.run(times, inputs, pairs=True)
        dev = np.maximum(dev, y.max(axis=0))
        acc = np.maximum(acc, u.max(axis=0))
        pair_dev = np.maximum(pair_dev, pd.max(axis=0, initial=0.0))
        final = np.linalg.norm(loop.final_deviation(times, inputs)[i])
        lb = exact.lower_bound[i]
        if lb > 0:
            witness_error = max(witness_error, abs(final - lb) / lb)
    for w in exact.data.get("pair_witness", {}).get("pairs", []):
        times, inputs = pair_witness_inputs(formation, exact, w["a"], w["b"], rng)
        y, u, pd = loop.run(times, inputs, pairs=True)
        dev = np.maximum(dev, y.max(axis=0))
        acc = np.maximum(acc, u.max(axis=0))
        pair_dev = np.maximum(pair_dev, pd.max(axis=0, initial=0.0))
        yf = loop.final_deviation(times, inputs)
        final = float(np.linalg.norm(yf[idx[w["a"]]] - yf[idx[w["b"]]]))
        lb = next(p.lower_bound for p in exact.pairs if (p.a, p.b) == (w["a"], w["b"]))
        if lb > 0:
            witness_error = max(witness_error, abs(final - lb) / lb)
    for kind in ("bang-bang", "random"):
        for _ in range(runs):
            times, inputs = random_inputs(formation, rng, duration=duration, kind=kind,
                                          switch_s=float(rng.uniform(0.3, 3.0)) / slow)
            y, u, pd = loop.run(times, inputs, pairs=True)
            dev = np.maximum(dev, y.max(axis=0))
            acc = np.maximum(acc, u.max(axis=0))
            pair_dev = np.maximum(pair_dev, pd.max(axis=0, initial=0.0))
    out = {"witness_error": witness_error}
    for m, c in certs.items():
        r = np.array(c.radius)
        a = np.array(c.accel_bound)
        out[m] = {
            "max_dev_ratio": float(max(dev[i] / r[i] for i in followers if r[i] > 0)),
            # the leader's bound a_max + K_1 is met with equality by construction
            "max_accel_ratio": float(max(acc[i] / a[i] for i in followers)),
            "max_pair_ratio": float(max((d / p.radius for d, p in zip(pair_dev, c.pairs,
                                                                      strict=True)
                                         if p.radius > 0), default=0.0)),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """Falsify on random trees (both modes); print the worst ratios; exit 1 on excess."""
    trees = int(argv[0]) if argv else 12
    rng = np.random.default_rng(2026)
    worst = {m: [0.0, 0.0, 0.0] for m in METHODS}
    worst_witness = 0.0
    for seed in range(trees):
        n = int(rng.integers(2, 7))
        for mode in ("follow", "broadcast"):
            f = replace(random_tree(n, seed), mode=mode)
            res = falsify(f, rng)
            worst_witness = max(worst_witness, res["witness_error"])
            for m in METHODS:
                worst[m][0] = max(worst[m][0], res[m]["max_dev_ratio"])
                worst[m][1] = max(worst[m][1], res[m]["max_accel_ratio"])
                worst[m][2] = max(worst[m][2], res[m]["max_pair_ratio"])
    print(f"{trees} random trees x 2 modes; witness vs lower_bound: max rel. error "
          f"{worst_witness:.1e}")
    print("| method | max deviation / radius | max accel / accel_bound | max pair deviation / "
          "pair radius |")
    print("|---|---|---|---|")
    for m in METHODS:
        print(f"| {m} | {worst[m][0]:.6f} | {worst[m][1]:.6f} | {worst[m][2]:.6f} |")
    bad = any(max(v) > 1 for v in worst.values()) or worst_witness > 1e-6
    print("EXCESS FOUND: a bug" if bad else "no excess found")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
