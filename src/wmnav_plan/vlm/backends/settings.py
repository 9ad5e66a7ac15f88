"""Reading backend settings from TOML: strict tables -> dataclasses, no secrets in files, API
keys only from the environment variable a config names."""

from __future__ import annotations

import dataclasses
import os
import re
import typing
from pathlib import Path
from typing import Any, TypeVar

from wmnav_plan import files

from .errors import BackendConfigError

T = TypeVar("T")

SECRET_NAMES: frozenset[str] = frozenset(
    {"api_key", "apikey", "key", "token", "access_token", "secret", "password", "authorization",
     "bearer", "x-goog-api-key", "x_goog_api_key"})
"""Keys a config file may not have: a key lives in the environment, the file names the variable."""

_ENV_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
_KEY_LIKE = re.compile(r"^(sk-|AIza|hf_|gsk_)")


def read_toml(path: Path) -> dict[str, Any]:
    """The TOML file's tables. Raises BackendConfigError when it cannot be read or parsed."""
    data = files.read_toml(path, BackendConfigError)
    reject_secrets(data, str(path))
    return data


def reject_secrets(data: Any, where: str) -> None:
    """Raise BackendConfigError if any key of `data` (recursively) is a secret's name."""
    if isinstance(data, dict):
        for k, v in data.items():
            if str(k).lower() in SECRET_NAMES:
                raise BackendConfigError(
                    f"{where}: {k!r} is not allowed in a config file; put the key in an environment "
                    f"variable and give its name as api_key_env")
            reject_secrets(v, f"{where}: [{k}]" if isinstance(v, dict) else where)


def from_table(cls: type[T], table: Any, where: str) -> T:
    """An instance of the dataclass `cls` from a TOML table: unknown keys and wrong types are
    errors (an int is accepted for a float); missing keys keep their defaults."""
    if not isinstance(table, dict):
        raise BackendConfigError(f"{where} must be a table")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - known)
    if unknown:
        raise BackendConfigError(f"{where}: unknown keys {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    values: dict[str, Any] = {}
    for k, v in table.items():
        want = hints[k]
        if want is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(want, type) or not isinstance(v, want) or isinstance(v, bool) != (want is bool):
            raise BackendConfigError(f"{where}: {k} must be a {getattr(want, '__name__', want)}, got {v!r}")
        values[k] = v
    try:
        return cls(**values)
    except (ValueError, TypeError) as e:
        raise BackendConfigError(f"{where}: {e}") from None


def check_env_name(name: str, where: str) -> None:
    """Raise BackendConfigError unless `name` looks like an environment variable's name (not
    like a key pasted in its place; the message then does not repeat it)."""
    if not name:
        return
    if _KEY_LIKE.match(name) or not _ENV_NAME.match(name):
        raise BackendConfigError(f"{where}: api_key_env must be the name of an environment variable "
                                 f"(A-Z, 0-9, _), not the key itself")


def key_from_env(name: str, where: str) -> str | None:
    """The API key in environment variable `name` ("" = the backend needs no key: None).
    Raises BackendConfigError naming the variable (never a value) when it is unset or empty."""
    if not name:
        return None
    check_env_name(name, where)
    key = os.environ.get(name, "").strip()
    if not key:
        raise BackendConfigError(f"{where}: the environment variable {name} (api_key_env) is not set")
    return key
