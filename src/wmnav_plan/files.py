"""Reading the project's input files with one-line errors: each reader raises the caller's
error class (a UserError) with the file's name and what is wrong, never a traceback."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from wmnav_plan.errors import UserError


def read_text(path: str | Path, error: type[UserError] = UserError) -> str:
    """The file's UTF-8 text. Raises `error` when it is missing or unreadable."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{p}: cannot read ({type(e).__name__}: {e})") from None


def read_json(path: str | Path, error: type[UserError] = UserError) -> Any:
    """The file's JSON value. Raises `error` when it is missing, unreadable or not JSON."""
    try:
        return json.loads(read_text(path, error))
    except json.JSONDecodeError as e:
        raise error(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from None


def read_toml(path: str | Path, error: type[UserError] = UserError) -> dict[str, Any]:
    """The file's TOML tables. Raises `error` when it is missing, unreadable or not TOML."""
    try:
        return tomllib.loads(read_text(path, error))
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML ({e})") from None
