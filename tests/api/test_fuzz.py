"""Property-based fuzzing of the whole OpenAPI schema (schemathesis): never a 5xx.

Bounded: a fixed number of generated requests per operation, so the run takes a minute or two.
schemathesis' strategies are driven by hypothesis directly (its pytest plugin's fixture mode is
not used, so the test does not depend on pytest internals).
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings

from tomoscope.api.app import create_app
from tomoscope.api.settings import Settings

EXAMPLES_PER_OPERATION = 25


@pytest.fixture(scope="module")
def fuzz_schema(api_db_path, tmp_path_factory):
    # A job queue of one and short request lists keep the cost of fuzzed work bounded (the
    # rest are 429 or 422, which are fine answers).
    s = Settings(db_path=api_db_path, state_dir=tmp_path_factory.mktemp("fuzz"),
                 job_queue_length=1, max_profiles_per_request=3, small_upload_profiles=3)
    return schemathesis.openapi.from_asgi("/openapi.json", create_app(s))


def test_no_server_errors(fuzz_schema):
    failures: list[str] = []
    n_ops = 0
    for result in fuzz_schema.get_all_operations():
        operation = result.ok()
        n_ops += 1
        @given(case=operation.as_strategy())
        @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        def check(case) -> None:  # type: ignore[no-untyped-def]
            response = case.call()
            if response.status_code >= 500:
                failures.append(f"{case.method} {case.formatted_path} {case.query} -> "
                                f"{response.status_code}: {response.text[:200]}")

        check()
    assert n_ops >= 20, f"only {n_ops} operations in the schema"
    assert not failures, "\n".join(failures[:20])
