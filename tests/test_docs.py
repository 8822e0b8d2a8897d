"""The documents a reader finds first: README.md, CHANGELOG.md, docs/*.md and CITATION.cff.

Every relative link and image in the Markdown documents points to a file of the repository,
every page under docs/ is linked from the README, every figure of a set names that set and
its figure number in its alt text, and CITATION.cff carries the keys that the
Citation File Format 1.2.0 requires, with the package's own version.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from urllib.parse import unquote

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS_DIR = REPO / "docs"
CITATION = REPO / "CITATION.cff"


def markdown_documents() -> list[Path]:
    """README.md, CHANGELOG.md and every page under docs/."""
    return [README, REPO / "CHANGELOG.md", *sorted(DOCS_DIR.glob("*.md"))]


FENCED_CODE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
INLINE_CODE = re.compile(r"`[^`\n]*`")
# [text](target) and ![alt](target), with an optional "title"; <target> in angle brackets too
LINK = re.compile(r"\]\(\s*(<[^>]*>|[^)\s]+)(?:\s+\"[^\"]*\")?\s*\)")


def link_targets(markdown: str) -> list[str]:
    """The targets of the inline links and images of ``markdown``, code spans left out."""
    prose = INLINE_CODE.sub("", FENCED_CODE.sub("", markdown))
    return [target.strip("<>") for target in LINK.findall(prose)]


def relative_file_target(target: str) -> str | None:
    """The file part of a relative link; None for web links, mail and anchors within a page."""
    if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("#"):
        return None
    return unquote(target.split("#", 1)[0].split("?", 1)[0]) or None


def test_link_parser_finds_links_and_images_outside_code() -> None:
    text = ("See [the docs](docs/install.md#setup) and ![fig](results/a.png \"Figure 1\").\n"
            "[web](https://example.org) [here](#anchor) `[not](code.md)`\n"
            "```\n[nor](fenced.md)\n```\n")
    targets = link_targets(text)
    assert targets == ["docs/install.md#setup", "results/a.png", "https://example.org",
                       "#anchor"]
    assert [relative_file_target(t) for t in targets] == [
        "docs/install.md", "results/a.png", None, None]


@pytest.mark.parametrize("document", markdown_documents(), ids=lambda p: p.name)
def test_every_relative_link_points_to_a_file_of_the_repository(document: Path) -> None:
    assert document.is_file(), f"{document.relative_to(REPO)} is missing"
    broken = []
    for target in link_targets(document.read_text(encoding="utf-8")):
        path = relative_file_target(target)
        if path is None:
            continue
        resolved = (document.parent / path).resolve()
        if not resolved.is_relative_to(REPO) or not resolved.exists():
            broken.append(target)
    assert not broken, f"{document.relative_to(REPO)} links to missing files: {broken}"


def test_every_docs_page_is_linked_from_the_readme() -> None:
    linked = {(README.parent / path).resolve()
              for path in map(relative_file_target, link_targets(README.read_text()))
              if path is not None}
    pages = sorted(DOCS_DIR.glob("*.md"))
    assert pages, "docs/ holds no page"
    unlinked = [page.name for page in pages if page.resolve() not in linked]
    assert not unlinked, f"docs pages the README does not link: {unlinked}"


# ![alt](.../results/<set>/figures/figure<k>_...): a figure that a set's analysis draws
SET_FIGURE = re.compile(r"!\[([^\]]*)\]\(\s*<?[^)\s>]*?results/([^)\s>]+?)/figures/"
                        r"(?:figure(\d+)_)?[^)\s>/]+>?\s*\)")


def figure_alt_mismatches(markdown: str) -> list[str]:
    """Each image of a set's figure whose alt text does not name the set as `<set>`, or names
    another figure number than its file's: the alt text is what a screen reader, a broken
    image and a search read, and it is written by hand beside a path that can change."""
    problems = []
    for alt, set_name, number in SET_FIGURE.findall(FENCED_CODE.sub("", markdown)):
        if f"`{set_name}`" not in alt:
            problems.append(f"the alt text {alt!r} does not name its set `{set_name}`")
        named = re.search(r"\bFigure (\d+)\b", alt)
        if number and named and named.group(1) != number:
            problems.append(f"the alt text {alt!r} names Figure {named.group(1)}, "
                            f"its file is figure{number}")
    return problems


def test_a_figure_whose_alt_text_names_another_set_or_figure_is_named() -> None:
    text = ("![Figure 1 of `ant-1m` (Ant-2x4)](results/ant-1m/figures/figure1_hv.png)\n"
            "![Figure 2 of `precision/bf16`](../results/precision/bf16/figures/figure2_f.png)\n"
            "![Performance profile of `suite`](results/suite/figures/performance_profile.png)\n"
            "![a rollout](results/suite/HalfCheetah-2x3/e2m2/seed0/gifs/front.gif)\n"
            "```\n![Figure 1 of the 1M set](results/paper/figures/figure1_hv.png)\n```\n")
    assert figure_alt_mismatches(text) == []
    stale = ("![Figure 1 of the Ant-2x4 1M set](results/paper/figures/figure1_hv.png)\n"
             "![Figure 1 of `paper`](results/paper/figures/figure2_fronts.png)\n"
             "![Figure 1 of `ant-1m`](results/paper/figures/figure1_hv.png)\n")
    assert figure_alt_mismatches(stale) == [
        "the alt text 'Figure 1 of the Ant-2x4 1M set' does not name its set `paper`",
        "the alt text 'Figure 1 of `paper`' names Figure 1, its file is figure2",
        "the alt text 'Figure 1 of `ant-1m`' does not name its set `paper`",
    ]


@pytest.mark.parametrize("document", markdown_documents(), ids=lambda p: p.name)
def test_every_set_figure_names_its_set_and_figure_in_its_alt_text(document: Path) -> None:
    problems = figure_alt_mismatches(document.read_text(encoding="utf-8"))
    assert not problems, f"{document.relative_to(REPO)}:\n" + "\n".join(problems)


# | setting | `config field` | value | from |
SETTING_ROW = re.compile(r"^\|[^|]*\| `([a-z_]+)` \| ([^|]+?) \|", re.MULTILINE)


def setting_mismatches(page: str, config: dict) -> list[str]:
    """Each row of ``page``'s settings table whose value (a Python literal; thousands commas
    allowed) is not ``config[field]``, or whose field ``config`` lacks."""
    import ast

    problems = []
    for field, written in SETTING_ROW.findall(page):
        if field not in config:
            problems.append(f"`{field}` is no config field")
            continue
        try:
            value = ast.literal_eval(written.replace(",", "") if "(" not in written
                                     else written)
        except (ValueError, SyntaxError):
            problems.append(f"`{field}`: {written!r} is not a value")
            continue
        if value != config[field] or isinstance(value, bool) != isinstance(config[field], bool):
            problems.append(f"`{field}` is {config[field]!r} in e2m2/config.py, not {written}")
    return problems


def test_a_setting_that_differs_from_the_config_is_named() -> None:
    config = {"tau": 0.005, "buffer_size": 1_000_000, "hidden_sizes": (256, 256),
              "param_match": True, "expert_hidden_sizes": (), "reference_point": (0.0, -3e3)}
    page = ("| a | `tau` | 0.005 | x |\n| b | `buffer_size` | 1,000,000 | x |\n"
            "| c | `hidden_sizes` | (256, 256) | x |\n| d | `param_match` | True | x |\n"
            "| e | `expert_hidden_sizes` | () | x |\n| f | `reference_point` | (0, -3000) | x |\n")
    assert setting_mismatches(page, config) == []
    wrong = ("| a | `tau` | 0.05 | x |\n| b | `buffer_size` | 100,000 | x |\n"
             "| c | `param_match` | 1 | x |\n| d | `gamma` | 0.99 | x |\n")
    assert setting_mismatches(wrong, config) == [
        "`tau` is 0.005 in e2m2/config.py, not 0.05",
        "`buffer_size` is 1000000 in e2m2/config.py, not 100,000",
        "`param_match` is True in e2m2/config.py, not 1",
        "`gamma` is no config field"]


def test_the_methods_page_gives_the_configs_settings() -> None:
    import dataclasses

    from e2m2.config import build_config

    config = build_config("paper", method="e2m2", seed=0)
    fields = {**dataclasses.asdict(config), **dataclasses.asdict(config.algorithm)}
    page = (DOCS_DIR / "methods.md").read_text(encoding="utf-8")
    assert len(SETTING_ROW.findall(page)) >= 20, "docs/methods.md has no settings table"
    problems = setting_mismatches(page, fields)
    assert not problems, "docs/methods.md:\n" + "\n".join(problems)


def cff_person_is_named(person: dict) -> bool:
    """CFF 1.2.0 names a person by family-names and/or given-names, an entity by name."""
    return any(isinstance(person.get(key), str) and person[key].strip()
               for key in ("family-names", "given-names", "name"))


def test_citation_cff_has_the_required_keys_and_the_package_version() -> None:
    citation = yaml.safe_load(CITATION.read_text(encoding="utf-8"))
    missing = [key for key in ("cff-version", "message", "title", "authors")
               if not citation.get(key)]
    assert not missing, f"CITATION.cff lacks the required keys {missing}"
    assert str(citation["cff-version"]) == "1.2.0"
    assert all(cff_person_is_named(author) for author in citation["authors"]), (
        citation["authors"])
    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert str(citation.get("version")) == version, (
        f"CITATION.cff version {citation.get('version')!r}, pyproject.toml {version!r}")
    for reference in citation.get("references", []):
        assert reference.get("type") and reference.get("title"), reference
        assert reference.get("authors") and all(
            cff_person_is_named(author) for author in reference["authors"]), reference


def test_the_reliability_page_counts_the_input_battery_it_names() -> None:
    """docs/reliability.md gives the number of cases of tests/test_cli_inputs.py: as many as
    pytest collects there."""
    import subprocess
    import sys

    row = re.search(r"\| (\d+) \(`tests/test_cli_inputs\.py`\) \|",
                    (DOCS_DIR / "reliability.md").read_text())
    assert row, "docs/reliability.md has no row counting tests/test_cli_inputs.py"
    collected = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
         str(REPO / "tests" / "test_cli_inputs.py")],
        capture_output=True, text=True, check=True, cwd=REPO).stdout
    count = re.search(r"^(\d+) tests? collected", collected, re.MULTILINE)
    assert count, collected[-500:]
    assert int(row.group(1)) == int(count.group(1))
