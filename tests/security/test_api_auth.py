"""The status API lets nobody change anything without the token; reads stay open; CORS is closed.

Real HTTP against uvicorn on 127.0.0.1 (the fixtures of tests/api).
"""

from __future__ import annotations

import pytest

from gcs.api import ApiServer, create_app
from gcs.api.auth import TOKEN_FILE, TokenFileError, ensure_token_file
from gcs.settings import Settings
from gcs.store import StateStore
from tests.api.conftest import TOKEN, make_api  # noqa: F401 - fixture
from tests.helpers.fsfaults import read_only_dir

ORIGIN = "http://ops.example:9000"


class _Services:
    def __init__(self):
        self.replans: list[str] = []

    async def request_replan(self, reason: str) -> None:
        self.replans.append(reason)


def _unauthorized(r, *words: str) -> None:
    assert r.status_code == 401, r.text
    assert r.headers["www-authenticate"] == "Bearer"
    body = r.json()
    assert set(body) == {"status", "error", "detail", "path"}
    assert body["status"] == 401 and body["error"] == "unauthorized" and body["path"] == "/route/replan"
    for w in words:
        assert w in body["detail"], body
    assert TOKEN not in r.text


def test_post_needs_the_bearer_token(make_api):  # noqa: F811
    services = _Services()
    api = make_api(services=services)
    _unauthorized(api.client.post("/route/replan"), "Authorization: Bearer", TOKEN_FILE)
    _unauthorized(api.client.post("/route/replan", headers={"Authorization": "Bearer nope"}), "wrong API token")
    _unauthorized(api.client.post("/route/replan", headers={"Authorization": f"Basic {TOKEN}"}))
    _unauthorized(api.client.post("/route/replan", headers={"Authorization": f"Bearer {TOKEN}x"}), "wrong")
    _unauthorized(api.client.post("/route/replan", headers={"Authorization": f"Bearer {TOKEN[:-1]}"}), "wrong")
    assert services.replans == []  # nothing reached the daemon
    r = api.client.post("/route/replan", params={"reason": "op"}, headers={"Authorization": f"bearer  {TOKEN}"})
    assert r.status_code == 202 and services.replans == ["op"]


def test_reads_stay_open_without_a_token(make_api):  # noqa: F811
    api = make_api()
    for path in ("/status", "/vehicles", "/missions", "/overlay.json", "/dashboard", "/"):
        assert api.client.get(path).status_code == 200, path


def test_without_a_configured_token_every_post_is_refused(make_api):  # noqa: F811
    api = make_api(services=_Services(), token=None)
    _unauthorized(api.client.post("/route/replan"), "no token configured")
    _unauthorized(api.client.post("/route/replan", headers={"Authorization": "Bearer None"}), "no token configured")


def test_unknown_and_other_unsafe_methods_are_checked_before_routing(make_api):  # noqa: F811
    api = make_api()
    for method in ("POST", "PUT", "PATCH", "DELETE"):
        r = api.client.request(method, "/status")
        assert r.status_code == 401, method
        assert r.json()["path"] == "/status"
    assert api.client.delete("/status", headers=api.auth).status_code == 405


def test_cors_closed_by_default_and_opened_per_origin(make_api):  # noqa: F811
    closed = make_api()
    r = closed.client.get("/status", headers={"Origin": ORIGIN})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    pre = closed.client.options("/route/replan", headers={"Origin": ORIGIN, "Access-Control-Request-Method": "POST"})
    assert "access-control-allow-origin" not in pre.headers
    opened = make_api(cors_origins=(ORIGIN,))
    r = opened.client.get("/status", headers={"Origin": ORIGIN})
    assert r.headers["access-control-allow-origin"] == ORIGIN
    r = opened.client.get("/status", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers
    pre = opened.client.options("/route/replan", headers={
        "Origin": ORIGIN, "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "authorization"})
    assert pre.status_code == 200 and pre.headers["access-control-allow-origin"] == ORIGIN
    assert "authorization" in pre.headers["access-control-allow-headers"].lower()
    r = opened.client.post("/route/replan", headers={"Origin": ORIGIN})  # a 401 a browser page can read
    assert r.status_code == 401 and r.headers["access-control-allow-origin"] == ORIGIN


def test_token_file_is_made_once_owner_only(tmp_path):
    token, created = ensure_token_file(tmp_path)
    path = tmp_path / TOKEN_FILE
    assert created and len(token) >= 32
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    assert path.read_text().strip() == token
    again, created2 = ensure_token_file(tmp_path)
    assert again == token and not created2
    path.chmod(0o644)
    with pytest.raises(TokenFileError, match=rf"{path}: mode 0644.*chmod 600"):
        ensure_token_file(tmp_path)
    path.chmod(0o600)
    path.write_text("short\n")
    with pytest.raises(TokenFileError, match="too short"):
        ensure_token_file(tmp_path)


def test_token_file_in_a_read_only_folder_is_a_clear_error(tmp_path):
    with read_only_dir(tmp_path) as ro:
        if ro is None:
            pytest.skip("cannot make a read-only folder here (root without mount)")
        with pytest.raises(TokenFileError, match=rf"{ro / TOKEN_FILE}: cannot create: Read-only file system|"
                                                 rf"{ro / TOKEN_FILE}: cannot create: Permission denied"):
            ensure_token_file(ro)


def test_the_api_binds_loopback_by_default():
    assert Settings().api_host == "127.0.0.1"
    server = ApiServer(create_app(StateStore()), port=0)
    try:
        assert server._sock.getsockname()[0] == "127.0.0.1"
    finally:
        server._sock.close()


def test_openapi_declares_bearer_auth_on_post_only(make_api):  # noqa: F811
    schema = make_api().client.get("/openapi.json").json()
    scheme = schema["components"]["securitySchemes"]["bearerAuth"]
    assert (scheme["type"], scheme["scheme"]) == ("http", "bearer")
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            if method == "get":
                assert "security" not in op, path
            else:
                assert op["security"] == [{"bearerAuth": []}], (method, path)
                assert op["responses"]["401"]["content"]["application/json"]["schema"] == {
                    "$ref": "#/components/schemas/ErrorModel"}
