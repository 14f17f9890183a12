"""The file chores every command shares, with the project's one-line errors: read a YAML file, make an
output folder, lock it against a second run, replace a file atomically."""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

import yaml

from exo_gym.errors import ParameterError


def read_yaml(path: str | Path, name: str, missing_hint: str = ""):
    """The parsed YAML of ``path``; errors name the parameter ``name``, the file and what is wrong."""
    p = Path(path)
    if p.is_dir():
        raise ParameterError(f"{name}={str(path)!r} is a folder, not a file (a YAML file is expected)")
    if not p.is_file():
        raise ParameterError(f"{name}={str(path)!r} does not exist{f' ({missing_hint})' if missing_hint else ''}")
    try:
        return yaml.safe_load(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ParameterError(f"{name}={str(path)!r} is not a UTF-8 text file (a YAML file is expected)") from None
    except yaml.YAMLError as e:
        raise ParameterError(f"{name}={str(path)!r} is not valid YAML: {str(e).splitlines()[0]}") from None


def out_dir(out: str | Path) -> Path:
    """``out`` as a created folder (an unwritable one is a one-line error naming it)."""
    if str(out) == "":
        raise ParameterError("out='' is empty; give a folder (out=. writes into the current one)")
    p = Path(out)
    _make_dirs(p, "out", out)
    if not os.access(p, os.W_OK | os.X_OK):  # an existing read-only folder (root passes this check)
        raise ParameterError(f"out={str(out)!r} cannot be written: Permission denied")
    return p


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """A temporary path in ``path``'s folder to write to; when the block ends without an error it replaces
    ``path`` in one step (``os.replace``), so a kill mid-write leaves the old file (or none), never a torn one;
    on an error the temporary file is removed and ``path`` is untouched. The temporary name keeps no suffix of
    its own that a writer would append to (``.tmp`` last: SB3 adds ``.zip``/``.pkl`` only to a suffix-less path)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> None:
    """``path.write_text(text)``, atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def append_text_atomic(path: str | Path, text: str) -> None:
    """Append ``text`` to ``path`` by rewriting it atomically: a kill leaves the old lines or all of them."""
    p = Path(path)
    old = p.read_text() if p.is_file() else ""
    write_text_atomic(p, old + text)


def mark_partial(folder: str | Path, stale, text: str) -> None:
    """Make ``folder`` one run's while a run writes it: remove an earlier run's artefacts ``stale`` (file names or
    glob patterns in ``folder``), then write ``summary.md`` saying the results are partial (``text``), atomically;
    the run's own report replaces it when it finishes. (evaluate, experiment and sweep start this way.)"""
    p = Path(folder)
    for pattern in stale:
        for f in p.glob(pattern):
            if f.is_file():
                f.unlink(missing_ok=True)
    write_text_atomic(p / "summary.md", text)


_HELD: dict[str, list] = {}  # folder -> [open lock fd, depth]: a process may re-enter its own lock

#: the lock file's name inside an output folder (it goes with the lock: a finished run leaves none)
LOCK_NAME = ".exo_gym.lock"


def _lock_path(folder: Path) -> Path:
    """The lock file of an output folder: inside the folder itself, so every run that writes the folder sees it,
    whatever its temp dir (a cluster scheduler sets ``TMPDIR`` per job) or its machine, where the file system's
    ``flock`` reaches."""
    return folder / LOCK_NAME


def _make_dirs(p: Path, name: str, folder) -> list[Path]:
    """Create ``p`` and its missing parents; the folders this created, deepest first (a one-line error naming
    ``name`` when it cannot be: a file in the way, no permission)."""
    made = []
    q = p
    while not q.exists() and q != q.parent:
        made.append(q)
        q = q.parent
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ParameterError(f"{name}={str(folder)!r} cannot be written: a file is in the way (a folder is expected)") from None
    except OSError as e:
        raise ParameterError(f"{name}={str(folder)!r} cannot be written: {e.strerror or e}") from None
    return made


@contextlib.contextmanager
def output_lock(folder: str | Path, name: str = "out"):
    """Hold an exclusive lock on the output ``folder`` while the block runs: a second exo-gym run into the same
    folder, in any process, is refused at once with a line naming the holder's pid, instead of interleaving rows.
    The lock is the kernel's (``flock``) on ``folder/.exo_gym.lock``, so it dies with its process. The folder is
    created as needed; the lock file is removed on release, and so are the folders the lock created if the run
    left them empty (a refused run creates nothing)."""
    if str(folder) == "":
        raise ParameterError(f"{name}='' is empty; give a folder ({name}=. writes into the current one)")
    p = Path(folder).expanduser().resolve()
    key = str(p)
    if key in _HELD:  # the same process, nested (e.g. the CLI around a library call)
        _HELD[key][1] += 1
        try:
            yield p
        finally:
            _HELD[key][1] -= 1
        return
    made = _make_dirs(p, name, folder)
    lock = _lock_path(p)
    for _ in range(100):  # a holder may unlink the file between our open and our flock: then take the new one
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except FileNotFoundError:  # another run removed the folder it had created: create it again
            made = made or _make_dirs(p, name, folder)
            continue
        except OSError as e:
            _remove_made(made)
            raise ParameterError(f"{name}={str(folder)!r} cannot be written: {e.strerror or e}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ParameterError(
                f"{name}={str(folder)!r} is in use by another exo-gym run (pid {holder}); wait for it to finish or use another {name}"
            ) from None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:  # pragma: no cover - a hundred holders in a row
        raise ParameterError(
            f"{name}={str(folder)!r} is in use by another exo-gym run; wait for it to finish or use another {name}"
        )
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    _HELD[key] = [fd, 1]
    try:
        yield p
    finally:
        del _HELD[key]
        with contextlib.suppress(OSError):
            os.unlink(lock)  # while still held: a run that opened it meanwhile sees it gone and retries
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
        _remove_made(made)


def _remove_made(made: list[Path]) -> None:
    """Remove the folders a lock created, deepest first, where they are empty."""
    for d in made:
        try:
            d.rmdir()
        except OSError:
            break


def load_object(spec: str, what: str, missing_ok: bool = False):
    """The attribute ``Name`` of ``module:Name`` or ``path/file.py:Name`` (one-line errors naming ``what=spec``; a
    missing attribute is None with ``missing_ok``). Shared by user devices and user controllers."""
    import importlib
    import importlib.util
    from pathlib import Path

    mod_name, _, attr = spec.rpartition(":")
    try:
        if mod_name.endswith(".py"):
            path = Path(mod_name)
            if not path.is_file():
                raise ParameterError(f"{what}={spec!r}: file {mod_name!r} does not exist")
            ms = importlib.util.spec_from_file_location(f"exo_gym_user_{what}_{path.stem}", path)
            mod = importlib.util.module_from_spec(ms)
            ms.loader.exec_module(mod)
        else:
            mod = importlib.import_module(mod_name)
    except ParameterError:
        raise
    except Exception as e:  # an import error, or any error the user's module raises while it loads
        raise ParameterError(f"{what}={spec!r}: cannot import {mod_name!r} ({type(e).__name__}: {e})") from None
    if not hasattr(mod, attr):
        if missing_ok:
            return None
        raise ParameterError(f"{what}={spec!r}: {mod_name!r} has no attribute {attr!r}")
    return getattr(mod, attr)


def package_dir(package: str) -> Path:
    """The folder of one of the project's data packages (``exo_gym.agents``, ``exo_gym.configs``, ``exo_gym.envs``):
    the top-level folder of the source tree in an editable install, the installed package data in a wheel
    install; from a bare checkout on ``PYTHONPATH`` (no install), the source tree's folder."""
    from importlib.resources import files

    try:
        return Path(str(files(package)))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[1] / package.rsplit(".", 1)[-1]
