"""Typed errors of the HTTP backends. Every failure to get a reply is a `VLMError` (the agents'
VLMClient turns it into the task's counted fallback); a bad configuration is a
`BackendConfigError`, raised before a run starts."""

from __future__ import annotations

from wmnav_plan.errors import UserError
from wmnav_plan.vlm.errors import VLMError

RETRY_STATUSES: frozenset[int] = frozenset({408, 409, 429} | set(range(500, 600)))
"""HTTP statuses worth another attempt: timeout, conflict, rate limit, server errors."""


class BackendConfigError(UserError):
    """A backend configuration that cannot be used; the message names the file and field."""


class VLMTimeout(VLMError):
    """No complete reply within the configured timeout."""

    retryable = True
    cause = "timeout"


class VLMConnectionError(VLMError):
    """The connection failed, was dropped, or the body was cut short."""

    cause = "connection"

    def __init__(self, message: str, retryable: bool = True) -> None:
        super().__init__(message)
        self.retryable = retryable


class VLMBadResponse(VLMError):
    """A success status whose body is not the protocol's JSON (malformed, wrong shape)."""

    retryable = True
    cause = "bad_response"


class VLMRefused(VLMError):
    """The server answered but gave no text (blocked prompt, refusal)."""

    retryable = False
    cause = "refused"


class VLMBudgetExhausted(VLMError):
    """The run's budget of request attempts is spent; no request was sent."""

    retryable = False
    cause = "budget"


class VLMCacheMiss(VLMError):
    """Replay mode found no recorded reply for the request's key."""

    retryable = False
    cause = "cache_miss"


class VLMHTTPError(VLMError):
    """The server answered with an error status."""

    def __init__(self, status: int, message: str, retry_after: float | None = None) -> None:
        super().__init__(message)
        self.status = status
        """The HTTP status code."""
        self.retry_after = retry_after
        """Seconds the server asked to wait (Retry-After), when it said."""
        self.retryable = status in RETRY_STATUSES
        self.cause = f"http_{status}"


class VLMRateLimited(VLMHTTPError):
    """429 Too Many Requests (or a Retry-After longer than the policy waits)."""


class VLMServerError(VLMHTTPError):
    """A 5xx status."""


class VLMAuthError(VLMHTTPError):
    """401/403: the key is missing, wrong or not allowed this model."""


def http_error(status: int, message: str, retry_after: float | None = None) -> VLMHTTPError:
    """The VLMHTTPError subclass for `status`."""
    if status == 429:
        cls: type[VLMHTTPError] = VLMRateLimited
    elif status >= 500:
        cls = VLMServerError
    elif status in (401, 403):
        cls = VLMAuthError
    else:
        cls = VLMHTTPError
    return cls(status, message, retry_after)


def is_retryable(e: BaseException) -> bool:
    """Whether another attempt may succeed."""
    return bool(getattr(e, "retryable", False))


def cause_of(e: BaseException) -> str:
    """A short name of the failure for counters ("timeout", "http_429", ...)."""
    return str(getattr(e, "cause", type(e).__name__))
