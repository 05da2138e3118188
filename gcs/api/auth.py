"""Who may change things: a bearer token for every state-changing request, and closed CORS.

* ``GET``/``HEAD``/``OPTIONS`` stay open (status, dashboard, exports are read-only).
* Every other method needs ``Authorization: Bearer <token>``; a missing or wrong token is
  answered ``401`` with the shared error body (:class:`~gcs.api.models.ErrorModel`) and
  ``WWW-Authenticate: Bearer``, before routing, so a new endpoint cannot forget the check.
  Tokens are compared in constant time (:func:`hmac.compare_digest`).
* An app built without a token refuses every state-changing request.
* The token lives in ``OUT/api_token`` (mode 0600), made on first start by
  :func:`ensure_token_file`; it is never put in ``/status``, notes or logs.
* No ``Access-Control-Allow-Origin`` unless origins are listed (``api_cors_origins``).
"""

from __future__ import annotations

import hmac
import os
import pathlib
import secrets
import stat
import sys
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from gcs.api import models

__all__ = [
    "SAFE_METHODS",
    "TOKEN_FILE",
    "BearerTokenMiddleware",
    "TokenFileError",
    "daemon_token",
    "ensure_token_file",
    "install_security",
]

#: Methods that never change state and need no token.
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Token file name in the output folder.
TOKEN_FILE = "api_token"
BEARER_SCHEME = "bearerAuth"


class TokenFileError(OSError):
    """The token file cannot be created or read, or others may read it (message names the file)."""


def ensure_token_file(out_dir: str | os.PathLike[str]) -> tuple[str, bool]:
    """Return the API token of an output folder, creating ``api_token`` (mode 0600) if absent.

    Returns
    -------
    (token, created) : (str, bool)
        ``created`` is True when the file was made now (the caller shows the token once).

    Raises
    ------
    TokenFileError
        The file cannot be made or read, is empty, or group/others may read or write it.
    """
    path = pathlib.Path(out_dir) / TOKEN_FILE
    token = secrets.token_urlsafe(32)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return _read_token(path), False
    except OSError as exc:
        raise TokenFileError(exc.errno, f"API token file {path}: cannot create: {exc.strerror}") from None
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(token + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return token, True


def daemon_token(out_dir: str | os.PathLike[str], *, announce: Any = None) -> tuple[str | None, str | None]:
    """The daemon's token: :func:`ensure_token_file`, shown once on stderr when made now.

    Returns
    -------
    (token, problem) : (str or None, str or None)
        ``token`` None (every state-changing request refused) with ``problem`` saying why
        when the token file cannot be used; the daemon keeps serving the read-only API.
    """
    try:
        token, created = ensure_token_file(out_dir)
    except TokenFileError as exc:
        return None, f"{exc}; state-changing API requests are refused"
    if created:
        say = announce or (lambda text: print(text, file=sys.stderr, flush=True))
        say(f"API token (shown once; kept in {pathlib.Path(out_dir) / TOKEN_FILE}, mode 0600): {token}")
    return token, None


def _read_token(path: pathlib.Path) -> str:
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:
            raise TokenFileError(f"API token file {path}: mode {mode:04o} lets group/others read it; "
                                 f"run: chmod 600 {path}")
        token = path.read_text(encoding="utf-8").strip()
    except TokenFileError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise TokenFileError(f"API token file {path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if len(token) < 16:
        raise TokenFileError(f"API token file {path}: too short or empty (delete it to make a new one)")
    return token


def _bearer(headers: list[tuple[bytes, bytes]]) -> str | None:
    for name, value in headers:
        if name.lower() == b"authorization":
            scheme, _, cred = value.decode("latin-1").strip().partition(" ")
            return cred.strip() if scheme.lower() == "bearer" else None
    return None


class BearerTokenMiddleware:
    """ASGI middleware: unsafe methods need ``Authorization: Bearer <token>``.

    Parameters
    ----------
    app : ASGI app
    token : str or None
        The token; ``None`` refuses every state-changing request.
    """

    def __init__(self, app: ASGIApp, token: str | None) -> None:
        self.app = app
        self._token = token.encode() if token else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in SAFE_METHODS:
            await self.app(scope, receive, send)
            return
        given = _bearer(scope.get("headers", []))
        if self._token is None:
            detail = "state-changing requests are disabled: this API has no token configured"
        elif given is None:
            detail = f"{scope['method']} needs 'Authorization: Bearer <token>' (the token is in the output folder's {TOKEN_FILE})"
        elif not hmac.compare_digest(given.encode("utf-8", "replace"), self._token):
            detail = "wrong API token"
        else:
            await self.app(scope, receive, send)
            return
        body = models.ErrorModel(status=401, error="unauthorized", detail=detail, path=scope.get("path", ""))
        response = JSONResponse(body.model_dump(), status_code=401, headers={"WWW-Authenticate": "Bearer"})
        await response(scope, receive, send)


def install_security(app: FastAPI, *, token: str | None, cors_origins: Sequence[str] = ()) -> None:
    """Add the token check, CORS (only for ``cors_origins``) and the OpenAPI security scheme."""
    app.add_middleware(BearerTokenMiddleware, token=token)
    if cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(cors_origins), allow_methods=["GET", "POST"],
                           allow_headers=["Authorization", "Content-Type", "Last-Event-ID"])
    _document_security(app)


def _document_security(app: FastAPI) -> None:
    """Declare bearer auth and the 401 answer on every state-changing operation of the schema."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = build()
        comps = schema.setdefault("components", {})
        comps.setdefault("securitySchemes", {})[BEARER_SCHEME] = {
            "type": "http", "scheme": "bearer",
            "description": f"the token in the output folder's {TOKEN_FILE} (state-changing requests only)"}
        error_ref = {"$ref": "#/components/schemas/ErrorModel"}
        for ops in schema.get("paths", {}).values():
            for method, op in ops.items():
                if method.upper() in SAFE_METHODS or not isinstance(op, dict):
                    continue
                op["security"] = [{BEARER_SCHEME: []}]
                op.setdefault("responses", {})["401"] = {
                    "description": "missing or wrong API token",
                    "content": {"application/json": {"schema": error_ref}}}
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
