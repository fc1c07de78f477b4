"""Occupancy images: reading PGM/PBM (and PNG via pillow) and turning pixels into boxes.

Images are ``(H, W)`` arrays whose row 0 is the *top* of the picture; the world frame has
y up, so :func:`occupancy_to_boxes` flips rows: pixel ``(i, j)`` covers
``x in origin_x + [j, j+1] * res`` and ``y in origin_y + [H-1-i, H-i] * res``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxplan.errors import ConfigError
from jaxplan.limits import MAX_BITMAP_PIXELS, MAX_BITMAP_RUNS
from jaxplan.maps.shapes import (
    MAX_BOXES,
    Bounds,
    Slab,
    chains_to_boxes,
    clip_boxes,
    link_chains,
    merge_exact,
    swap_xy,
)

_WHITESPACE = b" \t\n\r\v\f"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- reading


def _header(data: bytes, count: int, file: str) -> tuple[list[int], int]:
    """The ``count`` integers after the 2-byte magic, skipping whitespace and ``#`` comments.

    Returns the integers and the offset just past the last one.
    """
    pos, values = 2, []
    while len(values) < count:
        while pos < len(data) and (data[pos] in _WHITESPACE or data[pos] == ord("#")):
            if data[pos] == ord("#"):
                while pos < len(data) and data[pos] not in b"\n\r":
                    pos += 1
            else:
                pos += 1
        start = pos
        while pos < len(data) and data[pos] not in _WHITESPACE and data[pos] != ord("#"):
            pos += 1
        token = data[start:pos]
        if not token:
            raise ConfigError(file, "", "truncated image header")
        if not token.isdigit():
            raise ConfigError(file, "", f"bad image header value {token[:20]!r}")
        values.append(int(token))
    return values, pos


def _ascii_body(data: bytes, pos: int) -> str:
    """The text after the header with ``#`` comments removed."""
    return re.sub(r"#[^\n\r]*", " ", data[pos:].decode("ascii", errors="replace"))


def _check_size(width: int, height: int, file: str) -> None:
    if width < 1 or height < 1:
        raise ConfigError(file, "", f"image dimensions must be positive, got {width} x {height}")
    if width * height > MAX_BITMAP_PIXELS:
        raise ConfigError(file, "", f"a {width} x {height} image has more than "
                          f"{MAX_BITMAP_PIXELS} pixels (limit)")


def parse_netpbm(data: bytes, file: str = "<image>") -> tuple[np.ndarray, int, bool]:
    """Decode a PBM (P1/P4) or PGM (P2/P5) image.

    Returns ``(values (H, W) int64, maxval, is_bitmap)``; for PBM ``maxval = 1`` and a value
    of 1 means black.
    """
    magic = data[:2]
    if magic not in (b"P1", b"P2", b"P4", b"P5") or not (
            len(data) > 2 and (data[2] in _WHITESPACE or data[2] == ord("#"))):
        raise ConfigError(file, "", f"not a PBM (P1/P4) or PGM (P2/P5) image "
                          f"(starts with {data[:2]!r})")
    is_bitmap = magic in (b"P1", b"P4")
    (width, height, *rest), pos = _header(data, 2 if is_bitmap else 3, file)
    _check_size(width, height, file)
    maxval = 1 if is_bitmap else rest[0]
    if not 1 <= maxval <= 65535:
        raise ConfigError(file, "", f"maxval must be in 1..65535, got {maxval}")
    n = width * height
    if magic == b"P1":
        digits = re.sub(r"\s+", "", _ascii_body(data, pos))
        if set(digits) - {"0", "1"}:
            raise ConfigError(file, "", "P1 pixels must be 0 or 1")
        if len(digits) != n:
            raise ConfigError(file, "", f"expected {n} pixels for {width} x {height}, "
                              f"got {len(digits)}")
        values = (np.frombuffer(digits.encode(), dtype=np.uint8) - ord("0")).astype(np.int64)
    elif magic == b"P2":
        tokens = _ascii_body(data, pos).split()
        if len(tokens) != n:
            raise ConfigError(file, "", f"expected {n} pixels for {width} x {height}, "
                              f"got {len(tokens)}")
        if not all(t.isdigit() for t in tokens):
            raise ConfigError(file, "", "P2 pixels must be non-negative integers")
        values = np.array([int(t) for t in tokens], dtype=np.int64)
    else:
        raster = data[pos + 1:]
        if magic == b"P4":
            row_bytes = (width + 7) // 8
            need = row_bytes * height
        else:
            itemsize = 1 if maxval < 256 else 2
            need = n * itemsize
        if len(raster) != need:
            raise ConfigError(file, "", f"expected {need} raster bytes for {width} x {height}, "
                              f"got {len(raster)}")
        if magic == b"P4":
            packed = np.frombuffer(raster, dtype=np.uint8).reshape(height, row_bytes)
            return np.unpackbits(packed, axis=1)[:, :width].astype(np.int64), 1, True
        dtype = np.uint8 if maxval < 256 else np.dtype(">u2")
        values = np.frombuffer(raster, dtype=dtype).astype(np.int64)
    if values.max(initial=0) > maxval:
        raise ConfigError(file, "", f"pixel value {int(values.max())} exceeds maxval {maxval}")
    return values.reshape(height, width), maxval, is_bitmap


def _read_png(path: str) -> tuple[np.ndarray, int]:
    """Grey values ``(H, W)`` and their maxval of a PNG, through pillow (imported lazily)."""
    try:
        from PIL import Image
    except ImportError:
        raise ConfigError(path, "", "reading PNG images needs pillow "
                          "(pip install pillow), or convert the image to PGM") from None
    try:
        with Image.open(path) as img:
            _check_size(*img.size, path)
            if img.mode.startswith("I;16"):
                return np.asarray(img).astype(np.int64), 65535
            return np.asarray(img.convert("L")).astype(np.int64), 255
    except (OSError, ValueError) as e:
        raise ConfigError(path, "", f"cannot read PNG image: {e}") from None


def read_bitmap(path: str | Path, threshold: float = 0.5, invert: bool = False) -> np.ndarray:
    """Occupancy ``(H, W)`` bool of a PBM, PGM or PNG image; row 0 is the image's top.

    PGM/PNG: a pixel is occupied when its value is below ``threshold * maxval`` (dark is
    occupied); PBM: bit 1 (black) is occupied and ``threshold`` is not used. ``invert``
    swaps occupied and free. Raises :class:`ConfigError` naming ``path``.
    """
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise ConfigError(file, "", f"cannot read image: {e.strerror or e}") from None
    if data.startswith(_PNG_MAGIC):
        values, maxval = _read_png(file)
        occ = values < threshold * maxval
    else:
        values, maxval, is_bitmap = parse_netpbm(data, file)
        occ = values == 1 if is_bitmap else values < threshold * maxval
    return ~occ if invert else occ


# --------------------------------------------------------------------------- boxes


def row_slabs(occ_up: np.ndarray) -> list[Slab]:
    """One slab per pixel row of a y-up occupancy ``(H, W)``: its runs of occupied pixels,
    in pixel units, keyed by ``(x0, x1)`` so identical runs of adjacent rows merge."""
    h, w = occ_up.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = occ_up
    d = np.diff(padded, axis=1)
    rs, x0 = np.nonzero(d == 1)
    _, x1 = np.nonzero(d == -1)
    bounds = np.searchsorted(rs, np.arange(h + 1))
    slabs: list[Slab] = []
    x0l, x1l = x0.tolist(), x1.tolist()
    for r in range(h):
        runs = range(bounds[r], bounds[r + 1])
        slabs.append((float(r), float(r + 1),
                      [((x0l[k], x1l[k]), float(x0l[k]), float(x0l[k]), float(x1l[k]),
                        float(x1l[k])) for k in runs]))
    return slabs


def _runs(occ: np.ndarray) -> int:
    """Runs of occupied pixels along the rows of ``occ``."""
    occ = np.asarray(occ, bool)
    if occ.size == 0:
        return 0
    starts = occ[:, 0].sum() + (occ[:, 1:] & ~occ[:, :-1]).sum()
    return int(starts)


def occupancy_to_boxes(occ: np.ndarray, origin: Sequence[float] = (0.0, 0.0),
                       resolution: float = 1.0, tolerance: float = 0.0,
                       bounds: Bounds | None = None) -> np.ndarray:
    """Boxes ``(B, 4)`` covering the occupied pixels of ``occ`` ``(H, W)`` (row 0 = top).

    With ``tolerance = 0`` the union of the boxes is exactly the set of occupied pixels:
    runs of each row, stacked while identical in the next rows, in whichever of the two
    orientations (rows or columns) gives fewer boxes, then merged where two boxes form an
    exact rectangle. With ``tolerance > 0`` (world units) a box may also cover free pixels
    within ``tolerance`` of an occupied one (see :mod:`jaxplan.maps.shapes`). ``origin`` is
    the world position of the image's bottom-left corner; boxes are clipped to ``bounds``.
    """
    occ_up = np.asarray(occ, dtype=bool)[::-1]
    if occ_up.ndim != 2:
        raise ValueError(f"occupancy must be 2-D, got shape {occ_up.shape}")
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    tol_px = float(tolerance) / resolution
    runs = max(_runs(occ_up), _runs(occ_up.T))
    if runs > MAX_BITMAP_RUNS:
        raise ValueError(f"the image has {runs} runs of occupied pixels in its "
                         f"{'rows' if _runs(occ_up) >= _runs(occ_up.T) else 'columns'}; more "
                         f"than {MAX_BITMAP_RUNS} (limit; use a coarser or cleaner image)")
    limit = MAX_BOXES

    def make(grid: np.ndarray) -> np.ndarray:
        return merge_exact(chains_to_boxes(link_chains(row_slabs(grid)), tol_px, None, limit))

    def attempt(grid: np.ndarray) -> np.ndarray | None:
        try:
            return make(grid)
        except ValueError as e:
            if "needs more than" not in str(e):
                raise
            return None

    direct = attempt(occ_up)
    other = attempt(np.ascontiguousarray(occ_up.T))
    if direct is None and other is None:
        raise ValueError(f"needs more than {MAX_BOXES} boxes at tolerance {tolerance:g} "
                         "(limit; raise the tolerance or use a coarser image)")
    other = None if other is None else swap_xy(other)
    px = direct if other is None or (direct is not None and len(direct) <= len(other)) \
        else other
    world = px * resolution + np.array([origin[0], origin[1], origin[0], origin[1]])
    return clip_boxes(world, bounds)
