"""Atomic writes and clear read errors for every file kinesync writes or reads as bytes.

Outputs are written through a temporary file in the destination folder and moved into
place with ``os.replace``, so a reader never sees a partial file; parts of a source file
can be spliced in by the kernel (``copy_file_range``/``sendfile``) without passing through
Python (the PLY rewrite copies its face block that way).
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
import threading
import uuid
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from kinesync.errors import InputError, OutputError


@dataclass(frozen=True)
class FileRange:
    """Bytes ``[offset, offset + length)`` of ``src``, to be copied into an output by the
    kernel (``copy_file_range``/``sendfile``) without passing through Python."""

    src: Path
    offset: int
    length: int


@dataclass(frozen=True)
class Tail:
    """What an earlier read of a frame found: its bytes from ``start`` on hold no vertex
    position (an OBJ's faces after its last ``v``/``vn`` line), so a rewrite may copy them
    by the kernel (:class:`FileRange`) instead of reading them. Valid only while the file
    keeps ``size`` and ``mtime_ns`` (:func:`read_head` checks). ``mtllibs``: the texts of
    its OBJ ``mtllib`` lines found in the same read (None: not known, scan the file)."""

    start: int
    size: int
    mtime_ns: int
    mtllibs: tuple[str, ...] | None = None

    def holds_for(self, st: os.stat_result) -> bool:
        """Whether a file with this ``os.stat`` is the one the tail was found in."""
        return (st.st_size, st.st_mtime_ns) == (self.size, self.mtime_ns) \
            and 0 <= self.start <= st.st_size


def read_head(path: Path, tail: Tail, what: str = "frame") -> bytes | None:
    """The bytes before ``tail.start`` of the input file, or None when the file is not the
    one ``tail`` was found in (another size or modification time: read it whole then)."""
    with open_input(path, what, "frame") as fh:
        if not tail.holds_for(os.fstat(fh.fileno())):
            return None
        try:
            data = fh.read(tail.start)
        except OSError as exc:
            raise InputError(f"cannot read the {what} ({_os_message(exc)})",
                             file=path) from exc
    return data if len(data) == tail.start else None


def copy_range(part: FileRange, out_fd: int) -> None:
    with open(part.src, "rb") as fin:
        in_fd = fin.fileno()
        off, left = part.offset, part.length
        while left > 0:
            try:
                n = os.copy_file_range(in_fd, out_fd, left, off)
            except (AttributeError, OSError):
                n = -1
            if n <= 0:
                try:
                    n = os.sendfile(out_fd, in_fd, off, left)
                except OSError:
                    n = -1
            if n <= 0:  # portable fallback
                fin.seek(off)
                chunk = fin.read(min(left, 1 << 24))
                if not chunk:
                    raise OSError(f"{part.src} ended early (file changed while copying)")
                os.write(out_fd, chunk)
                n = len(chunk)
            off += n
            left -= n


#: Bytes per write(2) of an output. One syscall of several MiB was 15-20x slower than the
#: same bytes in 1 MiB pieces on the Linux 6.18 VMs of this project (ext4 buffered writes:
#: about 140 MB/s against 2.3 GB/s; docs/decisions/mesh-edit-pipeline.md);
#: 1 MiB pieces cost nothing measurable elsewhere (cp and Python's own copies are smaller).
WRITE_CHUNK = 1 << 20


def _write_chunked(fh: BinaryIO, part: bytes | bytearray | memoryview | np.ndarray) -> None:
    view = memoryview(part).cast("B")  # type: ignore[arg-type]
    for start in range(0, len(view), WRITE_CHUNK):
        fh.write(view[start:start + WRITE_CHUNK])


_SCRATCH = threading.local()


def scratch_buffer(n: int) -> np.ndarray:
    """A buffer of ``n`` bytes of this thread's own, reused call after call (it holds what
    the last call left; valid until this thread's next call). A fresh buffer each frame
    costs its page faults, which the frame workers' threads take one at a time (a process
    has one lock over its memory map)."""
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or len(buf) < n:
        buf = _SCRATCH.buf = np.empty(max(n, 1 << 20), np.uint8)
    return buf[:n]


def frame_digest(data: bytes | memoryview) -> str:
    """BLAKE3 (hex, 256 bits) of a frame's bytes, as the provenance record keeps it
    (:data:`kinesync.provenance.MESH_SCHEME`). BLAKE3, a cryptographic hash, runs at 4-6
    GB/s a core here against SHA-256's 1.4-1.5 (with the CPU's SHA extensions;
    bench/mesh_rewrite.py --micro): 3D video is gigabytes, and every edit hashes all of it.
    It releases the GIL."""
    import blake3

    return blake3.blake3(data).hexdigest()


def _tmp_name(dst: Path) -> Path:
    return dst.with_name(f".{dst.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


def atomic_write(
    dst: Path, *parts: bytes | bytearray | memoryview | np.ndarray | FileRange
) -> None:
    """Write the parts (buffers, or ranges of a source file) to ``dst`` through a temporary
    file in the same folder and ``os.replace``: readers never see a partial frame."""
    atomic_write_parts(dst, parts)


def atomic_write_parts(
    dst: Path, parts: Iterable[bytes | bytearray | memoryview | np.ndarray | FileRange]
) -> None:
    """:func:`atomic_write` of parts made one at a time (a generator: only the part being
    written is in memory); an exception while making a part leaves no file behind."""
    dst = Path(dst)
    tmp = _tmp_name(dst)
    with _removed_on_error(tmp, dst):
        with open(tmp, "xb") as fh:
            for part in parts:
                if isinstance(part, FileRange):
                    fh.flush()
                    copy_range(part, fh.fileno())
                else:
                    _write_chunked(fh, part)
        os.replace(tmp, dst)


@contextmanager
def _removed_on_error(tmp: Path, dst: str | os.PathLike[str]) -> Iterator[None]:
    """Remove the temporary file ``tmp`` when the block fails; an OSError becomes an
    OutputError naming ``dst``."""
    try:
        yield
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{dst}: cannot write ({_os_message(exc)})") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@dataclass(frozen=True)
class OutputTarget:
    """An output file checked by :func:`check_output_file`: ``path`` is where it goes,
    ``mode`` the permission bits of the file it replaces (None: it does not exist yet)."""

    path: Path
    mode: int | None


def is_within(dst: Path, src: Path) -> bool:
    """Whether ``dst`` is the input ``src`` (the same file, by name or by inode) or lies
    inside it (a folder)."""
    d, s = dst.resolve(), Path(src).resolve()
    if d == s or s in d.parents:
        return True
    try:
        return os.path.samefile(d, s)
    except OSError:
        return False


def _refused(dst: Path, inputs: Iterable[str | os.PathLike[str]], flag: str,
             ) -> os.stat_result | None:
    """What every output file is checked for whatever the command (OutputError): inside
    or equal to an input, a symbolic link, not a regular file. Returns its ``os.stat``
    (None: it does not exist)."""
    for src in inputs:
        if is_within(dst, Path(src)):
            raise OutputError(f"{dst} is an input ({src}); {flag}must name a new file "
                              "outside the inputs")
    if os.path.islink(dst):
        try:
            to = os.readlink(dst)
        except OSError:
            to = "?"
        raise OutputError(f"{dst} is a symbolic link (to {to[:200]}); not written through "
                          f"it: {flag}must name the file itself (remove the link, or name "
                          "another file)")
    try:
        st = os.stat(dst)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputError(f"{dst}: cannot write ({_os_message(exc)})") from None
    bad = not_regular(st.st_mode)
    if bad:
        raise OutputError(f"{dst} is {bad}; {flag}takes the name of a file to write")
    return st


def check_output_file(dst: str | Path, *, force: bool = False, replace: bool = False,
                      inputs: Iterable[str | os.PathLike[str]] = (), where: str | None = None,
                      ) -> OutputTarget:
    """Check the output file ``dst`` before any work is done and say where it goes.

    Refused with an OutputError: a target inside (or equal to) one of ``inputs``; a
    symbolic link (never written through: the file it names may be anyone's, an input's
    included); one that is not a regular file (a folder, a FIFO, a device, a socket); an
    existing file unless ``force`` or ``replace`` (the caller replaces a file it owns, e.g.
    the studio's Save); a read-only existing file unless ``force``; a folder that does not
    exist or cannot be written."""
    dst = Path(dst)
    flag = f"{where} " if where else ""
    st = _refused(dst, inputs, flag)
    path = dst
    if st is not None:
        if not (force or replace):
            raise OutputError(f"{dst} already exists; pass --force to replace it")
        if not force and (not st.st_mode & 0o222 or not os.access(dst, os.W_OK)):
            raise OutputError(f"{dst} is read-only; not replaced (make it writable, or "
                              "pass --force)")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{dst}: cannot write (the folder {parent} does not exist)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{dst}: cannot write (the folder {parent} is not writable)")
    return OutputTarget(path, None if st is None else stat.S_IMODE(st.st_mode))


def exclusive_temp(dst: Path) -> tuple[Path, int]:
    """A new temporary file beside ``dst`` (a unique name, created with ``O_EXCL`` and
    ``O_NOFOLLOW``: never a file or link someone placed there) and its open descriptor."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) \
        | getattr(os, "O_CLOEXEC", 0)
    for _ in range(16):
        tmp = _tmp_name(dst)
        try:
            return tmp, os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
    raise OutputError(f"{dst}: cannot make a temporary file beside it")


def place_output(tmp: Path, target: OutputTarget) -> None:
    """Move the written ``tmp`` to ``target``: the replaced file's permission bits are
    kept; a new target is linked exclusively (an existing file there by now is not
    replaced), else renamed atomically."""
    if target.mode is not None:
        os.chmod(tmp, target.mode)
        os.replace(tmp, target.path)
        return
    try:
        os.link(tmp, target.path, follow_symlinks=False)
    except FileExistsError:
        raise OutputError(f"{target.path} appeared while it was written; not replaced "
                          "(pass --force to replace it)") from None
    except OSError:  # a file system without hard links
        os.replace(tmp, target.path)
        return
    os.unlink(tmp)


def write_output(dst: str | Path, *parts: bytes | bytearray | memoryview | np.ndarray,
                 force: bool = False, replace: bool = False,
                 inputs: Iterable[str | os.PathLike[str]] = (), where: str | None = None) -> Path:
    """The one writer of a file a command is asked to write (``view --export``,
    ``suggest --out``, the studio's Save; ``export --usd`` through :func:`check_output_file`
    and :func:`place_output`): checked (:func:`check_output_file`), written to an exclusive
    temporary file (:func:`exclusive_temp`) and moved into place (:func:`place_output`).
    Returns where it was written."""
    target = check_output_file(dst, force=force, replace=replace, inputs=inputs, where=where)
    tmp, fd = exclusive_temp(target.path)
    with _removed_on_error(tmp, dst):
        with os.fdopen(fd, "wb") as fh:
            for part in parts:
                _write_chunked(fh, part)
        place_output(tmp, target)
    return target.path


@contextmanager
def output_path(dst: str | Path, *, force: bool = False, replace: bool = False,
                inputs: Iterable[str | os.PathLike[str]] = (), where: str | None = None,
                ) -> Iterator[Path]:
    """:func:`write_output` for a file another writer makes by its path (``write_bvh``):
    ``dst`` checked (:func:`check_output_file`), the block writes the exclusive temporary
    file it is given, which is then moved into place (:func:`place_output`); a failure in
    the block leaves nothing behind."""
    target = check_output_file(dst, force=force, replace=replace, inputs=inputs, where=where)
    tmp, fd = exclusive_temp(target.path)
    os.close(fd)
    with _removed_on_error(tmp, dst):
        yield tmp
        place_output(tmp, target)


def _same_bytes(a: Path, b: Path) -> bool:
    """Whether two regular files hold the same bytes (read in pieces; False when either
    cannot be read)."""
    try:
        if os.stat(a).st_size != os.stat(b).st_size:
            return False
        with open_input(a) as fa, open_input(b) as fb:
            while True:
                x, y = fa.read(WRITE_CHUNK), fb.read(WRITE_CHUNK)
                if x != y:
                    return False
                if not x:
                    return True
    except (OSError, InputError):
        return False


def check_output_folder(folder: Path, where: str = "--out") -> bool:
    """Refuse (OutputError) a folder of outputs that is a symbolic link or not a folder;
    True when it exists."""
    if os.path.islink(folder):
        raise OutputError(f"{folder} is a symbolic link; {where} must name the folder itself")
    if os.path.lexists(folder):
        if not folder.is_dir():
            raise OutputError(f"{folder} exists and is not a folder; {where} names a folder")
        return True
    return False


@contextmanager
def staged_outputs(folder: str | Path, *, force: bool = False,
                   inputs: Iterable[str | os.PathLike[str]] = (), where: str = "--out",
                   ) -> Iterator[Path]:
    """The checked writer of a command that writes many files into ``folder`` (``demo``'s
    inputs, ``make-benchmark``, ``synth``'s frames): the block writes them into the staging
    folder it is given (a new private folder inside ``folder``, created); then every one is
    checked as :func:`check_output_file` checks a file (never an input, never through a
    symbolic link, a FIFO, a device or a folder, nor a sub-folder that is a link), and only
    when all pass are they moved into place. A file already there with the same bytes is
    left as it is (a seeded generator run again replaces nothing); one with other bytes is
    replaced only with ``force`` (a studio Save of the demo's scene is never lost). On any
    refusal or failure nothing in ``folder`` has changed, and the staging folder is
    removed."""
    import tempfile

    folder = Path(folder)
    existed = check_output_folder(folder, where)
    made = [q for q in (folder, *folder.parents) if not os.path.lexists(q)]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".kinesync-staging-", dir=folder))
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write ({_os_message(exc)})") from None
    try:
        yield stage
        _place_staged(stage, folder, force, list(inputs), where)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if not existed:
            for q in made:  # deepest first: what this call created, if still empty
                try:
                    q.rmdir()
                except OSError:
                    break


def _place_staged(stage: Path, folder: Path, force: bool,
                  inputs: list[str | os.PathLike[str]], where: str) -> None:
    flag = f"{where} "
    moves: list[tuple[Path, OutputTarget]] = []
    dirs: list[Path] = []
    differ: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(stage):
        rel = Path(dirpath).relative_to(stage)
        dirnames.sort()
        for d in dirnames:
            target = folder / rel / d
            if os.path.islink(target) or (os.path.lexists(target) and not target.is_dir()):
                raise OutputError(f"{target} is "
                                  + ("a symbolic link" if os.path.islink(target)
                                     else "not a folder")
                                  + f"; not written into (remove it, or give another {where})")
            if not os.path.lexists(target):
                dirs.append(target)
        for name in sorted(filenames):
            src, target = Path(dirpath) / name, folder / rel / name
            st = _refused(target, inputs, flag)
            if st is not None:
                if _same_bytes(src, target):
                    continue
                if not force:
                    differ.append(target)
                    continue
            moves.append((src, OutputTarget(target, None if st is None
                                            else stat.S_IMODE(st.st_mode))))
    if differ:
        more = f" (and {len(differ) - 1} more)" if len(differ) > 1 else ""
        raise OutputError(f"{differ[0]}{more} already exists with other content; not "
                          "replaced (pass --force to replace it, or give another "
                          f"{where})")
    try:
        for new_dir in dirs:
            new_dir.mkdir(exist_ok=True)
        for staged, placed in moves:
            place_output(staged, placed)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write ({_os_message(exc)})") from exc


def atomic_copy(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst`` byte for byte through a temporary file in dst's folder."""
    dst = Path(dst)
    tmp = _tmp_name(dst)
    try:
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    except FileNotFoundError as exc:
        tmp.unlink(missing_ok=True)
        if not Path(src).exists():
            raise InputError("frame file not found", file=src) from exc
        raise OutputError(f"{dst}: cannot write ({exc.strerror or exc})") from exc
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if not os.access(src, os.R_OK):
            raise InputError(f"cannot read the frame ({exc.strerror or exc})", file=src) from exc
        raise OutputError(f"{dst}: cannot write ({exc.strerror or exc})") from exc


#: Largest input file read, per kind (bytes): checked from the file's size before reading.
MAX_BYTES = {
    "scene": 16 << 20,       # a scene file (TOML)
    "bvh": 512 << 20,        # a BVH file (after gzip decompression too)
    "frame": 8 << 30,        # one mesh frame (OBJ or PLY)
    "sidecar": 64 << 20,     # an OBJ's .mtl file
    "sound": 8 << 30,        # a performer's sound or the music (only the part that plays is read)
    "result": 1 << 30,       # a result folder's CSV (read line by line)
    "report": 256 << 20,     # a result folder's report.json or a mesh timeline.json
}

#: Bytes asked of one read(2) beyond a file's known size (a file that grows while read).
READ_CHUNK = 1 << 24

_KIND = {stat.S_IFDIR: "a folder", stat.S_IFIFO: "a FIFO (named pipe)",
         stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device",
         stat.S_IFSOCK: "a socket"}


def _os_message(exc: OSError) -> str:
    if exc.errno == errno.ELOOP:
        return "symbolic link loop (too many levels of symbolic links)"
    if exc.errno == errno.ENAMETOOLONG:
        return "the path or a file name in it is too long"
    return exc.strerror or str(exc)


def file_identity(st: os.stat_result) -> tuple[int, ...]:
    """What tells a file from the same file changed: its device, inode, size and times of
    last modification and status change (ns)."""
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def not_regular(mode: int) -> str | None:
    """What a file of ``st_mode`` is when it is not a regular file ("a FIFO ..."), else None."""
    if stat.S_ISREG(mode):
        return None
    return _KIND.get(stat.S_IFMT(mode), "not a regular file")


def check_input(path: Path, what: str = "frame", kind: str = "frame") -> int:
    """Size in bytes of the input ``path`` when it is a readable regular file within
    ``MAX_BYTES[kind]``; InputError naming it (missing, a folder/FIFO/device, too big,
    symlink loop, unreadable) otherwise. Never opens the file."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{what} file not found", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({_os_message(exc)})", file=path) from None
    bad = not_regular(st.st_mode)
    if bad:
        raise InputError(f"is {bad}, not a {what} file", file=path,
                         hint="give a regular file")
    _check_size(path, st.st_size, what, kind)
    return st.st_size


def _check_size(path: Path, size: int, what: str, kind: str) -> None:
    limit = MAX_BYTES[kind]
    if size > limit:
        raise InputError(f"the {what} file is {size / 2**20:.0f} MiB, more than the "
                         f"{limit / 2**20:.0f} MiB kinesync reads", file=path,
                         hint="is it the right file?")


def open_input(path: Path, what: str = "frame", kind: str = "frame") -> BinaryIO:
    """Open an input file for reading: only a regular file (a FIFO, a device or a folder is
    refused without blocking: opened non-blocking, checked with ``fstat``) no bigger than
    ``MAX_BYTES[kind]``; InputError naming it when that fails."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError as exc:
        raise InputError(f"{what} file not found", file=path) from exc
    except IsADirectoryError as exc:
        raise InputError(f"is a folder, not a {what} file", file=path) from exc
    except OSError as exc:
        raise InputError(f"cannot read the {what} ({_os_message(exc)})", file=path) from exc
    try:
        st = os.fstat(fd)
        bad = not_regular(st.st_mode)
        if bad:
            raise InputError(f"is {bad}, not a {what} file", file=path,
                             hint="give a regular file")
        _check_size(path, st.st_size, what, kind)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: Path, what: str = "frame", kind: str = "frame") -> bytes:
    """The whole input file (see :func:`open_input`), with an InputError naming it when it
    cannot be read."""
    return read_bytes_stat(path, what, kind)[0]


def read_bytes_stat(path: Path, what: str = "frame", kind: str = "frame",
                    ) -> tuple[bytes, os.stat_result | None]:
    """:func:`read_bytes` and the file's ``os.stat`` from the same open file, or None for
    the stat when the file changed while it was read (its size or modification time)."""
    with open_input(path, what, kind) as fh:
        try:
            # read the size fstat gives (+1 to see growth), not the limit: a read(limit)
            # makes Python allocate, and the kernel fault in, a buffer of the limit's size
            limit = MAX_BYTES[kind] + 1
            st = os.fstat(fh.fileno())
            data = fh.read(min(limit, st.st_size + 1))
            if len(data) > st.st_size:  # the file grew since the fstat: the rest in pieces
                pieces = [data]
                got = len(data)
                while got < limit:
                    more = fh.read(min(limit - got, READ_CHUNK))
                    if not more:
                        break
                    pieces.append(more)
                    got += len(more)
                data = b"".join(pieces)
            after = os.fstat(fh.fileno())
        except OSError as exc:
            raise InputError(f"cannot read the {what} ({_os_message(exc)})",
                             file=path) from exc
    same = len(data) == st.st_size and (after.st_size, after.st_mtime_ns) == (
        st.st_size, st.st_mtime_ns)
    return data, st if same else None
