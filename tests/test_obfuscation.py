"""Eq. 1: the partially obfuscating encoder is variance preserving."""

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from samil_core.obfuscation import ObfuscatingEncoder, Standardizer, obfuscate


def standardized_data(n=20000, d=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    raw = torch.randn(n, d, generator=g) * torch.linspace(0.05, 7.0, d) + torch.arange(d)
    return Standardizer(d).fit(raw)(raw)


@settings(max_examples=25, deadline=None)
@given(score=st.floats(0.0, 1.0))
def test_mean_zero_variance_one_for_any_score(score):
    z = standardized_data()
    out = obfuscate(z, torch.full((z.shape[0],), score))
    assert out.mean(0).abs().max() < 0.05
    assert (out.var(0) - 1.0).abs().max() < 0.06


def test_score_one_is_exactly_the_clean_latent():
    z = standardized_data(n=100)
    assert torch.equal(obfuscate(z, torch.ones(100)), z)


def test_score_zero_is_standard_normal_and_independent_of_the_state():
    z = standardized_data()
    out = obfuscate(z, torch.zeros(z.shape[0]))
    assert out.mean(0).abs().max() < 0.05
    cov = torch.cov(out.T)
    assert (cov - torch.eye(z.shape[1])).abs().max() < 0.06
    # no information about the state survives
    corr = torch.corrcoef(torch.cat([out, z], 1).T)[: z.shape[1], z.shape[1] :]
    assert corr.abs().max() < 0.05


def test_mix_matches_formula_with_given_noise():
    z, eps = torch.randn(4, 3), torch.randn(4, 3)
    s = torch.tensor([0.0, 0.25, 0.5, 1.0])
    expected = s.sqrt()[:, None] * z + (1 - s).sqrt()[:, None] * eps
    assert torch.allclose(obfuscate(z, s, eps), expected)


def test_encoder_standardizes_per_dimension():
    raw = torch.randn(5000, 60) * 3.0 + 2.0
    enc = ObfuscatingEncoder(60).fit(raw)
    z = enc.encode(raw)
    assert ObfuscatingEncoder(60, (3, 7)).fit(raw).encode(raw).allclose(z[:, [3, 7]])
    assert z.mean(0).abs().max() < 1e-4
    assert (z.std(0) - 1).abs().max() < 1e-3
    assert enc(raw[:10], torch.ones(10)).allclose(z[:10])


def test_shape_mismatch_is_rejected():
    import pytest

    with pytest.raises(ValueError):
        obfuscate(torch.zeros(4, 3), torch.zeros(3))
