"""API requests fuzzed from the OpenAPI schema (schemathesis) against a real uvicorn server.

Schemathesis is driven through its Hypothesis strategies inside ordinary tests, not through its
pytest plugin (whose lazy fixture reads pytest internals that pytest 9.2 removed). Every operation is called with generated valid and invalid parameters; each response must
be no 5xx, a status code and content type the schema declares, and a body that matches the
declared schema (the shared error body for every error). ``/events`` is left out: it is an
endless stream (tests/api/test_api_http.py tests it). Without the token, every POST must
be answered 401; with it, the fuzzer must get no 500.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
import schemathesis
from schemathesis import GenerationMode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from autopilot_bridge.missionfile import MissionFile
from autopilot_bridge.types import MissionItem
from gcs.api.auth import SAFE_METHODS
from gcs.store import StateStore, VehicleStatus
from tests.api.conftest import TOKEN

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
FUZZ = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))


class _Services:
    def __init__(self):
        self.replans: list[str] = []
        self.verdicts: list[tuple[int, str | None]] = []

    async def request_replan(self, reason: str) -> None:
        self.replans.append(reason)

    async def set_stretch_state(self, stretch_id: int, state: str | None) -> None:
        if not 0 <= stretch_id < 10:  # ten road stretches known
            raise LookupError(f"no road stretch {stretch_id}")
        self.verdicts.append((stretch_id, state))


def _png() -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((8, 8, 3), 90, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _store() -> StateStore:
    """A store with something behind every endpoint (vehicles, a mission, artifacts, notes)."""
    store = StateStore()
    store.set_vehicle(VehicleStatus(name="copter", kind="copter", sysid=1, connected=True, mode="AUTO", armed=True,
                                    lat_deg=-35.36, lon_deg=149.16, alt_rel_m=60.0, mission_seq=2, mission_total=4))
    store.set_vehicle(VehicleStatus(name="rover", kind="rover", sysid=2))
    home = MissionItem(seq=0, command=16, frame=0, current=1, x=-35.363261, y=149.16523, z=584.0)
    wp = MissionItem(seq=1, command=16, frame=3, x=-35.3620, y=149.1650, z=60.0)
    store.set_mission("survey", MissionFile(items=(home, wp), vehicle_type=2))
    store.set_artifact("mosaic.png", _png())
    store.set_artifact("roads.geojson", b'{"type": "FeatureCollection", "features": []}')
    store.update_pipeline(images_ingested=3, route_status="planning")
    store.note("fuzzing")
    return store


@pytest.fixture
def fuzz_api(make_api):
    services = _Services()
    api = make_api(services=services, store=_store())
    api.services = services
    return api


@pytest.fixture
def api_schema(fuzz_api):
    schema = schemathesis.openapi.from_url(f"{fuzz_api.url}/openapi.json")
    schema.config.base_url = fuzz_api.url
    return schema


def _operations(schema):
    """Every operation of the schema but the endless ``/events`` stream, each fuzzed on its own."""
    ops = [result.ok() for result in schema.exclude(path="/events").get_all_operations()]
    assert ops, "the schema has no operation to fuzz"
    return ops


def _fuzz(schema, check_case) -> int:
    """Run ``check_case`` on valid and invalid cases generated for every operation; count them."""
    calls = 0
    for op in _operations(schema):
        cases = st.one_of(op.as_strategy(GenerationMode.POSITIVE), op.as_strategy(GenerationMode.NEGATIVE))

        @FUZZ
        @given(case=cases)
        def run(case):
            nonlocal calls
            calls += 1
            check_case(case)

        run()
    return calls


@pytest.mark.slow
def test_fuzz_with_the_token(fuzz_api, api_schema):
    def check(case):
        case.call_and_validate(base_url=fuzz_api.url, headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKS)

    assert _fuzz(api_schema, check) >= len(_operations(api_schema))


def test_fuzz_without_a_token(fuzz_api, api_schema):
    def check(case):
        response = case.call_and_validate(base_url=fuzz_api.url, checks=CHECKS)
        if case.method.upper() not in SAFE_METHODS:  # incl. the methods an operation does not have
            assert response.status_code == 401, (case.method, case.path, response.status_code)
            assert response.json()["error"] == "unauthorized"

    assert _fuzz(api_schema, check) >= len(_operations(api_schema))


def test_the_fuzzer_reached_the_action_with_the_token(fuzz_api, api_schema):
    """The fuzz above is not vacuous: the schema has the POST and the token gets it through."""
    ops = {(op.ok().method.upper(), op.ok().path) for op in api_schema.get_all_operations()}
    assert ("POST", "/route/replan") in ops and ("GET", "/status") in ops
    r = fuzz_api.client.post("/route/replan", params={"reason": "ünïcode ✓"}, headers=fuzz_api.auth)
    assert r.status_code == 202 and fuzz_api.services.replans == ["ünïcode ✓"]
