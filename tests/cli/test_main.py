"""``tomoscope --help`` lists every command without importing any command's module."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tomoscope.cli import main

HEAVY = ("numpy", "pandas", "scipy", "astropy", "fastapi", "numba", "tomoscope.fourier")


def test_help_lists_every_command_without_importing_them():
    code = ("import sys\nfrom tomoscope.cli.main import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "import json\n"
            "print('LOADED', json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
            f"{HEAVY!r} or m.startswith(('tomoscope.fourier', 'tomoscope.cli.')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout.rsplit("LOADED", 1)[1]))
    assert loaded == {"tomoscope.cli.errors", "tomoscope.cli.main"}, loaded
    for name in main.COMMANDS:
        assert f"    {name}" in out.stdout, name


def test_the_command_list_says_what_each_module_says():
    full = main.build_parser(full=True)
    sub = next(a for a in full._actions if a.dest == "command")
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps == main.SUMMARIES


ROOT = Path(__file__).resolve().parents[2]
MD_REFERENCE = re.compile(r"(?<![\w/.%-])((?:\.\./|[\w-]+/)*[\w.-]+\.md)(?:#([\w-]+))?")
"""A Markdown file named in text, with its anchor: ``docs/api.md#limits``, ``README.md``."""


def _anchors(markdown: Path) -> set[str]:
    """The anchors of a Markdown file's headings, as GitHub makes them."""
    out = set()
    for line in markdown.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return out


def _unresolved(text: str, folder: Path) -> list[str]:
    """The Markdown references of ``text`` that name no file of the repository (relative to
    ``folder`` or to the repository's root) or no heading of that file."""
    bad = []
    for m in MD_REFERENCE.finditer(text):
        name, anchor = m.group(1), m.group(2)
        found = [p.resolve() for p in (folder / name, ROOT / name) if p.is_file()]
        found = [p for p in found if p.is_relative_to(ROOT)]
        if not found or (anchor and anchor not in _anchors(found[0])):
            bad.append(m.group(0))
    return bad


def test_every_markdown_file_named_in_the_repository_is_in_it():
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    bad = {}
    for name in listed.stdout.decode().split("\0"):
        path = ROOT / name
        if not name or name.startswith(("data/", "frontend/vendor/")) or not path.is_file():
            continue
        raw = path.read_bytes()
        if b"\0" in raw:
            continue
        found = _unresolved(raw.decode("utf-8", "replace"), path.parent)
        if found:
            bad[name] = found
    assert not bad, bad


def test_help_texts_and_warnings_point_to_docs_that_exist():
    from tomoscope.fourier.system import SystemConfig
    from tomoscope.service.tomography import lgs_warnings

    parsers = [main.build_parser(full=True)]
    texts = []
    while parsers:
        p = parsers.pop()
        texts.append(p.format_help())
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                parsers.extend(action.choices.values())
    warning = lgs_warnings(np.array([0.0, 95e3]), np.array([1e-13, 1e-14]), SystemConfig())
    for group in (texts, warning):  # each names at least one page of docs/
        assert any(m.group(0).startswith("docs/") for t in group for m in MD_REFERENCE.finditer(t))
    assert [b for t in texts + warning for b in _unresolved(t, ROOT)] == []
