"""Sound files: read (WAV, FLAC, OGG, MP3: what libsndfile reads, through ``soundfile``) and
encode (WAV, FLAC), nothing else; what a sound means on the timeline is
:mod:`kinesync.sound`.

Inputs are opened through :func:`kinesync.io.files.open_input` (a regular file within
``MAX_BYTES["sound"]``, never a FIFO or a device) and handed to libsndfile by descriptor;
every failure is an :class:`~kinesync.errors.InputError` naming the file, the scene key and
what to do. Outputs are encoded into bytes here and written by the caller through the
project's writers (:func:`kinesync.io.files.atomic_write`).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinesync.errors import InputError

#: Sample rates kinesync reads (Hz): telephone speech to studio masters.
MIN_RATE = 4_000
MAX_RATE = 384_000
#: Channels of one sound (a microphone array of a capture stage has a few).
MAX_CHANNELS = 16
#: What a sound input may be, for the messages.
FORMATS_TEXT = "WAV, FLAC, OGG (Vorbis, Opus) or MP3"


@dataclass(frozen=True)
class SoundInfo:
    """A sound file's header: ``rate`` (Hz), ``channels``, ``frames`` (samples per
    channel), libsndfile's ``format`` and ``subtype`` names."""

    path: Path
    rate: int
    channels: int
    frames: int
    format: str
    subtype: str

    @property
    def duration(self) -> float:
        return self.frames / self.rate

    @property
    def deep(self) -> bool:
        """More than 16 bits per sample (24- or 32-bit PCM, float): written as 24-bit PCM."""
        return self.subtype in ("PCM_24", "PCM_32", "FLOAT", "DOUBLE", "ALAC_24", "ALAC_32")


def _fail(path: Path, key: str | None, scene: Path | None, message: str,
          hint: str | None = None) -> InputError:
    """An InputError naming the scene key (with the scene file) or the sound file itself."""
    if scene is not None and key is not None:
        return InputError(f"{message} ({path})", file=scene, where=f"key '{key}'", hint=hint)
    return InputError(message, file=path, where=None if key is None else f"key '{key}'",
                      hint=hint)


def _open(path: Path, key: str | None, scene: Path | None):  # -> soundfile.SoundFile
    """The sound file opened by libsndfile over a checked input file object."""
    import soundfile

    from kinesync.io.files import open_input

    try:
        fh = open_input(path, "sound", "sound")
    except InputError as e:
        raise _fail(path, key, scene, e.message, e.hint or "check the path (relative to "
                    "the scene file's folder)") from None
    try:
        # by its descriptor: libsndfile reads the checked file itself (a file object would
        # make it call back into Python for every read, where a Ctrl-C cannot be raised)
        return soundfile.SoundFile(fh.fileno(), closefd=False), fh
    except (RuntimeError, ValueError, TypeError, OSError, EOFError) as e:
        fh.close()
        text = str(e).split(":", 1)[-1].strip() or type(e).__name__
        raise _fail(path, key, scene, f"not a sound file that can be read ({text[:120]})",
                    f"give a {FORMATS_TEXT} file") from None


def _check_header(f, path: Path, key: str | None, scene: Path | None) -> SoundInfo:
    rate, channels, frames = int(f.samplerate), int(f.channels), int(f.frames)
    if not MIN_RATE <= rate <= MAX_RATE:
        raise _fail(path, key, scene, f"a sample rate of {rate} Hz is not plausible",
                    f"kinesync reads {MIN_RATE} to {MAX_RATE} Hz")
    if not 1 <= channels <= MAX_CHANNELS:
        raise _fail(path, key, scene, f"{channels} channels", f"at most {MAX_CHANNELS}")
    if frames <= 0:
        raise _fail(path, key, scene, "the sound holds no samples (zero length)",
                    "give the take's sound file, or leave the key out")
    return SoundInfo(path=path, rate=rate, channels=channels, frames=frames,
                     format=str(f.format), subtype=str(f.subtype))


def sound_info(path: str | Path, key: str | None = None, scene: Path | None = None
               ) -> SoundInfo:
    """The header of the sound file ``path``, checked (exists, a regular file within the
    size limit, readable by libsndfile, a plausible rate and channel count, not empty);
    InputError naming ``key`` of ``scene`` (or the file) otherwise. Reads no samples."""
    path = Path(path)
    f, fh = _open(path, key, scene)
    try:
        return _check_header(f, path, key, scene)
    finally:
        f.close()
        fh.close()


def read_sound(path: str | Path, key: str | None = None, scene: Path | None = None, *,
               start: int = 0, frames: int | None = None) -> tuple[np.ndarray, SoundInfo]:
    """Samples ``[start, start + frames)`` of the sound file (all from ``start`` when
    ``frames`` is None) as float32 (n, channels) in [-1, 1], and its header; the samples
    past its end are not there (n may be shorter). InputError (naming ``key``) for a file
    that cannot be read or decoded, or that holds samples that are not finite."""
    path = Path(path)
    f, fh = _open(path, key, scene)
    try:
        info = _check_header(f, path, key, scene)
        start = max(0, min(int(start), info.frames))
        n = info.frames - start if frames is None else max(0, min(int(frames),
                                                                  info.frames - start))
        try:
            if start:
                f.seek(start)
            data = f.read(n, dtype="float32", always_2d=True)
        except (RuntimeError, ValueError, TypeError, OSError, EOFError, MemoryError) as e:
            text = str(e).split(":", 1)[-1].strip() or type(e).__name__
            raise _fail(path, key, scene, f"the sound cannot be decoded ({text[:120]})",
                        "the file is damaged: export it again") from None
    finally:
        f.close()
        fh.close()
    if data.size and not np.isfinite(data).all():
        bad = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0]) + start
        raise _fail(path, key, scene, f"sample {bad} ({bad / info.rate:.3f} s) is not a "
                    "finite number", "the file is damaged: export it again")
    return np.ascontiguousarray(data, dtype=np.float32), info


def quantize(samples: np.ndarray, deep: bool = False) -> np.ndarray:
    """Float samples in [-1, 1] as 16-bit PCM (int16), or 24-bit PCM held in the top bits of
    int32 (``deep``): the step is 2**-15 (2**-23), the scale libsndfile reads PCM with, so a
    sample read from a PCM file is written back as the same integer; rounded to the nearest
    step, clipped at full scale. Done here, not by libsndfile, so that the bytes never
    depend on its conversion."""
    x = np.asarray(samples, dtype=np.float64)
    if deep:
        q = np.clip(np.rint(x * 8388608.0), -8388608, 8388607).astype(np.int32)
        return q * np.int32(256)
    return np.clip(np.rint(x * 32768.0), -32768, 32767).astype(np.int16)


def _wav(q: np.ndarray, rate: int, deep: bool) -> bytes:
    """A RIFF/WAVE file of PCM samples ``q`` (n, channels) as :func:`quantize` gives them:
    the 44-byte header (``fmt `` chunk, format 1) and the little-endian samples."""
    import struct

    n, ch = q.shape
    width = 3 if deep else 2
    if deep:   # the top three bytes of each little-endian int32
        data = (q.astype("<i4").view(np.uint8).reshape(n, ch, 4)[:, :, 1:]).tobytes()
    else:
        data = q.astype("<i2").tobytes()
    if len(data) % 2:
        data += b"\0"   # a chunk's bytes are even
    fmt = struct.pack("<HHIIHH", 1, ch, int(rate), int(rate) * ch * width, ch * width,
                      8 * width)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack(
        "<I", n * ch * width) + data
    return b"RIFF" + struct.pack("<I", len(body)) + body


def encode(samples: np.ndarray, rate: int, *, fmt: str = "WAV", deep: bool = False) -> bytes:
    """The bytes of a sound file (``fmt`` "WAV" or "FLAC") of float samples (n,) or
    (n, channels) at ``rate``: 16-bit PCM, or 24-bit with ``deep`` (:func:`quantize`). The
    same samples always give the same bytes (no date or tool name in the header). WAV is
    written here (:func:`_wav`), FLAC by libsndfile."""
    import soundfile

    x = np.asarray(samples)
    if x.ndim == 1:
        x = x[:, None]
    q = quantize(x, deep)
    if fmt == "WAV":
        return _wav(q, rate, deep)
    buf = io.BytesIO()
    with soundfile.SoundFile(buf, "w", samplerate=int(rate), channels=x.shape[1],
                             format=fmt, subtype="PCM_24" if deep else "PCM_16") as f:
        f.write(q)
    return buf.getvalue()


def decode_bytes(data: bytes) -> tuple[np.ndarray, int]:
    """Samples (n, channels) float32 and rate of a sound file held in memory (for tests and
    the result reader's checks)."""
    import soundfile

    x, rate = soundfile.read(io.BytesIO(data), dtype="float32", always_2d=True)
    return x, int(rate)


def db_to_gain(db: float) -> float:
    return float(10.0 ** (db / 20.0))


def gain_to_db(gain: float) -> float:
    return float(20.0 * math.log10(gain)) if gain > 0 else -math.inf
