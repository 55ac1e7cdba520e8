"""Colour images of disparity, events and errors; PNG panels. All images are RGB uint8 [H, W, 3]."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from .._errors import ShapeError
from ..events import EventStream

#: KITTI devkit error colours: normalised error ``n = min(|e|/3, |e|/(0.05·gt))``
#: in ``[lo, hi)`` gets the RGB colour; n ≥ 1 is a D1 outlier.
KITTI_ERROR_BINS = (
    (0.0, 0.0625, (49, 54, 149)),
    (0.0625, 0.125, (69, 117, 180)),
    (0.125, 0.25, (116, 173, 209)),
    (0.25, 0.5, (171, 217, 233)),
    (0.5, 1.0, (224, 243, 248)),
    (1.0, 2.0, (254, 224, 144)),
    (2.0, 4.0, (253, 174, 97)),
    (4.0, 8.0, (244, 109, 67)),
    (8.0, 16.0, (215, 48, 39)),
    (16.0, np.inf, (165, 0, 38)),
)
ON_COLOUR = (255, 0, 0)
OFF_COLOUR = (0, 0, 255)


def _colour(name: str, value) -> np.ndarray:
    c = np.asarray(value)
    if c.shape != (3,) or c.dtype.kind not in "iu" or c.min() < 0 or c.max() > 255:
        raise ShapeError(f"{name}: expected an RGB triple of integers in [0, 255], got {value!r}")
    return c.astype(np.uint8)


#: Colour maps read from OpenCV's built-in tables (``cv2.applyColorMap``), which equal matplotlib's
#: 256-entry tables of the same name exactly (tests compare them); other names fall back to matplotlib.
OPENCV_COLOUR_MAPS = ("cividis", "inferno", "magma", "plasma", "turbo", "viridis")


@lru_cache(maxsize=16)
def colour_table(cmap: str) -> np.ndarray:
    """The 256-entry RGB table of a colour map, uint8 ``[256, 3]`` (read-only).

    The maps of :data:`OPENCV_COLOUR_MAPS` come from OpenCV without importing matplotlib; any other
    matplotlib name is looked up in matplotlib (imported then).
    """
    if not isinstance(cmap, str):
        raise ShapeError(f"cmap: expected a colour-map name, found {cmap!r}")
    if cmap in OPENCV_COLOUR_MAPS:
        import cv2

        grey = np.arange(256, dtype=np.uint8)[None]
        lut = np.ascontiguousarray(cv2.applyColorMap(grey, getattr(cv2, f"COLORMAP_{cmap.upper()}"))[0, :, ::-1])
    else:
        import matplotlib

        try:
            cm = matplotlib.colormaps[cmap]
        except KeyError as exc:
            raise ShapeError(f"cmap: unknown colour map {cmap!r} (OpenCV's {OPENCV_COLOUR_MAPS} or a matplotlib "
                             "name)") from exc
        lut = (np.asarray(cm(np.linspace(0.0, 1.0, 256)))[:, :3] * 255.0 + 0.5).astype(np.uint8)
    lut.flags.writeable = False
    return lut


def _image2d(name: str, a) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.dtype.kind not in "fiub":
        raise ShapeError(f"{name}: expected a numeric [H, W] array, found {arr.dtype} {arr.shape}")
    return arr.astype(np.float64)


def colorize_disparity(disp, *, max_disp: float, min_disp: float = 0.0, cmap: str = "magma",
                       invalid_colour=(0, 0, 0)) -> np.ndarray:
    """Colour a disparity map with a fixed range (so frames and methods compare).

    Parameters
    ----------
    disp : array_like, shape (H, W)
        Disparity in pixels; NaN/±inf are invalid.
    max_disp, min_disp : float
        Range mapped onto the colour map; values outside are clipped.
    cmap : str
        A colour-map name: OpenCV's tables for :data:`OPENCV_COLOUR_MAPS` (no matplotlib import),
        else matplotlib's.
    invalid_colour : (int, int, int)
        RGB of invalid pixels (black by default).

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8 (RGB)

    Examples
    --------
    >>> import numpy as np
    >>> img = colorize_disparity(np.array([[0.0, np.nan, 192.0]]), max_disp=192)
    >>> img.shape, img[0, 1].tolist()
    ((1, 3, 3), [0, 0, 0])
    """
    d = _image2d("disp", disp)
    if not np.isfinite(max_disp) or not np.isfinite(min_disp) or not max_disp > min_disp:
        raise ShapeError(f"need finite min_disp < max_disp, got min_disp={min_disp!r}, max_disp={max_disp!r}")
    lut = colour_table(cmap)
    valid = np.isfinite(d)
    idx = np.zeros(d.shape, dtype=np.intp)
    scaled = (np.clip(d[valid], min_disp, max_disp) - min_disp) / (max_disp - min_disp)
    idx[valid] = np.rint(scaled * 255.0).astype(np.intp)
    out = lut[idx]
    out[~valid] = _colour("invalid_colour", invalid_colour)
    return out


def colorbar(*, max_disp: float, min_disp: float = 0.0, cmap: str = "magma", height_px: int = 260,
             width_px: int = 56, n_ticks: int = 5, unit: str = "px") -> np.ndarray:
    """A vertical colour bar (top = ``max_disp``) with tick labels, to sit beside :func:`colorize_disparity`.

    Returns
    -------
    image : ndarray, shape (height_px, width_px, 3), uint8 (RGB)
        White background; the bar fills the left ``width_px // 3`` columns.
    """
    import cv2

    if height_px < 16 or width_px < 24 or n_ticks < 2:
        raise ShapeError(f"colorbar needs height_px ≥ 16, width_px ≥ 24, n_ticks ≥ 2; got "
                         f"{height_px}, {width_px}, {n_ticks}")
    values = np.linspace(max_disp, min_disp, height_px)[:, None]
    bar_w = width_px // 3
    out = np.full((height_px, width_px, 3), 255, dtype=np.uint8)
    out[:, :bar_w] = colorize_disparity(np.repeat(values, bar_w, axis=1), max_disp=max_disp, min_disp=min_disp,
                                        cmap=cmap)
    canvas = np.ascontiguousarray(out)
    for k in range(n_ticks):
        row = int(round(k * (height_px - 1) / (n_ticks - 1)))
        value = max_disp - k * (max_disp - min_disp) / (n_ticks - 1)
        canvas[row, bar_w:bar_w + 3] = 0
        y = min(max(row + 4, 10), height_px - 2)
        cv2.putText(canvas, f"{value:g}", (bar_w + 4, y), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(canvas, unit, (bar_w + 4, height_px // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (80, 80, 80), 1,
                cv2.LINE_AA)
    return canvas


def colorize_events(rep_or_stream, *, background: str = "white") -> np.ndarray:
    """The paper's event image: ON pixels red, OFF pixels blue, OFF drawn over ON.

    Parameters
    ----------
    rep_or_stream : EventStream or array_like, shape (2, H, W)
        A stream, or a count image with channel 0 = OFF and 1 = ON counts.
    background : {"white", "black"}

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8 (RGB)
    """
    if background not in ("white", "black"):
        raise ShapeError(f"background must be 'white' or 'black', got {background!r}")
    if isinstance(rep_or_stream, EventStream):
        s = rep_or_stream
        on = np.zeros(s.shape, dtype=bool)
        off = np.zeros(s.shape, dtype=bool)
        x, y, p = s.x.astype(np.intp), s.y.astype(np.intp), s.p
        on[y[p == 1], x[p == 1]] = True
        off[y[p == 0], x[p == 0]] = True
    else:
        rep = np.asarray(rep_or_stream)
        if rep.ndim != 3 or rep.shape[0] != 2 or rep.dtype.kind not in "fiub":
            raise ShapeError(
                f"rep_or_stream: expected an EventStream or a [2, H, W] count image (0 = OFF, 1 = ON), "
                f"found {rep.dtype} {rep.shape}"
            )
        off, on = rep[0] > 0, rep[1] > 0
    out = np.full(on.shape + (3,), 255 if background == "white" else 0, dtype=np.uint8)
    out[on] = ON_COLOUR
    out[off] = OFF_COLOUR
    return out


def error_map(pred, gt, *, max_disp: float = 192, abs_thresh_px: float = 3.0, rel_thresh: float = 0.05,
              missing_colour=(128, 128, 128)) -> np.ndarray:
    """KITTI-style disparity error image.

    Each valid gt pixel (finite, ``0 < gt < max_disp``) with a finite prediction
    is coloured by ``n = min(|e| / abs_thresh_px, |e| / (rel_thresh · gt))`` through
    :data:`KITTI_ERROR_BINS` (blue = small, red = n ≥ 1, a D1 outlier); valid gt
    without a prediction gets ``missing_colour``; invalid gt is black.

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8 (RGB)
    """
    p, g = _image2d("pred", pred), _image2d("gt", gt)
    if p.shape != g.shape:
        raise ShapeError(f"pred has shape {p.shape} but gt has shape {g.shape}; they must match")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(g) & (g > 0) & (g < max_disp)
    answered = valid & np.isfinite(p)
    out = np.zeros(g.shape + (3,), dtype=np.uint8)
    out[valid & ~answered] = _colour("missing_colour", missing_colour)
    e = np.abs(p[answered] - g[answered])
    n = np.minimum(e / abs_thresh_px, e / (rel_thresh * g[answered]))
    colours = np.zeros((n.size, 3), dtype=np.uint8)
    for lo, hi, rgb in KITTI_ERROR_BINS:
        colours[(n >= lo) & (n < hi)] = rgb
    out[answered] = colours
    return out


def _as_rgb(name: str, image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ShapeError(f"{name}: expected uint8, found {img.dtype} (use colorize_* first)")
    if img.ndim == 3 and img.shape[0] == 1 and img.shape[2] != 3:
        img = img[0]  # a single-channel image in the package's [1, H, W] layout (to_single_channel)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ShapeError(f"{name}: expected [H, W, 3] RGB, [H, W] or [1, H, W] grey, found shape {img.shape}")
    return img


def save_png(path, image) -> Path:
    """Write an RGB (or grey) uint8 image as PNG; parent folders are created. Returns the path.

    The file is written under a temporary name and renamed into place (an existing one is
    replaced whole).
    """
    import cv2

    from .._atomic import atomic_output

    img = _as_rgb("image", image)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(p, overwrite=True, suffix=p.suffix) as tmp:
        try:
            written = cv2.imwrite(str(tmp), np.ascontiguousarray(img[..., ::-1]))
        except cv2.error:  # e.g. an extension OpenCV has no encoder for
            written = False
        if not written:
            raise OSError(f"{p}: could not write PNG (check the extension, the free space and permissions)")
    return p


def make_panel(images, *, ncols: int | None = None, pad_px: int = 4, title_px: int = 18,
               background: int = 255) -> np.ndarray:
    """Tile images side by side (row-major) with optional titles; see :func:`save_panel`.

    Returns
    -------
    panel : ndarray, shape (H', W', 3), uint8 (RGB)
    """
    import cv2

    items = list(images)
    if not items:
        raise ShapeError("images: need at least one image")
    tiles, titles = [], []
    for i, it in enumerate(items):
        if isinstance(it, dict):
            if "image" not in it:
                raise ShapeError(f"images[{i}]: a dict item needs an 'image' key (and optionally 'title')")
            tiles.append(_as_rgb(f"images[{i}]", it["image"]))
            titles.append(str(it.get("title", "")))
        else:
            tiles.append(_as_rgb(f"images[{i}]", it))
            titles.append("")
    n = len(tiles)
    ncols = n if ncols is None else int(ncols)
    if ncols < 1:
        raise ShapeError(f"ncols must be ≥ 1, got {ncols}")
    nrows = -(-n // ncols)
    th = title_px if any(titles) else 0
    cell_h = max(t.shape[0] for t in tiles) + th
    cell_w = max(t.shape[1] for t in tiles)
    H = nrows * cell_h + (nrows + 1) * pad_px
    W = ncols * cell_w + (ncols + 1) * pad_px
    panel = np.full((H, W, 3), background, dtype=np.uint8)
    for i, (tile, title) in enumerate(zip(tiles, titles)):
        r, c = divmod(i, ncols)
        y0 = pad_px + r * (cell_h + pad_px)
        x0 = pad_px + c * (cell_w + pad_px)
        if title:
            canvas = np.ascontiguousarray(panel[y0:y0 + th, x0:x0 + cell_w])
            cv2.putText(canvas, title, (2, th - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
            panel[y0:y0 + th, x0:x0 + cell_w] = canvas
        panel[y0 + th:y0 + th + tile.shape[0], x0:x0 + tile.shape[1]] = tile
    return panel


def save_panel(path, images, *, ncols: int | None = None, pad_px: int = 4, title_px: int = 18,
               background: int = 255) -> Path:
    """Write images side by side as one PNG.

    Parameters
    ----------
    path : str or Path
    images : sequence of ndarray or dict
        Each an RGB uint8 ``[H, W, 3]`` (or grey ``[H, W]``) image, or
        ``{"image": array, "title": str}``. Sizes may differ (cells fit the largest).
    ncols : int, optional
        Images per row (default: all in one row).

    Returns
    -------
    Path
    """
    return save_png(path, make_panel(images, ncols=ncols, pad_px=pad_px, title_px=title_px,
                                     background=background))
