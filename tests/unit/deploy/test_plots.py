"""The run's PNG plots: the graph plot sized to the house, one style."""

from __future__ import annotations

import cv2

from dgmem.tools.plots import TITLE_H, _curve, graph_scale, render_graph


def test_the_graph_plot_scale_follows_the_house():
    assert graph_scale(7.9, 3.5) == 160.0             # the studio: the finest scale
    manor = graph_scale(22.3, 9.6)                     # the manor's long side near 1800 px
    assert 60.0 <= manor < 90.0 and abs(22.3 * manor - 1800) < 1
    assert graph_scale(100.0, 80.0) == 60.0            # never coarser: ids stay readable


def test_render_graph_and_curves_share_the_title_bar(tmp_path):
    nodes = [{"id": i, "pose": [0.5 * i, 0.3 * (i % 3), 0.0, 0.0], "visits": i}
             for i in range(12)]
    edges = [{"a": i, "b": i + 1, "count": i} for i in range(11)]
    out = tmp_path / "g.png"
    render_graph(nodes, edges, out)
    img = cv2.imread(str(out))
    assert img.shape == (1000 + TITLE_H, 1000, 3)
    assert (img[:TITLE_H] < 128).any()                 # the title's text
    curve = _curve([0, 10, 20], [1.0, 2.0, 1.5], "nodes", "nodes")
    assert curve.shape[0] == 400 + TITLE_H
