"""Discrete planner over the lifted maps: leader acceleration, angular acceleration
of the formation and scale acceleration, with braking of all three.

Each control period the planner samples commands ``(a, α, s̈)`` held for one period
``T``, each followed by braking to rest (translation at ``a_max`` against the velocity,
rotation at ``α_max`` against ``ω``, scale at ``s̈_max`` against ``ṡ``). A candidate is
admissible when its whole path — every pose ``(x, y, θ, s)`` of the period and of the
braking — is free in the lifted FLO (checked on sub-steps, each sub-step's swept box of
cells in every bin its heading and scale range may touch) and its value at rest is not
above the current one. With ``V = ½‖ṙ‖² + ½ c_θ ω² + ½ c_s ṡ² + (kp/2) NF(x, y, θ, s)``
evaluated at the plan's rest pose (where the kinetic terms vanish), continuing to brake
along the previous plan is always admissible: it is the previous plan's own, already
checked tail, with the same rest pose, so ``V`` never increases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formopt.exceptions import InfeasibleError
from formopt.rotation.lifted_nf import LiftedNF
from formopt.rotation.motion import FormationMotion

__all__ = ["RotatingPlanner", "Plan", "Pose", "braking_profile", "saturation_time"]


@dataclass(frozen=True)
class Pose:
    """Leader state with the formation's heading and scale and their rates."""

    p: np.ndarray
    v: np.ndarray
    theta: float
    omega: float
    s: float
    sdot: float


def saturation_time(v0: np.ndarray, a: np.ndarray, hold: np.ndarray, v_lim: float
                    ) -> np.ndarray:
    """When ``‖v0 + a t‖`` reaches ``v_lim`` within ``[0, hold]`` (``hold`` if never).

    Vectorised over the leading axis (``v0, a``: (m, d); ``hold``: (m,)). The speed
    along a line is convex in ``t``, so with ``‖v0‖ <= v_lim`` there is at most one
    crossing, the larger root of ``‖a‖²t² + 2(v0·a)t + ‖v0‖² - v_lim² = 0``.
    """
    v0, a = np.atleast_2d(v0), np.atleast_2d(a)
    aa = (a * a).sum(axis=1)
    va = (v0 * a).sum(axis=1)
    vv = (v0 * v0).sum(axis=1)
    end = v0 + a * hold[:, None]
    over = (end * end).sum(axis=1) > v_lim * v_lim
    disc = np.maximum(va * va - aa * (vv - v_lim * v_lim), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        root = (-va + np.sqrt(disc)) / aa
    return np.where(over & (aa > 0), np.clip(root, 0.0, hold), hold)


def braking_profile(x0, v0, a, T: float, a_max: float, t: np.ndarray,
                    v_lim: float = math.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at times ``t`` of: ``a`` for ``T`` (coasting
    once the speed reaches ``v_lim``), then braking at ``a_max`` against the velocity
    until rest. ``x0, v0, a``: shape (d,); returns arrays (len(t), d).
    """
    x0, v0, a = (np.atleast_1d(np.asarray(z, dtype=float)) for z in (x0, v0, a))
    t = np.asarray(t, dtype=float)[:, None]
    ts = float(saturation_time(v0, a, np.array([T]), v_lim)[0]) if math.isfinite(v_lim) else T
    vs = v0 + a * ts
    xs = x0 + v0 * ts + 0.5 * a * ts * ts
    v1 = vs
    x1 = xs + vs * (T - ts)
    sp = float(np.linalg.norm(v1))
    tb = sp / a_max if a_max > 0 else 0.0
    dirn = v1 / sp if sp > 0 else np.zeros_like(v1)
    db = -a_max * dirn
    tau = np.clip(t - T, 0.0, tb)
    t1 = np.minimum(t, ts)
    t2 = np.clip(t - ts, 0.0, T - ts)
    x_hold = x0 + v0 * t1 + 0.5 * a * t1 * t1 + vs * t2
    v_hold = np.where(t <= ts, v0 + a * t1, vs)
    first = t <= T
    x = np.where(first, x_hold, x1 + v1 * tau + 0.5 * db * tau * tau)
    v = np.where(first, v_hold, v1 + db * tau)
    acc = np.where(t < ts, a, np.where(first, 0.0, np.where(t - T < tb, db, 0.0)))
    return x, v, acc


@dataclass
class Plan:
    """A checked plan: commands for one period, then braking to rest.

    Attributes
    ----------
    a, alpha, sdd : the held commands (each coasts once its rate limit is reached)
    rates : (speed_max, heading_rate_max, scale_rate_max)
    t0 : float
        Start time of the plan (s).
    rest : (xy, theta, s) at rest; value : V at rest.
    """

    start: Pose
    a: np.ndarray
    alpha: float
    sdd: float
    T: float
    limits: tuple[float, float, float]
    value: float
    rates: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    duration: float = 0.0
    samples: dict = field(default_factory=dict, repr=False)

    def at(self, tau: np.ndarray) -> dict[str, np.ndarray]:
        """State and commands ``tau`` seconds into the plan (arrays)."""
        a_max, al_max, sd_max = self.limits
        st = self.start
        v_max, w_max, s_max = self.rates
        x, v, acc = braking_profile(st.p, st.v, self.a, self.T, a_max, tau, v_max)
        th, om, al = braking_profile([st.theta], [st.omega], [self.alpha], self.T, al_max,
                                     tau, w_max)
        sc, sd, sdd = braking_profile([st.s], [st.sdot], [self.sdd], self.T, sd_max, tau,
                                      s_max)
        return {"p": x, "v": v, "a": acc, "theta": th[:, 0], "omega": om[:, 0],
                "alpha": al[:, 0], "s": sc[:, 0], "sdot": sd[:, 0], "sdd": sdd[:, 0]}


class RotatingPlanner:
    """The discrete planner over a lifted navigation function (module doc).

    Parameters
    ----------
    nf : LiftedNF
    motion : FormationMotion
    accel_max, speed_max : float
        Leader limits (m/s², m/s).
    period_s : float
    kp, c_theta, c_scale : float
        CLF weights.
    directions : int
        Sampled acceleration directions (two magnitudes each, plus zero).
    holds : tuple of int
        Hold durations of a command, in periods, before braking.
    """

    def __init__(self, nf: LiftedNF, motion: FormationMotion, *, accel_max: float,
                 speed_max: float, period_s: float = 0.5, kp: float = 1.0,
                 c_theta: float = 1.0, c_scale: float = 1.0, directions: int = 16,
                 holds: tuple[int, ...] = (1, 2, 4, 8)) -> None:
        if not (accel_max > 0 and speed_max > 0 and period_s > 0):
            raise InfeasibleError("rotating planner: accel_max, speed_max and period_s must "
                                  "be > 0")
        self.nf, self.motion = nf, motion
        self.a_max, self.v_max, self.T = float(accel_max), float(speed_max), float(period_s)
        self.kp, self.c_theta, self.c_scale = kp, c_theta, c_scale
        ph = 2 * math.pi * np.arange(directions) / directions
        unit = np.stack([np.cos(ph), np.sin(ph)], axis=1)
        self.accels = np.vstack([np.zeros((1, 2)), unit * accel_max, unit * accel_max / 2])
        al = motion.heading_accel_max
        self.alphas = np.array([0.0, al, -al]) if motion.rotate else np.zeros(1)
        sd = motion.scale_accel_max
        self.sdds = np.array([0.0, sd, -sd]) if motion.scaling else np.zeros(1)
        self.limits = (self.a_max, max(al, 1e-12), max(sd, 1e-12))
        self.rates = (self.v_max, motion.heading_rate_max, motion.scale_rate_max)
        # held for 1, 2, 4 or 8 periods, then braking: rest poses far enough to reach a
        # lower cell or heading bin of the piecewise-constant NF
        self.commands = [(a, float(x), float(y), m * self.T) for m in holds
                         for a in self.accels for x in self.alphas for y in self.sdds]
        g = nf.lifted.grid
        self.h = g.resolution_m
        # summed-area table per bin: any blocked cell in a box in O(1), vectorised
        b = nf.lifted.blocked.astype(np.int32)
        self.sat = np.zeros(b.shape[:2] + (g.rows + 1, g.cols + 1), dtype=np.int32)
        self.sat[:, :, 1:, 1:] = b.cumsum(axis=2).cumsum(axis=3)
        cmd = self.commands
        self._A = np.array([c[0] for c in cmd])
        self._AL = np.array([c[1] for c in cmd])
        self._SD = np.array([c[2] for c in cmd])
        self._HOLD = np.array([c[3] for c in cmd])

    def _bins(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heading bins of ``theta ∓ ε`` (both neighbours at a bin edge)."""
        K = self.nf.lifted.heading_bins
        if self.nf.lifted.fixed_heading is not None:  # the heading never changes
            zero = np.zeros(np.shape(theta), dtype=np.int64)
            return zero, zero
        d = 2 * math.pi / K
        eps = 1e-9 * (1 + np.abs(theta))
        return tuple(np.floor((theta + e + d / 2) / d).astype(np.int64) % K
                     for e in (-eps, eps))

    def _levels(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scale levels of ``s ∓ ε``; -1 outside the range."""
        se = self.nf.lifted.scale_edges
        out = []
        for e in (-1e-12, 1e-12):
            lv = np.clip(np.searchsorted(se, s + e, side="right") - 1, 0, se.size - 2)
            out.append(np.where((s >= se[0] - 1e-12) & (s <= se[-1] + 1e-12), lv, -1))
        return tuple(out)

    def rest_values(self, pose: Pose) -> np.ndarray:
        """``V`` at rest of every sampled command from ``pose`` (vectorised)."""
        a_max, al_max, sd_max = self.limits
        v_max, w_max, s_max = self.rates
        hold = self._HOLD

        def held(x0, v0, acc, lim):
            x0, v0 = np.atleast_1d(x0), np.atleast_1d(v0)
            acc = acc.reshape(len(hold), -1)
            ts = saturation_time(np.broadcast_to(v0, acc.shape), acc, hold, lim)[:, None]
            vs = v0 + acc * ts
            return x0 + v0 * ts + 0.5 * acc * ts * ts + vs * (hold[:, None] - ts), vs

        x1, v1 = held(pose.p, pose.v, self._A, v_max)
        rest = x1 + v1 * np.hypot(v1[:, 0], v1[:, 1])[:, None] / (2 * a_max)
        t1, w1 = held(pose.theta, pose.omega, self._AL, w_max)
        th = (t1 + w1 * np.abs(w1) / (2 * al_max))[:, 0]
        s1, sd1 = held(pose.s, pose.sdot, self._SD, s_max)
        sc = (s1 + sd1 * np.abs(sd1) / (2 * sd_max))[:, 0]
        g = self.nf.lifted.grid
        x0, y0 = g.origin_xy
        c = np.floor((rest[:, 0] - x0) / self.h).astype(np.int64)
        r = np.floor((rest[:, 1] - y0) / self.h).astype(np.int64)
        inside = (r >= 0) & (r < g.rows) & (c >= 0) & (c < g.cols)
        rr, cc = np.where(inside, r, 0), np.where(inside, c, 0)
        val = np.full(len(hold), -np.inf)
        for kk in self._bins(th):
            for lv in self._levels(sc):
                v = self.nf.value[np.maximum(lv, 0), kk, rr, cc]
                val = np.maximum(val, np.where(lv >= 0, v, np.inf))
        return np.where(inside, 0.5 * self.kp * val, np.inf)

    def value(self, xy, theta: float, s: float) -> float:
        """``V`` at rest: ``(kp/2) NF``."""
        return 0.5 * self.kp * self.nf.at(xy, theta, s)

    def path_free(self, plan: Plan) -> bool:
        """Whether every pose of ``plan`` (held commands and braking) is free."""
        a_max, al_max, sd_max = self.limits
        st, hold = plan.start, plan.T
        sp = max(float(np.linalg.norm(st.v + plan.a * hold)), float(np.linalg.norm(st.v)))
        om = max(abs(st.omega + plan.alpha * hold), abs(st.omega))
        dur = hold + sp / a_max + om / al_max + abs(st.sdot + plan.sdd * hold) / sd_max
        lifted = self.nf.lifted
        dth = 2 * math.pi / lifted.heading_bins
        # sub-steps: move at most h/2, turn at most a quarter bin, scale a quarter level
        ds_lvl = (lifted.scale_edges[-1] - lifted.scale_edges[0]) / lifted.scale_levels or 1.0
        vmax = max(sp, 1e-9)
        wmax = max(om, 1e-9)
        smax_rate = max(abs(st.sdot + plan.sdd * hold), abs(st.sdot), 1e-9)
        dt = min(self.h / 2 / vmax, dth / 4 / wmax, ds_lvl / 4 / smax_rate, self.T / 4)
        n = max(2, math.ceil(dur / dt) + 1)
        # the end of the held period is a kink of every profile: sample it exactly
        tau = np.unique(np.concatenate([np.linspace(0.0, dur, n), [min(hold, dur)]]))
        n = tau.size
        q = plan.at(tau)
        plan.duration = dur
        plan.samples = q
        if np.any(np.hypot(q["v"][:, 0], q["v"][:, 1]) > self.v_max + 1e-9):
            return False
        if np.any(np.abs(q["omega"]) > self.motion.heading_rate_max + 1e-9):
            return False
        s_lo, s_hi = self.motion.scale
        if np.any(q["s"] < s_lo - 1e-12) or np.any(q["s"] > s_hi + 1e-12):
            return False
        if np.any(np.abs(q["sdot"]) > self.motion.scale_rate_max + 1e-9):
            return False
        step = float(np.diff(tau).max())
        bulge_p = a_max * step * step / 8 + 1e-9
        bulge_t = al_max * step * step / 8 + 1e-12
        g = lifted.grid
        x0, y0 = g.origin_xy
        p, th, sc = q["p"], q["theta"], q["s"]
        lo = np.minimum(p[:-1], p[1:]) - bulge_p
        hi = np.maximum(p[:-1], p[1:]) + bulge_p
        c0 = np.floor((lo[:, 0] - x0) / self.h).astype(np.int64)
        c1 = np.floor((hi[:, 0] - x0) / self.h).astype(np.int64)
        r0 = np.floor((lo[:, 1] - y0) / self.h).astype(np.int64)
        r1 = np.floor((hi[:, 1] - y0) / self.h).astype(np.int64)
        if c0.min() < 0 or r0.min() < 0 or c1.max() >= g.cols or r1.max() >= g.rows:
            return False
        t_lo = np.minimum(th[:-1], th[1:]) - bulge_t
        t_hi = np.maximum(th[:-1], th[1:]) + bulge_t
        s_lo, s_hi = np.minimum(sc[:-1], sc[1:]), np.maximum(sc[:-1], sc[1:])
        ks = [self._bins(t) for t in (t_lo, t_hi)]
        ls = [self._levels(x) for x in (s_lo, s_hi)]
        if any((x < 0).any() for pair in ls for x in pair):
            return False
        sat = self.sat
        for kk in (ks[0][0], ks[0][1], ks[1][0], ks[1][1]):
            for lv in (ls[0][0], ls[0][1], ls[1][0], ls[1][1]):
                n_b = (sat[lv, kk, r1 + 1, c1 + 1] - sat[lv, kk, r0, c1 + 1]
                       - sat[lv, kk, r1 + 1, c0] + sat[lv, kk, r0, c0])
                if n_b.any():
                    return False
        return True

    def step(self, pose: Pose, previous: tuple[Plan, float] | None = None
             ) -> tuple[Plan, float]:
        """The best admissible plan from ``pose``: ``(plan, offset)``, run from ``offset``.

        Candidates (``offset`` 0) are sorted by their value at rest and checked in order;
        only those not above the current value count. The continuation of ``previous``
        (its plan, at its offset plus one period: its own checked braking tail, same
        value) is the last resort and needs no check.

        Raises
        ------
        InfeasibleError
            No previous plan and no admissible candidate (a start the planner cannot
            leave safely, e.g. a blocked start pose).
        """
        current_value = math.inf if previous is None else previous[0].value
        vals = self.rest_values(pose)
        keep = np.nonzero(vals <= current_value + 1e-12)[0]
        # ties: the shorter plan first (replanning sooner), then sampling order
        order = keep[np.lexsort((keep, self._HOLD[keep], vals[keep]))]
        cands = []
        for i in order.tolist():
            plan = Plan(pose, self._A[i], float(self._AL[i]), float(self._SD[i]),
                        float(self._HOLD[i]), self.limits, float(vals[i]), self.rates)
            cands.append((float(vals[i]), 0, 0, plan))
        for val, _, _, plan in cands:
            if previous is not None and val >= current_value:
                break  # no better than braking on: keep the checked plan
            if self.path_free(plan):
                return plan, 0.0
        if previous is None:
            raise InfeasibleError("rotating planner: no admissible plan from the start pose")
        return previous[0], previous[1] + self.T
