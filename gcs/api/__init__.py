"""HTTP status API of the GCS daemon (FastAPI over :class:`gcs.store.StateStore`)."""

from gcs.api.app import (
    ERROR_TABLE,
    ApiError,
    GcsServices,
    InvalidRequest,
    NotFound,
    NotReady,
    Unavailable,
    create_app,
)
from gcs.api.server import ApiServer

__all__ = [
    "ERROR_TABLE",
    "ApiError",
    "ApiServer",
    "GcsServices",
    "InvalidRequest",
    "NotFound",
    "NotReady",
    "Unavailable",
    "create_app",
]
