"""The files of an eval directory and how they are written so that nothing is lost or
duplicated when a run is killed.

- config.toml: the whole experiment config (experiment.config; written first, --resume checks it).
- episodes.jsonl: one JSON line per finished episode, appended with a single write +
  flush + fsync, so a kill leaves at most one partial last line; reading ignores a
  trailing line without its newline (and a resumed run cuts it off before appending).
- results.json: the aggregate (eval.aggregate), written atomically (temporary file +
  rename) at the end of a run, or when it is interrupted.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
from pathlib import Path
from typing import Any

from wmnav_plan.errors import UserError

log = logging.getLogger(__name__)

CONFIG = "config.toml"
EPISODES = "episodes.jsonl"
RESULTS = "results.json"


class StoreError(UserError):
    """The output directory cannot be used (another run's results, unreadable files)."""


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The complete lines of an episodes.jsonl (first row per episode_id kept); a trailing
    line without a newline (a write cut short by a kill) is ignored. Raises StoreError for
    a complete line that is not a JSON object with an episode_id."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return []
    except OSError as e:
        raise StoreError(f"{path}: cannot read ({e.strerror or e})") from None
    end = data.rfind(b"\n")
    rows: list[dict[str, Any]] = []
    seen: set[str] = set()
    for k, line in enumerate(data[:end + 1].splitlines()):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise StoreError(f"{path}: line {k + 1} is not valid JSON ({e})") from None
        if not isinstance(row, dict) or "episode_id" not in row:
            raise StoreError(f"{path}: line {k + 1} is not an episode record")
        eid = str(row["episode_id"])
        if eid in seen:
            log.warning("%s: episode %s appears twice; keeping the first", path, eid)
            continue
        seen.add(eid)
        rows.append(row)
    return rows


def _json_default(o: Any) -> Any:
    if hasattr(o, "item"):  # numpy scalars
        return o.item()
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    """JSON has no NaN/inf: non-finite floats become None (recursively)."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def dumps_row(row: dict[str, Any]) -> bytes:
    """One episodes.jsonl line (UTF-8, ending in a newline)."""
    text = json.dumps(_clean(row), default=_json_default, allow_nan=False, separators=(",", ":"))
    return (text + "\n").encode("utf-8")


def write_atomic(path: Path, text: str) -> None:
    """Write a whole file via a temporary file in the same directory and a rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class EvalStore:
    """An eval directory: open it with `open(config_text, resume)`, then `append` rows."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.episodes_path = self.out / EPISODES
        self.config_path = self.out / CONFIG
        self.results_path = self.out / RESULTS
        self._fd: int | None = None

    def holds_results(self) -> bool:
        return any((self.out / f).exists() for f in (EPISODES, RESULTS, CONFIG, "meta.json"))

    def open(self, config_text: str, resume: bool, same_config) -> list[dict[str, Any]]:
        """Prepare the directory and return the rows already finished (empty unless
        resuming). `same_config(old_text)` returns "" when a stored config.toml matches the
        current one, else what differs. Raises StoreError when the directory holds another
        run's results (without resume, or with a different configuration)."""
        if (self.out / "meta.json").exists():
            raise StoreError(f"{self.out} holds a single run (meta.json), not an eval; choose another --out")
        if self.holds_results() and not resume:
            raise StoreError(f"{self.out} already holds eval results; use --resume to continue it or choose "
                             f"another --out")
        if self.config_path.exists():
            try:
                old = self.config_path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as e:
                raise StoreError(f"{self.config_path}: cannot read ({e})") from None
            diff = same_config(old)
            if diff:
                raise StoreError(f"{self.out} holds results of another configuration ({diff}); "
                                 f"choose another --out")
        elif self.episodes_path.exists():
            raise StoreError(f"{self.out} has {EPISODES} but no {CONFIG}; cannot tell which run it belongs to")
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.episodes_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as e:
            raise StoreError(f"cannot write to {self.out}: {e.strerror or e}") from None
        try:  # one writer at a time; the lock goes with the process, however it ends
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.close()
            raise StoreError(f"another eval is writing to {self.out}") from None
        try:
            rows = read_rows(self.episodes_path)
            self._cut_partial_line()
            write_atomic(self.config_path, config_text)
        except OSError as e:
            self.close()
            raise StoreError(f"cannot write to {self.out}: {e.strerror or e}") from None
        return rows

    def _cut_partial_line(self) -> None:
        """Drop a trailing partial line (left by a kill mid-write) before appending."""
        p = self.episodes_path
        if not p.exists():
            return
        data = p.read_bytes()
        keep = data.rfind(b"\n") + 1
        if keep != len(data):
            log.warning("%s: dropping a partial last line (%d bytes) left by an interrupted run", p,
                        len(data) - keep)
            with open(p, "r+b") as f:
                f.truncate(keep)
                f.flush()
                os.fsync(f.fileno())

    def append(self, row: dict[str, Any]) -> None:
        """Append one finished episode: a single write of the whole line, then fsync."""
        if self._fd is None:
            raise RuntimeError("EvalStore.open must be called first")
        data = dumps_row(row)
        n = os.write(self._fd, data)
        if n != len(data):  # a regular file takes a whole write; be loud if it ever does not
            raise OSError(f"short write to {self.episodes_path} ({n} of {len(data)} bytes)")
        os.fsync(self._fd)

    def write_results(self, results: dict[str, Any]) -> None:
        write_atomic(self.results_path,
                     json.dumps(_clean(results), indent=1, default=_json_default, allow_nan=False) + "\n")

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
