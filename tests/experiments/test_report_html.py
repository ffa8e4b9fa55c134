"""report.html: the report's Markdown rendered (tables, lists, emphasis, folds), its figures
inlined and its laws drawn as SVG, all on the page itself."""

import re
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch
from tests.policies.test_equations import actor_with

from sparsepolicy.experiments import report
from sparsepolicy.policies import term_contributions
from sparsepolicy.policies.cards import law_cards

#: The law on the card of ``law_report``.
LAW = actor_with({"m1": -1.0, "m1 mu": -0.5, "mu": 0.25, "m3^2": 0.1, "1": 0.05})

#: What the page must not show as text: Markdown or LaTeX left unrendered.
RAW = ("$$", "\\left(", "\\tanh", "|---", "| kind |", "*")


class _VisibleText(HTMLParser):
    """The text a reader sees: everything but the contents of ``<svg>`` (drawn, its
    ``<title>`` a tooltip), ``<style>`` and ``<title>``."""

    HIDDEN = ("svg", "style", "title")

    def __init__(self) -> None:
        super().__init__()
        self.depth, self.parts = 0, []

    def handle_starttag(self, tag, attrs):
        self.depth += tag in self.HIDDEN

    def handle_endtag(self, tag):
        self.depth -= tag in self.HIDDEN

    def handle_data(self, data):
        if not self.depth:
            self.parts.append(data)


def visible_text(page: str) -> str:
    """The text of an HTML page that a reader sees (see ``_VisibleText``)."""
    parser = _VisibleText()
    parser.feed(page)
    return "".join(parser.parts)


def assert_rendered(page: str, law: bool = True) -> None:
    """No Markdown or LaTeX shows as text, tables and lists are elements, and (``law``) the
    page has a drawn law and an emphasis."""
    text = visible_text(page)
    assert not [raw for raw in RAW if raw in text], text
    assert "<table>" in page and "<ul>" in page and "<li>" in page
    if law:
        assert "<em>" in page
        assert re.search(r'<svg [^>]*aria-label="a1 = tanh\(', page)


def law_report(root: Path) -> list[str]:
    """A report's Markdown lines as ``write_report`` writes them, in small: a figure (written
    under ``root``), the frontier's table, a fold, a law card and the provenance."""
    (root / "figures").mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(1, 1))
    fig.savefig(root / "figures" / "curves.png")
    plt.close(fig)
    states = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (500, 3))).float()
    (card,) = law_cards(
        LAW.library,
        LAW.dictionary.coefficients().double().numpy(),
        term_contributions(LAW, states).numpy(),
        ["a1"],
        ["m1"],
        ["mu"],
        physical={"mu": 10.0},
    )
    cut = {"agent": "l0-poly-td3", "kind": "pruned, no retraining", "budget": 2}
    frontier = [
        {**cut, "set": s, "noise": n, "c1_mean": 0.5, "c1_std": 0.1, "terms_per_actuator": 2}
        for s in ("interpolation", "extrapolation")
        for n in (0.0, 0.1)
    ]
    return [
        "## Figures",
        "",
        "![Curves](figures/curves.png) ([PDF](figures/curves.pdf), [data](figures/curves.csv))",
        "",
        *report._frontier_table(frontier),
        *report._folded("Show the law", ["```", "a1 = tanh(-1.0 m1)", "```"]),
        "### Law card: l0-poly-td3 (seed-1)",
        "",
        card.markdown() + "\n",
        *report._provenance(root / "runs", [], (1.0, 0.5), {"env": "cdr"}),
    ]


def test_the_html_report_renders_its_markdown_and_draws_its_laws(tmp_path):
    page = report._html(law_report(tmp_path), tmp_path)
    assert_rendered(page)
    # the figure inlined, its files named (a page that travels alone links to nothing)
    sources = re.findall(r"\b(?:src|href)\s*=\s*[\"']?([^\"'\s>]+)", page)
    assert len(sources) == 1 and sources[0].startswith("data:image/png;base64,")
    assert not re.search(r"<(?:script|link|iframe|object|embed)\b|@import|url\(|https?:", page)
    text = visible_text(page)
    assert "PDF: figures/curves.pdf" in text
    # the law drawn (glyph outlines: no font needed), its plain text the drawing's title
    law = str(LAW.equations(physical={"mu": 10.0})).splitlines()[0]
    assert f"<title>{law}</title>" in page and law not in text
    assert "<text" not in page and re.search(r'<path d="M[-\d. MLQCZ]+"', page)
    assert "<details><summary>Show the law</summary>" in page and "<pre><code>" in page
    assert "<em>without retraining</em>" in page and "<li>sparsepolicy " in page


def test_a_law_mathtext_cannot_draw_is_shown_as_text(tmp_path):
    page = report._html(["The law:", "", r"$$a_{1} = \tanh\left(\frac{m_{1}\right)$$"], tmp_path)
    assert "<svg" not in page
    assert "<code>a1 = tanh(frac m1)</code>" in page
    assert "$$" not in visible_text(page) and "\\" not in visible_text(page)


def test_a_long_law_is_drawn_on_several_lines_broken_between_terms():
    terms = " ".join(f"{'-' if i % 2 else '+'} 0.{i:03d} m_{{{i}}}^{{2}} \\mu" for i in range(40))
    page = report._html([rf"$$a_{{1}} = \tanh\left(1.0 {terms}\right)$$"], Path())
    size = re.search(r'<svg width="(\S+)" height="(\S+)"', page)
    width, height = float(size[1]), float(size[2])
    assert width <= report.MATH_WIDTH and height > 4 * report.MATH_SIZE


def test_the_plain_text_of_a_law_is_the_text_the_equations_print():
    equations = LAW.equations(physical={"mu": 10.0})
    assert report._latex_text(equations.latex()) == str(equations).splitlines()[0]
    tiny = actor_with({"m1": -1.0, "mu": 2e-6}).equations()
    assert report._latex_text(tiny.latex()) == "a1 = tanh(-1.000 m1 + 2 · 10^-6 mu)"
    # a shared law's names: a_i, and the window's sensors mL1, m0 (latex_name's m_{L1}, m_{0})
    shared = r"a_{i} = \tanh\left(0.1 m_{L1} m_{0}^{2} - 0.2 \mu_{loc}\right)"
    assert report._latex_text(shared) == "a_i = tanh(0.1 mL1 m0^2 - 0.2 mu_loc)"
