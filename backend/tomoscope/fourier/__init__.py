"""The analytical Fourier-domain model of laser-tomography AO (Neichel, Fusco & Conan 2009)."""

from tomoscope.fourier.engine import ENGINE_VERSION, EngineResult, tomographic_error
from tomoscope.fourier.system import SystemConfig, SystemConfigError

__all__ = [
    "ENGINE_VERSION",
    "EngineResult",
    "SystemConfig",
    "SystemConfigError",
    "tomographic_error",
]
