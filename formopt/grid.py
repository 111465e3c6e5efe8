"""Occupancy grids and their loaders.

Conventions (``docs/conventions.md``): ``occupied[row, col]``, row 0 is the **bottom**
row, y grows with the row index. Cell ``(row, col)`` covers
``[x0 + col·h, x0 + (col+1)·h] × [y0 + row·h, y0 + (row+1)·h]``.

Loaders (``docs/guide/maps.md``): ROS map_server YAML + PGM/PNG, plain images, Moving AI
``.map`` and ``.npz``; :func:`load_map` dispatches on the suffix.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formopt import limits
from formopt._readers import (
    finite,
    positive_resolution,
    read_yaml,
    require_regular,
    show_value,
    show_word,
)
from formopt.exceptions import MapError

__all__ = [
    "OccupancyGrid",
    "cell_coords",
    "cell_index",
    "load_map",
    "load_ros_yaml",
    "load_image",
    "load_movingai",
    "load_npz",
    "save_npz",
    "MOVINGAI_PASSABLE",
    "MOVINGAI_BLOCKED",
]


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A frozen occupancy grid.

    Parameters
    ----------
    occupied : bool array, (rows, cols)
        True where a cell is known to be occupied.
    resolution_m : float
        Cell side ``h``, m.
    origin_xy : tuple of float
        World position of the lower-left corner of cell ``(0, 0)``, m.
    unknown : bool array, (rows, cols), optional
        True where a cell's state is unknown; never True where ``occupied`` is.
        Defaults to all known.
    """

    occupied: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)
    unknown: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        occ = np.array(self.occupied, dtype=bool, copy=True)
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise MapError(f"grid: expected a 2-D occupancy array, got shape {occ.shape}")
        if occ.size > limits.MAX_CELLS:
            raise MapError(f"grid: expected at most {limits.MAX_CELLS} cells (docs/limits.md), "
                           f"got {occ.shape[0]} x {occ.shape[1]} = {occ.size}")
        h = self.resolution_m
        if isinstance(h, bool) or not isinstance(h, int | float | np.floating | np.integer):
            raise MapError(f"grid: resolution must be a positive number, got {show_value(h)}")
        h = positive_resolution(h, "grid")
        try:
            ox, oy = (finite(v) for v in self.origin_xy)
        except (TypeError, ValueError):
            shown = (f"({', '.join(show_value(v) for v in self.origin_xy)})"
                     if isinstance(self.origin_xy, tuple | list) and len(self.origin_xy) <= 3
                     else show_value(self.origin_xy))
            raise MapError(f"grid: origin must be (x, y) finite numbers, got {shown}") from None
        if max(abs(ox), abs(oy)) > limits.MAX_COORDINATE_M:
            raise MapError(f"grid: expected origin coordinates within +-{limits.MAX_COORDINATE_M:g}"
                           f" m (docs/limits.md), got ({ox:g}, {oy:g})")
        if self.unknown is None:
            unk = np.zeros_like(occ)
        else:
            unk = np.array(self.unknown, dtype=bool, copy=True)
            if unk.shape != occ.shape:
                raise MapError(
                    f"grid: unknown mask shape {unk.shape} differs from occupancy {occ.shape}"
                )
            unk &= ~occ
        occ.setflags(write=False)
        unk.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "unknown", unk)
        object.__setattr__(self, "resolution_m", float(h))
        object.__setattr__(self, "origin_xy", (ox, oy))

    # --- shape and geometry ----------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def rows(self) -> int:
        """Number of rows (y direction)."""
        return self.occupied.shape[0]

    @property
    def cols(self) -> int:
        """Number of columns (x direction)."""
        return self.occupied.shape[1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the mapped area, m."""
        x0, y0 = self.origin_xy
        h = self.resolution_m
        return (x0, x0 + self.cols * h, y0, y0 + self.rows * h)

    @property
    def blocked(self) -> np.ndarray:
        """Occupied or unknown: what safety must avoid."""
        return self.occupied | self.unknown

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` integer indices of the cells containing points ``xy`` (..., 2).

        Points outside the map get indices outside ``[0, rows) × [0, cols)``.
        """
        return cell_index(xy, self.origin_xy, self.resolution_m)

    def cell_coords(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` as real numbers, ``(xy − origin)/h``: :meth:`cell_of` before the floor."""
        return cell_coords(xy, self.origin_xy, self.resolution_m)

    def cell_center(self, row: np.ndarray | int, col: np.ndarray | int) -> np.ndarray:
        """World coordinates of cell centres, (..., 2)."""
        x0, y0 = self.origin_xy
        h = self.resolution_m
        return np.stack(
            np.broadcast_arrays(x0 + (np.asarray(col) + 0.5) * h, y0 + (np.asarray(row) + 0.5) * h),
            axis=-1,
        )

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether points ``xy`` (..., 2) lie inside the mapped rectangle."""
        row, col = self.cell_of(xy)
        return (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)

    def with_cells(
        self,
        occupied: np.ndarray | None = None,
        unknown: np.ndarray | None = None,
    ) -> OccupancyGrid:
        """A copy with new occupancy and/or unknown masks on the same geometry."""
        return OccupancyGrid(
            self.occupied if occupied is None else occupied,
            self.resolution_m,
            self.origin_xy,
            self.unknown if unknown is None else unknown,
        )


def cell_coords(xy: np.ndarray, origin_xy: tuple[float, float], resolution_m: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Real cell coordinates ``((y − y0)/h, (x − x0)/h)`` of points ``xy`` (..., 2).

    The one world → cell conversion: every module that locates points on a grid (the
    grid itself, the navigation function, the sensor) goes through it or
    :func:`cell_index`, so they all agree on which cell a point is in.
    """
    xy = np.asarray(xy, dtype=float)
    x0, y0 = origin_xy
    return (xy[..., 1] - y0) / resolution_m, (xy[..., 0] - x0) / resolution_m


def cell_index(xy: np.ndarray, origin_xy: tuple[float, float], resolution_m: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(row, col)`` int64 indices ``floor((xy − origin)/h)`` of points ``xy`` (..., 2)."""
    v, u = cell_coords(xy, origin_xy, resolution_m)
    return np.floor(v).astype(np.int64), np.floor(u).astype(np.int64)


# --- loaders -----------------------------------------------------------------------
MOVINGAI_PASSABLE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")
_IMAGE_SUFFIXES = (".png", ".pgm", ".ppm", ".pnm", ".bmp", ".jpg", ".jpeg", ".tif", ".tiff")
_MODES = ("trinary", "scale", "raw")


def load_map(path: str | Path, resolution_m: float | None = None) -> OccupancyGrid:
    """Load a map file, dispatching on its suffix.

    ``.yaml``/``.yml`` (ROS map_server), an image (``.png``, ``.pgm``...; needs
    ``resolution_m``), ``.map`` (Moving AI, 1 m cells) or ``.npz``
    (see :func:`save_npz`). Raises :class:`MapError` with one line.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return load_ros_yaml(p)
    if suffix == ".map":
        return load_movingai(p)
    if suffix == ".npz":
        return load_npz(p)
    if suffix in _IMAGE_SUFFIXES:
        if resolution_m is None:
            raise MapError(
                f"map {p}: expected a cell size for a plain image (--resolution H, in m), got none"
            )
        return load_image(p, resolution_m)
    raise MapError(
        f"map {p}: expected a .yaml, .yml, .png, .pgm, .map or .npz file, got {p.suffix!r}"
    )


def _read_shade(path: Path, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Pixel brightness in [0, 1] and opacity mask, image row 0 at the top.

    As map_server (nav2 ``map_io.cpp``): colour channels are averaged; in trinary mode
    an alpha channel is averaged in too; in scale mode a non-opaque pixel is unknown.
    """
    from PIL import Image, UnidentifiedImageError

    where = f"map image {path}"
    require_regular(path, limits.MAX_MAP_BYTES, "image file", where)
    try:
        with warnings.catch_warnings():
            # Pillow's own bomb check is replaced by formopt's cell limit, checked on
            # the header before any pixel is decoded.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img_cm = Image.open(path)
        with img_cm as img:
            w, h = img.size
            if w * h > limits.MAX_CELLS:
                raise MapError(f"{where}: expected at most {limits.MAX_CELLS} pixels "
                               f"(docs/limits.md), got {w} x {h} = {w * h}")
            img.load()
            im = img
            if im.mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif im.mode == "1":
                im = im.convert("L")
            elif im.mode == "PA":
                im = im.convert("RGBA")
            elif im.mode == "CMYK":
                im = im.convert("RGB")
            arr = np.asarray(im)
            bands = im.getbands()
            pil_mode = im.mode
    except FileNotFoundError:
        raise MapError(f"{where}: expected an existing file, got none") from None
    except Image.DecompressionBombError:
        raise MapError(f"{where}: expected at most {limits.MAX_CELLS} pixels "
                       f"(docs/limits.md), got more") from None
    except UnidentifiedImageError:
        raise MapError(f"{where}: expected an image Pillow can read, got another kind "
                       f"of file") from None
    except (OSError, ValueError, SyntaxError) as exc:
        raise MapError(f"{where}: expected a readable image, got "
                       f"{type(exc).__name__}: {str(exc)[:80]}") from None
    if pil_mode.startswith("I;16") or pil_mode == "I":
        full = 65535.0
    elif arr.dtype == np.uint8:
        full = 255.0
    else:
        raise MapError(f"map image {path}: expected 8- or 16-bit pixels, got mode {pil_mode!r}")
    arr = arr.astype(np.float64)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise MapError(f"map image {path}: expected a 2-D image, got shape {arr.shape}")
    has_alpha = "A" in bands
    if has_alpha:
        alpha = arr[..., bands.index("A")]
        colour = [arr[..., i] for i, b in enumerate(bands) if b != "A"]
    else:
        alpha = np.full(arr.shape[:2], full)
        colour = [arr[..., i] for i in range(arr.shape[2])]
    if len(colour) == 1:  # map_server reads grey as R = G = B
        colour = colour * 3
    channels = list(colour)
    if mode == "trinary" and has_alpha:
        channels.append(alpha)
    shade = np.sum(channels, axis=0) / len(channels) / full
    return shade, alpha == full


def _classify(
    shade: np.ndarray,
    opaque: np.ndarray,
    *,
    mode: str,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(occupied, unknown)`` in image orientation, map_server's rule per mode."""
    if mode == "raw":
        # map_server stores round(shade·255) as the cell value, 0..100 valid; the boolean
        # grid thresholds that value, read as a probability, like the other modes.
        value = np.round(shade * 255.0)
        valid = value <= 100
        occ = valid & (value / 100.0 > occupied_thresh)
        free = valid & (value / 100.0 < free_thresh)
        return occ, ~(occ | free)
    p = shade if negate else 1.0 - shade
    occ = occupied_thresh < p
    free = p < free_thresh
    if mode == "scale":
        # Cells between the thresholds get a graded value in map_server; a boolean grid
        # cannot hold it, so they stay unknown (free for the NF, occupied for safety).
        occ &= opaque
        free &= opaque
    return occ, ~(occ | free)


def _thresholds(occupied_thresh: Any, free_thresh: Any, where: str) -> tuple[float, float]:
    for name, v in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
            raise MapError(f"{where}: expected {name} a number in [0, 1], got {show_value(v)}")
    if free_thresh > occupied_thresh:
        raise MapError(
            f"{where}: expected free_thresh <= occupied_thresh, got {free_thresh} > "
            f"{occupied_thresh}"
        )
    return float(occupied_thresh), float(free_thresh)


def load_image(
    path: str | Path,
    resolution_m: float,
    origin_xy: tuple[float, float] = (0.0, 0.0),
    *,
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
    mode: str = "trinary",
) -> OccupancyGrid:
    """Load a plain image as a map (dark = occupied), with map_server's rule.

    Parameters
    ----------
    path : path to an image Pillow reads (PNG, PGM...).
    resolution_m : cell size, m.
    origin_xy : world position of the lower-left corner of the lower-left pixel, m.
    negate, occupied_thresh, free_thresh, mode : as in a map_server YAML file.
    """
    p = Path(path)
    where = f"map image {p}"
    h = positive_resolution(resolution_m, where)
    occ_t, free_t = _thresholds(occupied_thresh, free_thresh, where)
    if mode not in _MODES:
        raise MapError(f"{where}: expected mode one of {', '.join(_MODES)}, got {show_word(mode)}")
    shade, opaque = _read_shade(p, mode)
    occ, unk = _classify(
        shade, opaque, mode=mode, negate=bool(negate), occupied_thresh=occ_t, free_thresh=free_t
    )
    # Image row 0 is the top of the map; grid row 0 is the bottom.
    return OccupancyGrid(occ[::-1], h, origin_xy, unk[::-1])


def load_ros_yaml(path: str | Path) -> OccupancyGrid:
    """Load a ROS map_server map: a YAML file and the PGM/PNG image it names.

    Keys as nav2 ``loadMapYaml`` requires them: ``image``, ``resolution``, ``origin``
    ``[x, y, yaw]``, ``negate``, ``occupied_thresh``, ``free_thresh``; ``mode``
    (``trinary`` by default, ``scale``, ``raw``). A relative image path is taken from
    the YAML file's folder. The origin yaw is not representable in an axis-aligned grid
    and is ignored with a warning (as nav2's costmap does). Unknown extra keys are
    ignored, as map_server does.
    """
    p = Path(path)
    where = f"map {p}"
    data = read_yaml(p)
    for key in ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"):
        if key not in data:
            raise MapError(f"{where}: expected the key {key!r} (a ROS map_server YAML), "
                           f"got a mapping without it")
    image = data["image"]
    if not isinstance(image, str) or not image:
        raise MapError(f"{where}: expected image to be a file name, got {show_value(image)}")
    h = positive_resolution(data["resolution"], where)
    origin = data["origin"]
    try:
        if not isinstance(origin, list | tuple) or len(origin) != 3:
            raise ValueError("not a 3-vector")
        origin = [finite(v) for v in origin]
    except ValueError:
        shown = (f"[{', '.join(show_value(v) for v in origin)}]"
                 if isinstance(origin, list) and len(origin) <= 3 else show_value(origin))
        raise MapError(f"{where}: expected origin [x, y, yaw] (3 finite numbers), "
                       f"got {shown}") from None
    negate = data["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(f"{where}: expected negate 0 or 1, got {show_value(negate)}")
    mode = data.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in _MODES:
        raise MapError(f"{where}: expected mode one of {', '.join(_MODES)}, got {show_word(mode)}")
    occ_t, free_t = _thresholds(data["occupied_thresh"], data["free_thresh"], where)
    if origin[2] != 0:
        warnings.warn(
            f"{where}: origin yaw {origin[2]} ignored (grids are axis-aligned)", stacklevel=2
        )
    img_path = Path(image)
    if not img_path.is_absolute():
        img_path = p.parent / img_path
    return load_image(
        img_path,
        h,
        (float(origin[0]), float(origin[1])),
        negate=bool(negate),
        occupied_thresh=occ_t,
        free_thresh=free_t,
        mode=mode.lower(),
    )


def load_movingai(path: str | Path) -> OccupancyGrid:
    """Load a Moving AI ``.map`` file: 1 m cells, origin (0, 0).

    Passable ``.``, ``G``, ``S``; blocked ``@``, ``O``, ``T``, ``W``. A ``.scen``
    coordinate ``(x, y)`` (y counted from the top line) is cell
    ``(row, col) = (height - 1 - y, x)``, centre ``(x + 0.5, height - y - 0.5)``.
    """
    p = Path(path)
    where = f"map {p}"
    # Errors name the line, never echo it: a mistyped path may point at a secret file.
    try:
        raw = limits.read_regular(p, limits.MAX_MAP_BYTES, "Moving AI map file")
    except FileNotFoundError:
        raise MapError(f"{where}: expected an existing file, got none") from None
    except OSError as exc:
        raise MapError(f"{where}: expected a readable Moving AI map, got {exc.strerror}") from None
    except ValueError as exc:
        raise MapError(f"{where}: {exc}") from None
    try:
        lines = raw.decode("ascii").splitlines()
    except UnicodeDecodeError as exc:
        raise MapError(f"{where}: expected an ASCII Moving AI map, got a non-ASCII byte at "
                       f"offset {exc.start}") from None
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) != 2 or parts[0].lower() not in ("type", "height", "width"):
            raise MapError(
                f"{where}: expected a Moving AI header line 'type|height|width VALUE' "
                f"on line {i + 1}, got another line"
            )
        header[parts[0].lower()] = parts[1]
        i += 1
    dims = {}
    for key in ("height", "width"):
        value = header.get(key, "")
        if value.isdigit() and int(value) > limits.MAX_CELLS:
            raise MapError(f"{where}: expected at most {limits.MAX_CELLS} cells "
                           f"(docs/limits.md), got {key} {int(value)}")
        if not value.isdigit() or int(value) < 1:
            raise MapError(f"{where}: expected a Moving AI header with a positive integer "
                           f"{key} and a 'map' line, got " + ("none" if key not in header
                                                               else "another value"))
        dims[key] = int(value)
    rows, cols = dims["height"], dims["width"]
    if rows * cols > limits.MAX_CELLS:
        raise MapError(f"{where}: expected at most {limits.MAX_CELLS} cells (docs/limits.md), "
                       f"got {rows} x {cols} = {rows * cols}")
    if i == len(lines):
        raise MapError(f"{where}: expected a 'map' line after the header, got none")
    body = [ln.rstrip("\r") for ln in lines[i + 1 :]]
    while body and not body[-1]:
        body.pop()
    if len(body) != rows:
        raise MapError(f"{where}: expected {rows} map lines after 'map', got {len(body)}")
    bad = next((k for k, ln in enumerate(body) if len(ln) != cols), None)
    if bad is not None:
        raise MapError(
            f"{where}: expected {cols} characters on map line {bad + 1}, got {len(body[bad])}"
        )
    chars = np.frombuffer("".join(body).encode("ascii"), dtype=np.uint8).reshape(rows, cols)
    known = np.frombuffer("".join(sorted(MOVINGAI_PASSABLE | MOVINGAI_BLOCKED)).encode(), np.uint8)
    bad_cells = np.argwhere(~np.isin(chars, known))
    if bad_cells.size:
        r, c = (int(v) + 1 for v in bad_cells[0])
        raise MapError(
            f"{where}: expected only the characters .GS@OTW, got another character on map "
            f"line {r}, column {c}"
        )
    blocked = np.isin(chars, np.frombuffer("".join(sorted(MOVINGAI_BLOCKED)).encode(), np.uint8))
    return OccupancyGrid(blocked[::-1], 1.0, (0.0, 0.0))


def load_npz(path: str | Path) -> OccupancyGrid:
    """Load a grid saved by :func:`save_npz` (arrays ``occupied``, optional ``unknown``,
    ``resolution``, ``origin``); ``flo --out`` files load too."""
    import zipfile

    p = Path(path)
    where = f"map {p}"
    require_regular(p, limits.MAX_MAP_BYTES, ".npz file", where)
    try:
        with zipfile.ZipFile(p) as zf:
            # The sizes the archive declares, before anything is inflated (a zip bomb);
            # numpy checks each member's true length against its header when reading.
            inflated = sum(info.file_size for info in zf.infolist())
        budget = limits.MAX_CELLS * 9 + (1 << 20)  # occupied + unknown + float arrays
        if inflated > budget:
            raise MapError(f"{where}: expected at most {budget} bytes of arrays "
                           f"(docs/limits.md), got {inflated}")
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MapError(f"{where}: expected an existing file, got none") from None
    except zipfile.BadZipFile:
        raise MapError(f"{where}: expected a .npz archive (a zip of .npy arrays), got a "
                       f"truncated or different file") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.LargeZipFile) as exc:
        raise MapError(f"{where}: expected a readable .npz archive, got "
                       f"{type(exc).__name__}: {str(exc)[:80]}") from None
    for key in ("occupied", "resolution", "origin"):
        if key not in arrays:
            raise MapError(f"{where}: expected the array {key!r}, got {sorted(arrays)}")
    occ = arrays["occupied"]
    if occ.ndim != 2 or occ.dtype.kind not in "biu":
        raise MapError(
            f"{where}: expected 'occupied' a 2-D bool array, got {occ.dtype} {occ.shape}"
        )
    res = arrays["resolution"]
    origin = arrays["origin"]
    for key, arr in (("resolution", res), ("origin", origin)):
        if arr.dtype.kind not in "iuf":
            raise MapError(f"{where}: expected {key!r} real numbers, got dtype {arr.dtype}")
    if res.size != 1 or origin.shape != (2,):
        raise MapError(
            f"{where}: expected a scalar 'resolution' and a 2-vector 'origin', got shapes "
            f"{res.shape} and {origin.shape}"
        )
    unknown = arrays.get("unknown")
    if unknown is not None and unknown.dtype.kind not in "biu":
        raise MapError(f"{where}: expected 'unknown' a bool array, got {unknown.dtype}")
    return OccupancyGrid(
        occ.astype(bool),
        positive_resolution(res.reshape(()).item(), where),
        (origin[0].item(), origin[1].item()),
        None if unknown is None else unknown.astype(bool),
    )


def save_npz(path: str | Path, grid: OccupancyGrid) -> None:
    """Write ``grid`` as arrays ``occupied``, ``unknown``, ``resolution``, ``origin``."""
    np.savez_compressed(
        Path(path),
        occupied=grid.occupied,
        unknown=grid.unknown,
        resolution=np.float64(grid.resolution_m),
        origin=np.asarray(grid.origin_xy, dtype=np.float64),
    )
