"""Grids as ROS ``map_server`` maps: a YAML file and the PGM image it names.

What :func:`formopt.grid.load_map` (and Nav2's ``map_server``, RViz, a Nav2 keepout
filter mask) reads back, cell for cell:

- :func:`write_ros_map` writes any occupancy grid (occupied, free, unknown);
- :func:`write_flo_map` writes a formation-leader obstacle map: blocked cells are
  occupied (lethal: a keepout mask), all others free;
- :func:`write_nf_map` writes a navigation function: cells that cannot reach the goal
  are occupied, the others free, shaded by their NF value (white at the goal, mid-grey
  at the farthest reachable cell) so the image shows the function. The NF in metres
  is recoverable to 1/126 of its range from the pixel (the YAML's comment says how);
  the exact values are in ``navfn --out nf.npz``.

Images are trinary, 8-bit, ``negate: 0``, written top row first (ROS images have
their origin at the top left; grid row 0 is the bottom). Each class sits well inside
its band of ``p = (255 - pixel) / 255``: occupied 0 (p = 1 > ``occupied_thresh`` 0.65),
unknown 205 (p = 0.196), free 254 (p = 0.004 < ``free_thresh`` 0.1). The NF map has no
unknown cells and uses ``free_thresh: 0.5``, so all its shades 128–254 (p ≤ 0.498)
read as free.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formopt.exceptions import FormoptError, MapError
from formopt.grid import OccupancyGrid

__all__ = ["write_ros_map", "write_flo_map", "write_nf_map", "image_path_for"]

OCCUPIED_PIXEL = 0
UNKNOWN_PIXEL = 205
FREE_PIXEL = 254
# The NF's shades: the goal white (254), the farthest reachable cell NF_DARKEST.
NF_DARKEST = 128


def image_path_for(yaml_path: str | Path) -> Path:
    """The PGM written beside a map YAML: same name, suffix ``.pgm``."""
    return Path(yaml_path).with_suffix(".pgm")


def _check_yaml_path(path: str | Path) -> Path:
    out = Path(path)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise FormoptError(f"ROS map: expected a file ending in .yaml, got {str(out)!r}")
    return out


def _write(path: Path, pixels: np.ndarray, resolution_m: float,
           origin_xy: tuple[float, float], occupied_thresh: float, free_thresh: float,
           comment: str, image_to: str | Path | None, image_name: str | None
           ) -> tuple[Path, Path]:
    """Write the PGM (grid row 0 = bottom, so flipped) and the YAML naming it."""
    from PIL import Image

    image = image_path_for(path) if image_to is None else Path(image_to)
    name = image.name if image_name is None else str(image_name)
    if not name or "\n" in name or name != name.strip():
        raise FormoptError(f"ROS map: expected a plain image file name, got {name!r}")
    Image.fromarray(np.ascontiguousarray(pixels[::-1]).astype(np.uint8), mode="L").save(
        image, format="PPM")  # Pillow's PPM writer writes binary PGM (P5) for mode L
    # repr() of a float round-trips exactly through YAML, so origin and resolution do.
    lines = [
        *(f"# {c}" for c in comment.splitlines() if c),
        f"image: {name}",
        "mode: trinary",
        f"resolution: {float(resolution_m)!r}",
        f"origin: [{float(origin_xy[0])!r}, {float(origin_xy[1])!r}, 0.0]",
        "negate: 0",
        f"occupied_thresh: {occupied_thresh!r}",
        f"free_thresh: {free_thresh!r}",
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path, image


def write_ros_map(path: str | Path, grid: OccupancyGrid, *,
                  image_to: str | Path | None = None, image_name: str | None = None
                  ) -> tuple[Path, Path]:
    """Write ``grid`` as ``path`` (YAML) and the PGM beside it.

    Parameters
    ----------
    path : str or Path
        The YAML file (``.yaml``); the image is :func:`image_path_for` of it.
    grid : OccupancyGrid
        Occupied cells are written black, unknown cells grey (205), free cells white.
    image_to : str or Path, optional
        Write the PGM here instead (all three writers take it), e.g. a temporary file
        to be renamed; ``image_name`` is then the name the YAML gives (default: the
        name of the file written).
    image_name : str, optional
        The ``image:`` entry of the YAML, resolved by readers beside the YAML.

    Returns
    -------
    tuple of Path
        The YAML and the PGM written. ``load_map`` of the YAML gives back the same
        ``occupied``, ``unknown``, ``resolution_m`` and ``origin_xy``.
    """
    out = _check_yaml_path(path)
    pixels = np.full(grid.shape, FREE_PIXEL, dtype=np.uint8)
    pixels[grid.unknown] = UNKNOWN_PIXEL
    pixels[grid.occupied] = OCCUPIED_PIXEL
    return _write(out, pixels, grid.resolution_m, grid.origin_xy, 0.65, 0.1,
                  "written by formopt (formopt.ros_export.write_ros_map)", image_to, image_name)


def write_flo_map(path: str | Path, grid: OccupancyGrid, blocked: np.ndarray, *,
                  image_to: str | Path | None = None, image_name: str | None = None
                  ) -> tuple[Path, Path]:
    """Write a formation-leader obstacle map: blocked cells occupied, the rest free.

    Loaded by ``map_server`` it is a map (or a Nav2 keepout filter mask) in which the
    formation's leader may go exactly where no robot's certified region touches an
    obstacle; ``load_map`` gives ``occupied == blocked`` and no unknown cell.
    """
    out = _check_yaml_path(path)
    mask = np.asarray(blocked, dtype=bool)
    if mask.shape != grid.shape:
        raise MapError(f"FLO: expected an array of the map's shape {grid.shape}, "
                       f"got {mask.shape}")
    pixels = np.where(mask, OCCUPIED_PIXEL, FREE_PIXEL).astype(np.uint8)
    return _write(out, pixels, grid.resolution_m, grid.origin_xy, 0.65, 0.1, (
        "formation-leader obstacle map (FLO) written by formopt: occupied = cells where\n"
        "the leader must not be (some robot's certified region would touch an obstacle)"),
        image_to, image_name)


def write_nf_map(path: str | Path, grid: OccupancyGrid, values: np.ndarray, *,
                 image_to: str | Path | None = None, image_name: str | None = None
                 ) -> tuple[Path, Path]:
    """Write a navigation function: unreachable cells occupied, reachable ones shaded.

    A reachable cell's pixel is ``254 - round(126 · NF / NF_max)`` (254 at the goal,
    128 at the farthest cell), all of them free in ``map_server``'s trinary reading;
    ``load_map`` gives ``occupied == ~isfinite(values)`` and no unknown cell.
    """
    out = _check_yaml_path(path)
    nf = np.asarray(values, dtype=float)
    if nf.shape != grid.shape:
        raise MapError(f"NF: expected an array of the map's shape {grid.shape}, "
                       f"got {nf.shape}")
    reach = np.isfinite(nf)
    top = float(nf[reach].max()) if reach.any() else 0.0
    span = FREE_PIXEL - NF_DARKEST
    shade = np.zeros(nf.shape)
    if top > 0:
        shade[reach] = np.round(span * nf[reach] / top)
    pixels = np.where(reach, FREE_PIXEL - shade, OCCUPIED_PIXEL).astype(np.uint8)
    return _write(out, pixels, grid.resolution_m, grid.origin_xy, 0.65, 0.5, (
        "navigation function written by formopt: occupied = cannot reach the goal;\n"
        f"free pixels p (128..254) encode NF [m] = (254 - p) / {span} * {top!r}"),
        image_to, image_name)
