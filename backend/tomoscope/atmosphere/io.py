"""Reading and writing profile files: the public names, kept here for the callers that import
them from ``tomoscope.atmosphere.io``. The readers and writers live in
:mod:`tomoscope.atmosphere.formats`, one module per format; the formats and the NaN/zero policy
are described in ``docs/formats.md``.

Every reader returns a :class:`~tomoscope.atmosphere.profileset.ProfileSet` and an
:class:`ImportReport` that counts everything read, kept, changed, guessed and dropped; malformed
input raises :class:`ProfileFormatError` naming the file, HDU, row, column and keyword. Writers
are atomic: the file appears complete or not at all.
"""

from tomoscope.atmosphere.formats import (
    FORMATS,
    MAX_FITS_BYTES,
    MAX_NAN_FRACTION,
    READ_FORMATS,
    SCIDAR_LEADING,
    SCIDAR_PER_BIN,
    TOMOSCOPE_FORMAT_NAME,
    TOMOSCOPE_FORMAT_VERSION,
    ImageOptions,
    ImportReport,
    ProfileFormatError,
    ReadLimits,
    atomic_open,
    csv_wide_text,
    detect_format,
    json_document,
    read_profiles,
    write_profiles,
)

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
