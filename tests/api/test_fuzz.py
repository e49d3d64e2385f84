"""Schema-driven fuzzing: every operation of the app's own OpenAPI, positive and negative examples.

Zero 5xx, and every response conforms to the documented status codes, content type and schema.
"""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")

from api_fake_world import AUTH  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import negative_data_rejection, positive_data_acceptance  # noqa: E402

#: Examples per operation: enough to hit each field's edges, few enough to stay well under a minute.
MAX_EXAMPLES = 25


@pytest.fixture
def api_schema(app):
    """The suite's app (tests/api/conftest.py): the fake world, the test's experiments and maps managers."""
    return schemathesis.openapi.from_asgi("/openapi.json", app)


schema = schemathesis.pytest.from_fixture("api_schema")


# Not checked: that every schema-valid body is accepted. Some rules depend on the loop's current state
# (gains belong to the current controller, f_min_n must stay below the current f_max_n), which no static
# schema can express; those are answered 422 with the field, as the bad-input tests check.
STATE_DEPENDENT = [positive_data_acceptance]


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors_and_conforming_responses(case):
    response = case.call(headers=AUTH)
    # A body over the route's size limit is refused 413 before it is read (documented for every operation
    # with a body): a rejection, whatever else was wrong with it.
    too_big = [negative_data_rejection] if response.status_code == 413 else []
    case.validate_response(response, headers=AUTH, excluded_checks=STATE_DEPENDENT + too_big)
