"""Law cards: term kinds read from the law, contributions and shares."""

import numpy as np
import pytest
import torch
from tests.policies.test_equations import actor_with

from sparsepolicy.policies import PolynomialLibrary, term_contributions
from sparsepolicy.policies.cards import law_cards, term_kind


@pytest.mark.parametrize(
    ("variables", "kind"),
    [
        (set(), "constant"),
        ({"mu"}, "feed-forward"),
        ({"m1"}, "collocated"),
        ({"m1", "mu"}, "collocated x parameter"),
        ({"m3"}, "non-local"),
        ({"m1", "m3"}, "non-local"),
        ({"m3", "mu"}, "non-local x parameter"),
    ],
)
def test_term_kind(variables, kind):
    assert term_kind(variables, own="m1", parameters={"mu"}) == kind


def test_card_of_a_known_law():
    actor = actor_with({"m1": -1.0, "m1 mu": -0.5, "mu": 0.25, "m3": 0.1, "1": 0.05})
    states = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (4000, 3))).float()
    contributions = term_contributions(actor, states).numpy()
    (card,) = law_cards(
        actor.library,
        actor.dictionary.coefficients().double().numpy(),
        contributions,
        ["a1"],
        ["m1"],
        ["mu"],
        physical={"mu": 10.0},
    )
    kinds = [(t.text, t.kind) for t in card.terms]
    assert kinds == [  # largest first: 1/sqrt(3), 0.5/3, 0.25/sqrt(3), 0.1/sqrt(3), 0.05
        ("m1", "collocated"),
        ("m1 mu", "collocated x parameter"),
        ("mu", "feed-forward"),
        ("m3", "non-local"),
        ("1", "constant"),
    ]
    by_text = {t.text: t for t in card.terms}
    assert by_text["mu"].coefficient == pytest.approx(2.5)  # in the physical mu = observed / 10
    assert by_text["m1"].contribution == pytest.approx(1 / np.sqrt(3), rel=0.02)
    assert sum(t.share for t in card.terms) == pytest.approx(1.0)
    assert next(iter(card.shares())) == "collocated"
    text = card.markdown()
    assert "| collocated |" in text and "$$a_{1} = " in text and "(own sensor `m1`)" in text


def test_card_validation():
    library = PolynomialLibrary(2, 1, ["m1", "mu"])
    with pytest.raises(ValueError, match="contributions"):
        law_cards(library, np.ones((3, 1)), np.ones((2, 1)), ["a1"], ["m1"], ["mu"])
    with pytest.raises(ValueError, match="own_inputs"):
        law_cards(library, np.ones((3, 1)), np.ones((3, 1)), ["a1"], [], ["mu"])
