"""Property-based fuzzing of the app against its own OpenAPI schema (schemathesis 4.x): schema-valid and
schema-violating requests alike, a bounded number per operation, derandomized; none may produce a 5xx
and every response must match what the schema documents."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, settings
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from canonnav.server.app import create_app
from canonnav.server.settings import Settings

pytestmark = pytest.mark.slow

# Explicit settings: CANONNAV_* variables of the developer's shell must not apply (a token would 401 all).
app = create_app(Settings(api_token=None, model_dir=None, max_concurrency=1, max_queue=8))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)
schema.config.generation.update(modes=[GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@schema.parametrize()
@settings(max_examples=30, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck),
          phases=[Phase.explicit, Phase.generate], database=None)
def test_no_server_errors(case: schemathesis.Case) -> None:
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.path}: {response.status_code} {response.text[:300]}"
    case.validate_response(response, checks=CHECKS)
