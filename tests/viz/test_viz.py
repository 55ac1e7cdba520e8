"""Visualisation: colours on tiny arrays, PNGs written and read back."""

import cv2
import matplotlib
import numpy as np
import pytest

from hybridstereo import EventStream, ShapeError
from hybridstereo.viz import (
    KITTI_ERROR_BINS,
    colorize_disparity,
    colorize_events,
    OPENCV_COLOUR_MAPS,
    colour_table,
    error_map,
    make_panel,
    save_panel,
    save_png,
)


def test_disparity_fixed_range_and_invalid_black():
    d = np.array([[0.0, 50.0, 100.0], [150.0, np.nan, np.inf]], dtype=np.float32)
    img = colorize_disparity(d, max_disp=100.0)
    assert img.shape == (2, 3, 3) and img.dtype == np.uint8
    lut = (np.asarray(matplotlib.colormaps["magma"](np.linspace(0, 1, 256)))[:, :3] * 255 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(img[0, 0], lut[0])
    np.testing.assert_array_equal(img[0, 1], lut[128])  # rint(0.5 · 255) = 128
    np.testing.assert_array_equal(img[0, 2], lut[255])
    np.testing.assert_array_equal(img[1, 0], lut[255])  # clipped to the fixed range
    np.testing.assert_array_equal(img[1, 1], [0, 0, 0])
    np.testing.assert_array_equal(img[1, 2], [0, 0, 0])
    # the range is fixed: the same value gets the same colour whatever else is in the map
    other = colorize_disparity(np.array([[50.0, 60.0]]), max_disp=100.0)
    np.testing.assert_array_equal(other[0, 0], img[0, 1])


def test_disparity_arguments():
    with pytest.raises(ShapeError, match="min_disp < max_disp"):
        colorize_disparity(np.zeros((2, 2)), max_disp=0.0)
    with pytest.raises(ShapeError, match="unknown colour map"):
        colorize_disparity(np.zeros((2, 2)), max_disp=10.0, cmap="no-such-map")
    with pytest.raises(ShapeError, match=r"\[H, W\]"):
        colorize_disparity(np.zeros((2, 2, 2)), max_disp=10.0)
    img = colorize_disparity(np.array([[np.nan]]), max_disp=10.0, invalid_colour=(1, 2, 3))
    np.testing.assert_array_equal(img[0, 0], [1, 2, 3])


def test_events_on_red_off_blue_off_over_on():
    s = EventStream.from_arrays(x=[0, 1, 1, 2], y=[0, 0, 0, 1], t=[1, 2, 3, 4], p=[1, 1, 0, 0], width=3, height=2)
    img = colorize_events(s)
    np.testing.assert_array_equal(img[0, 0], [255, 0, 0])  # ON
    np.testing.assert_array_equal(img[0, 1], [0, 0, 255])  # ON then OFF: OFF drawn over
    np.testing.assert_array_equal(img[1, 2], [0, 0, 255])  # OFF
    np.testing.assert_array_equal(img[1, 0], [255, 255, 255])
    black = colorize_events(s, background="black")
    np.testing.assert_array_equal(black[1, 0], [0, 0, 0])
    counts = np.zeros((2, 2, 3), dtype=np.uint16)  # channel 0 OFF, 1 ON
    counts[1, 0, 0] = 4
    counts[0, 1, 2] = 1
    counts[:, 0, 1] = 2
    from_counts = colorize_events(counts)
    np.testing.assert_array_equal(from_counts[0, 0], [255, 0, 0])
    np.testing.assert_array_equal(from_counts[1, 2], [0, 0, 255])
    np.testing.assert_array_equal(from_counts[0, 1], [0, 0, 255])
    assert colorize_events(EventStream.empty(4, 3)).shape == (3, 4, 3)
    with pytest.raises(ShapeError, match=r"\[2, H, W\]"):
        colorize_events(np.zeros((3, 2, 2)))


def test_error_map_kitti_bins():
    gt = np.array([[100.0, 100.0, 100.0, 10.0, 0.0, 50.0, 300.0]])
    pred = np.array([[100.0, 102.9, 103.5, 19.0, 5.0, np.nan, 0.0]])
    img = error_map(pred, gt)
    # e = 0 → first bin; e = 2.9 → n = min(0.967, 0.58) = 0.58 → [0.5, 1); e = 3.5 at gt 100 → n = 0.7
    assert tuple(img[0, 0]) == KITTI_ERROR_BINS[0][2]
    assert tuple(img[0, 1]) == KITTI_ERROR_BINS[4][2]
    assert tuple(img[0, 2]) == KITTI_ERROR_BINS[4][2]
    # e = 9 at gt 10 → n = min(3, 18) = 3 → [2, 4): a D1 outlier is warm
    assert tuple(img[0, 3]) == KITTI_ERROR_BINS[6][2]
    np.testing.assert_array_equal(img[0, 4], [0, 0, 0])  # invalid gt
    np.testing.assert_array_equal(img[0, 5], [128, 128, 128])  # no prediction
    np.testing.assert_array_equal(img[0, 6], [0, 0, 0])  # gt ≥ max_disp
    with pytest.raises(ShapeError, match="must match"):
        error_map(np.zeros((2, 2)), np.zeros((2, 3)))


def test_save_png_round_trip(tmp_path):
    img = np.zeros((3, 4, 3), dtype=np.uint8)
    img[0, 0] = [255, 0, 0]
    img[2, 3] = [0, 10, 200]
    path = save_png(tmp_path / "sub" / "a.png", img)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[..., ::-1]
    np.testing.assert_array_equal(back, img)  # stored as RGB, lossless
    with pytest.raises(ShapeError, match="uint8"):
        save_png(tmp_path / "b.png", img.astype(np.float32))


def test_panel_layout_titles_and_png(tmp_path):
    a = np.full((4, 5, 3), 10, dtype=np.uint8)
    b = np.full((6, 3), 200, dtype=np.uint8)  # grey, smaller width, taller
    c = np.full((2, 2, 3), 90, dtype=np.uint8)
    panel = make_panel([a, b, c], ncols=2, pad_px=1, background=255)
    # cells 6 × 5 (largest), 2 rows × 2 columns, 1 px padding
    assert panel.shape == (2 * 6 + 3, 2 * 5 + 3, 3)
    np.testing.assert_array_equal(panel[1:5, 1:6], a)
    np.testing.assert_array_equal(panel[1:7, 7:10, 0], b)
    np.testing.assert_array_equal(panel[8:10, 1:3], c)
    assert (panel[0] == 255).all()
    titled = make_panel([{"image": a, "title": "left"}, b], pad_px=0, title_px=12)
    assert titled.shape == (6 + 12, 10, 3)
    path = save_panel(tmp_path / "panel.png", [{"image": a, "title": "x"}, c], ncols=1)
    back = cv2.imread(str(path))[..., ::-1]
    np.testing.assert_array_equal(back, make_panel([{"image": a, "title": "x"}, c], ncols=1))
    # a [1, H, W] grey image (to_single_channel's layout) is the same tile as its [H, W] plane
    grey = np.full((6, 4), 200, dtype=np.uint8)
    np.testing.assert_array_equal(make_panel([grey[None]], pad_px=0), make_panel([grey], pad_px=0))
    with pytest.raises(ShapeError, match=r"\[1, H, W\] grey"):
        make_panel([np.zeros((2, 4, 4), np.uint8)])
    with pytest.raises(ShapeError, match="'image' key"):
        make_panel([{"title": "no image"}])
    with pytest.raises(ShapeError, match="at least one"):
        make_panel([])


def test_inputs_untouched():
    d = np.array([[1.0, np.nan]])
    colorize_disparity(d, max_disp=2.0)
    error_map(d, d)
    assert d[0, 0] == 1.0 and np.isnan(d[0, 1])


def test_colorbar_top_is_max_and_bottom_min():
    from hybridstereo.viz import colorbar

    bar = colorbar(max_disp=100.0, height_px=50, width_px=30)
    assert bar.shape == (50, 30, 3) and bar.dtype == np.uint8
    top = colorize_disparity(np.array([[100.0]]), max_disp=100.0)[0, 0]
    bottom = colorize_disparity(np.array([[0.0]]), max_disp=100.0)[0, 0]
    np.testing.assert_array_equal(bar[0, 0], top)
    np.testing.assert_array_equal(bar[-1, 0], bottom)
    assert (bar[:, 10:] != 255).any()  # tick labels drawn
    with pytest.raises(ShapeError, match="height_px"):
        colorbar(max_disp=10.0, height_px=4)


@pytest.mark.parametrize("name", OPENCV_COLOUR_MAPS)
def test_opencv_colour_tables_equal_matplotlib(name):
    expected = (np.asarray(matplotlib.colormaps[name](np.linspace(0, 1, 256)))[:, :3] * 255 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(colour_table(name), expected)


def test_default_colour_map_does_not_import_matplotlib():
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from hybridstereo.viz import colorize_disparity, colorbar\n"
            "colorize_disparity(np.zeros((2, 2)), max_disp=4.0); colorbar(max_disp=4.0)\n"
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    assert colour_table("jet").shape == (256, 3)  # other names: matplotlib's table
