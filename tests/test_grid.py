"""Tests of the map loaders (formopt.grid)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from formopt.exceptions import MapError
from formopt.grid import (
    OccupancyGrid,
    load_image,
    load_map,
    load_movingai,
    load_npz,
    load_ros_yaml,
    save_npz,
)

DATA = Path(__file__).resolve().parent / "data"
TESTMAP = DATA / "ros" / "nav2_testmap"
ALL_MAPS = sorted(DATA.rglob("*.yaml")) + sorted(DATA.rglob("*.map"))


def _expected_testmap() -> np.ndarray:
    """g_valid_image_content of map_server's test_constants.cpp, row 0 = bottom."""
    text = (TESTMAP / "test_constants.cpp").read_text()
    body = re.search(r"g_valid_image_content\[\] = \{(.*?)\};", text, re.S).group(1)
    vals = np.array([int(v) for v in body.replace("\n", " ").split(",") if v.strip()])
    return vals.reshape(10, 10)


def _load_quiet(path, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the test map's origin yaw
        return load_map(path, *args)


@pytest.mark.parametrize("name", ["testmap.yaml", "testmap.pgm", "testmap.png"])
def test_nav2_testmap_exact_occupancy(name):
    grid = _load_quiet(TESTMAP / name, 0.1)
    expected = _expected_testmap()
    assert set(np.unique(expected)) == {0, 100}
    np.testing.assert_array_equal(grid.occupied, expected == 100)
    assert not grid.unknown.any()
    assert grid.resolution_m == 0.1


def test_nav2_testmap_geometry_and_yaw_warning():
    with pytest.warns(UserWarning, match="yaw"):
        grid = load_ros_yaml(TESTMAP / "testmap.yaml")
    assert grid.origin_xy == (2.0, 3.0)
    # lower-left pixel of the image is cell (0, 0): origin is its lower-left corner
    assert grid.cell_of(np.array([2.05, 3.05])) == (0, 0)


@pytest.mark.parametrize("path", ALL_MAPS, ids=lambda p: p.name)
def test_every_map_loads(path):
    grid = _load_quiet(path)
    assert grid.rows > 0 and grid.cols > 0
    assert grid.occupied.any() and (~grid.occupied).any()
    assert not (grid.occupied & grid.unknown).any()


def test_every_shared_map_loads_when_present():
    shared = Path(__file__).resolve().parents[2] / "shared" / "data"
    if not shared.is_dir():
        pytest.skip("../shared/data not beside the repository")
    paths = sorted(shared.rglob("*.yaml")) + sorted(shared.rglob("*.map"))
    assert len(paths) >= 11
    for p in paths:
        assert _load_quiet(p).occupied.any()


def test_ros_trinary_rule_on_real_pixels():
    # turtlebot3 map: pixel values {0, 205, 254}; p = (255 - v) / 255
    grid = load_ros_yaml(DATA / "ros" / "turtlebot3_world" / "map.yaml")
    raw = np.asarray(Image.open(DATA / "ros" / "turtlebot3_world" / "map.pgm"))[::-1]
    np.testing.assert_array_equal(grid.occupied, raw == 0)
    np.testing.assert_array_equal(grid.unknown, raw == 205)  # p = 0.196... ≥ free_thresh
    assert grid.shape == (384, 384) and grid.origin_xy == (-10.0, -10.0)


def test_movingai_orientation_and_characters(tmp_path):
    text = "type octile\nheight 3\nwidth 4\nmap\n@.GS\n.OTW\n....\n"
    p = tmp_path / "m.map"
    p.write_text(text)
    grid = load_movingai(p)
    # line 0 (top) is grid row 2
    expected = np.array([[0, 0, 0, 0], [0, 1, 1, 1], [1, 0, 0, 0]], dtype=bool)
    np.testing.assert_array_equal(grid.occupied, expected)
    assert grid.resolution_m == 1.0 and grid.origin_xy == (0.0, 0.0)


def _write_png(path: Path, pixels: np.ndarray, mode: str | None = None) -> Path:
    Image.fromarray(pixels.astype(np.uint8), mode=mode).save(path)
    return path


def _yaml(path: Path, image_name: str, **over) -> Path:
    keys = {"image": image_name, "resolution": 0.5, "origin": "[1.0, -1.0, 0.0]", "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196}
    keys.update(over)
    path.write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None))
    return path


def test_negate_and_thresholds(tmp_path):
    px = np.array([[0, 100, 200, 255]])
    img = _write_png(tmp_path / "a.png", px)
    g = load_ros_yaml(_yaml(tmp_path / "a.yaml", "a.png"))
    # p = 1, .608, .216, 0 -> occ, unknown, unknown, free
    np.testing.assert_array_equal(g.occupied[0], [True, False, False, False])
    np.testing.assert_array_equal(g.unknown[0], [False, True, True, False])
    gn = load_ros_yaml(_yaml(tmp_path / "b.yaml", "a.png", negate=1))
    # p = shade: 0, .392, .784, 1 -> free, unknown, occ, occ
    np.testing.assert_array_equal(gn.occupied[0], [False, False, True, True])
    np.testing.assert_array_equal(gn.unknown[0], [False, True, False, False])
    gp = load_image(img, 0.5, free_thresh=0.5, occupied_thresh=0.6)
    np.testing.assert_array_equal(gp.occupied[0], [True, True, False, False])
    assert gp.origin_xy == (0.0, 0.0) and g.origin_xy == (1.0, -1.0)


def test_rgb_is_averaged_and_alpha_as_map_server(tmp_path):
    rgb = np.zeros((1, 2, 3))
    rgb[0, 0] = (255, 0, 0)  # mean 85 -> p = .667 -> occupied
    rgb[0, 1] = (255, 255, 0)  # mean 170 -> p = .333 -> unknown
    _write_png(tmp_path / "c.png", rgb, "RGB")
    g = load_image(tmp_path / "c.png", 1.0)
    np.testing.assert_array_equal(g.occupied[0], [True, False])
    np.testing.assert_array_equal(g.unknown[0], [False, True])
    rgba = np.zeros((1, 2, 4))
    rgba[0, 0] = (255, 255, 255, 0)  # trinary: alpha averaged in, (3·255 + 0)/4 -> p = .25
    rgba[0, 1] = (255, 255, 255, 255)
    _write_png(tmp_path / "d.png", rgba, "RGBA")
    t = load_image(tmp_path / "d.png", 1.0, mode="trinary")
    np.testing.assert_array_equal(t.unknown[0], [True, False])
    s = load_image(tmp_path / "d.png", 1.0, mode="scale")  # scale: transparent = unknown
    np.testing.assert_array_equal(s.unknown[0], [True, False])
    s2 = load_image(tmp_path / "d.png", 1.0, mode="scale", free_thresh=0.3)
    np.testing.assert_array_equal(s2.unknown[0], [True, False])
    t2 = load_image(tmp_path / "d.png", 1.0, mode="trinary", free_thresh=0.3)
    np.testing.assert_array_equal(t2.unknown[0], [False, False])


def test_raw_mode(tmp_path):
    _write_png(tmp_path / "r.png", np.array([[0, 50, 100, 101]]))
    g = load_image(tmp_path / "r.png", 1.0, mode="raw", free_thresh=0.25, occupied_thresh=0.65)
    np.testing.assert_array_equal(g.occupied[0], [False, False, True, False])
    np.testing.assert_array_equal(g.unknown[0], [False, True, False, True])


def test_npz_round_trip(tmp_path):
    occ = np.zeros((3, 5), dtype=bool)
    occ[1, 2] = True
    unk = np.zeros_like(occ)
    unk[0, 0] = True
    g = OccupancyGrid(occ, 0.25, (-1.0, 2.0), unk)
    save_npz(tmp_path / "g.npz", g)
    h = load_map(tmp_path / "g.npz")
    np.testing.assert_array_equal(h.occupied, occ)
    np.testing.assert_array_equal(h.unknown, unk)
    assert (h.resolution_m, h.origin_xy) == (0.25, (-1.0, 2.0))
    assert load_npz(tmp_path / "g.npz").shape == (3, 5)


# --- bad input: one line, MapError ----------------------------------------------------
def _bad(tmp_path: Path, case: str) -> tuple[Path, float | None]:
    png = _write_png(tmp_path / "ok.png", np.full((2, 2), 255))
    if case == "missing file":
        return tmp_path / "nope.yaml", None
    if case == "corrupt image":
        p = tmp_path / "bad.png"
        p.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
        return p, 1.0
    if case == "yaml names corrupt image":
        (tmp_path / "bad.pgm").write_bytes(b"P5\n10 10\n255\n\x00")
        return _yaml(tmp_path / "m.yaml", "bad.pgm"), None
    if case == "yaml names missing image":
        return _yaml(tmp_path / "m.yaml", "missing.pgm"), None
    if case.startswith("yaml missing "):
        return _yaml(tmp_path / "m.yaml", png.name, **{case.split()[-1]: None}), None
    if case == "occupied_thresh > 1":
        return _yaml(tmp_path / "m.yaml", png.name, occupied_thresh=1.5), None
    if case == "free > occupied":
        return _yaml(tmp_path / "m.yaml", png.name, free_thresh=0.8), None
    if case == "negative resolution":
        return _yaml(tmp_path / "m.yaml", png.name, resolution=-0.1), None
    if case == "bad origin":
        return _yaml(tmp_path / "m.yaml", png.name, origin="[1, 2]"), None
    if case == "bad mode":
        return _yaml(tmp_path / "m.yaml", png.name, mode="fancy"), None
    if case == "yaml not a mapping":
        p = tmp_path / "l.yaml"
        p.write_text("- 1\n- 2\n")
        return p, None
    if case == "yaml syntax":
        p = tmp_path / "s.yaml"
        p.write_text("image: [unclosed\n")
        return p, None
    if case == "png without resolution":
        return png, None
    if case == "unknown suffix":
        p = tmp_path / "map.txt"
        p.write_text("hello")
        return p, None
    if case == "movingai bad char":
        p = tmp_path / "x.map"
        p.write_text("type octile\nheight 1\nwidth 2\nmap\n.X\n")
        return p, None
    if case == "movingai short line":
        p = tmp_path / "x.map"
        p.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n.\n")
        return p, None
    if case == "movingai no header":
        p = tmp_path / "x.map"
        p.write_text("hello world\n")
        return p, None
    if case == "npz missing array":
        p = tmp_path / "x.npz"
        np.savez(p, occupied=np.zeros((2, 2), bool))
        return p, None
    if case == "npz not an archive":
        p = tmp_path / "x.npz"
        p.write_text("not a zip")
        return p, None
    raise AssertionError(case)


BAD_CASES = [
    "missing file", "corrupt image", "yaml names corrupt image", "yaml names missing image",
    "yaml missing image", "yaml missing resolution", "yaml missing origin",
    "yaml missing negate", "yaml missing occupied_thresh", "yaml missing free_thresh",
    "occupied_thresh > 1", "free > occupied", "negative resolution", "bad origin", "bad mode",
    "yaml not a mapping", "yaml syntax", "png without resolution", "unknown suffix",
    "movingai bad char", "movingai short line", "movingai no header", "npz missing array",
    "npz not an archive",
]


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_is_one_line_map_error(tmp_path, case):
    path, res = _bad(tmp_path, case)
    with pytest.raises(MapError) as info:
        load_map(path, res)
    msg = str(info.value)
    assert "\n" not in msg and "expected" in msg


def test_sixteen_bit_and_palette_images(tmp_path):
    Image.fromarray(np.array([[0, 30000, 65535]], dtype=np.uint16)).save(tmp_path / "w.png")
    g16 = load_image(tmp_path / "w.png", 1.0)
    # 30000 / 65535 = .458 -> p = .542: between the thresholds
    np.testing.assert_array_equal(g16.occupied[0], [True, False, False])
    np.testing.assert_array_equal(g16.unknown[0], [False, True, False])
    pal = Image.fromarray(np.array([[0, 1, 2]], np.uint8), mode="P")
    pal.putpalette([0, 0, 0, 128, 128, 128, 255, 255, 255])
    pal.save(tmp_path / "p.png")
    gp = load_image(tmp_path / "p.png", 1.0)
    np.testing.assert_array_equal(gp.occupied[0], [True, False, False])
    np.testing.assert_array_equal(gp.unknown[0], [False, True, False])


def test_yaml_with_absolute_image_path_and_scale_mode(tmp_path):
    img = _write_png(tmp_path / "abs.png", np.array([[0, 128, 255]]))
    sub = tmp_path / "sub"
    sub.mkdir()
    g = load_ros_yaml(_yaml(sub / "m.yaml", str(img), mode="scale"))
    np.testing.assert_array_equal(g.occupied[0], [True, False, False])
    np.testing.assert_array_equal(g.unknown[0], [False, True, False])
