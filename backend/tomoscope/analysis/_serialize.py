"""Conversion of analysis results to JSON-native types (see :mod:`tomoscope.serialize`)."""

from tomoscope.serialize import to_json

__all__ = ["to_json"]
