"""tomoscope.database."""
