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

__all__ = ["RotatingPlanner", "Plan", "Pose", "braking_profile"]


@dataclass(frozen=True)
class Pose:
    """Leader state with the formation's heading and scale and their rates."""

    p: np.ndarray
    v: np.ndarray
    theta: float
    omega: float
    s: float
    sdot: float


def braking_profile(x0: np.ndarray, v0: np.ndarray, a: np.ndarray, T: float, a_max: float,
                    t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at times ``t`` of: ``a`` for ``T``, then braking
    at ``a_max`` along the velocity until rest (works per component-group: 1-D or 2-D).

    ``x0, v0, a``: shape (d,). Returns arrays (len(t), d).
    """
    x0, v0, a = (np.atleast_1d(np.asarray(z, dtype=float)) for z in (x0, v0, a))
    t = np.asarray(t, dtype=float)[:, None]
    v1 = v0 + a * T
    x1 = x0 + v0 * T + 0.5 * a * T * T
    sp = float(np.linalg.norm(v1))
    tb = sp / a_max if a_max > 0 else 0.0
    dirn = v1 / sp if sp > 0 else np.zeros_like(v1)
    db = -a_max * dirn
    tau = np.clip(t - T, 0.0, tb)
    first = t <= T
    tt = np.minimum(t, T)
    x = np.where(first, x0 + v0 * tt + 0.5 * a * tt * tt, x1 + v1 * tau + 0.5 * db * tau * tau)
    v = np.where(first, v0 + a * tt, v1 + db * tau)
    acc = np.where(first, a, np.where(t - T < tb, db, 0.0))
    return x, v, acc


@dataclass
class Plan:
    """A checked plan: commands for one period, then braking to rest.

    Attributes
    ----------
    a, alpha, sdd : the held commands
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
    duration: float = 0.0
    samples: dict = field(default_factory=dict, repr=False)

    def at(self, tau: np.ndarray) -> dict[str, np.ndarray]:
        """State and commands ``tau`` seconds into the plan (arrays)."""
        a_max, al_max, sd_max = self.limits
        st = self.start
        x, v, acc = braking_profile(st.p, st.v, self.a, self.T, a_max, tau)
        th, om, al = braking_profile([st.theta], [st.omega], [self.alpha], self.T, al_max, tau)
        sc, sd, sdd = braking_profile([st.s], [st.sdot], [self.sdd], self.T, sd_max, tau)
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
        # held for 1, 2, 4 or 8 periods, then braking: rest poses far enough to reach a
        # lower cell or heading bin of the piecewise-constant NF
        self.commands = [(a, float(x), float(y), m * self.T) for m in holds
                         for a in self.accels for x in self.alphas for y in self.sdds]
        g = nf.lifted.grid
        self.h = g.resolution_m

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
        blocked = lifted.blocked
        p, th, sc = q["p"], q["theta"], q["s"]
        for k in range(n - 1):
            lo = np.minimum(p[k], p[k + 1]) - bulge_p
            hi = np.maximum(p[k], p[k + 1]) + bulge_p
            c0, c1 = math.floor((lo[0] - x0) / self.h), math.floor((hi[0] - x0) / self.h)
            r0, r1 = math.floor((lo[1] - y0) / self.h), math.floor((hi[1] - y0) / self.h)
            if c0 < 0 or r0 < 0 or c1 >= g.cols or r1 >= g.rows:
                return False
            t_lo = min(th[k], th[k + 1]) - bulge_t
            t_hi = max(th[k], th[k + 1]) + bulge_t
            s_a, s_b = min(sc[k], sc[k + 1]), max(sc[k], sc[k + 1])
            bins = set(lifted.bins_of(t_lo, s_a)) | set(lifted.bins_of(t_hi, s_b)) | set(
                lifted.bins_of(t_lo, s_b)) | set(lifted.bins_of(t_hi, s_a))
            if not bins:
                return False
            for lv, kk in bins:
                if blocked[lv, kk, r0:r1 + 1, c0:c1 + 1].any():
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
        cands = []
        for a, al, sdd, hold in self.commands:
            plan = Plan(pose, a, float(al), float(sdd), hold, self.limits, math.inf)
            end = plan.at(np.array([1e6]))  # at rest
            val = self.value(end["p"][0], float(end["theta"][0]), float(end["s"][0]))
            plan.value = val
            if val <= current_value + 1e-12:
                # ties: the shorter plan first (replanning sooner)
                cands.append((val, hold, len(cands), plan))
        cands.sort(key=lambda c: c[:3])
        for val, _, _, plan in cands:
            if previous is not None and val >= current_value:
                break  # no better than braking on: keep the checked plan
            if self.path_free(plan):
                return plan, 0.0
        if previous is None:
            raise InfeasibleError("rotating planner: no admissible plan from the start pose")
        return previous[0], previous[1] + self.T
