"""Property-based fuzzing of the whole OpenAPI schema (schemathesis): never a 5xx.

Bounded: a few examples per operation, so the run takes a minute or two in CI.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from tomoscope.api.app import create_app
from tomoscope.api.settings import Settings


@pytest.fixture(scope="module")
def fuzz_app(api_db_path, tmp_path_factory):
    # Jobs are not fuzzed into the real queue: a queue of one keeps their cost bounded (the
    # rest are 429, which is a fine answer).
    s = Settings(db_path=api_db_path, state_dir=tmp_path_factory.mktemp("fuzz"),
                 job_queue_length=1, max_profiles_per_request=3)
    return create_app(s)


schema = schemathesis.pytest.from_fixture("fuzz_schema")


@pytest.fixture(scope="module")
def fuzz_schema(fuzz_app):
    return schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)


@schema.parametrize()
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                 HealthCheck.function_scoped_fixture])
def test_no_server_errors(case):
    response = case.call()
    assert response.status_code < 500, (
        f"{case.method} {case.formatted_path} -> {response.status_code}: {response.text[:300]}"
    )
