"""Re-derive every fitted constant of the synthetic-database generators from its published
targets and print them beside the shipped values.

    python tools/calibrate.py            # the same as `tomoscope generate --calibrate`

The Paranal generator's constants come out of a fixed-point iteration on a large calibration
sample (tomoscope.atmosphere.calibration.fit_generator, started from the shipped constants);
TipTop's joint (r0, θ0) law from closed forms. docs/generator.md describes each fit.
"""

from __future__ import annotations

import sys

from tomoscope.cli.generate import print_calibration

if __name__ == "__main__":
    sys.exit(print_calibration())
