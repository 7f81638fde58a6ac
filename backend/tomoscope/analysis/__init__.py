"""tomoscope.analysis."""
