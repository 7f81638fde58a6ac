"""tomoscope: tomographic error of laser-tomography AO over turbulence-profile databases."""

__version__ = "0.1.0"
