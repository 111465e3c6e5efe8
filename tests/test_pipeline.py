"""The pipeline computed once: counts of certificates, FLOs and NFs; one code path."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import formopt.certify
import formopt.flo
import formopt.navfn
import formopt.planner
from formopt.cli import main
from formopt.pipeline import leader_maps, prepare
from formopt.scenario import load_scenario
from formopt.simulate import simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture
def counts(monkeypatch):
    """Count every certify / FLO / NF computation and the pipeline's two checks."""
    seen: dict[str, int] = {}

    def wrap(module, name):
        real = getattr(module, name)

        def counted(*args, **kwargs):
            seen[name] = seen.get(name, 0) + 1
            return real(*args, **kwargs)

        monkeypatch.setattr(module, name, counted)

    wrap(formopt.certify, "certify")
    wrap(formopt.flo, "leader_obstacles")
    wrap(formopt.navfn, "navigation_function")
    wrap(formopt.planner, "check_reachable")
    wrap(formopt.planner, "check_consistency")
    return seen


@pytest.fixture
def short_trap(tmp_path):
    text = (EXAMPLES / "u_trap.toml").read_text(encoding="utf-8")
    text = text.replace('map = "maps/', f'map = "{EXAMPLES}/maps/')
    text = text.replace("duration_s = 60.0", "duration_s = 2.0")
    path = tmp_path / "trap.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_run_computes_each_map_once(counts, short_trap, capsys):
    assert main(["run", str(short_trap), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["control_steps"] == 20
    assert counts == {"certify": 1, "leader_obstacles": 1, "navigation_function": 1,
                      "check_reachable": 1, "check_consistency": 1}


def test_compare_computes_each_map_once_for_three_planners(counts, short_trap, capsys):
    pytest.importorskip("formopt.planner.continuous")
    assert main(["compare", str(short_trap), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["planners"]) == {"discrete", "continuous", "classic"}
    assert counts == {"certify": 1, "leader_obstacles": 1, "navigation_function": 1,
                      "check_reachable": 1, "check_consistency": 1}


def test_a_setup_serves_only_its_scenario(short_trap):
    sc = load_scenario(short_trap)
    setup = prepare(sc)
    moved = dataclasses.replace(sc, goal=(8.0, 4.0))
    with pytest.raises(ValueError, match="another map"):
        simulate(moved, setup)
    # A shorter run needs the same maps: accepted, and the same run as without a setup.
    calm = dataclasses.replace(sc, duration_s=1.0)
    np.testing.assert_array_equal(simulate(calm, setup).positions,
                                  simulate(calm).positions)


@pytest.fixture(scope="module")
def unicycle():
    return load_scenario(EXAMPLES / "unicycle.toml")


def test_unicycle_maps_are_those_of_the_grown_bodies(unicycle):
    """The run's FLO certifies bodies grown by the offset; the raw formation's is smaller."""
    setup = prepare(unicycle)
    raw = leader_maps(setup.true_flo.grid, unicycle.formation, unicycle.certify_method)
    assert raw.flo.blocked.sum() < setup.true_flo.blocked.sum()
    body = np.asarray(setup.certificate.body_radius)
    np.testing.assert_allclose(body, unicycle.formation.body_radii() + unicycle.robot.offset_m)


def test_paper_reproduce_uses_the_runs_flo(unicycle):
    from formopt.paper import reproduce

    repro = reproduce(unicycle, methods=(unicycle.certify_method,), simulate_runs=False)
    got = repro.methods[unicycle.certify_method]
    setup = prepare(unicycle)
    np.testing.assert_array_equal(got.flo.blocked, setup.true_flo.blocked)
    np.testing.assert_array_equal(got.nf.values, setup.true_nf.values)


def test_flo_and_navfn_of_a_scenario_are_the_runs(unicycle, capsys, tmp_path):
    path = EXAMPLES / "unicycle.toml"
    setup = prepare(unicycle)
    assert main(["flo", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["flo_cells"] == int(setup.true_flo.blocked.sum())
    out = tmp_path / "nf.npz"
    assert main(["navfn", str(path), "--json", "--out", str(out)]) == 0
    reach = json.loads(capsys.readouterr().out)["reachable_cells"]
    assert reach == int(np.isfinite(setup.true_nf.values).sum())
    np.testing.assert_array_equal(np.load(out)["nf"], setup.true_nf.values)


@pytest.mark.parametrize("argv", [
    ["flo", "{sc}", "--formation", "f.toml"],
    ["navfn", "{sc}", "--goal", "1", "1"],
    ["flo", "{map}"],
    ["navfn", "{map}"],
])
def test_flo_navfn_argument_errors_are_one_line_exit_2(argv, capsys):
    sub = {"{sc}": str(EXAMPLES / "unicycle.toml"), "{map}": str(EXAMPLES / "maps/clutter.npz")}
    assert main([sub.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


def test_paper_reproduce_computes_each_methods_maps_once(counts, tmp_path):
    """Two methods, each with a plain and a worst-case run: two of each map, not six."""
    from formopt.paper import reproduce, write_inputs

    sc = load_scenario(write_inputs(tmp_path)["scenario"])
    sc = dataclasses.replace(sc, duration_s=1.0)
    repro = reproduce(sc, methods=("paper", "exact"))
    assert {m: r.run is not None and r.stress_run is not None
            for m, r in repro.methods.items()} == {"paper": True, "exact": True}
    assert counts == {"certify": 2, "leader_obstacles": 2, "navigation_function": 2,
                      "check_reachable": 2, "check_consistency": 2}
