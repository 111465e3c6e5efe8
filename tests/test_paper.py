"""The paper's Section IV: inputs, geometry helpers, and ``formopt paper`` end to end."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from formopt import paper
from formopt.cli import main
from formopt.commands.paper import FIGURES, INPUTS
from formopt.grid import OccupancyGrid, load_map

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


# --- inputs --------------------------------------------------------------------------
def test_examples_are_the_in_package_definition(tmp_path: Path) -> None:
    """examples/ holds exactly what `formopt paper` writes (one source of truth)."""
    written = paper.write_inputs(tmp_path)
    for role, path in written.items():
        shipped = EXAMPLES / path.relative_to(tmp_path)
        assert shipped.read_bytes() == path.read_bytes(), f"{role}: {shipped} differs"


def test_paper_map_geometry() -> None:
    grid = load_map(EXAMPLES / "maps" / "paper.yaml")
    assert grid.extent == pytest.approx((0.0, 14.0, 1.0, 8.0))
    assert grid.resolution_m == 0.1
    np.testing.assert_array_equal(grid.occupied, paper.paper_grid().occupied)
    assert not grid.unknown.any()
    # map_server trinary values only: 254 free, 0 occupied.
    raw = (EXAMPLES / "maps" / "paper.pgm").read_bytes()
    assert raw.startswith(b"P5\n140 70\n255\n")
    assert set(np.unique(np.frombuffer(raw[len(b"P5\n140 70\n255\n"):], np.uint8))) == {0, 254}
    # The pillar at (5.4, 5) and the wall's two openings, read back through the loader.
    for xy, occupied in (((5.4, 5.0), True), ((5.4, 4.2), False), ((5.4, 5.8), False),
                         ((5.4, 2.0), True), ((5.4, 7.5), True), ((9.8, 5.0), True)):
        r, c = grid.cell_of(np.array(xy))
        assert grid.occupied[r, c] == occupied, xy


def test_free_intervals_and_ridge_on_synthetic_grid() -> None:
    occ = np.zeros((10, 4), dtype=bool)
    occ[[0, 4, 5, 9], 1] = True
    grid = OccupancyGrid(occ, 0.5, (0.0, -1.0))
    # Column 1 covers x in [0.5, 1.0): free rows 1-3 and 6-8.
    assert paper.free_intervals(~occ, grid, 0.7) == ((-0.5, 1.0), (2.0, 3.5))
    assert paper.free_intervals(~occ, grid, 0.2) == ((-1.0, 4.0),)
    values = np.tile(np.array([3.0, 2.0, 1.0, 2.0, 5.0, 6.0, 5.0, 4.0, 3.0, np.inf])[:, None],
                     (1, 4))
    ys = grid.cell_center(np.arange(10), 0)[:, 1]
    assert paper.ridge_y(values, grid, 0.2, (ys[3], ys[8])) == pytest.approx(ys[5])
    # A maximum on the range's edge is no ridge; nor is one next to an unreachable cell.
    assert paper.ridge_y(values, grid, 0.2, (ys[5], ys[8])) is None
    assert paper.ridge_y(values, grid, 0.2, (ys[7], ys[9])) is None
    # A local maximum counts even when the flanks rise higher further out; a plateau
    # gives its centre.
    values = np.tile(np.array([9.0, 5.0, 6.0, 6.0, 5.0, 4.0, 4.5, 4.0, 9.0, 9.0])[:, None],
                     (1, 4))
    assert paper.ridge_y(values, grid, 0.2, (ys[0], ys[9])) == pytest.approx(
        0.5 * (ys[2] + ys[3]))
    assert paper.ridge_y(values, grid, 0.2, (ys[4], ys[9])) == pytest.approx(ys[6])


# --- the command ---------------------------------------------------------------------
def _run(*argv: str) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["paper", *argv])
    return rc, out.getvalue()


@pytest.fixture(scope="module")
def produced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    out = tmp_path_factory.mktemp("paper") / "out"
    rc, text = _run("--out", str(out))
    return out, rc, text


@pytest.fixture(scope="module")
def reproduction(produced: tuple[Path, int, str]):
    """The reproduction the command computed, read back through its own inputs.

    Recomputed from the command's ``inputs/`` rather than captured, so the checks also
    cover the files a user reruns.
    """
    from formopt.scenario import load_scenario

    return paper.reproduce(load_scenario(produced[0] / "inputs" / "paper.toml"))


def test_paper_command_writes_everything(produced: tuple[Path, int, str]) -> None:
    out, rc, text = produced
    assert rc == 0
    assert "wrote" in text and "report.md" in text
    for name in FIGURES.values():
        with Image.open(out / name) as im:
            assert im.format == "PNG" and im.width > 400, name
    for name in INPUTS:
        assert (out / name).is_file(), name


def test_paper_report_has_the_numbers(produced: tuple[Path, int, str]) -> None:
    report = (produced[0] / "report.md").read_text(encoding="utf-8")
    assert re.search(r"\| ISS gain .*\| 9 \| 8\.9443 \(√80\), rounded up: 9\.0 \|", report)
    assert "| 3/8 = 0.375 | 0.3750 |" in report
    exact = re.search(r"\| UR radius, exact worst case \| — \| (0\.\d+) ", report)
    assert exact and 0.0578 < float(exact.group(1)) < 0.0581
    assert re.search(r"\| reached goal \| True \| True \|", report)
    assert re.search(r"\| collisions \(steps × robots\) \| 0 \| 0 \|", report)
    assert re.search(r"\| UR violations \(steps × robots\) \| 0 \| 0 \|", report)
    assert re.search(r"\| leader samples inside the FLO \| 0 \| 0 \|", report)
    clear = re.search(r"\| min clearance \(body to obstacle\), m \| ([\d.]+) \| ([\d.]+) \|",
                      report)
    assert clear and float(clear.group(1)) > 0 and float(clear.group(2)) > 0
    assert "| free y-intervals on x = 7 (the slot) | [1.0, 8.0] | [4.9, 5.1] |" in report
    for name in FIGURES.values():
        assert f"`{name}`" in report


def test_paper_rerun_refuses_to_overwrite_a_user_edit(produced: tuple[Path, int, str],
                                                      capsys: pytest.CaptureFixture) -> None:
    out = produced[0]
    report = out / "report.md"
    original = report.read_text(encoding="utf-8")
    report.write_text(original + "\nmy notes\n", encoding="utf-8")
    try:
        capsys.readouterr()
        rc, _ = _run("--out", str(out))
        err = capsys.readouterr().err
        assert rc == 2
        assert err.count("\n") == 1 and "report.md" in err and "--force" in err
        assert report.read_text(encoding="utf-8").endswith("my notes\n")
    finally:
        report.write_text(original, encoding="utf-8")


def test_paper_out_must_be_a_directory(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    target = tmp_path / "file.txt"
    target.write_text("x")
    rc, _ = _run("--out", str(target))
    assert rc == 2
    assert "not a directory" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_force_overwrites_and_plain_rerun_replaces_own_files(
        produced: tuple[Path, int, str], tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(produced[0], out)           # the manifest travels with the files
    # formopt's own unchanged files may be replaced without --force (the manifest)...
    assert _run("--out", str(out))[0] == 0
    # ...a user's edit needs --force, which regenerates the file.
    (out / FIGURES["flo"]).write_bytes(b"user file")
    assert _run("--out", str(out))[0] == 2
    assert (out / FIGURES["flo"]).read_bytes() == b"user file"
    assert _run("--out", str(out), "--force")[0] == 0
    with Image.open(out / FIGURES["flo"]) as im:
        assert im.format == "PNG"


def _verification_module():
    """verification/ is not a package on the test path: load the script by its file."""
    import importlib.util
    import sys

    path = EXAMPLES.parent / "verification" / "paper_reproduction.py"
    spec = importlib.util.spec_from_file_location("_paper_reproduction", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module   # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_reproduction_passes_independent_checks(reproduction) -> None:
    checks = _verification_module().run_checks(reproduction, samples=500)
    failed = [f"{c.name}: {c.detail}" for c in checks if not c.passed]
    assert not failed
    assert len(checks) >= 30


def test_verification_references_on_small_cases() -> None:
    """The references the verification uses, checked against quadrature and hand values."""
    from scipy.integrate import quad

    v = _verification_module()
    for kp, kd in ((1.0, 1.0), (4.0, 1.0), (2.0, 2.0)):
        a, w = kd / 2, np.sqrt(kp - kd * kd / 4)
        h = lambda t, a=a, w=w: abs(np.exp(-a * t) * np.sin(w * t) / w)  # noqa: E731
        # Quadrature over half-periods, where |h| is smooth; the tail past 80/a is < e^-80.
        edges = np.arange(0.0, 80.0 / a, np.pi / w)
        ref = sum(quad(h, lo, hi)[0] for lo, hi in zip(edges[:-1], edges[1:], strict=True))
        assert v.exact_radius_closed_form(kp, kd, 0.5) == pytest.approx(0.5 * ref, rel=1e-9)
    assert v.paper_gain_from_lyapunov() == pytest.approx(np.sqrt(80.0), rel=1e-12)
    occ = np.zeros((10, 10), dtype=bool)
    occ[4, 4] = True                                   # the square [4, 5] x [4, 5]
    pts = np.array([[6.5, 4.5], [7.0, 7.0], [0.2, 9.0], [4.5, 4.5]])
    got = v.clearance_brute_force(occ, 1.0, (0.0, 0.0), pts)
    np.testing.assert_allclose(got, [1.5, np.hypot(2.0, 2.0), 0.2, 0.0])


def test_paper_scenario_geometry_with_real_modules() -> None:
    """Start/goal free in both FLOs; the double passage becomes one slot, wider if exact."""
    from formopt.scenario import load_scenario

    repro = paper.reproduce(load_scenario(EXAMPLES / "paper.toml"), simulate_runs=False)
    grid = repro.scenario.grid
    ends = np.array([paper.START, paper.GOAL])
    for m in repro.methods.values():
        assert m.flo.is_free(ends).all(), m.method
        assert m.nf.reachable(ends).all(), m.method
    wall = paper.free_intervals(~grid.occupied, grid, 5.4)
    assert wall == ((3.4, 4.9), (5.1, 6.6))
    slot_paper = repro.methods["paper"].slot()
    slot_exact = repro.methods["exact"].slot()
    assert len(slot_paper) == 1 and slot_paper[0][0] < 5.0 < slot_paper[0][1]
    assert len(slot_exact) == 1 and slot_exact[0][0] < slot_paper[0][0]
    assert slot_exact[0][1] > slot_paper[0][1]
    for x in (8.0, 8.5, 9.0):
        y = paper.ridge_y(repro.methods["paper"].nf.values, grid, x, (4.0, 6.0))
        assert y is not None and abs(y - 5.0) <= 0.3, (x, y)


# --- the report's claims, measured (issue 8) -------------------------------------------
def test_fraction_and_gain_texts_follow_the_inputs() -> None:
    import math

    from formopt.formation import formation_from_mapping

    assert paper.fraction_text(1 / 24) == "1/24"
    assert paper.fraction_text(0.0416666666666667) == "1/24"  # as the TOML writes it
    assert paper.fraction_text(0.3) == "3/10"
    assert paper.fraction_text(math.pi) == f"{math.pi:g}"
    base = {"mode": "broadcast", "leader_accel_max": 0.5, "robots": [
        {"name": "a", "body_radius": 0.1},
        {"name": "b", "parent": "a", "offset": [-1.0, 0.0], "kp": 1.0, "kd": 1.0,
         "body_radius": 0.1}]}
    assert paper.gains_text(formation_from_mapping(base)) == "kp = kd = 1"
    base["robots"][1].update(kp=2.0, kd=3.0)
    assert paper.gains_text(formation_from_mapping(base)) == "kp = 2, kd = 3"
    base["robots"].append({"name": "c", "parent": "a", "offset": [-1.0, 1.0], "kp": 1.0,
                           "kd": 1.0, "body_radius": 0.1})
    assert paper.gains_text(formation_from_mapping(base)) == "gains per robot"


def test_passage_claim_is_measured_not_assumed() -> None:
    grid = paper.paper_grid()
    h = grid.resolution_m
    col = int((paper.SLOT_XY[0] - grid.origin_xy[0]) / h)
    one = np.ones(grid.shape, dtype=bool)
    one[:, col] = False
    one[38:42, col] = True  # a single free run, y in [4.8, 5.2]: centre (7, 5)
    assert (paper.passage_claim(grid, [one, one])
            == "the double passage becomes the single slot at (7, 5)")
    two = one.copy()
    two[10:12, col] = True  # a second free run on the slot's column
    assert (paper.passage_claim(grid, [one, two])
            == "the double passage leaves 1, 2 free intervals on x = 7")
    moved = np.ones(grid.shape, dtype=bool)
    moved[:, col] = False
    moved[48:52, col] = True
    assert paper.passage_claim(grid, [one, moved]).endswith("1, 1 free intervals on x = 7")
