"""docs/RESULTS.md's numbers are the committed per-run files' (benchmarks/results_page.py)."""

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _page_module():
    spec = importlib.util.spec_from_file_location("results_page",
                                                  REPO / "benchmarks" / "results_page.py")
    module = importlib.util.module_from_spec(spec)
    # dataclasses look the module up by name while the class body runs.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def page():
    return _page_module()


def _copies(tmp_path):
    shutil.copy(REPO / "docs" / "RESULTS.md", tmp_path / "RESULTS.md")
    shutil.copy(REPO / "README.md", tmp_path / "README.md")
    return tmp_path / "RESULTS.md", tmp_path / "README.md"


def _check(page, results, readme):
    return page.main(["--check", "--page", str(results), "--readme", str(readme)])


def test_the_page_and_the_readme_agree_with_the_committed_data(page, capsys):
    assert page.main(["--check"]) == 0, capsys.readouterr().err


def test_an_edited_number_in_a_table_fails_the_check(page, tmp_path, capsys):
    results, readme = _copies(tmp_path)
    text = results.read_text()
    # COX-Q's pooled IQM episode cost, in the all-seven aggregate table.
    row = next(ln for ln in text.splitlines() if ln.startswith("| COX-Q | 20,000 | 30 |"))
    assert row.endswith("| 0.72 [0.61, 0.82] |"), row
    results.write_text(text.replace(row, row.replace("0.72 [0.61, 0.82]", "0.62 [0.61, 0.82]")))
    assert _check(page, results, readme) == 1
    assert "aggregate_seven" in capsys.readouterr().err
    assert "0.62 [0.61" in results.read_text(), "--check must not rewrite the page"


def test_an_edited_value_in_a_sentence_fails_the_check(page, tmp_path, capsys):
    results, readme = _copies(tmp_path)
    marked = "<!-- value:speed_limit_coxq_over_budget -->6 of 30<!-- /value:"
    text = results.read_text()
    assert marked in text
    results.write_text(text.replace(marked, marked.replace("6 of 30", "3 of 30")))
    assert _check(page, results, readme) == 1
    assert "speed_limit_coxq_over_budget" in capsys.readouterr().err


def test_a_measured_number_outside_the_generated_parts_fails_the_check(page, tmp_path, capsys):
    results, readme = _copies(tmp_path)
    text = results.read_text()
    results.write_text(text.replace("What the table says, in short:",
                                    "What the table says (COX-Q 0.72 D), in short:"))
    assert _check(page, results, readme) == 1
    assert "'0.72' in: What the table says" in capsys.readouterr().err


def test_a_removed_table_and_an_unknown_one_are_reported(page, tmp_path, capsys):
    results, readme = _copies(tmp_path)
    text = results.read_text()
    results.write_text(text.replace("<!-- table:chain -->", "<!-- table:chains -->")
                       .replace("<!-- /table:chain -->", "<!-- /table:chains -->"))
    assert _check(page, results, readme) == 1
    err = capsys.readouterr().err
    assert "table 'chain' is missing from the page" in err
    assert "table 'chains' is not one this script computes" in err


def test_writing_restores_an_edited_page_budget_row_included(page, tmp_path):
    results, readme = _copies(tmp_path)
    original = results.read_text()
    budget_row = next(ln for ln in original.splitlines() if ln.startswith("| (7)"))
    edited = original.replace("| 0.72 [0.61, 0.82] |", "| 9.99 [0.61, 0.82] |")
    edited = edited.replace(budget_row, budget_row.replace(" runs within", " runs  within", 1))
    results.write_text(edited)
    assert page.main(["--page", str(results), "--readme", str(readme)]) == 0
    assert results.read_text() == original


def test_paired_intervals_are_the_t_interval_of_the_per_seed_differences(page):
    # Hand-computed: differences 1, 2, 3 -> mean 2, s = 1, t_{0.975,2} = 4.302653 -> ±2.484138.
    runs = {"a": {0: {"q": 2.0}, 1: {"q": 4.0}, 2: {"q": 6.0}, 5: {"q": 100.0}},
            "b": {0: {"q": 1.0}, 1: {"q": 2.0}, 2: {"q": 3.0}}}
    s = page.paired(runs, "a", "b", "q")
    assert (s.n, s.above) == (3, 3)
    assert s.mean == pytest.approx(2.0)
    assert (s.low, s.high) == pytest.approx((2.0 - 2.484138, 2.0 + 2.484138), abs=1e-6)
    assert page.ci(s, 2, True) == "+2.00 [-0.48, 4.48]"
    assert page.verdict_sign(s) == "not shown"
    assert page.verdict_sign(page.Stat(1.0, 0.1, 2.0, 3)) == "holds"
    assert page.verdict_sign(page.Stat(-1.0, -2.0, -0.1, 3)) == "fails"
