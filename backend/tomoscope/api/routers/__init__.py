"""Routers of the REST API, one per resource, all under ``/api/v1``."""
