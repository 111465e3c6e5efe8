"""Error dynamics: structure, DC gains, follow vs broadcast, the Certificate contract."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from formopt.certify import Certificate, certify, channel_bounds, error_dynamics
from formopt.exceptions import CertificationError
from formopt.formation import load_formation
from verification.cases import chain


def test_state_space_names_and_shapes():
    f = load_formation("examples/tree7.toml")
    sys = error_dynamics(f)
    assert sys.nstates == 12 and sys.ninputs == 7 and sys.noutputs == 14
    assert sys.input_labels[0] == "w[lead]" and sys.output_labels[3] == "y[l_out]"
    assert np.all(np.linalg.eigvals(sys.A).real < 0)


def test_dc_gains_match_static_analysis():
    # Constant inputs, steady state (ë = ė = 0): kp e_k = w_k - v_parent and v_k = w_k - kp e_k.
    # Chain r0 -> r1 -> r2, kp = 2. Constant w_1: e_1 = w_1/2, v_1 = 0, e_2 = 0, so
    # y_1 = y_2 = w_1/2. Constant leader channel c: e_1 = -c/2, v_1 = c, e_2 = -c/2,
    # so y_1 = -c/2, y_2 = -c and every robot accelerates with the leader (v = c).
    f = chain(3, kp=2.0, kd=3.0, mode="broadcast")
    dc = control.dcgain(error_dynamics(f))
    n = 3
    assert dc[1, 1] == pytest.approx(0.5)
    assert dc[2, 1] == pytest.approx(0.5)
    assert dc[2, 2] == pytest.approx(0.5)
    assert dc[1, 2] == pytest.approx(0.0, abs=1e-12)  # a child does not move its parent
    assert dc[1, 0] == pytest.approx(-0.5)
    assert dc[2, 0] == pytest.approx(-1.0)
    assert dc[n + 1, 0] == pytest.approx(1.0) and dc[n + 2, 0] == pytest.approx(1.0)
    assert dc[n + 1, 1] == pytest.approx(0.0, abs=1e-12)


def test_channel_bounds_follow_vs_broadcast():
    f = load_formation("examples/tree7.toml")          # broadcast, K_lead = 0.02
    assert channel_bounds(f)[0] == pytest.approx(0.02)
    from dataclasses import replace

    g = replace(f, mode="follow")
    assert channel_bounds(g)[0] == pytest.approx(0.52)
    assert certify(g).radius[1] > certify(f).radius[1]


def test_two_d_worst_case_equals_scalar():
    # the witness is applied along one direction; rotating it rotates y, same norm
    from verification.falsify import ClosedLoop, witness_inputs

    f = chain(3, kp=1.0, kd=1.0, disturbance=0.1, mode="follow", accel_max=0.2)
    cert = certify(f)
    loop = ClosedLoop(f)
    times, inputs = witness_inputs(f, cert, "r2", np.random.default_rng(0))
    c, s = np.cos(0.7), np.sin(0.7)
    rot = inputs @ np.array([[c, s], [-s, c]])
    y1 = loop.final_deviation(times, inputs)[2]
    y2 = loop.final_deviation(times, rot)[2]
    assert np.linalg.norm(y1) == pytest.approx(np.linalg.norm(y2), rel=1e-12)
    assert np.linalg.norm(y1) == pytest.approx(cert.lower_bound[2], rel=1e-9)


def test_certificate_to_dict_is_the_cli_contract():
    cert = certify(load_formation("examples/paper_triangle.toml"))
    d = json.loads(json.dumps(cert.to_dict(), allow_nan=False))
    assert set(d) == {"method", "mode", "robots", "pairs", "certificate"}
    assert set(d["robots"][0]) == {"name", "radius", "lower_bound", "offset_from_leader",
                                   "body_radius", "accel_bound"}
    assert d["robots"][1]["offset_from_leader"] == [-1.5, 0.75]
    assert d["robots"][0]["radius"] == 0.0
    assert "assumptions" in d["certificate"]


def test_certificate_validation():
    good = certify(load_formation("examples/paper_triangle.toml"), "paper")
    with pytest.raises(CertificationError):
        Certificate(**{**good.__dict__, "radius": (0.0, -1.0, 0.1)})
    with pytest.raises(CertificationError):
        Certificate(**{**good.__dict__, "method": "guess"})
    with pytest.raises(CertificationError):
        Certificate(**{**good.__dict__, "names": ("a", "b")})
    bad = Certificate(**{**good.__dict__, "lower_bound": (0.0, 1.0, 0.0)})
    with pytest.raises(CertificationError):
        bad.check()
