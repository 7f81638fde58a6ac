"""The request contract of the command line and the web API.

One definition of every request (:mod:`tomoscope.service.models`), validated once and strictly,
bounded in memory and time before any work (:mod:`tomoscope.service.bounds`), and evaluated by
the same functions for ``tomoscope tomo``, ``POST /api/v1/tomography``, jobs and selections.
The command line and the routers are adapters: they decode, call this package and turn
:class:`InvalidRequest` into exit status 2 or a 422.
"""

from tomoscope.service.errors import InvalidRequest, Problem, dotted
from tomoscope.service.jsonio import decode_json
from tomoscope.service.limits import DEFAULT_LIMITS, Limits

__all__ = ["DEFAULT_LIMITS", "InvalidRequest", "Limits", "Problem", "decode_json", "dotted"]
