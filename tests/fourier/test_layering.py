"""The engine knows nothing of HTTP: importing it loads no web framework."""

import subprocess
import sys


def test_importing_the_engine_loads_no_web_stack():
    code = (
        "import sys, tomoscope.fourier, tomoscope.atmosphere;"
        "bad = [m for m in ('fastapi', 'pydantic', 'uvicorn', 'starlette', 'plotly') "
        "if m in sys.modules]; print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
