"""tomoscope.api."""
