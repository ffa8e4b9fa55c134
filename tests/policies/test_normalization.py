"""InputNormalizer: identity until fitted, exact standardisation after, frozen and saved."""

import pytest
import torch

from sparsepolicy.policies import InputNormalizer


def test_identity_until_fitted_then_standardises():
    norm = InputNormalizer(3)
    x = torch.randn(500, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 4.0
    torch.testing.assert_close(norm(x.float()), x.float())
    norm.fit(x)
    z = norm(x.float()).double()
    torch.testing.assert_close(z.mean(0), torch.zeros(3, dtype=torch.float64), atol=1e-5, rtol=0)
    torch.testing.assert_close(
        z.std(0, correction=0), torch.ones(3, dtype=torch.float64), atol=1e-5, rtol=0
    )
    assert not any(p.requires_grad for p in norm.parameters())  # nothing to train


def test_constant_feature_is_centred_not_blown_up():
    norm = InputNormalizer(2, min_std=1e-2)
    x = torch.stack([torch.randn(100), torch.full((100,), 0.7)], dim=1)
    norm.fit(x)
    assert norm.std[1] == pytest.approx(1e-2)
    assert norm(x)[:, 1].abs().max() < 1e-4


def test_bad_samples_are_refused():
    norm = InputNormalizer(3)
    for bad in (torch.zeros(0, 3), torch.zeros(4, 2), torch.zeros(3)):
        with pytest.raises(ValueError, match="samples of shape"):
            norm.fit(bad)
