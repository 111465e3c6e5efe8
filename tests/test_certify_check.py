"""Certificate.check() re-derives every field from its data: each perturbation fails."""

from __future__ import annotations

import copy
from dataclasses import replace

import pytest

from formopt.certify import METHODS, Certificate, certify
from formopt.exceptions import CertificationError
from verification.cases import random_tree


def rebuilt(cert: Certificate, **changes) -> Certificate:
    return Certificate(**{**cert.__dict__, **changes})


@pytest.fixture(scope="module", params=list(METHODS))
def cert(request) -> Certificate:
    c = certify(random_tree(5, 3, mode="follow"), request.param)
    c.check()
    return c


def scaled(values, i, factor):
    return tuple(v * factor if k == i else v for k, v in enumerate(values))


def field_mutations(c: Certificate):
    i = 1 if c.radius[1] > 0 else 2
    yield "radius / 100", {"radius": tuple(r / 100 for r in c.radius)}
    yield "one radius +1%", {"radius": scaled(c.radius, i, 1.01)}
    yield "one radius -1%", {"radius": scaled(c.radius, i, 0.99)}
    yield "accel_bound +1%", {"accel_bound": scaled(c.accel_bound, i, 1.01)}
    off = list(c.offset_from_leader)
    off[i] = (off[i][0] + 0.01, off[i][1])
    yield "offset moved", {"offset_from_leader": tuple(off)}
    yield "body grown", {"body_radius": tuple(b + 0.05 * (k == i)
                                              for k, b in enumerate(c.body_radius))}
    yield "assumption dropped", {"assumptions": c.assumptions[:-1] + ("",)}
    yield "mode flipped", {"mode": "broadcast"}
    names = list(c.names)
    names[1], names[2] = names[2], names[1]
    yield "names swapped", {"names": tuple(names)}
    other = "paper" if c.method != "paper" else "exact"
    yield "method relabelled", {"method": other}
    if c.method == "exact":
        yield "witness -1%", {"lower_bound": scaled(c.lower_bound, i, 0.99)}
        yield "witness dropped", {"lower_bound": (None,) * c.n}
    else:
        yield "witness invented", {"lower_bound": tuple(0.0 for _ in c.radius)}
    pairs = list(c.pairs)
    k = next(q for q, p in enumerate(pairs) if p.radius > 0 and c.names[0] not in (p.a, p.b))
    yield "pair radius -1%", {"pairs": tuple(
        replace(p, radius=0.99 * p.radius) if q == k else p for q, p in enumerate(pairs))}
    yield "pair gap +1 cm", {"pairs": tuple(
        replace(p, min_distance_m=p.min_distance_m + 0.01) if q == k else p
        for q, p in enumerate(pairs))}
    yield "pair dropped", {"pairs": tuple(pairs[:-1])}
    yield "data empty", {"data": {}}
    yield "tenfold radius, data empty", {"radius": tuple(10 * r for r in c.radius), "data": {}}
    for key in c.data:
        yield f"data without {key!r}", {"data": {k: v for k, v in c.data.items() if k != key}}


def test_every_field_perturbation_fails(cert):
    passed = []
    for what, change in field_mutations(cert):
        try:
            rebuilt(cert, **change).check()
        except CertificationError:
            continue
        passed.append(what)
    # data keys that carry no claim (step, horizon, counters, the witness) may go
    harmless = {f"data without {k!r}" for k in ("dt_s", "horizon_s", "shared_responses",
                                                  "responses", "witness", "pair_witness",
                                                  "paths")}
    assert set(passed) <= harmless, f"{cert.method}: check passed after {passed}"


def evidence_mutations(c: Certificate):
    d = c.data
    name = next(iter(d.get("edges", d.get("l1_bounds", {"x": 0}))))
    if c.method in ("paper", "lemma"):
        for key in ("kp", "kd", "gain_unrounded", "gain_paper", "input_bound",
                    "edge_radius" if c.method == "paper" else "iss_bound"):
            m = copy.deepcopy(dict(d))
            m["edges"][name][key] *= 1.01
            yield f"edges[{name}].{key}", m
        m = copy.deepcopy(dict(d))
        m["edges"][name]["P"][0][0] *= 1.01
        yield "P[0][0]", m
    if c.method == "ellipsoid":
        for key, factor in (("alpha", 1e-3), ("bound_per_unit", 0.9)):
            m = copy.deepcopy(dict(d))
            m["ellipsoids"][0][key] *= factor
            yield f"ellipsoids[0].{key}", m
        m = copy.deepcopy(dict(d))
        m["ellipsoids"][0]["A"][1][0] *= 2  # a stiffer edge than the formation's
        yield "ellipsoids[0].A", m
        m = copy.deepcopy(dict(d))
        del m["ellipsoids"][-1]
        yield "an ellipsoid removed", m
    if c.method == "exact":
        for table in ("l1_bounds", "accel_l1_bounds"):
            m = copy.deepcopy(dict(d))
            per = m[table][name]
            ch = next(iter(per))
            per[ch][1] *= 0.9
            yield f"{table}[{name}][{ch}] upper", m
            m = copy.deepcopy(dict(d))
            del m[table][name][ch]
            yield f"{table}[{name}][{ch}] removed", m
        m = copy.deepcopy(dict(d))
        entry = m["pair_l1_bounds"][-1]["channels"]
        ch = next(iter(entry))
        entry[ch][1] *= 0.9
        yield "pair_l1_bounds upper", m
        m = copy.deepcopy(dict(d))
        del m["pair_l1_bounds"][-1]["channels"][ch]
        yield "pair_l1_bounds channel removed", m
        m = copy.deepcopy(dict(d))
        first = next(iter(m["channel_bounds"]))
        m["channel_bounds"][first] *= 0.5
        yield "channel_bounds", m
        m = copy.deepcopy(dict(d))
        m["rtol"] = "0.001"
        yield "rtol not a number", m
    m = copy.deepcopy(dict(d))
    m["formation"]["robots"][1]["kp"] *= 1.01
    yield "formation kp", m
    m = copy.deepcopy(dict(d))
    m["formation"]["leader_accel_max"] *= 1.01
    yield "formation leader_accel_max", m


def test_every_evidence_perturbation_fails(cert):
    for what, data in evidence_mutations(cert):
        with pytest.raises(CertificationError):
            rebuilt(cert, data=data).check()
            pytest.fail(f"{cert.method}: check passed with {what} perturbed")


def test_broadcast_and_single_robot_certificates_check():
    for method in METHODS:
        certify(random_tree(6, 8, mode="broadcast"), method).check()
        certify(random_tree(1, 0), method).check()


def test_check_against_the_formation_it_certifies():
    f = random_tree(4, 2, mode="follow")
    cert = certify(f, "paper")
    cert.check(f)
    other = replace(f, leader_accel_max=f.leader_accel_max * 1.01)
    with pytest.raises(CertificationError, match="another formation"):
        cert.check(other)
