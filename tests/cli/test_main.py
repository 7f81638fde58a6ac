"""``tomoscope --help`` lists every command without importing any command's module."""

from __future__ import annotations

import json
import subprocess
import sys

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
