"""Profile file formats, one module per format.

=====================  ==========================================  ===============
module                 format                                      read / written
=====================  ==========================================  ===============
``scidar``             Stereo-SCIDAR per-night text files          both
``csv_tables``         CSV, wide (per profile) and long (per layer) both
``fits_table``         FITS binary tables                          both
``tomoscope_fits``     tomoscope's own FITS profile file           both
``fits_image``         ESO-style profile images (FITS)             read
``tiptop_ini``         TipTop/P3 ``[atmosphere]`` ini sections     read
``tiptop_ini_write``   the same, and complete TipTop files         written
``json_profiles``      JSON                                        both
=====================  ==========================================  ===============

``detection`` tells the format of a file, ``fits_safety`` opens FITS files with their sizes
bounded before any data is read, ``common`` holds the error, the import report and the NaN/zero
policy, ``readwrite`` the entry points :func:`read_profiles` and :func:`write_profiles`.
The formats are described in ``docs/formats.md``.
"""

from tomoscope.atmosphere.formats.common import (
    FORMATS,
    MAX_NAN_FRACTION,
    READ_FORMATS,
    SCIDAR_LEADING,
    SCIDAR_PER_BIN,
    TOMOSCOPE_FORMAT_NAME,
    TOMOSCOPE_FORMAT_VERSION,
    ImportReport,
    ProfileFormatError,
    ReadLimits,
    atomic_open,
)
from tomoscope.atmosphere.formats.csv_tables import csv_wide_text
from tomoscope.atmosphere.formats.detection import detect_format
from tomoscope.atmosphere.formats.fits_image import ImageOptions
from tomoscope.atmosphere.formats.fits_safety import MAX_FITS_BYTES
from tomoscope.atmosphere.formats.json_profiles import json_document
from tomoscope.atmosphere.formats.readwrite import read_profiles, write_profiles

__all__ = [
    "FORMATS",
    "MAX_FITS_BYTES",
    "MAX_NAN_FRACTION",
    "READ_FORMATS",
    "SCIDAR_LEADING",
    "SCIDAR_PER_BIN",
    "TOMOSCOPE_FORMAT_NAME",
    "TOMOSCOPE_FORMAT_VERSION",
    "ImageOptions",
    "ImportReport",
    "ProfileFormatError",
    "ReadLimits",
    "atomic_open",
    "csv_wide_text",
    "detect_format",
    "json_document",
    "read_profiles",
    "write_profiles",
]
