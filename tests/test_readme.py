"""The README's Python snippets run as written (each in a fresh namespace and a scratch
directory), its two commands are what ``.ci/run`` runs, and neither it, ``docs/`` nor the
packages cite a file outside the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```$", README.read_text(), flags=re.S | re.M)


# A snippet that flies a thousand flights is a slow check; the others are quick.
_SNIPPETS = [
    pytest.param(code, id=f"block{i + 1}", marks=[pytest.mark.slow] if "(1000)" in code else [])
    for i, code in enumerate(_blocks("python"))
]


@pytest.mark.parametrize("code", _SNIPPETS)
def test_readme_python_snippet_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    if "print(" in code:
        assert capsys.readouterr().out.strip()


def test_readme_opens_with_the_main_and_the_test_command():
    main, test = _blocks("bash")[:2]
    assert main.startswith("pip install torch==2.13.0 && ") and "rocket-attitude benchmark" in main
    assert test.startswith("pip install torch==2.13.0 && ") and "python -m pytest" in test
    ci = (README.parent / ".ci" / "run").read_text()
    assert "readme_block 1" in ci and "readme_block 2" in ci  # run from the README, verbatim


def _assert_headline_is_the_run(doc: Path, run: str) -> None:
    """The table between ``<!-- headline: docs/results/RUN -->`` and ``<!-- /headline -->``
    in `doc` is ``overview_table`` of that committed ``standard`` run, whose report and
    provenance are beside its results.json."""
    import json

    from experiments.report import overview_table

    published = README.parent / "docs" / "results" / run
    results = json.loads((published / "results.json").read_text())
    assert results["budget"]["name"] == "standard"
    text = doc.read_text()
    start, end = f"<!-- headline: docs/results/{run} -->\n", "<!-- /headline -->"
    assert start in text and end in text
    table = text.split(start)[1].split(end)[0].strip().splitlines()
    assert table == overview_table(results)
    for name in ("README.md", "results.md", "iae_ratio.png", "performance_profile.png"):
        assert (published / name).is_file()


def test_readme_headline_is_the_published_standard_run():
    _assert_headline_is_the_run(README, "standard")


def test_the_benchmark_docs_results_table_is_the_published_standard_run():
    _assert_headline_is_the_run(README.parent / "docs" / "benchmark.md", "standard")


# Paths that lie outside the repository: the project's working copy of the thesis and its
# design notes. The thesis is cited by title and by its own section, table and figure numbers.
_OUTSIDE = re.compile(r"\.\./shared|shared/spec|thesis\.txt|DESIGN\.md")


def test_docs_and_code_cite_no_file_outside_the_repository():
    root = README.parent
    files = [README, *sorted((root / "docs").rglob("*.md"))]
    for package in ("rocket_env", "baselines", "agents", "experiments"):
        files += sorted((root / package).rglob("*.py"))
    cited = {
        f"{path.relative_to(root)}:{n}": line.strip()
        for path in files
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if _OUTSIDE.search(line)
    }
    assert not cited
