"""Every number in REPRODUCTION.md's summary table comes from the committed JSON its row cites.

The test reads the table under ``## Summary``. Each row names its JSON files in the ``source`` column (backticked
paths under ``benchmarks/results/``; a dash where the row has nothing to check). Every number of the row's
``ours`` and ``held?`` cells must appear in one of those files. The ``paper`` column quotes the paper and is not
checked. Rows marked "not run" have no numbers, so nothing is checked there; a number in such a row would be.

**When a printed number matches a JSON value.** A printed number with d decimals (thousands separators dropped,
U+2212 and "-" read as a minus sign) matches a JSON number v when v rounds to it at d decimals, i.e.
``|v - x| <= 0.5 * 10**-d``. A percentage ("50 %") also matches 100 * v, so a JSON fraction 0.5 matches 50 %.
A ratio ("1.05" followed by the multiplication sign) is matched like a plain number: the JSON holds the ratio.
JSON numbers are every int and float in the file, at any depth, plus every string that is one number (some
scripts store their arguments and runs as strings). A seed count "k/N" (two integers, no spaces) also matches a
JSON string "k/N" (the matrix games' ``solved`` field).

**What is not a number to check** (each rule removes text before the numbers are read):

- *Code and file names*: anything in backticks (``suite.py --timing``, the cited paths).
- *Names that contain digits*: a digit run glued to a letter, an underscore or a hyphen-and-letter is part of a
  name (map names 3m, 2s3z, 10m_vs_11m, task names LBF 2p, algorithms T-A2C, "the 0-block", Fig. / Table /
  Thm / B.4 references). A consequence: write a checked quantity in full ("10,000", not "10k").
- *Settings named in the text*: a number right after ``name=`` without spaces (N=3, k=-100).
- *Joint actions*: integer tuples such as (1,1) or (0,0).
- *Seed indices*: the numbers after the word "seed" / "seeds" (seed 0, seeds 0-4); counts of seeds before the
  word ("3 seeds") are checked.
- *Seed multiplicities*: the N of "100 x 5" (the multiplication sign with spaces around it: the score 100 is
  checked, the 5 repeats it over seeds) and the denominator N of "k/N" (the numerator k is checked). Both
  count the seeds of a run, which the row states and the JSON's length implies.
- *One-off phrases*: from a bold "**one-off**" marker (any case) to the end of its sentence (a full stop
  followed by a space and a capital letter or "*", or the end of the cell). The page's convention: a one-off
  number is in no committed JSON (a run whose JSON went to /tmp, a value read off a notebook's figure); the
  marker is followed by its reason in parentheses (checked).

Two unit markers carry over: the first number of a range "a-b" (en dash) takes b's percent sign, and the
number after a plus-minus sign takes the percent sign of the number before it ("-4.8 % +- 4.8").

The suite rows (SMAC/SMAX, B.4's suite ratios, distillation on SMAX) read ``suite.json`` and
``suite_timing.json`` as they are committed, so regenerated results fail this test until the text follows them.

A limit of matching anywhere in a file: a changed number passes when the new value happens to round from some
other number of the cited files (``suite.json`` and ``throughput.json`` hold hundreds: timings, per-seed
returns). Typos into values that no cited file holds fail.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "REPRODUCTION.md"
RESULTS = "benchmarks/results/"
CHECKED_COLUMNS = ("ours", "held?")

MINUS, EN_DASH, TIMES, PLUS_MINUS = "\u2212", "\u2013", "\u00d7", "\u00b1"

_ONE_OFF = re.compile(r"\*\*one-off\*\*.*?(?:\.\s+(?=[A-Z*])|$)", re.IGNORECASE | re.DOTALL)
_BACKTICKS = re.compile(r"`[^`]*`")
_JOINT_ACTION = re.compile(r"\(\s*\d+\s*(?:,\s*\d+\s*)+\)")
_SEED_INDEX = re.compile(rf"\bseeds?\s+\d+(?:\s*[{EN_DASH},-]\s*\d+)*", re.IGNORECASE)
_NUMERIC_STRING = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
_NUMBER = re.compile(rf"(?<![\w.,])([{MINUS}-]?)(\d{{1,3}}(?:,\d{{3}})+|\d+)(?:\.(\d+))?")


@dataclass(frozen=True)
class Printed:
    """A number as printed: its value, its decimals, whether it is a percentage, and an optional "k/N" text."""

    text: str
    value: float
    decimals: int
    percent: bool = False
    fraction: str | None = None


def _blank(match: re.Match) -> str:
    return " " * len(match.group(0))  # keep offsets and separate what was around it


def numbers_to_check(cell: str) -> list[Printed]:
    """The numbers of one table cell that must come from a JSON (see the module docstring for the rules)."""
    text = _ONE_OFF.sub(_blank, cell)
    for pattern in (_BACKTICKS, _JOINT_ACTION, _SEED_INDEX):
        text = pattern.sub(_blank, text)
    found: list[Printed] = []
    previous_end = 0
    for match in _NUMBER.finditer(text):
        sign, whole, decimals = match.groups()
        start, end = match.span()
        before, after = text[:start], text[end:]
        if re.search(r"[A-Za-z_]-?$", before) or re.match(r"[A-Za-z_]|-[A-Za-z]", after):
            continue  # glued to a name: 3m, 2s3z, 10m_vs_11m, LBF 2p, T-A2C, the 0-block
        if re.search(r"[A-Za-z]=$", before):
            continue  # a setting named in the text: N=3
        if re.search(rf"\s{TIMES}\s*$", before):
            continue  # "100 x 5": the seed count
        if not decimals and re.search(r"(?<![\d.,])\d+/$", before):
            continue  # the denominator of "k/N"
        value = float(whole.replace(",", "") + ("." + decimals if decimals else ""))
        if sign:
            value = -value
        fraction = None
        denominator = re.match(r"/(\d+)(?![\d.])", after)
        if denominator and not decimals:
            fraction = f"{whole.replace(',', '')}/{denominator.group(1)}"
        percent = bool(re.match(r"\s*%", after))
        if not percent and re.match(rf"{EN_DASH}[{MINUS}-]?[\d,]+(?:\.\d+)?\s*%", after):
            percent = True  # "5-10 %": the range's percent sign covers both ends
        if not percent and found and re.search(rf"{PLUS_MINUS}\s*$", text[previous_end:start]):
            percent = found[-1].percent  # "-4.8 % +- 4.8"
        found.append(Printed(match.group(0), value, len(decimals or ""), percent, fraction))
        previous_end = end
    return found


def _json_values(node, numbers: list[float], strings: set[str]) -> None:
    if isinstance(node, bool) or node is None:
        return
    if isinstance(node, int | float):
        numbers.append(float(node))
    elif isinstance(node, str):
        strings.add(node.strip())
        if _NUMERIC_STRING.fullmatch(node.strip()):
            numbers.append(float(node))
    elif isinstance(node, dict):
        for value in node.values():
            _json_values(value, numbers, strings)
    elif isinstance(node, list):
        for value in node:
            _json_values(value, numbers, strings)


def _subtrees(node, keys: frozenset[str]) -> list:
    """The values of every dict key in ``keys``, at any depth (a key's subtree is not searched further)."""
    found: list = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in keys:
                found.append(value)
            else:
                found += _subtrees(value, keys)
    elif isinstance(node, list):
        for value in node:
            found += _subtrees(value, keys)
    return found


@functools.cache
def json_values(source: str) -> tuple[tuple[float, ...], frozenset[str]]:
    """The numbers and strings of a cited JSON: ``path`` (all of it) or ``path#key,key`` (the subtrees of
    those keys, at any depth: e.g. ``suite.json#smax-3m`` reads that task's entry only, so a number of
    another task cannot match by chance)."""
    path, _, keys = source.partition("#")
    document = json.loads((ROOT / path).read_text())
    if keys:
        wanted = frozenset(k.strip() for k in keys.split(","))
        document = _subtrees(document, wanted)
        assert document, f"{path} has none of the keys {sorted(wanted)}"
    numbers: list[float] = []
    strings: set[str] = set()
    _json_values(document, numbers, strings)
    return tuple(numbers), frozenset(strings)


def matches(printed: Printed, numbers, strings) -> bool:
    if printed.fraction is not None and printed.fraction in strings:
        return True
    tolerance = 0.5 * 10.0**-printed.decimals + 1e-9
    for value in numbers:
        if abs(value - printed.value) <= tolerance:
            return True
        if printed.percent and abs(100 * value - printed.value) <= tolerance:
            return True
    return False


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


@functools.cache
def summary_table() -> tuple[list[str], list[list[str]]]:
    text = PAGE.read_text()
    start = text.index("\n## Summary\n")
    end = text.index("\n## ", start + 1)
    lines = [line for line in text[start:end].splitlines() if line.startswith("|")]
    header, rule, *rows = lines
    assert set(rule.replace("|", "").strip()) <= {"-", ":"}, "the summary table's second line is its rule"
    columns = _cells(header)
    table = [_cells(row) for row in rows]
    for row in table:
        assert len(row) == len(columns), f"row {row[0]!r} has {len(row)} cells for {len(columns)} columns"
    return columns, table


def _column(name: str) -> int:
    columns, _ = summary_table()
    assert name in columns, f"the summary table has no {name!r} column: {columns}"
    return columns.index(name)


def cited_jsons(row: list[str]) -> list[str]:
    return re.findall(r"`([^`]+\.json(?:#[^`]+)?)`", row[_column("source")])


def _row_id(row: list[str]) -> str:
    return re.sub(r"\W+", "-", row[0].split(":")[0]).strip("-")


ROWS = summary_table()[1]


def test_summary_table_has_its_columns_and_rows():
    columns, rows = summary_table()
    assert columns == ["claim", "paper", "ours", "held?", "source"]
    assert len(rows) >= 10
    checked = [p for row in rows for column in CHECKED_COLUMNS for p in numbers_to_check(row[_column(column)])]
    assert len(checked) >= 50, "the rules left too few numbers to check: a rule may be swallowing the table"


@pytest.mark.parametrize("row", ROWS, ids=[_row_id(r) for r in ROWS])
def test_cited_jsons_are_committed_results(row):
    for path in cited_jsons(row):
        assert path.startswith(RESULTS), f"{path} is not under {RESULTS}"
        assert (ROOT / path.partition("#")[0]).is_file(), f"{path} does not exist"
        json_values(path)  # and it parses
    source = row[_column("source")]
    assert cited_jsons(row) or source in ("\u2014", "-", ""), f"source cell {source!r} names no JSON"


@pytest.mark.parametrize("row", ROWS, ids=[_row_id(r) for r in ROWS])
def test_every_number_is_in_a_cited_json(row):
    printed = [p for column in CHECKED_COLUMNS for p in numbers_to_check(row[_column(column)])]
    if not printed:
        return
    paths = cited_jsons(row)
    assert paths, f"{[p.text for p in printed]} are printed but the row cites no JSON"
    numbers, strings = (), frozenset()
    for path in paths:
        more_numbers, more_strings = json_values(path)
        numbers, strings = numbers + more_numbers, strings | more_strings
    missing = [p.text.strip() + (" %" if p.percent else "") for p in printed if not matches(p, numbers, strings)]
    assert not missing, f"not in {paths}: {missing}"


@pytest.mark.parametrize("row", ROWS, ids=[_row_id(r) for r in ROWS])
def test_one_off_phrases_say_why(row):
    for column in CHECKED_COLUMNS:
        for marker in re.finditer(r"\*\*one-off\*\*", row[_column(column)], flags=re.IGNORECASE):
            after = row[_column(column)][marker.end() :]
            assert after.startswith(" ("), f"{row[0]!r}: a one-off phrase gives its reason in parentheses"


@pytest.mark.parametrize(
    ("cell", "expected"),
    [
        ("T-DQN 100 \u00d7 5 and 6/10 seeds, 0/5", [("100", 0, False), ("6", 0, False), ("0", 0, False)]),
        ("first opt. \u2264 4,000 real steps, median 5,120", [("4,000", 0, False), ("5,120", 0, False)]),
        ("0.44\u00d7 (SMAX 3m), 0.45\u00d7 (2s3z), LBF 2p, 10m_vs_11m", [("0.44", 2, False), ("0.45", 2, False)]),
        ("1.05\u00d7 (simple_spread N=3) and T-A2C: 5 \u00d7 5", [("1.05", 2, False), ("5", 0, False)]),
        (
            "wins 50 % (3m), 0.0 % and \u22124.8 % \u00b1 4.8",
            [("50", 0, True), ("0.0", 1, True), ("\u22124.8", 1, True), ("4.8", 1, True)],
        ),
        ("scores 99\u201399.8, 5\u201310 %", [("99", 0, False), ("99.8", 1, False), ("5", 0, True), ("10", 0, True)]),
        ("stuck at (1,1) on the 0-block; seed 0's policy, seeds 0\u20134; 3 seeds", [("3", 0, False)]),
        ("1.00 / 0.999, `suite.py --timing 2`", [("1.00", 2, False), ("0.999", 3, False)]),
        ("No JSON. **One-off** (why): 1 seed reached 1000. Then 7 runs", [("7", 0, False)]),
        ("E[r] = \u22120.006 and 0.68/0.11", [("\u22120.006", 3, False), ("0.68", 2, False), ("0.11", 2, False)]),
    ],
)
def test_number_rules(cell, expected):
    got = [(p.text.strip(), p.decimals, p.percent) for p in numbers_to_check(cell)]
    assert got == expected


def test_matching_rounds_the_json_value_to_the_printed_decimals():
    numbers, strings = (0.43658966599302956, 0.6166666666666667, -0.048, 5120.0, 0.0476), frozenset({"6/10"})
    (ratio,) = numbers_to_check("0.44\u00d7")
    assert matches(ratio, numbers, strings)
    (percent,) = numbers_to_check("62 %")
    assert matches(percent, numbers, strings)
    (gap, spread) = numbers_to_check("\u22124.8 % \u00b1 4.8")
    assert matches(gap, numbers, strings) and matches(spread, numbers, strings)
    (steps,) = numbers_to_check("5,120")
    assert matches(steps, numbers, strings)
    (solved,) = numbers_to_check("6/10")
    assert solved.fraction == "6/10" and matches(solved, (), strings)
    for wrong in ("0.43\u00d7", "63 %", "4.9 %", "5,121", "0.436", "7/10"):
        (printed,) = numbers_to_check(wrong)
        assert not matches(printed, numbers, strings), wrong
    (unsigned,) = numbers_to_check("4.8 %")
    assert not matches(unsigned, (-0.048,), strings), "the sign counts"
