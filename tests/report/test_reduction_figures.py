"""The report's before / after reduction pictures: one view and one scale for both states."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from bonegraph.artifacts import Fragments
from bonegraph.report.figures import reduction_figures
from bonegraph.report.render import view_rotation
from report_cases import box


def drawn_width(png: bytes) -> int:
    """Width (px) of the columns holding non-white pixels in the picture's drawing area (below the
    title, left of the colour bar)."""
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    drawing = pixels[int(0.1 * pixels.shape[0]) :, : int(0.8 * pixels.shape[1])]
    columns = np.flatnonzero((drawing.sum(axis=2) < 3 * 245).any(axis=0))
    return int(columns[-1] - columns[0] + 1)


def test_the_fragments_before_and_after_their_reduction_share_one_scale():
    """A 20 mm block 60 mm off its place and then back on its host: at one scale the reduced pair
    covers less of the picture than the loaded one; each picture alone would fill its frame."""
    host = box([0, 0, 0], [20, 20, 10])
    before = Fragments.from_dict({"host": host, "piece": box([60, 0, 10], [80, 20, 20])})
    after = Fragments.from_dict({"host": host, "piece": box([0, 0, 10], [20, 20, 20])})
    (caption_before, png_before), (caption_after, png_after) = reduction_figures(before, after)
    assert caption_before.startswith("Before the reduction") and caption_after.startswith("After the reduction")
    rotation = view_rotation(-60.0, 20.0)  # the pictures' view

    def screen_width_mm(fragments: Fragments) -> float:
        x = (np.concatenate([m.vertices for m in fragments.meshes]) @ rotation.T)[:, 0]
        return float(x.max() - x.min())

    ratio = screen_width_mm(after) / screen_width_mm(before)
    assert ratio < 0.8
    assert abs(drawn_width(png_after) / drawn_width(png_before) - ratio) < 0.05  # one scale
    alone = reduction_figures(after, after)[1][1]
    assert drawn_width(alone) > 1.5 * drawn_width(png_after)  # in its own frame the reduced pair fills it


def test_no_picture_when_the_fragments_do_not_match_by_name():
    assert reduction_figures(Fragments.from_dict({"a": box([0, 0, 0], [1, 1, 1])}),
                             Fragments.from_dict({"b": box([0, 0, 0], [1, 1, 1])})) == []
