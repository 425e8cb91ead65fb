"""The README is a manual that cannot fall behind: its test command is the one CI runs, its
Python example runs, its commands table names every subcommand, and docs/index.md sorts
every page of docs/. User-facing pages name no issue numbers."""
from __future__ import annotations

import argparse
import re
from pathlib import Path

from bullet_salt.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
INDEX = (ROOT / "docs" / "index.md").read_text(encoding="utf-8")
#: the pages a new user reads first (the older pages are design notes and findings)
USER_PAGES = ("README.md", "docs/index.md", "docs/my_particle.md", "docs/results.md")


def test_readme_is_a_manual_of_reasonable_length():
    n = len(README.splitlines())
    assert 80 <= n <= 250, n
    for heading in ("## Install", "## The two commands", "## Commands", "## Exit codes", "## Documentation",
                    "## Citing"):
        assert heading in README, heading


def test_ci_runs_the_readmes_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    m = re.search(r"\.venv/bin/python (-m pytest[^\n`]*)", README)
    assert m, "the README's test command"
    command = m.group(1).strip()
    assert "-n auto" in command                        # in parallel (pytest-xdist, the test extra)
    assert re.search(rf"^\.venv-ci/bin/python {re.escape(command)}$", ci, re.M), ci
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert re.search(r'^test = \[.*"pytest-xdist', pyproject, re.M)


def test_readme_python_example_runs(tmp_path, monkeypatch):
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "models").symlink_to(ROOT / "models")
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    assert (tmp_path / "heights.png").stat().st_size > 1000


def test_commands_table_names_every_subcommand():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    table = README[README.index("## Commands"):README.index("## Exit codes")]
    for name in sub.choices:
        assert f"`bullet-salt {name}" in table, name


def test_index_sorts_every_page_of_docs():
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} - {"index.md"}
    linked = set(re.findall(r"\]\(([\w.-]+\.md)\)", INDEX))
    assert pages <= linked, sorted(pages - linked)
    assert linked <= pages, sorted(linked - pages)
    for part in ("## Guides", "## Design", "## Findings"):
        assert part in INDEX


def test_user_pages_name_no_issue_numbers():
    for rel in USER_PAGES:
        text = (ROOT / rel).read_text(encoding="utf-8")
        assert not re.search(r"\bissues? ?#?\d+|\bissue-\d+", text, re.I), rel
