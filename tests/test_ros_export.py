"""ROS map_server export: YAML + PGM that load back with load_map cell for cell."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from formopt.certify import certify
from formopt.cli import main
from formopt.exceptions import FormoptError, MapError
from formopt.flo import leader_obstacles, regions_from_certificate
from formopt.formation import load_formation
from formopt.grid import OccupancyGrid, load_map
from formopt.navfn import navigation_function
from formopt.ros_export import image_path_for, write_flo_map, write_nf_map, write_ros_map

ROOT = Path(__file__).resolve().parents[1]
PAPER_MAP = ROOT / "examples" / "maps" / "paper.yaml"
TRIANGLE = ROOT / "examples" / "paper_triangle.toml"


def _same(a: OccupancyGrid, b: OccupancyGrid) -> None:
    np.testing.assert_array_equal(a.occupied, b.occupied)
    np.testing.assert_array_equal(a.unknown, b.unknown)
    assert a.resolution_m == b.resolution_m
    assert a.origin_xy == b.origin_xy


def test_any_grid_round_trips_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    occ = rng.random((37, 53)) < 0.2
    unknown = ~occ & (rng.random(occ.shape) < 0.3)
    grid = OccupancyGrid(occ, 0.037, (-3.1234567891, 2.5e-3), unknown)
    yaml, pgm = write_ros_map(tmp_path / "m.yaml", grid)
    assert pgm == tmp_path / "m.pgm" and pgm.read_bytes()[:2] == b"P5"
    _same(load_map(yaml), grid)


def test_image_is_top_row_first(tmp_path: Path) -> None:
    occ = np.zeros((4, 6), dtype=bool)
    occ[0, 0] = True                                  # grid row 0 is the bottom
    _, pgm = write_ros_map(tmp_path / "m.yaml", OccupancyGrid(occ, 1.0, (0.0, 0.0)))
    with Image.open(pgm) as im:
        pixels = np.asarray(im)
    assert pixels[-1, 0] == 0 and (pixels != 0).sum() == pixels.size - 1


def test_a_shipped_slam_map_round_trips(tmp_path: Path) -> None:
    grid = load_map(ROOT / "examples" / "maps" / "turtlebot3_world" / "map.yaml")
    assert grid.unknown.any() and grid.occupied.any()
    _same(load_map(write_ros_map(tmp_path / "tb3.yaml", grid)[0]), grid)


def test_flo_command_writes_a_map_of_the_flo(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "flo.yaml"
    assert main(["flo", str(PAPER_MAP), "--formation", str(TRIANGLE), "--out", str(out)]) == 0
    grid = load_map(PAPER_MAP)
    flo = leader_obstacles(grid, regions_from_certificate(certify(load_formation(TRIANGLE))))
    back = load_map(out)
    np.testing.assert_array_equal(back.occupied, flo.blocked)
    assert not back.unknown.any()
    assert back.resolution_m == grid.resolution_m and back.origin_xy == grid.origin_xy
    assert "FLO" in out.read_text()
    # The PGM beside it is a user's file too: not replaced without --force.
    out.unlink()
    args = ["flo", str(PAPER_MAP), "--formation", str(TRIANGLE), "--out", str(out)]
    assert main(args) == 2
    assert "flo.pgm exists" in capsys.readouterr().err
    assert main([*args, "--force"]) == 0


def test_navfn_command_writes_reachability_and_shades(tmp_path: Path) -> None:
    out = tmp_path / "nf.yaml"
    goal = (13.05, 5.05)
    assert main(["navfn", str(PAPER_MAP), "--goal", *map(str, goal), "--formation",
                 str(TRIANGLE), "--out", str(out)]) == 0
    grid = load_map(PAPER_MAP)
    flo = leader_obstacles(grid, regions_from_certificate(certify(load_formation(TRIANGLE))))
    nf = navigation_function(grid, goal, free=flo.free).values
    back = load_map(out)
    np.testing.assert_array_equal(back.occupied, ~np.isfinite(nf))
    assert not back.unknown.any()
    # The shades give the NF back to within half a grey level of its range.
    with Image.open(image_path_for(out)) as im:
        pixels = np.asarray(im)[::-1].astype(float)
    reach = np.isfinite(nf)
    top = nf[reach].max()
    decoded = (254 - pixels[reach]) / 126 * top
    assert np.abs(decoded - nf[reach]).max() <= top / 126 / 2 + 1e-9
    assert pixels[grid.cell_of(np.array(goal))] == 254


def test_bad_paths_and_shapes(tmp_path: Path) -> None:
    grid = OccupancyGrid(np.zeros((3, 3), dtype=bool), 1.0, (0.0, 0.0))
    with pytest.raises(FormoptError, match=r"\.yaml"):
        write_ros_map(tmp_path / "m.png", grid)
    with pytest.raises(MapError, match="shape"):
        write_flo_map(tmp_path / "f.yaml", grid, np.zeros((2, 3), dtype=bool))
    with pytest.raises(MapError, match="shape"):
        write_nf_map(tmp_path / "n.yaml", grid, np.zeros((3, 2)))


def test_staged_write_names_the_final_image(tmp_path: Path) -> None:
    """Written under temporary names and renamed (as the CLI does): the YAML must name
    the final PGM, not the temporary one."""
    grid = OccupancyGrid(np.eye(5, dtype=bool), 0.5, (1.0, 2.0))
    yaml_tmp, pgm_tmp = tmp_path / ".m.yaml.tmp.yaml", tmp_path / ".m.pgm.tmp.pgm"
    write_flo_map(yaml_tmp, grid, grid.occupied, image_to=pgm_tmp, image_name="m.pgm")
    assert "image: m.pgm" in yaml_tmp.read_text()
    yaml_tmp.rename(tmp_path / "m.yaml")
    pgm_tmp.rename(tmp_path / "m.pgm")
    _same(load_map(tmp_path / "m.yaml"), grid)
    with pytest.raises(FormoptError, match="image file name"):
        write_ros_map(tmp_path / "x.yaml", grid, image_name="a\nb.pgm")
