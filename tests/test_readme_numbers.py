"""The README's numbers are the shipped summaries' numbers.

The README's headline, its "Results at a glance" table and its table of the paper's claims are
written by hand (they carry prose that no summary has), so nothing regenerates them when a set
is retrained or a new set becomes the headline. These tests read every number and verdict they
copy from a set's ``summary.md`` (written by ``make figures``) and check it against that
summary:

- "Results at a glance": per set, each method's final hypervolume (mean ± SEM) and seeds,
  E2M2's improvement over the matched baseline and Welch's p;
- the claims table: each verdict (with its seeds, where the README names them) and every
  number a verdict cell quotes, against that claim's row of the headline set's summary (and its
  few-seeds section, which holds the seeds a test would need); the seeds per method and the
  link of the paragraph that leads the table, and the measured numbers of the paragraph below
  it;
- the headline paragraph: its measured numbers (a percentage, a decimal, an exponent), those
  before its first "On ..." sentence against the headline set alone, with the direction
  "above" / "below" that follows a percentage; Figure 1 from the headline set;
- the means of docs/results.md's table of sets, and the commands it gives for the rows not
  trained yet (those ``make sets`` writes into results/README.md).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"

GLANCE_HEADING = "## Results at a glance"
FINAL_HEADING = "## Last training evaluation"
WELCH_HEADING = "## Candidate vs baseline (last training evaluation)"
CLAIMS_HEADING = "## The paper's claims against this set"
FEW_SEEDS_HEADING = "## Few seeds"
CLAIMS_LEAD = re.compile(r"^\*\*The paper's claims against `([^`]+)`\*\*", re.MULTILINE)
HEADLINE = re.compile(r"^\*\*Headline, measured here\*\*(.*?)\n\n", re.MULTILINE | re.DOTALL)
FIGURE = re.compile(r"^!\[[^\]]*\]\(results/(.+?)/figures/figure1_hypervolume\.png\)",
                    re.MULTILINE)
SUMMARY_LINK = re.compile(r"\]\(([^)]+/summary\.md)\)")
SEEDS_PER_METHOD = re.compile(r"(\d+)\s+seeds\s+per\s+method")
# a number as written, not part of a name ("E2M2", "Ant-2x4"): thousands commas, a decimal
# point, an exponent, and k, M or %
NUMBER = re.compile(r"(?<![\w.,])([+-]?)(\d{1,3}(?:,\d{3})+(?:\.\d+)?|\d+(?:\.\d+)?)"
                    r"(?:e([+-]?\d+))?([kM%]?)(?![\w,]\d|\w)")
SCALE = {"k": 1_000, "M": 1_000_000, "%": 1, "": 1}
DIRECTION = re.compile(r"\s*\*?(above|below)\b")
MEAN_AND_SEM = re.compile(r"-?\d{1,3}(?:,\d{3})*(?:\.\d+)? ± \d{1,3}(?:,\d{3})*(?:\.\d+)?")
VERDICTS = ("does not hold", "cannot tell", "holds")


def markdown_tables(text: str) -> list[list[dict[str, str]]]:
    """Every pipe table of ``text``, each as its rows keyed by the header's cells."""
    tables, block = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            block.append([cell.strip() for cell in line.strip().strip("|").split("|")])
            continue
        if len(block) >= 2 and set("".join(block[1])) <= set("-: "):
            header = block[0]
            tables.append([dict(zip(header, row, strict=True)) for row in block[2:]])
        block = []
    return tables


def only_table(text: str, where: str) -> list[dict[str, str]]:
    """The one table of ``text``, which has rows (``where`` names it in the failure)."""
    tables = markdown_tables(text)
    assert len(tables) == 1, f"{where}: {len(tables)} tables, one expected (one env per set)"
    assert tables[0], f"{where}: the table has no rows"
    return tables[0]


def section(text: str, heading: str) -> str:
    """The text below the first line that starts with ``heading``, up to the next heading of
    the same level or above."""
    level = heading.split(" ", 1)[0]
    found = re.compile(rf"^{re.escape(heading)}.*\n", re.MULTILINE).search(text)
    assert found, f"no heading {heading!r}"
    stop = re.compile(rf"^#{{1,{len(level)}}} ", re.MULTILINE).search(text, found.end())
    return text[found.end():stop.start() if stop else len(text)]


def verdict_of(cell: str) -> str:
    """holds, does not hold or cannot tell: the verdict a claims cell starts with."""
    plain = cell.replace("*", "").strip().lower()
    for verdict in VERDICTS:
        if plain.startswith(verdict):
            return verdict
    raise AssertionError(f"the cell {cell!r} starts with none of the verdicts {VERDICTS}")


def numbers(text: str) -> list[str]:
    """The numbers written in ``text``, as written."""
    return ["".join(match.group(1, 2)) + (f"e{match.group(3)}" if match.group(3) else "")
            + match.group(4) for match in NUMBER.finditer(text)]


def value_of(written: str) -> float:
    """The value of a number as written (``numbers``); a percentage's value is its number."""
    match = NUMBER.fullmatch(written)
    assert match, f"{written!r} is not a number"
    sign, digits, exponent, suffix = match.groups()
    value = float(digits.replace(",", "")) * 10 ** int(exponent or 0) * SCALE[suffix]
    return -value if sign == "-" else value


def rounds_to(shown: str, candidate: str, sign: int | None = None) -> bool:
    """Whether ``candidate`` rounded as ``shown`` is written gives ``shown``: to the significant
    digits of an exponent's mantissa ("5.7e5" for -5.73e+05), else to the decimals of the
    number before its k or M ("862k" for 862,345; "0.67" for 0.671). Both are percentages or
    neither. The sign counts where ``shown`` is signed or ``sign`` (+1, -1) is given; else the
    sizes are compared (prose says "8.9% below")."""
    if shown.endswith("%") != candidate.endswith("%"):
        return False
    _, digits, exponent, suffix = NUMBER.fullmatch(shown).groups()
    target, value = value_of(shown), value_of(candidate)
    if shown[0] in "+-":
        sign = 1 if shown[0] == "+" else -1
    if sign is not None and math.copysign(1, value) != sign:
        return False
    if exponent:
        significant = len(digits.replace(",", "").replace(".", "").lstrip("0"))
        return math.isclose(float(f"{abs(value):.{significant}g}"), abs(target),
                            rel_tol=1e-9)
    decimals = len(digits.split(".", 1)[1]) if "." in digits else 0
    return math.isclose(round(abs(value) / SCALE[suffix], decimals),
                        abs(target) / SCALE[suffix], rel_tol=1e-9)


def measured(written: str) -> bool:
    """A number that reads as measured: a percentage, or one with a decimal point or an
    exponent (the counts of seeds, steps and agents in prose are protocol, not results)."""
    return written.endswith("%") or "." in written or "e" in written


def unmatched(text: str, candidates: list[str], only_measured: bool = False) -> list[str]:
    """The numbers of ``text`` that none of ``candidates`` rounds to (:func:`rounds_to`), a
    percentage followed by "above" or "below" taking that sign."""
    missing = []
    for match in NUMBER.finditer(text):
        shown = numbers(match.group(0))[0]
        if only_measured and not measured(shown):
            continue
        direction = DIRECTION.match(text, match.end())
        sign = None if direction is None else (1 if direction.group(1) == "above" else -1)
        if not any(rounds_to(shown, candidate, sign) for candidate in candidates):
            missing.append(shown + (f" {direction.group(1)}" if direction else ""))
    return missing


def summary_text(repo: Path, set_name: str) -> str:
    return (repo / "results" / set_name / "summary.md").read_text(encoding="utf-8")


def final_rows(summary: str, where: str) -> dict[str, dict[str, str]]:
    """The rows of the summary's last training evaluation, by method."""
    return {row["method"]: row for row in only_table(section(summary, FINAL_HEADING), where)}


def glance_mismatches(readme: str, repo: Path) -> list[str]:
    """What the README's "Results at a glance" rows say differently from their summaries."""
    problems = []
    for row in only_table(section(readme, GLANCE_HEADING), "README's results at a glance"):
        set_name = row["set"].strip("`")
        link = SUMMARY_LINK.search(row["summary"])
        if link is None or link.group(1) != f"results/{set_name}/summary.md":
            problems.append(f"{set_name}: links {link and link.group(1)!r}, not "
                            f"results/{set_name}/summary.md")
            continue
        summary = summary_text(repo, set_name)
        final = final_rows(summary, f"results/{set_name}/summary.md")
        for method, column in (("e2m2", "E2M2"), ("moma-td3", "MOMA-TD3 (matched)")):
            cell = row[column]
            if method not in final:
                if cell not in ("-", "–"):
                    problems.append(f"{set_name}: {column} {cell!r}, the summary has no "
                                    f"{method}")
                continue
            shown = cell.split(" (", 1)[0]
            if shown != final[method]["hypervolume"]:
                problems.append(f"{set_name}: {column} {shown!r}, the summary "
                                f"{final[method]['hypervolume']!r}")
            seeds = re.match(r"\d+", row["seeds"]).group(0)
            if seeds != final[method]["seeds"]:
                problems.append(f"{set_name}: {seeds} seeds, the summary "
                                f"{final[method]['seeds']} for {method}")
        if not {"e2m2", "moma-td3"} <= set(final):
            continue
        comparison = re.search(r"\((?:E2M2 )?([+-]\d+(?:\.\d+)?%), p = (\d[\d.]*(?:e-?\d+)?)\)",
                               row["MOMA-TD3 (matched)"])
        if comparison is None:
            problems.append(f"{set_name}: no '(E2M2 +X%, p = Y)' after MOMA-TD3's hypervolume")
            continue
        improvement = final["e2m2"]["HV vs baseline"].split(" ", 1)[0]
        if comparison.group(1) != improvement:
            problems.append(f"{set_name}: E2M2 {comparison.group(1)}, the summary "
                            f"{improvement}")
        welch = {line["metric"]: line for line in only_table(
            section(summary, WELCH_HEADING), f"results/{set_name}/summary.md, Welch")}["HV"]
        if not rounds_to(comparison.group(2), welch["Welch p"]):
            problems.append(f"{set_name}: p = {comparison.group(2)}, the summary "
                            f"{welch['Welch p']}")
    return problems


def claims_set(readme: str) -> str:
    lead = CLAIMS_LEAD.search(readme)
    assert lead, "the README has no paragraph '**The paper's claims against `<set>`**'"
    return lead.group(1)


def claims_mismatches(readme: str, repo: Path) -> list[str]:
    """What the README's table of the paper's claims, the paragraph that leads it and the one
    below it say differently from the headline set's summary."""
    set_name = claims_set(readme)
    where = f"results/{set_name}/summary.md"
    summary = summary_text(repo, set_name)
    after_lead = readme[CLAIMS_LEAD.search(readme).start():]
    lead_text, table_and_rest = after_lead.split("\n|", 1)
    table_text, below = re.match(r"(.*?\n)(?!\|)(.*)", "|" + table_and_rest, re.DOTALL).groups()
    below = below.strip().split("\n\n", 1)[0]
    readme_rows = only_table(table_text, "README's claims")
    summary_rows = only_table(section(summary, CLAIMS_HEADING), f"{where}, claims")
    seeds = {row["seeds"] for row in final_rows(summary, where).values()}
    problems = []
    if f"]({where})" not in lead_text:
        problems.append(f"the claims' lead does not link {where}")
    problems += [f"the claims' lead says {n} seeds per method, the summary {sorted(seeds)}"
                 for n in SEEDS_PER_METHOD.findall(lead_text) if {n} != seeds]
    if len(readme_rows) != len(summary_rows):
        problems.append(f"{len(readme_rows)} claims in the README, {len(summary_rows)} in "
                        f"{where}")
    few_seeds = numbers(section(summary, FEW_SEEDS_HEADING))
    for readme_row, summary_row in zip(readme_rows, summary_rows, strict=False):
        claim, cell = readme_row["the paper's claim"], readme_row["verdict here"]
        verdict = summary_row["verdict"].replace("*", "").strip()
        if verdict_of(cell) != verdict_of(verdict):
            problems.append(f"{claim}: {verdict_of(cell)!r} in the README, "
                            f"{verdict_of(verdict)!r} in the summary")
        if (named := re.match(r"\W*(cannot tell with \d+ seeds)", cell)) and \
                named.group(1) != verdict:
            problems.append(f"{claim}: {named.group(1)!r} in the README, {verdict!r} in the "
                            "summary")
        row_numbers = numbers(" ".join(summary_row.values())) + few_seeds
        if missing := unmatched(cell.split(":", 1)[-1], row_numbers):
            problems.append(f"{claim}: {missing} are not in the claim's row of the summary")
    if missing := unmatched(below, numbers(summary), only_measured=True):
        problems.append(f"the paragraph below the claims: {missing} are not in {where}")
    return problems


def headline_mismatches(readme: str, repo: Path) -> list[str]:
    """The measured numbers of the README's headline paragraph that its summaries lack: before
    its first "On ..." sentence the headline set's alone, after it any set of "Results at a
    glance"."""
    headline = HEADLINE.search(readme)
    assert headline, "the README has no paragraph '**Headline, measured here**'"
    own, _, others = headline.group(1).partition(". On ")
    set_name = claims_set(readme)
    summary = summary_text(repo, set_name)
    problems = [f"the headline's {n} is not in results/{set_name}/summary.md"
                for n in unmatched(own, numbers(summary), only_measured=True)]
    seeds = {row["seeds"] for row in final_rows(summary, set_name).values()}
    problems += [f"the headline says {n} seeds per method, results/{set_name} "
                 f"{sorted(seeds)}" for n in SEEDS_PER_METHOD.findall(own) if {n} != seeds]
    every_set = []
    for row in only_table(section(readme, GLANCE_HEADING), "README's results at a glance"):
        every_set += numbers(summary_text(repo, row["set"].strip("`")))
    problems += [f"the headline's {n} is in no summary"
                 for n in unmatched(others, every_set, only_measured=True)]
    return problems


def headline_figure_set(readme: str) -> str | None:
    """The set whose Figure 1 the README shows first (None: it shows none)."""
    figure = FIGURE.search(readme)
    return figure.group(1) if figure else None


def results_page_mismatches(page: str, repo: Path) -> list[str]:
    """Each "mean ± SEM" of the final-hypervolume column of docs/results.md's table of sets
    that is not a cell of the last training evaluation of the summaries its row links."""
    problems = []
    for row in markdown_tables(page)[0]:
        cells = set()
        for link in SUMMARY_LINK.findall(" ".join(row.values())):
            summary = (repo / "docs" / link).resolve().read_text(encoding="utf-8")
            for line in markdown_tables(section(summary, FINAL_HEADING))[0]:
                cells.update(value for value in line.values() if " ± " in value)
        shown = MEAN_AND_SEM.findall(row["final hypervolume (mean ± SEM)"])
        if not cells:
            problems.append(f"{row['set']}: links no summary.md")
        if not shown:
            problems.append(f"{row['set']}: no 'mean ± SEM' written as the summaries write it")
        problems += [f"{row['set']}: {value!r} is in no summary it links"
                     for value in shown if value not in cells]
    return problems


# --- the checks on small exact cases -------------------------------------------------

SUMMARY = """# Summary

## Last training evaluation (Figure 1's last point, 100 preferences)

| env | method | seeds | final step | hypervolume | HV vs baseline |
|---|---|---|---|---|---|
| Ant-2x4 | e2m2 | 3 | 1,000 | 120 ± 10 | +20.0% vs moma-td3 (paired) |
| Ant-2x4 | moma-td3 | 3 | 1,000 | 100 ± 5 | – |

## Candidate vs baseline (last training evaluation)

| metric | Welch p |
|---|---|
| HV | 0.0437 |
| EUM | 0.5 |

## The paper's claims against this set

| the paper's claim | measured here | verdict | why |
|---|---|---|---|
| higher | +20.0%, Welch p = 0.04 | **holds** | p < 0.05 |
| faster | E2M2 950k, MOMA-TD3 900,000 | **cannot tell with 3 seeds** | noise |

## Few seeds: robust statistics

Welch's test would need **7 seeds per method**.

## What the final fronts are made of

90% of E2M2's points are dominated at w_speed <= 0.2.
"""

README_TEXT = """# project

![Figure 1](results/toy/figures/figure1_hypervolume.png)

**Headline, measured here**: E2M2 is 20.0% *above* (120 against 1.00e2, p = 0.04) with 3 seeds
per method. On another task it is 20% above.

**The paper's claims against `toy`** (3 seeds per method; [summary](results/toy/summary.md)):

| the paper's claim | verdict here |
|---|---|
| higher | holds: +20.0%, p = 0.04 with 7 seeds |
| faster | cannot tell with 3 seeds: 950k against 900k |

At w_speed <= 0.2, 90% of E2M2's points are dominated.

## Results at a glance

| set | seeds | E2M2 | MOMA-TD3 (matched) | summary |
|---|---|---|---|---|
| `toy` | 3 per method | 120 ± 10 | 100 ± 5 (E2M2 +20.0%, p = 0.04) | [s](results/toy/summary.md) |

## Next
"""


@pytest.fixture
def toy_repository(tmp_path: Path) -> Path:
    (tmp_path / "results" / "toy").mkdir(parents=True)
    (tmp_path / "results" / "toy" / "summary.md").write_text(SUMMARY)
    return tmp_path


def test_tables_sections_and_verdicts_are_read_from_markdown() -> None:
    text = "intro | not a table\n\n| a | b |\n|---|:-:|\n| 1 | x y |\n| 2 | z |\nafter\n"
    assert markdown_tables(text) == [[{"a": "1", "b": "x y"}, {"a": "2", "b": "z"}]]
    assert section("## A\none\n### A1\ntwo\n## B\nthree\n", "## A") == "one\n### A1\ntwo\n"
    assert verdict_of("**cannot tell with 5 seeds**") == "cannot tell"
    assert verdict_of("does not hold: -3%") == "does not hold"


def test_numbers_are_read_as_written_and_compared_as_rounded() -> None:
    assert numbers("E2M2 on Ant-2x4: +15.9%, p = 0.67; 5,696,064 ± 1e+06 at 950k, 1M, "
                   "-2.5% and 1.2e-05.") == [
        "+15.9%", "0.67", "5,696,064", "1e+06", "950k", "1M", "-2.5%", "1.2e-05"]
    assert value_of("950k") == 950_000 and value_of("-5.7e5") == -570_000
    assert rounds_to("0.67", "0.671") and rounds_to("0.003", "0.00311")
    assert not rounds_to("0.66", "0.671") and not rounds_to("0.67", "67%")
    assert rounds_to("5.70e6", "5,696,064") and not rounds_to("5.72e6", "5,696,064")
    assert rounds_to("-5.7e5", "-5.73e+05") and not rounds_to("+5.7e5", "-5.73e+05")
    assert rounds_to("155%", "155.1%") and not rounds_to("155%", "155.6%")
    assert rounds_to("862k", "862,345") and rounds_to("200k", "200,000")
    assert rounds_to("8.9%", "-8.9%") and not rounds_to("8.9%", "-8.9%", sign=1)
    assert rounds_to("1.2e-05", "1.24e-05") and not rounds_to("1.3e-05", "1.24e-05")
    assert numbers("2,528 vs 2,116, and 12,34") == ["2,528", "2,116"]
    assert unmatched("8.9% *below* and 3.7% above, 2 seeds", ["-8.9%", "-3.7%", "2"]) == [
        "3.7% above"]


def test_a_readme_that_copies_its_summaries_passes(toy_repository: Path) -> None:
    assert glance_mismatches(README_TEXT, toy_repository) == []
    assert claims_mismatches(README_TEXT, toy_repository) == []
    assert headline_mismatches(README_TEXT, toy_repository) == []
    assert headline_figure_set(README_TEXT) == "toy"


@pytest.mark.parametrize(("wrong", "right", "names"), [
    ("| 121 ± 10 | 100 ± 5", "| 120 ± 10 | 100 ± 5", "E2M2 '121 ± 10', the summary '120 ± 10'"),
    ("(E2M2 +21.0%, p", "(E2M2 +20.0%, p", "E2M2 +21.0%, the summary +20.0%"),
    ("p = 0.05)", "p = 0.04)", "p = 0.05, the summary 0.0437"),
    ("p < 0.05)", "p = 0.04)", "no '(E2M2 +X%, p = Y)'"),
    ("| 2 per method |", "| 3 per method |", "2 seeds, the summary 3 for e2m2"),
    ("[s](results/other/summary.md)", "[s](results/toy/summary.md)",
     "toy: links 'results/other/summary.md', not results/toy/summary.md"),
])
def test_a_number_of_the_glance_table_that_differs_is_named(
        toy_repository: Path, wrong: str, right: str, names: str) -> None:
    tampered = README_TEXT.replace(right, wrong)
    assert tampered != README_TEXT
    assert any(names in problem for problem in glance_mismatches(tampered, toy_repository))


@pytest.mark.parametrize(("wrong", "right", "names"), [
    ("| holds: 950k", "| cannot tell with 3 seeds: 950k",
     "faster: 'holds' in the README, 'cannot tell' in the summary"),
    ("| cannot tell with 5 seeds: 950k", "| cannot tell with 3 seeds: 950k",
     "faster: 'cannot tell with 5 seeds' in the README, 'cannot tell with 3 seeds'"),
    ("+22.0%, p = 0.04 with 7", "+20.0%, p = 0.04 with 7",
     "higher: ['+22.0%'] are not in the claim's row"),
    ("950k against 800k", "950k against 900k", "faster: ['800k'] are not in the claim's row"),
    ("(5 seeds per method;", "(3 seeds per method;",
     "the claims' lead says 5 seeds per method, the summary ['3']"),
    ("[summary](results/ant/summary.md)", "[summary](results/toy/summary.md)",
     "the claims' lead does not link results/toy/summary.md"),
    ("0.2, 91% of", "0.2, 90% of", "the paragraph below the claims: ['91%']"),
    ("| higher | holds: +20.0%, p = 0.04 with 7 seeds |\n", "",
     "1 claims in the README, 2 in results/toy/summary.md"),
])
def test_a_claim_whose_verdict_or_numbers_differ_is_named(
        toy_repository: Path, wrong: str, right: str, names: str) -> None:
    tampered = (README_TEXT.replace(right, wrong) if right else
                README_TEXT.replace(wrong, ""))
    assert tampered != README_TEXT
    problems = claims_mismatches(tampered, toy_repository)
    assert any(names in problem for problem in problems), problems


@pytest.mark.parametrize(("wrong", "right", "names"), [
    ("22.0% *above*", "20.0% *above*", "the headline's 22.0% above is not in results/toy"),
    ("20.0% *below*", "20.0% *above*", "the headline's 20.0% below is not in results/toy"),
    ("1.10e2", "1.00e2", "the headline's 1.10e2 is not in results/toy"),
    ("with 5 seeds\nper method", "with 3 seeds\nper method",
     "the headline says 5 seeds per method, results/toy ['3']"),
    ("it is 21% above", "it is 20% above", "the headline's 21% above is in no summary"),
])
def test_a_headline_number_that_its_summary_lacks_is_named(
        toy_repository: Path, wrong: str, right: str, names: str) -> None:
    tampered = README_TEXT.replace(right, wrong)
    assert tampered != README_TEXT
    problems = headline_mismatches(tampered, toy_repository)
    assert any(names in problem for problem in problems), problems


def test_a_mean_of_the_results_page_that_is_in_no_summary_is_named(
        toy_repository: Path) -> None:
    (toy_repository / "docs").mkdir()
    page = ("| set | final hypervolume (mean ± SEM) |\n|---|---|\n"
            "| [`toy`](../results/toy/summary.md) | E2M2 120 ± 10, MOMA-TD3 100 ± 5. |\n")
    assert results_page_mismatches(page, toy_repository) == []
    assert results_page_mismatches(page.replace("100 ± 5", "100 ± 6"), toy_repository) == [
        "[`toy`](../results/toy/summary.md): '100 ± 6' is in no summary it links"]
    assert "no 'mean ± SEM'" in results_page_mismatches(
        page.replace("120 ± 10", "1.2e2").replace("100 ± 5", "1e2"), toy_repository)[0]


# --- the README as shipped ----------------------------------------------------------

def test_the_readme_results_at_a_glance_are_the_summaries_numbers() -> None:
    problems = glance_mismatches(README.read_text(encoding="utf-8"), REPO)
    assert not problems, "README.md differs from the summaries:\n" + "\n".join(problems)


def test_the_readme_claims_are_the_headline_sets_verdicts_and_numbers() -> None:
    readme = README.read_text(encoding="utf-8")
    problems = claims_mismatches(readme, REPO)
    assert not problems, "README.md differs from the summary:\n" + "\n".join(problems)
    assert headline_figure_set(readme) == claims_set(readme), (
        "the README's Figure 1 and its claims come from different sets")


def test_the_readme_headline_numbers_are_in_the_summaries() -> None:
    problems = headline_mismatches(README.read_text(encoding="utf-8"), REPO)
    assert not problems, "README.md's headline:\n" + "\n".join(problems)


NOT_TRAINED_COMMAND = re.compile(r"not trained yet: `([^`]+)`")


def training_commands_not_written_by_make_sets(page: str, sets_document: str) -> list[str]:
    """Each command that ``page`` gives for a row not trained yet and that ``make sets``
    (``results/README.md``, ``e2m2.analysis.published.train_command``) does not write."""
    written = set(NOT_TRAINED_COMMAND.findall(sets_document))
    return [command for command in NOT_TRAINED_COMMAND.findall(page) if command not in written]


def test_a_training_command_that_make_sets_does_not_write_is_named() -> None:
    sets_document = ('| a | not trained yet: `make reproduce METHODS="a b" RESULTS=results/x` |\n'
                     '| b | not trained yet: `make reproduce METHODS="c" RESULTS=results/y` |\n')
    page = ('| a | not trained yet: `make reproduce METHODS="a b" RESULTS=results/x` |\n'
            '| b | not trained yet: `make reproduce RESULTS=results/x` |\n')
    assert training_commands_not_written_by_make_sets(page, sets_document) == [
        "make reproduce RESULTS=results/x"]


def test_the_results_pages_training_commands_are_those_of_make_sets() -> None:
    page = (REPO / "docs" / "results.md").read_text(encoding="utf-8")
    sets_document = (REPO / "results" / "README.md").read_text(encoding="utf-8")
    assert NOT_TRAINED_COMMAND.search(page) is None or NOT_TRAINED_COMMAND.search(sets_document)
    missing = training_commands_not_written_by_make_sets(page, sets_document)
    assert not missing, "docs/results.md gives commands that make sets does not: " + str(missing)


def test_the_results_page_means_are_the_summaries_numbers() -> None:
    page = (REPO / "docs" / "results.md").read_text(encoding="utf-8")
    problems = results_page_mismatches(page, REPO)
    assert not problems, "docs/results.md differs from the summaries:\n" + "\n".join(problems)
