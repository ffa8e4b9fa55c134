"""The identities a PDE declares among its local parameter features: they hold at every
actuator, the actor's layout carries them in its observed variables, and a false one is refused
where the layout is built."""

import numpy as np
import pytest

from sparsepolicy.envs import KuramotoSivashinsky, local_actor_layout, pde_entry

CIRCLE = ((1.0, {"fc": 2}), (1.0, {"fs": 2}), (-1.0, {"mu": 2}))


def test_ks_declares_fc2_plus_fs2_equal_mu2():
    assert KuramotoSivashinsky().local_parameters().identities == (CIRCLE,)
    # the same in the observed variables (10 mu and fc = 10 mu cos(...)), as plain JSON data
    layout = local_actor_layout(KuramotoSivashinsky(), 3)
    assert layout["parameter_identities"] == [[[c, powers] for c, powers in CIRCLE]]
    # the 4 x 4 lattice of 2-D KS keeps only the sines, each +-mu at every jet
    ks2d = pde_entry("ks2d").pde.local_parameters()
    assert ks2d.identities == (
        ((1.0, {"fsx": 2}), (-1.0, {"mu": 2})),
        ((1.0, {"fsy": 2}), (-1.0, {"mu": 2})),
    )


@pytest.mark.parametrize("name", ["ks", "ks-88", "ks2d", "ks2d-8x8", "kolmogorov"])
def test_the_identities_hold_at_every_actuator(name):
    pde = pde_entry(name).pde
    local = pde.local_parameters()
    assert local.identities
    space = pde.parameters
    mu = np.random.default_rng(0).uniform(space.low, space.high, (32, space.dim))
    features = np.einsum("ikp,np->nik", local.weights, mu)  # (N, Na, K)
    values = {n: features[..., k] for k, n in enumerate(local.names)}
    rows = features.shape[:2]
    values |= {n: np.broadcast_to(mu[:, p, None], rows) for p, n in enumerate(space.names)}
    for identity in local.identities:
        monomials = [c * np.prod([values[v] ** e for v, e in m.items()], 0) for c, m in identity]
        size = np.abs(monomials).max()  # Re^2 on Kolmogorov flow is 1e4
        np.testing.assert_allclose(sum(monomials), 0.0, atol=1e-13 * size)


class FalseIdentity(KuramotoSivashinsky):
    """Declares ``fc^2 = mu^2``, which fails wherever the forcing's sine does not vanish."""

    def local_parameters(self):
        local = super().local_parameters()
        return type(local)(local.weights, local.names, local.descriptions, (CIRCLE[::2],))


class UnknownName(KuramotoSivashinsky):
    def local_parameters(self):
        local = super().local_parameters()
        identity = ((1.0, {"fc": 2}), (1.0, {"fs": 2}), (-1.0, {"nu": 2}))
        return type(local)(local.weights, local.names, local.descriptions, (identity,))


def test_a_false_identity_is_refused_where_the_layout_is_built():
    with pytest.raises(ValueError, match=r"identity 1 .* does not hold"):
        FalseIdentity().local_layout(3)
    with pytest.raises(ValueError, match=r"names \['nu'\], neither a local parameter"):
        UnknownName().local_layout(3)
