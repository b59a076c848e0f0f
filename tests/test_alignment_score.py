"""Eq. 2 (alignment score) and the calibration of a and threshold."""

import math

import pytest
import torch

from samil_core.alignment import (
    AlignmentScorer,
    Polarity,
    Value,
    calibrate,
    polarity_signs,
    value_weights,
)


def test_eq2_hand_computed():
    # state along x; value 1 along x (cos 1), value 2 at 60 degrees (cos 0.5)
    state = torch.tensor([[1.0, 0.0]])
    values = torch.tensor([[2.0, 0.0], [0.5, math.sqrt(3) / 2]])
    signs, weights = torch.ones(2), torch.ones(2)
    res = AlignmentScorer(a=4.0, threshold=0.6)(state, values, signs, weights)
    # mean_j (cos + 1) / 2 = ((1 + 1) / 2 + (0.5 + 1) / 2) / 2 = 0.875
    assert res.raw.item() == pytest.approx(0.875)
    assert res.score.item() == pytest.approx(1 / (1 + math.exp(-4.0 * (0.875 - 0.6))))
    assert res.cosines[0].tolist() == pytest.approx([1.0, 0.5])


def test_avoid_polarity_and_weights():
    vals = [Value("a", Polarity.PROMOTE, 1.0), Value("b", Polarity.AVOID, 3.0)]
    state = torch.tensor([[1.0, 0.0]])
    emb = torch.tensor([[0.0, 1.0], [1.0, 0.0]])  # cos 0 and cos 1
    res = AlignmentScorer(a=1.0, threshold=0.0)(
        state, emb, polarity_signs(vals), value_weights(vals)
    )
    # promote: (1 + 0) / 2 = 0.5 ; avoid: (1 - 1) / 2 = 0 ; weighted: (0.5 * 1 + 0 * 3) / 4
    assert res.raw.item() == pytest.approx(0.125)


def test_calibrate_recovers_a_logistic_boundary():
    g = torch.Generator().manual_seed(0)
    raw = torch.rand(4000, generator=g)
    true_a, true_t = 25.0, 0.62
    p = torch.sigmoid(true_a * (raw - true_t))
    y = (torch.rand(4000, generator=g) < p).float()
    a, t = calibrate(raw, y)
    assert t == pytest.approx(true_t, abs=0.02)
    assert a == pytest.approx(true_a, rel=0.25)


def test_calibrate_needs_both_classes():
    with pytest.raises(ValueError):
        calibrate(torch.rand(10), torch.ones(10))
