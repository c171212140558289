import numpy as np
import pytest

from sim import agreement


def test_counts_and_rates():
    ours = np.array([1, 1, 1, 0, 0, 0, 1, 0])
    ref = np.array([1, 1, 0, 1, 0, 0, 1, 1])
    a = agreement(ours, ref)
    assert (a.true_positive, a.false_positive, a.false_negative, a.true_negative) == (3, 1, 2, 2)
    assert a.precision == pytest.approx(3 / 4) and a.recall == pytest.approx(3 / 5)
    assert a.accuracy == pytest.approx(5 / 8) and a.f1 == pytest.approx(2 * 0.75 * 0.6 / 1.35)


def test_unknown_labels_are_left_out():
    # -1 marks a grasp not yet labelled (label-grasps fills files chunk by chunk)
    a = agreement(np.array([1, -1, 0, 1]), np.array([1, 1, -1, 0]))
    assert a.n == 2 and (a.true_positive, a.false_positive) == (1, 1)


def test_shapes_must_match():
    with pytest.raises(ValueError, match="two \\(N,\\) arrays"):
        agreement(np.zeros(3), np.zeros(4))
