"""A small on-disk cache for model pieces that take seconds to derive and never change for one install.

Isolating the MoBL finger from MyoHand costs 4-14 s a process (about 1,700 ``MjSpec.delete`` calls, measured
in ``docs/benchmark.md``); its result depends only on the versions of myo-sim and MuJoCo, the code that
isolates it, and the finger and muscle set. Each entry is one text file named by the SHA-256 of its key,
written atomically (a temporary file, then ``os.replace``), so concurrent processes (pytest-xdist workers,
SubprocVecEnv workers) never read a half-written entry.

Where: ``$EXO_GYM_CACHE_DIR``, else ``$XDG_CACHE_HOME/exo_gym``, else ``~/.cache/exo_gym``.
``EXO_GYM_CACHE_DIR=off`` turns the disk off (every process derives again); a folder that cannot be
written is skipped silently (the value is computed and returned all the same).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

#: the environment variable that moves (or, set to ``off``, disables) the cache
CACHE_ENV = "EXO_GYM_CACHE_DIR"


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off."""
    v = os.environ.get(CACHE_ENV)
    if v is not None:
        return None if v.strip().lower() in ("", "off", "0", "none") else Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "exo_gym"


def key_digest(kind: str, key: dict) -> str:
    """The entry's file stem: ``kind`` and the SHA-256 of its JSON key (sorted, so dict order does not count)."""
    blob = json.dumps({"kind": kind, **key}, sort_keys=True, default=str).encode()
    return f"{kind}-{hashlib.sha256(blob).hexdigest()[:24]}"


def cached_text(kind: str, key: dict, compute: Callable[[], str], suffix: str = ".txt") -> str:
    """The text stored under (``kind``, ``key``), computed by ``compute()`` and stored the first time."""
    folder = cache_dir()
    path = None if folder is None else folder / (key_digest(kind, key) + suffix)
    if path is not None:
        try:
            return path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            pass
    text = compute()
    if path is not None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=path.name, suffix=".tmp")
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    f.write(text)
                os.replace(tmp, path)
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError:
            pass
    return text


def cached_json(kind: str, key: dict, compute: Callable[[], object]):
    """:func:`cached_text` for a JSON value."""
    return json.loads(cached_text(kind, key, lambda: json.dumps(compute()), suffix=".json"))


def source_digest(*files: str) -> str:
    """SHA-256 of source files: a cache key part that changes when the code deriving an entry changes."""
    h = hashlib.sha256()
    for f in files:
        h.update(Path(f).read_bytes())
    return h.hexdigest()[:16]
