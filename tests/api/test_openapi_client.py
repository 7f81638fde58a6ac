"""The app's OpenAPI schema through a common client generator: every operation generated.

openapi-python-client refuses an operation whose schema it cannot type (an inline object in a
union was one: ``POST /tomography`` was left out with "Invalid property in union"); the run must
be free of warnings and generate ``POST /tomography`` with the body typed as one request or a
list of them.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("openapi_python_client")


def test_openapi_python_client_generates_every_operation(session_client, tmp_path: Path):
    doc = session_client.get("/openapi.json").json()
    spec = tmp_path / "openapi.json"
    spec.write_text(json.dumps(doc))
    config = tmp_path / "config.yml"
    config.write_text("post_hooks: []\n")  # no formatter run: warnings are the schema's only
    out = subprocess.run(
        [sys.executable, "-m", "openapi_python_client", "generate", "--path", str(spec),
         "--output-path", str(tmp_path / "client"), "--meta", "none", "--config", str(config)],
        capture_output=True, text=True, timeout=120)
    said = out.stdout + out.stderr
    assert out.returncode == 0, said
    assert "Warning" not in said and "will not be generated" not in said, said
    generated = {p.stem for p in (tmp_path / "client" / "api").rglob("*.py")}
    operations = {op["operationId"] for item in doc["paths"].values() for op in item.values()}
    assert operations <= generated, sorted(operations - generated)
    call = (tmp_path / "client" / "api" / "tomography" / "tomography.py").read_text()
    body = re.search(r"def sync\(\s*\*,.*?body: ([^\n]+),", call, re.DOTALL)
    assert body is not None, call[:2000]
    assert set(body.group(1).split(" | ")) == {"TomographyRequest",
                                               "list[TomographyRequest]"}
