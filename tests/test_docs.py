"""The README and the pages under docs/ stay true: their Python runs as written, the README's
test command is the one CI runs, and nothing points at files a user does not have."""

import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]
# A fenced block: its language (empty for a closing fence) and its body; fences may be indented
# (a block inside a list item).
FENCE = re.compile(r"^([ \t]*)```(\S*)\n(.*?)^\1```[ \t]*$", re.S | re.M)


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, body)`` of every fenced block of ``text``, in order, bodies dedented."""
    return [(lang, textwrap.dedent(body)) for _, lang, body in FENCE.findall(text)]


def page_id(page: Path) -> str:
    return str(page.relative_to(ROOT))


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_page_python_blocks_run_in_order(page):
    blocks = fenced_blocks(page.read_text())
    # a block meant not to run says what it is (text, console, bash, toml), so none hides
    assert all(lang for lang, _ in blocks), f"{page_id(page)}: a fence without a language"
    namespace: dict = {"__name__": f"docs.{page.stem}"}
    for i, (lang, body) in enumerate(blocks):
        if lang == "python":
            exec(compile(body, f"{page_id(page)}, block {i + 1}", "exec"), namespace)


def readme_test_command() -> list[str]:
    """The lines of the one fenced ``bash`` block under the README's "Tests" heading."""
    section = re.search(r"^## Tests\n(.*?)(?=^## |\Z)", README.read_text(), re.S | re.M)
    assert section, "the README has no Tests section"
    (command,) = [body for lang, body in fenced_blocks(section.group(1)) if lang == "bash"]
    return command.strip().splitlines()


def test_ci_runs_exactly_the_readme_test_command():
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    ci_tests = [line for line in ci if "pytest" in line and not line.startswith("#")]
    assert ci_tests == readme_test_command()


def test_readme_is_a_front_door_of_at_most_150_lines():
    assert len(README.read_text().splitlines()) <= 150


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_page_links_no_file_outside_the_repository(page):
    # the contract lives in docs/contract.md; the project's own SPEC.md is not shipped
    assert "SPEC.md" not in page.read_text()


def test_the_site_wraps_code_lines_rather_than_cut_them():
    # the custom-PDE tutorial's lines ran past the column's edge in a browser at a laptop's
    # width; the site's own stylesheet wraps them
    import yaml

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    sheets = [ROOT / "docs" / path for path in config.get("extra_css", [])]
    rules = " ".join(re.sub(r"/\*.*?\*/", "", s.read_text(), flags=re.S) for s in sheets)
    block = re.search(r"\.md-typeset pre > code\s*\{([^}]*)\}", rules)
    assert block and re.search(r"white-space:\s*pre-wrap", block.group(1))
