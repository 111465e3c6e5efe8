"""Actuator limits certified at load: accel_max, unicycle force and torque."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from formopt.certify import certify
from formopt.certify.limits import (
    deviation_speed_bounds,
    require_accel_limits,
    require_unicycle_limits,
    unicycle_input_bounds,
)
from formopt.exceptions import FormationError, InfeasibleError
from formopt.formation import Formation, formation_from_mapping, load_formation
from formopt.robot import UnicycleParams, linearizing_inputs
from verification.cases import random_tree
from verification.falsify import ClosedLoop, random_inputs


def with_accel_max(f: Formation, values) -> Formation:
    return replace(f, robots=tuple(replace(r, accel_max=a)
                                   for r, a in zip(f.robots, values, strict=True)))


def test_accel_max_key_is_read_validated_and_round_trips():
    d = load_formation("examples/paper_triangle.toml").to_dict()
    d["robots"][1]["accel_max"] = 2
    f = formation_from_mapping(d)
    assert f.robots[1].accel_max == 2.0 and f.robots[0].accel_max is None
    assert formation_from_mapping(f.to_dict()) == f
    for bad in (0, -1.0, "fast", math.inf):
        d["robots"][1]["accel_max"] = bad
        with pytest.raises(FormationError, match="accel_max"):
            formation_from_mapping(d)


def test_a_formation_that_would_saturate_is_refused_and_really_would():
    f = random_tree(4, 11, mode="follow")
    cert = certify(f)
    require_accel_limits(cert, with_accel_max(f, [a * 1.001 for a in cert.accel_bound]))
    # 10 % below the certified bound: refused, with the numbers ...
    tight = with_accel_max(f, [0.9 * a for a in cert.accel_bound])
    with pytest.raises(InfeasibleError, match=r"robot 'r0'.*m/s\^2.*above its accel_max"):
        require_accel_limits(cert, tight)
    # ... and bang-bang disturbances do drive some robot's command past that limit
    loop = ClosedLoop(f)
    rng = np.random.default_rng(2)
    worst = np.zeros(f.n)
    for _ in range(4):
        times, inputs = random_inputs(f, rng, duration=30.0, kind="bang-bang", switch_s=2.0)
        worst = np.maximum(worst, loop.run(times, inputs)[1].max(axis=0))
    assert np.all(worst <= np.array(cert.accel_bound) * (1 + 1e-9))
    assert np.any(worst > 0.9 * np.array(cert.accel_bound))


def test_unicycle_bounds_dominate_and_are_reached_by_the_linearisation():
    params = UnicycleParams(offset_m=0.1, mass=2.0, inertia=0.05)
    A, S = 0.8, 0.6
    force, torque = unicycle_input_bounds([A], [S], offset_m=0.1, mass=2.0, inertia=0.05)
    rng = np.random.default_rng(0)
    k = 20000
    ang, rad = rng.uniform(0, 2 * np.pi, k), np.sqrt(rng.uniform(0, 1, k)) * S
    th = rng.uniform(-np.pi, np.pi, k)
    state = np.zeros((k, 5))
    state[:, 2], state[:, 3], state[:, 4] = th, rad * np.cos(ang), rad * np.sin(ang) / 0.1
    ua = rng.uniform(0, 2 * np.pi, k)
    u = A * np.sqrt(rng.uniform(0, 1, k))[:, None] * np.stack([np.cos(ua), np.sin(ua)], 1)
    F, T, _ = linearizing_inputs(state, u, params)
    assert np.abs(F).max() <= force[0] and np.abs(T).max() <= torque[0]
    # the extreme cases reach the bounds: v = 0, ω = S/L, a along the heading (force);
    # v = Lω = S/√2, a across it (torque)
    ext = np.array([[0, 0, 0, 0, S / 0.1], [0, 0, 0, S / math.sqrt(2), -S / math.sqrt(2) / 0.1]])
    F, T, _ = linearizing_inputs(ext, np.array([[A, 0.0], [0.0, A]]), params)
    assert F[0] == pytest.approx(force[0]) and T[1] == pytest.approx(torque[0])


def test_deviation_speed_bound_holds_in_closed_loop():
    f = random_tree(4, 3, mode="follow")
    bound = deviation_speed_bounds(f)
    loop = ClosedLoop(f)
    n = f.n
    rng = np.random.default_rng(5)
    worst = np.zeros(n)
    for _ in range(3):
        times, inputs = random_inputs(f, rng, duration=30.0, kind="bang-bang", switch_s=1.0)
        z = np.zeros((2 * n, 2))
        for k in range(len(times) - 1):
            span = times[k + 1] - times[k]
            for _ in range(max(1, int(span / 0.05))):
                E, G = loop._maps(span / max(1, int(span / 0.05)))
                z = E @ z + G @ inputs[k]
                v = z[n:] - z[n + f.leader_index]
                worst = np.maximum(worst, np.linalg.norm(v, axis=1))
    assert np.all(worst <= bound * (1 + 1e-9))
    assert np.any(worst > 0.5 * bound)  # not vacuous


def test_unicycle_limits_refuse_with_numbers():
    f = load_formation("examples/paper_triangle.toml")
    cert = certify(f)
    loose = UnicycleParams(offset_m=0.1, force_max=100.0, torque_max=100.0)
    force, torque = require_unicycle_limits(cert, f, loose, leader_speed_max=0.5)
    tight = UnicycleParams(offset_m=0.1, force_max=0.9 * float(force.max()))
    with pytest.raises(InfeasibleError, match=r"may ask for force .* above force_max .*speed "
                                              r"bound"):
        require_unicycle_limits(cert, f, tight, leader_speed_max=0.5)
