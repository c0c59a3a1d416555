"""Safe file edges shared by every reader and writer of vaplan.

Threat model: a user (or someone who can place files next to them) points vaplan at paths that
are not what they look like -- ``/dev/zero`` as a task file, a FIFO as a log, a symlink planted
where an output will be written, a directory or a device as the output. vaplan must never hang,
read without bound, write through a planted link, or leave half-written files behind.

- :func:`check_regular` / :func:`read_regular`: inputs must be regular files (after following
  symlinks) and are read with a hard cap, so a file growing while read cannot exceed it either.
- :func:`check_output`: an output's directory exists, the path is not a directory, device or FIFO
  (nor ends with ``/``), and its extension is one the writer supports -- one line naming the path
  otherwise.
- :func:`atomic_output`: writes go to a temporary file created exclusively (``O_EXCL``, a random
  name no longer than the directory allows, same directory, never through a symlink) and renamed
  over the target, which replaces a symlink itself rather than the file it points to; a file
  replaced keeps its permission bits (and owner, where the user may set it). On any error the
  temporary file is removed; a failed write (disk full, quota, a file-size limit) is one line naming
  the target.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Callable, Iterable, Iterator

from vaplan.errors import InputError

__all__ = ["check_regular", "read_regular", "check_output", "atomic_output", "atomic_write", "create_new",
           "save_figure"]

_SPECIAL = {stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device", stat.S_IFIFO: "a FIFO",
            stat.S_IFSOCK: "a socket", stat.S_IFDIR: "a directory"}


def _kind(mode: int) -> str | None:
    """What a non-regular file is (``None`` for a regular file)."""
    return None if stat.S_ISREG(mode) else _SPECIAL.get(stat.S_IFMT(mode), "not a regular file")


def check_regular(path: str | os.PathLike, *, source: str | None = None, allow_dir: bool = False,
                  error: Callable[..., Exception] = InputError) -> int:
    """Refuse anything but a regular file (symlinks followed); returns its size in bytes.

    Raises :class:`~vaplan.errors.InputError` naming ``source`` (default ``path``).
    """
    src = source or os.fspath(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error("cannot read file: no such file", source=src) from None
    except OSError as exc:
        raise error(f"cannot read file: {exc.strerror or exc}", source=src) from None
    kind = _kind(st.st_mode)
    if kind is not None and not (allow_dir and stat.S_ISDIR(st.st_mode)):
        raise error(f"not a regular file ({kind})", source=src)
    return st.st_size


def read_regular(path: str | os.PathLike, *, limit: int, source: str | None = None,
                 what: str = "file", error: Callable[..., Exception] = InputError) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (checked before and while reading).

    The file is opened with ``O_NONBLOCK`` so a FIFO swapped in after the check cannot block the
    open, and re-checked on the open descriptor.
    """
    src = source or os.fspath(path)
    size = check_regular(path, source=src, error=error)
    if size > limit:
        raise error(f"{what} is {size} bytes, over the limit of {limit} bytes", source=src)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"cannot read file: {exc.strerror or exc}", source=src) from None
    with os.fdopen(fd, "rb") as fh:
        kind = _kind(os.fstat(fd).st_mode)
        if kind is not None:
            raise error(f"not a regular file ({kind})", source=src)
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise error(f"{what} grew past the limit of {limit} bytes while being read", source=src)
    return data


def check_output(path: str | os.PathLike, *, exts: Iterable[str] | None = None, place: str | None = None,
                 directory: bool = False) -> str:
    """Check an output path before any work is done; returns it as a string.

    Parameters
    ----------
    exts : iterable of str, optional
        Accepted extensions (lower case, with the dot); ``None`` accepts any.
    directory : bool
        The output is a directory: created with any missing parents by its writer, so only the
        nearest existing ancestor must be a directory. A file's own directory must exist.
    """
    p = os.fspath(path)
    if not p:
        raise InputError("empty output path", place=place)
    if not directory and p.endswith((os.sep, "/")):
        raise InputError("names a directory (it ends with '/'); give a file name", source=p, place=place)
    parent = os.path.dirname(os.path.abspath(p))
    if directory:
        while not os.path.lexists(parent) and os.path.dirname(parent) != parent:
            parent = os.path.dirname(parent)
        if not os.path.isdir(parent):
            raise InputError(f"{parent!r} is not a directory", source=p, place=place)
    elif not os.path.isdir(parent):
        raise InputError(f"directory {os.path.dirname(p) or parent!r} does not exist", source=p, place=place)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", source=p, place=place) from None
    if directory:
        if st is not None and not stat.S_ISDIR(st.st_mode):
            raise InputError("exists and is not a directory", source=p, place=place)
        return p
    if st is not None:
        kind = _kind(st.st_mode)
        if kind is not None:
            raise InputError(f"is {kind}; give a file name", source=p, place=place)
    if exts is not None:
        exts = tuple(exts)
        low = p.lower()
        if not low.endswith(exts):
            raise InputError(f"unsupported extension (use {', '.join(exts)})", source=p, place=place)
    return p


def _temp_beside(p: str, suffix: str | None = None) -> str:
    """A new empty file next to ``p``, created exclusively under a random name (never through a
    symlink), keeping ``p``'s extension unless ``suffix`` is given."""
    d = os.path.dirname(os.path.abspath(p))
    base = os.path.basename(p)
    ext = suffix if suffix is not None else os.path.splitext(base)[1]
    prefix, ext = _temporary_parts(d, base, ext)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = os.path.join(d, f".{prefix}.{secrets.token_hex(8)}.tmp{ext}")
        try:
            os.close(os.open(tmp, flags, 0o666))  # the umask applies, as for a plain open()
            return tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise InputError(f"cannot write: {exc.strerror or exc}", source=p) from None
    raise InputError("cannot create a temporary file", source=p)  # pragma: no cover - 100 collisions


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[str]:
    """Yield a fresh temporary path next to ``path``; on success it is renamed over ``path``.

    The temporary file is created with ``O_CREAT | O_EXCL`` under a random name in the target's
    directory (so the rename is atomic and a pre-placed symlink is never followed); it keeps the
    target's extension (``suffix``) for writers that pick a format from the name. A target that is
    a directory, device, FIFO or socket is refused. On an exception the temporary file is removed.
    """
    p = check_output(path)
    tmp = _temp_beside(p, suffix)
    try:
        yield tmp
        try:
            st = os.lstat(p)
        except FileNotFoundError:
            st = None
        if st is not None and not stat.S_ISLNK(st.st_mode) and _kind(st.st_mode) is not None:
            raise InputError(f"is {_kind(st.st_mode)}; refusing to replace it", source=p)
        if st is not None and stat.S_ISREG(st.st_mode):
            _keep_mode(tmp, st)
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):  # disk full, quota, file-size limit, I/O error: nothing written
            raise InputError(f"cannot write: {_why(exc)}", source=p) from None
        raise


def _why(exc: OSError) -> str:
    """What an ``OSError`` says, in the system's words (pyarrow's carry the errno in their text)."""
    import re

    code = exc.errno
    if code is None:
        m = re.search(r"\[errno (\d+)\]", str(exc), re.IGNORECASE)
        code = int(m.group(1)) if m else None
    if code is not None:
        return os.strerror(code)
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def _temporary_parts(directory: str, base: str, ext: str) -> tuple[str, str]:
    """The name prefix and extension of a temporary file beside ``base``, cut so that
    ``.<prefix>.<16 hex>.tmp<ext>`` fits the directory's longest file name (in bytes); an
    extension too long to fit is dropped (no writer picks its format from such a name)."""
    try:
        name_max = os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    fixed = len(".") + len(".") + 16 + len(".tmp")

    def size(s: str) -> int:
        return len(os.fsencode(s))

    if fixed + size(ext) > name_max:
        ext = ""
    room = min(100, name_max - fixed - size(ext))
    return os.fsdecode(os.fsencode(base)[:max(room, 0)]), ext  # a cut character stays its bytes


def _keep_mode(tmp: str, st: os.stat_result) -> None:
    """Give ``tmp`` the permission bits of the file it replaces, and its owner where allowed."""
    os.chmod(tmp, stat.S_IMODE(st.st_mode))
    if hasattr(os, "chown") and (st.st_uid, st.st_gid) != (os.getuid(), os.getgid()):
        with contextlib.suppress(OSError):  # only root may give a file away
            os.chown(tmp, st.st_uid, st.st_gid)


def atomic_write(path: str | os.PathLike, data: str | bytes, *, encoding: str = "utf-8") -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_output`)."""
    with atomic_output(path) as tmp:
        if isinstance(data, bytes):
            with open(tmp, "wb") as fh:
                fh.write(data)
        else:
            with open(tmp, "w", encoding=encoding, newline="") as fh:
                fh.write(data)


def create_new(path: str | os.PathLike, data: str, *, encoding: str = "utf-8") -> None:
    """Write ``data`` to a *new* file ``path``: refused (one line) when anything is there already.

    Written in full to a temporary file beside it (as :func:`atomic_output` does), then hard-linked
    to ``path``, which fails if ``path`` exists (a file, a directory or a symlink, dangling or not):
    atomic, so two writers racing for the same name never overwrite each other and a reader never
    sees half a file.
    """
    p = check_output(path)
    if os.path.lexists(p):
        raise InputError("exists; refusing to overwrite it", source=p)
    tmp = _temp_beside(p)
    try:
        with open(tmp, "w", encoding=encoding, newline="") as fh:
            fh.write(data)
        os.link(tmp, p)
    except FileExistsError:
        raise InputError("exists; refusing to overwrite it", source=p) from None
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", source=p) from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def save_figure(fig, path: str | os.PathLike, **options) -> None:
    """``fig.savefig`` through :func:`atomic_output` (the format from ``path``'s extension)."""
    p = os.fspath(path)
    ext = os.path.splitext(p)[1].lstrip(".").lower() or None
    with atomic_output(p) as tmp:
        fig.savefig(tmp, format=ext, **options)
