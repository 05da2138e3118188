"""A real uvicorn server on a free loopback port, serving the API over a fresh store."""

from __future__ import annotations

import httpx
import pytest

from gcs.api import ApiServer, create_app
from gcs.store import StateStore

#: The API token of the test servers (``Api.auth`` is the header that carries it).
TOKEN = "test-token-0123456789abcdef"


class Api:
    """A running API: ``store``, ``url``, ``token`` and an httpx ``client`` bound to it (no token sent)."""

    def __init__(self, store: StateStore, server: ApiServer, client: httpx.Client, token: str | None):
        self.store = store
        self.server = server
        self.client = client
        self.url = server.url
        self.token = token
        self.auth = {"Authorization": f"Bearer {token}"} if token else {}


@pytest.fixture
def make_api():
    """Factory: ``make_api(services=None, store=None, token=TOKEN, cors_origins=()) -> Api``; stopped afterwards."""
    stack = []

    def make(*, services=None, store: StateStore | None = None, token: str | None = TOKEN,
             cors_origins: tuple[str, ...] = ()) -> Api:
        store = store or StateStore()
        server = ApiServer(create_app(store, services, api_token=token, cors_origins=cors_origins), port=0)
        ctx = server.running_in_thread()
        ctx.__enter__()
        client = httpx.Client(base_url=server.url, timeout=5.0)
        stack.append((ctx, client))
        return Api(store, server, client, token)

    yield make
    for ctx, client in reversed(stack):
        client.close()
        ctx.__exit__(None, None, None)


@pytest.fixture
def api(make_api) -> Api:
    """An API over an empty store, without daemon services."""
    return make_api()
