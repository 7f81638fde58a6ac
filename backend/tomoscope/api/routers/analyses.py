"""Analyses over a database (DESIGN.md section 5): thin wrappers over ``tomoscope.analysis``."""

from __future__ import annotations

from fastapi import APIRouter

router = APIRouter(prefix="/databases/{db}", tags=["analyses"])
