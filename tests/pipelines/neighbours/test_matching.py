"""The centre rule that scores tracked boxes against truth boxes, on boxes of known geometry."""

from __future__ import annotations

import numpy as np

from uavtune.pipelines.neighbours.matching import centre_hits, match_centres, match_counts


def test_a_centre_inside_the_grown_box_hits_and_one_outside_does_not():
    truth = [[100, 100, 150, 120]]  # 50 x 20 px: grown by 10 px left and right, 4 px above and below
    below = [[140, 115, 170, 135]]  # centre (155, 125): 5 px right of the box (in), 5 px below it (out)
    assert not centre_hits(below, truth)[0, 0]
    assert centre_hits([[145, 110, 175, 130]], truth)[0, 0]  # centre (160, 120): on the grown edge
    assert not centre_hits([[146, 110, 176, 130]], truth)[0, 0]  # centre (161, 120): 11 px right
    tiny = [[10, 10, 14, 14]]  # 4 x 4 px: the margin is at least 2 px, not 0.8
    assert centre_hits([[14, 10, 18, 14]], tiny)[0, 0] and not centre_hits([[15, 10, 19, 14]], tiny)[0, 0]


def test_each_truth_and_each_box_is_matched_once_nearest_first():
    truth = np.array([[0, 0, 40, 40], [30, 0, 70, 40]], float)  # overlapping neighbours
    boxes = np.array([[28, 0, 68, 40], [2, 0, 42, 40], [29, 0, 69, 40]], float)
    pairs = match_centres(boxes, truth)
    # boxes 0 and 1 have their centres inside both grown truth boxes; box 1 (2 px off truth 0) takes truth 0,
    # box 2 (1 px off truth 1) beats box 0 (2 px off) for truth 1
    assert sorted(pairs) == [(1, 0), (2, 1)]
    assert match_counts(boxes, truth) == (2, 0, 1)  # the duplicate is a false box


def test_ignored_truth_is_neither_a_miss_nor_a_false_box():
    truth = np.array([[0, 0, 20, 20]], float)
    hidden = np.array([[100, 100, 120, 120]], float)
    boxes = np.array([[1, 1, 21, 21], [101, 99, 121, 119], [300, 300, 310, 310]], float)
    assert match_counts(boxes, truth, hidden) == (1, 0, 1)  # only the box on nothing is false
    assert match_counts(np.zeros((0, 4)), truth, hidden) == (0, 1, 0)
    assert match_counts(boxes, np.zeros((0, 4))) == (0, 0, 3)
