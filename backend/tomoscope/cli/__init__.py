"""tomoscope.cli."""
