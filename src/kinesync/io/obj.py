"""Wavefront OBJ frames: fast vertex reading and a lossless translate (spec, step 6 "Apply to
the 3D video").

A translated frame differs from its source only in the first three numbers of each ``v``
line; every other byte (comments, groups, materials, ``vt``/``vn``/``vp``, faces of any arity,
vertex colours or ``w`` after x y z, whitespace, LF/CRLF/mixed line endings, a missing final
newline) is copied unchanged. A zero offset component leaves that coordinate's text as it is.

Numbers are rewritten in **exact decimal arithmetic**: the new text is the exact decimal sum
of the source text and ``repr(offset)`` (the shortest decimal that is that float64), written
as the shortest positional decimal. So no rounding happens at all; a reader gets the
correctly rounded value of the true sum (at most 0.5 ulp from ``float(old) + offset``, never
worse than float64 addition), and translating back by ``-offset`` gives the source values
exactly. Tokens outside the exact range (sums of more than
:data:`kinesync.io.decimal_text.MAX_DIGITS` digits, ``nan``/``inf``) fall back to
``repr(float(old) + offset)``, also exact for the float64 sum. Whole-buffer work: the line
scan, the parse, the digit arithmetic and the splice are numba kernels over the file's
bytes (:mod:`kinesync.io.decimal_text`); no Python runs per vertex.

A **turn** (``yaw`` != 0, radians, about axis ``up``: p' = R p + offset with R =
:func:`kinesync.geometry.yaw_matrix`) also turns ``vn`` normals (n' = R n). R leaves the ``up``
component unchanged exactly, so that number keeps its text (or, with an offset on that axis,
gets the exact decimal sum as above); the two turned numbers of each ``v``/``vn`` line cannot
be exact decimals: they carry the input's digits, the float64 result rounded (to nearest,
ties to even) to the most significant digits any ``v`` (or ``vn``) number of the frame has,
at least 6 (:func:`frame_digits`: the samba's 6; :func:`kinesync.io.float_text.write_digits`),
so a turned frame is about as long as its input and no more precise than its capture. Where that
rounding does not apply (more than 15 digits, a magnitude outside 1e-7..1e15) they are the
shortest repr of the float64 (:func:`kinesync.io.decimal_text.float_texts`). ``yaw == 0``
runs the plain translate, byte for byte.

:func:`read_obj_mesh` reads a whole frame (positions, triangulated faces, colours, UVs) for
the viewer and the exporters.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinesync.errors import InputError
from kinesync.geometry import yaw_matrix
from kinesync.io import decimal_text as dtext
from kinesync.io import float_text as fltx
from kinesync.io.files import FileRange as _FileRange
from kinesync.io.files import Tail
from kinesync.io.files import atomic_copy as _atomic_copy
from kinesync.io.files import atomic_write as _atomic_write
from kinesync.io.files import atomic_write_parts as _atomic_write_parts
from kinesync.io.files import open_input as _open_input
from kinesync.io.files import read_bytes as _read_bytes
from kinesync.io.files import read_head as _read_head
from kinesync.io.kernel import (
    LITTLE_ENDIAN,
    borrow,
    copy_short,
    inline_kernel,
    kernel,
    load8,
    low_zero_bits,
)
from kinesync.io.rigid import (
    Offset,
    carried_digits,
    check_offset,
    check_turn,
    splice_groups,
    turned_texts,
)

__all__ = [
    "ObjTrackStats",
    "obj_has_vertices",
    "obj_track_stats",
    "read_obj_mesh",
    "read_obj_vertices",
    "translate_obj",
]

_jit = kernel  # numba, cached; recompiled when any kernel module changes (io/kernel.py)
_inline = inline_kernel


# ---------------------------------------------------------------- line scan


_ONES = np.uint64(0x0101010101010101)
_HIGHS = np.uint64(0x8080808080808080)
_NEWLINES = np.uint64(0x0A0A0A0A0A0A0A0A)


@_inline
def _line_end(buf, e, size):
    """Index of the first newline at or after ``e`` (or ``size``). Eight bytes a step
    (:func:`kernel.load8`; a byte of ``w ^ 0x0a..0a`` is zero where ``w`` has a newline,
    and ``(x - 0x01..01) & ~x & 0x80..80`` marks the lowest such byte exactly): a face line
    of 20 bytes takes three steps instead of twenty, and the face section is most of an OBJ
    frame that the root-track read scans."""
    if e < size and buf[e] == 10:  # after a v line's numbers: the newline itself
        return e
    if LITTLE_ENDIAN:
        while e + 8 <= size:
            x = load8(buf, e) ^ _NEWLINES
            hit = (x - _ONES) & ~x & _HIGHS
            if hit != 0:
                return e + (low_zero_bits(hit) >> 3)
            e += 8
    while e < size and buf[e] != 10:
        e += 1
    return e


_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_FS = np.uint64(0x6666666666666666)  # "f" in every byte


@_inline
def _past_face_lines(buf, p, size):
    """The first line start at or after line start ``p`` whose line does not begin with
    ``f`` (``size`` if none): the face lines a root-track scan steps over hold no vertex and
    no ``mtllib``. Eight bytes a step (:func:`kernel.load8`), without a branch per line: a
    newline in ``w`` whose next byte (in ``load8(buf, i + 1)``) is not ``f``, each marked by
    the exact zero-byte test ``~(((x & 0x7f..7f) + 0x7f..7f) | x | 0x7f..7f)`` (it marks
    no other byte, so the lowest mark is the answer without a check). A line starting with
    a space is not skipped: the caller looks at it."""
    if p >= size or buf[p] != 102:
        return p
    i = p
    if LITTLE_ENDIAN:
        while i + 9 <= size:
            x = load8(buf, i) ^ _NEWLINES
            y = load8(buf, i + 1) ^ _FS
            nl = ~(((x & _LOW7) + _LOW7) | x | _LOW7)
            f = ~(((y & _LOW7) + _LOW7) | y | _LOW7)
            hit = nl & ~f
            if hit != 0:
                return i + (low_zero_bits(hit) >> 3) + 1
            i += 8
    while i < size:
        if buf[i] == 10 and (i + 1 == size or buf[i + 1] != 102):
            return i + 1
        i += 1
    return size


@_jit
def _keyword_run(buf, size, kw, p, out_s, out_e, n):
    """:func:`_keyword_lines` from line start ``p`` with ``n`` lines found, until the end or
    ``out_s`` is full: (where it stopped, lines found). No array is rebound in the loop:
    numba counts a reference per iteration for an array variable a loop may rebind (the
    growth used to sit inside this loop and cost 60 % of the scan)."""
    buf, kw, out_s, out_e = borrow(buf), borrow(kw), borrow(out_s), borrow(out_e)
    cap = out_s.size
    k = kw.size
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        match = q + k <= size
        if match:
            for j in range(k):
                if buf[q + j] != kw[j]:
                    match = False
                    break
        if match and q + k < size and buf[q + k] > 32:
            match = False
        e = _line_end(buf, q, size)
        if match:
            if n == cap:
                return p, n
            out_s[n] = q + k
            out_e[n] = e
            n += 1
        p = e + 1
    return p, n


@_jit
def _keyword_lines(buf, size, kw):
    """(start after the keyword, end) of every line whose first token is ``kw`` (a line may
    be indented by spaces/tabs); ``end`` is the index of its newline or ``size``."""
    cap = 1024
    out_s = np.empty(cap, np.int64)
    out_e = np.empty(cap, np.int64)
    p, n = _keyword_run(buf, size, kw, 0, out_s, out_e, 0)
    while p < size:  # full: twice the room, and on from the line it stopped at
        cap *= 2
        s2 = np.empty(cap, np.int64)
        e2 = np.empty(cap, np.int64)
        s2[:n] = out_s[:n]
        e2[:n] = out_e[:n]
        out_s, out_e = s2, e2
        p, n = _keyword_run(buf, size, kw, p, out_s, out_e, n)
    return out_s[:n], out_e[:n]


@_jit
def _fast_vertices(buf, p10):
    """One pass over the file: x y z of every ``v`` line, parsed in the same pass as the
    scan (:func:`decimal_text.scan_decimal`; other tokens by the general parse). Returns
    (values (n, 3), ok); ok False when a line or token needs the general path (too few
    numbers, a token the kernel cannot parse), which then decides or names the problem."""
    buf, p10 = borrow(buf), borrow(p10)
    size = buf.size
    out = np.empty((size // 8 + 1, 3))  # a v line takes 7 bytes and a newline; pages that
    n = 0  # are not written cost no memory
    p = 0
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        e = q
        if q < size and buf[q] == 118 and (q + 1 == size or buf[q + 1] <= 32):
            r = q + 1
            for k in range(3):
                while r < size and buf[r] <= 32 and buf[r] != 10:
                    r += 1
                if r >= size or buf[r] == 10:
                    return out[:0], False
                t = r
                neg, mant, _, nf, r, plain = dtext.scan_decimal(buf, r, size)
                if plain and mant <= dtext.MANT_MAX:
                    v = mant / p10[nf]
                    out[n, k] = -v if neg else v
                else:
                    while r < size and buf[r] > 32:
                        r += 1
                    v, ok = dtext.parse_general(buf, t, r, p10)
                    if not ok:
                        return out[:0], False
                    out[n, k] = v
            n += 1
            e = r
        while e < size and buf[e] != 10:
            e += 1
        p = e + 1
    return out[:n], True


@_jit
def _fast_spans(buf):
    """One pass: spans (start, len), each (n, 3), of the first three tokens of every ``v``
    line and of every ``vn`` line. ok False when a line has fewer than three tokens (the
    general path then names it)."""
    buf = borrow(buf)
    size = buf.size
    cap_v = size // 24 + 16
    cap_n = 1024
    vs = np.empty((cap_v, 3), np.int64)
    vl = np.empty((cap_v, 3), np.int64)
    ns = np.empty((cap_n, 3), np.int64)
    nl = np.empty((cap_n, 3), np.int64)
    nv = 0
    nn = 0
    p = 0
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        e = q
        kind = 0
        if q < size and buf[q] == 118:
            if q + 1 == size or buf[q + 1] <= 32:
                kind = 1
            elif buf[q + 1] == 110 and (q + 2 == size or buf[q + 2] <= 32):
                kind = 2
        if kind:
            if kind == 1 and nv == cap_v:
                cap_v *= 2
                s2 = np.empty((cap_v, 3), np.int64)
                l2 = np.empty((cap_v, 3), np.int64)
                s2[:nv] = vs[:nv]
                l2[:nv] = vl[:nv]
                vs, vl = s2, l2
            if kind == 2 and nn == cap_n:
                cap_n *= 2
                s2 = np.empty((cap_n, 3), np.int64)
                l2 = np.empty((cap_n, 3), np.int64)
                s2[:nn] = ns[:nn]
                l2[:nn] = nl[:nn]
                ns, nl = s2, l2
            r = q + kind
            for k in range(3):
                while r < size and buf[r] <= 32 and buf[r] != 10:
                    r += 1
                if r >= size or buf[r] == 10:
                    return vs[:0], vl[:0], ns[:0], nl[:0], False
                t = r
                while r < size and buf[r] > 32:
                    r += 1
                if kind == 1:
                    vs[nv, k] = t
                    vl[nv, k] = r - t
                else:
                    ns[nn, k] = t
                    nl[nn, k] = r - t
            if kind == 1:
                nv += 1
            else:
                nn += 1
            e = r
        while e < size and buf[e] != 10:
            e += 1
        p = e + 1
    return vs[:nv], vl[:nv], ns[:nn], nl[:nn], True


@_jit
def _fast_translate(buf, moved, oidx, o_neg, o_dig, o_n, o_f, o_int, out):
    """One pass: ``buf`` copied into ``out`` with the numbers ``moved[k]`` of every ``v``
    line replaced by their exact sums: tokens of the one-pass parse by int64 arithmetic
    (:func:`decimal_text.write_int_sum`), others by :func:`decimal_text.write_sum`. Returns
    (bytes written, ok); ok False (nothing to trust in ``out``) when a line or token needs
    the general path or ``out`` is too small."""
    buf, moved, oidx, out = borrow(buf), borrow(moved), borrow(oidx), borrow(out)
    o_neg, o_dig, o_n = borrow(o_neg), borrow(o_dig), borrow(o_n)
    o_f, o_int = borrow(o_f), borrow(o_int)
    size = buf.size
    cap = out.size
    maxd = o_dig.shape[1]
    a = np.zeros(maxd, np.uint8)
    rr = np.zeros(maxd + 2, np.uint8)
    last = 0  # first byte of buf not yet copied
    w = 0
    p = 0
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        e = q
        if q < size and buf[q] == 118 and (q + 1 == size or buf[q + 1] <= 32):
            r = q + 1
            for k in range(3):
                while r < size and buf[r] <= 32 and buf[r] != 10:
                    r += 1
                if r >= size or buf[r] == 10:
                    return 0, False
                t = r
                if not moved[k]:
                    while r < size and buf[r] > 32:
                        r += 1
                    continue
                g = t - last
                if w + g + maxd + 3 > cap:
                    return 0, False
                if g < 64:
                    w = copy_short(out, w, buf, last, g)
                else:
                    out[w : w + g] = buf[last:t]
                    w += g
                j = oidx[k]
                neg, mant, nd, nf, r, plain = dtext.scan_decimal(buf, t, size)
                w2 = -1
                if plain and o_int[j] >= 0:
                    w2 = dtext.write_int_sum(neg, mant, nd, nf, o_neg[j], o_int[j], o_n[j],
                                             o_f[j], out, w)
                if w2 < 0:
                    while r < size and buf[r] > 32:
                        r += 1
                    w2, st = dtext.write_sum_digits(buf, t, r, j, o_neg, o_dig, o_n, o_f,
                                                    o_int, a, rr, out, w)
                    if st != 0:
                        return 0, False
                w = w2
                last = r
            e = r
        e = _line_end(buf, e, size)
        p = e + 1
    g = size - last
    if w + g > cap:
        return 0, False
    out[w : w + g] = buf[last:size]
    return w + g, True


@_jit
def _fast_turn(buf, rm, up, oa, ob, up_moved, oj, o_neg, o_dig, o_n, o_f, o_int,
               p10, i10, out, pl_ts, pl_tl, pl_pos, pl_kind, sig_v, sig_n):
    """One pass of the turn (:func:`_turned`): ``buf`` copied into ``out`` with the numbers
    of every ``v`` and ``vn`` line rewritten, parse, turn and text in the same pass. The
    two turned components (axes a, b of :func:`rigid.turn_axes`) are ``rm @ p`` (+ ``oa``,
    ``ob`` on ``v`` lines, added only when not 0, as :func:`rigid.turn_pair`) written with
    the frame's significant digits (``sig_v`` on ``v`` lines, ``sig_n`` on ``vn`` lines:
    :func:`float_text.write_digits`; its shortest repr, :func:`float_text.write_shortest`,
    where that does not take the value); the ``up`` component keeps its
    text, or on ``v`` lines with ``up_moved`` gets the exact sum with offset ``oj`` of the
    table. A token this pass does not take (not a plain decimal, a value outside the repr
    kernel, an up sum outside the digit path) is left out of ``out``: its line is recorded
    in ``pl_*`` (token starts, lengths, the positions in ``out`` where the tokens left out
    go, -1 for those written, the line kind 1 v / 2 vn) for the general path.

    Returns (bytes written, status, lines recorded): status 0 done, 1 the general path
    must decide (a short line, too many recorded lines), 2 ``out`` too small."""
    buf, rm, out, p10, i10 = borrow(buf), borrow(rm), borrow(out), borrow(p10), borrow(i10)
    o_neg, o_dig, o_n = borrow(o_neg), borrow(o_dig), borrow(o_n)
    o_f, o_int = borrow(o_f), borrow(o_int)
    pl_ts, pl_tl, pl_pos, pl_kind = borrow(pl_ts), borrow(pl_tl), borrow(pl_pos), borrow(pl_kind)
    size = buf.size
    cap = out.size
    a = (up + 1) % 3
    b = (up + 2) % 3
    maxd = o_dig.shape[1]
    sa = np.zeros(maxd, np.uint8)
    sr = np.zeros(maxd + 2, np.uint8)
    ts = np.zeros(3, np.int64)
    te = np.zeros(3, np.int64)
    val = np.zeros(3)
    plain = np.zeros(3, np.bool_)
    mcap = pl_kind.size
    m = 0
    last = 0
    w = 0
    p = 0
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        e = q
        kind = 0
        if q < size and buf[q] == 118:
            if q + 1 == size or buf[q + 1] <= 32:
                kind = 1
            elif buf[q + 1] == 110 and (q + 2 == size or buf[q + 2] <= 32):
                kind = 2
        if kind:
            r = q + kind
            for k in range(3):
                while r < size and buf[r] <= 32 and buf[r] != 10:
                    r += 1
                if r >= size or buf[r] == 10:
                    return w, 1, m
                ts[k] = r
                if k == up and not (kind == 1 and up_moved):
                    while r < size and buf[r] > 32:
                        r += 1
                    plain[k] = True
                else:
                    neg, mant, nd, nf, r, ok = dtext.scan_decimal(buf, r, size)
                    if k == up:  # the int64 sum may take it (below)
                        ok = ok and o_int[oj] >= 0
                    else:
                        ok = ok and mant <= dtext.MANT_MAX
                        if ok:
                            v = mant / p10[nf]
                            val[k] = -v if neg else v
                    plain[k] = ok
                    while r < size and buf[r] > 32:
                        r += 1
                te[k] = r
            if w + (te[2] - last) + 3 * 48 > cap:
                return w, 2, m
            sig = sig_v if kind == 1 else sig_n
            na = 0.0
            nb = 0.0
            if plain[a] and plain[b]:
                na = rm[a, a] * val[a] + rm[a, b] * val[b]
                nb = rm[b, a] * val[a] + rm[b, b] * val[b]
                if kind == 1:
                    if oa != 0.0:
                        na += oa
                    if ob != 0.0:
                        nb += ob
            rec = -1
            for k in range(3):
                g = ts[k] - last
                if g < 64:
                    w = copy_short(out, w, buf, last, g)
                else:
                    out[w : w + g] = buf[last : ts[k]]
                    w += g
                w2 = -1
                if k == up:
                    if not (kind == 1 and up_moved):
                        w2 = copy_short(out, w, buf, ts[k], te[k] - ts[k])
                    else:
                        if plain[k]:
                            neg, mant, nd, nf, _, _ = dtext.scan_decimal(buf, ts[k], size)
                            w2 = dtext.write_int_sum(neg, mant, nd, nf, o_neg[oj], o_int[oj],
                                                     o_n[oj], o_f[oj], out, w)
                        if w2 < 0:
                            w2, st = dtext.write_sum_digits(buf, ts[k], te[k], oj, o_neg,
                                                            o_dig, o_n, o_f, o_int, sa, sr,
                                                            out, w)
                            if st != 0:
                                w2 = -1
                elif plain[a] and plain[b]:
                    # the input's digits, not the float64's 17: a turned frame is as long
                    # as its input
                    w2 = fltx.write_digits(na if k == a else nb, sig, out, w, p10, i10)
                    if w2 < 0:
                        w2 = fltx.write_shortest(na if k == a else nb, out, w, p10, i10)
                if w2 < 0:  # left for the general path
                    if rec < 0:
                        if m == mcap:
                            return w, 1, m
                        rec = m
                        m += 1
                        for j in range(3):
                            pl_ts[rec, j] = ts[j]
                            pl_tl[rec, j] = te[j] - ts[j]
                            pl_pos[rec, j] = -1
                        pl_kind[rec] = kind
                    pl_pos[rec, k] = w
                else:
                    w = w2
                last = te[k]
            e = te[2]
        e = _line_end(buf, e, size)
        p = e + 1
    g = size - last
    if w + g > cap:
        return w, 2, m
    out[w : w + g] = buf[last:size]
    return w + g, 0, m


def _view(data: bytes) -> np.ndarray:
    return np.frombuffer(data, dtype=np.uint8)


def _line_number(buf: np.ndarray, pos: int) -> int:
    return int(np.count_nonzero(buf[:pos] == 10)) + 1


def _check_text(buf: np.ndarray, path: Path) -> None:
    if np.any(buf[:65536] == 0):
        raise InputError("not an OBJ file (binary data)", file=path)


def _lines(buf: np.ndarray, keyword: bytes) -> tuple[np.ndarray, np.ndarray]:
    return _keyword_lines(buf, buf.size, np.frombuffer(keyword, np.uint8))


def _keyword_spans(
    buf: np.ndarray,
    path: Path,
    keyword: bytes = b"v",
    what: str = "vertex line with fewer than three coordinates",
) -> tuple[np.ndarray, np.ndarray]:
    """Spans ``(start, len)``, each (n, 3), of the first three numbers of every line whose
    first token is ``keyword``, in file order."""
    vs, ve = _lines(buf, keyword)
    ts, tl = dtext.line_tokens(buf, vs, ve, (0, 1, 2))
    short = np.flatnonzero((tl == 0).any(axis=1))
    if short.size:
        line = _line_number(buf, int(vs[short[0]]))
        raise InputError(what, file=path, where=f"line {line}")
    return ts, tl


def _raise_bad(
    buf: np.ndarray,
    bad: np.ndarray,
    tstart: np.ndarray,
    tlen: np.ndarray,
    path: Path,
    what: str = "vertex coordinate",
) -> None:
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        pos = int(tstart.ravel()[k])
        tok = buf[pos : pos + int(tlen.ravel()[k])].tobytes().decode("latin-1")
        raise InputError(
            f"{what} {tok!r} is not a number",
            file=path,
            where=f"line {_line_number(buf, pos)}",
        )


# ---------------------------------------------------------------- reading


def read_obj_vertices(path: Path) -> np.ndarray:
    """Vertex positions (V, 3) float64 of an OBJ file: the first three numbers of every
    ``v`` line, in file order (values equal ``float(text)``). Faces are not parsed.

    Raises InputError (naming the file) for a missing/unreadable file, binary data or a
    malformed vertex line. An OBJ without vertices gives a (0, 3) array."""
    path = Path(path)
    buf = _view(_read_bytes(path))
    _check_text(buf, path)
    return _read_vertices_buf(buf, path)


def _read_vertices_buf(buf: np.ndarray, path: Path) -> np.ndarray:
    fast, ok = _fast_vertices(buf, dtext.P10)
    if ok:
        return fast
    ts, tl = _keyword_spans(buf, path)
    value, bad = dtext.parse_floats(buf, ts, tl)
    _raise_bad(buf, bad, ts, tl, path)
    return value.reshape(-1, 3)


@_jit
def _track_kernel(buf, p10, acc, libs):
    """One pass: count, compensated sum (Neumaier), min and max of x y z of every ``v``
    line, without storing the vertices (a 1024-row ring, the loop shape of
    :func:`_fast_vertices`, which measured faster than scalar accumulators), and the end of
    the last ``v``/``vn`` line. ``acc`` (4, 3) holds sum, compensation, min (+inf) and max
    (-inf) and is updated in place. ``libs`` gets the (start after the keyword, end) of
    the first ``mtllib`` lines (as many as it has rows). Returns (count, vertex end, number
    of mtllib lines, ok); ok False when a line or token needs the general path."""
    buf, p10, acc, libs = borrow(buf), borrow(p10), borrow(acc), borrow(libs)
    size = buf.size
    out = np.empty((1024, 3))
    n = 0
    vend = 0
    nlib = 0
    p = 0
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        e = q
        vline = False
        if q < size and buf[q] == 118 and (q + 1 == size or buf[q + 1] <= 32):
            r = q + 1
            for k in range(3):
                while r < size and buf[r] <= 32 and buf[r] != 10:
                    r += 1
                if r >= size or buf[r] == 10:
                    return n, vend, nlib, False
                t = r
                neg, mant, _, nf, r, plain = dtext.scan_decimal(buf, r, size)
                if plain and mant <= dtext.MANT_MAX:
                    v = mant / p10[nf]
                    out[n & 1023, k] = -v if neg else v
                else:
                    while r < size and buf[r] > 32:
                        r += 1
                    v, ok = dtext.parse_general(buf, t, r, p10)
                    if not ok:
                        return n, vend, nlib, False
                    out[n & 1023, k] = v
            for k in range(3):
                x = out[n & 1023, k]
                s = acc[0, k]
                y = s + x
                acc[1, k] += ((s - y) + x) if abs(s) >= abs(x) else ((x - y) + s)
                acc[0, k] = y
                if x < acc[2, k]:
                    acc[2, k] = x
                if x > acc[3, k]:
                    acc[3, k] = x
            n += 1
            e = r
            vline = True
        elif (q + 1 < size and buf[q] == 118 and buf[q + 1] == 110
              and (q + 2 == size or buf[q + 2] <= 32)):
            vline = True
        elif (q + 5 < size and buf[q] == 109 and buf[q + 1] == 116 and buf[q + 2] == 108
              and buf[q + 3] == 108 and buf[q + 4] == 105 and buf[q + 5] == 98
              and (q + 6 == size or buf[q + 6] <= 32)):  # an mtllib line
            e = _line_end(buf, q, size)
            if nlib < libs.shape[0]:
                libs[nlib, 0] = q + 6
                libs[nlib, 1] = e
            nlib += 1
        e = _line_end(buf, e, size)
        if vline:
            vend = e + 1 if e < size else size
        p = _past_face_lines(buf, e + 1, size)
    return n, vend, nlib, True


@_jit
def _vertex_end(buf):
    """The end of the last ``v``/``vn`` line (after its newline), 0 if none (the general
    path's; the fast track finds it in its own pass)."""
    buf = borrow(buf)
    size = buf.size
    vend = 0
    p = 0
    while p < size:
        q = p
        if buf[q] == 32 or buf[q] == 9:
            while q < size and buf[q] <= 32 and buf[q] != 10:
                q += 1
        kind = q < size and buf[q] == 118 and (
            q + 1 == size or buf[q + 1] <= 32
            or (buf[q + 1] == 110 and (q + 2 == size or buf[q + 2] <= 32)))
        e = _line_end(buf, q, size)
        if kind:
            vend = e + 1 if e < size else size
        p = _past_face_lines(buf, e + 1, size)  # face lines end no vertex
    return vend


@dataclass(frozen=True, eq=False)
class ObjTrackStats:
    """Vertex statistics of one OBJ frame (the root track's inputs, spec "Terms: Root")."""

    count: int  # number of ``v`` lines
    sum: np.ndarray  # (3,) sum of x y z
    mean: np.ndarray  # (3,) sum / count (NaN without vertices)
    min: np.ndarray  # (3,) (NaN without vertices)
    max: np.ndarray  # (3,)
    finite: bool  # every coordinate finite
    vertex_end: int  # byte offset just after the last ``v``/``vn`` line (0: none)
    #: the text after ``mtllib`` of each such line, stripped (None: not gathered)
    mtllibs: tuple[str, ...] | None = None


def obj_track_stats(path: Path, data: bytes | None = None) -> ObjTrackStats:
    """Count, sum, mean, min and max of the vertex positions of an OBJ frame in one pass
    over its text, without building the (V, 3) array (``data``: the file's bytes when
    already read), ``vertex_end``, where the text after the last ``v``/``vn`` line starts
    (a rewrite can copy it unchanged), and the texts of its ``mtllib`` lines (same pass;
    None when the frame takes the general path or has more than 8 of them).

    Values are those of :func:`read_obj_vertices` (``float(text)``); min and max equal its
    ``min(axis=0)``/``max(axis=0)``. The sum is compensated (Neumaier, in file order): the
    mean is the exact one to about an ulp, so it equals ``read_obj_vertices(path).mean(
    axis=0)`` only to numpy's own summation error (another order; ~1e-13 relative at 1e5
    vertices), not bit for bit. A token outside the kernel (nan,
    inf, too many digits) sends the frame through :func:`read_obj_vertices` and numpy
    (``finite`` False when a coordinate is not finite); errors name the file and line."""
    path = Path(path)
    buf = _view(_read_bytes(path) if data is None else data)
    _check_text(buf, path)
    acc = np.zeros((4, 3))
    acc[2], acc[3] = np.inf, -np.inf
    libs = np.zeros((8, 2), np.int64)
    n, vend, nlib, ok = _track_kernel(buf, dtext.P10, acc, libs)
    if ok:
        with np.errstate(all="ignore"):
            total = acc[0] + acc[1]
            mean = total / n if n else np.full(3, np.nan)
        lo, hi = (acc[2], acc[3]) if n else (np.full(3, np.nan), np.full(3, np.nan))
        names = None
        if nlib <= libs.shape[0]:
            names = tuple(buf[a:b].tobytes().decode("utf-8", errors="surrogateescape").strip()
                          for a, b in libs[:nlib].tolist())
        return ObjTrackStats(int(n), total, mean, lo.copy(), hi.copy(), True, int(vend),
                             names)
    v = _read_vertices_buf(buf, path)
    with np.errstate(all="ignore"):
        if v.shape[0]:
            stats = (v.sum(axis=0), v.mean(axis=0), v.min(axis=0), v.max(axis=0))
        else:
            stats = (np.zeros(3),) + (np.full(3, np.nan),) * 3
    return ObjTrackStats(int(v.shape[0]), *stats, bool(np.isfinite(v).all()),
                         int(_vertex_end(buf)))


@_inline
def _parse_int(buf, p, e):
    """Signed integer at buf[p:e] up to a '/' or the end: (value, next position, ok)."""
    neg = False
    if p < e and (buf[p] == 45 or buf[p] == 43):
        neg = buf[p] == 45
        p += 1
    v = 0
    nd = 0
    while p < e and 48 <= buf[p] <= 57:
        if nd < 18:
            v = v * 10 + (buf[p] - 48)
        nd += 1
        p += 1
    return (-v if neg else v), p, nd > 0 and nd < 18


@_jit
def _faces_run(buf, fs, fe, nv_before, nt_before, n_v, n_t, i, m, tri, tuv, cv, ct):
    """:func:`_faces_kernel` from face line ``i`` with ``m`` triangles written: (line, m,
    status, kind); status 0 done, 1 line ``i`` is bad (``kind`` as the kernel's), 2 the
    triangles or 3 the corner scratch are full at line ``i`` (grown by the caller, which
    runs on from that line). No array is rebound in the loop (see :func:`_keyword_run`)."""
    buf, fs, fe, nv_before = borrow(buf), borrow(fs), borrow(fe), borrow(nv_before)
    nt_before, tri, tuv = borrow(nt_before), borrow(tri), borrow(tuv)
    cv, ct = borrow(cv), borrow(ct)
    cap = tri.shape[0]
    while i < fs.size:
        p = fs[i]
        e = fe[i]
        c = 0
        while True:
            while p < e and buf[p] <= 32:
                p += 1
            if p >= e:
                break
            q = p
            while q < e and buf[q] > 32:
                q += 1
            v, r, ok = _parse_int(buf, p, q)
            if not ok or v == 0:
                return i, m, 1, 1
            t = 0
            if r < q and buf[r] == 47:  # '/'
                r += 1
                if r < q and buf[r] != 47:
                    t, r, ok = _parse_int(buf, r, q)
                    if not ok or t == 0:
                        return i, m, 1, 1
                if r < q and buf[r] == 47:  # '/normal': skipped
                    r = q
            if r != q:
                return i, m, 1, 1
            vi = nv_before[i] + v if v < 0 else v - 1
            ti = -1
            if t != 0:
                ti = nt_before[i] + t if t < 0 else t - 1
                if ti < 0 or ti >= n_t:
                    return i, m, 1, 2
            if vi < 0 or vi >= n_v:
                return i, m, 1, 2
            if c == cv.size:
                return i, m, 3, 0
            cv[c] = vi
            ct[c] = ti
            c += 1
            p = q
        if c < 3:
            return i, m, 1, 3
        if m + c - 2 > cap:
            return i, m, 2, 0
        for k in range(1, c - 1):
            tri[m, 0] = cv[0]
            tri[m, 1] = cv[k]
            tri[m, 2] = cv[k + 1]
            tuv[m, 0] = ct[0]
            tuv[m, 1] = ct[k]
            tuv[m, 2] = ct[k + 1]
            m += 1
        i += 1
    return i, m, 0, 0


@_jit
def _faces_kernel(buf, fs, fe, nv_before, nt_before, n_v, n_t):
    """Fan triangles of the ``f`` lines [fs, fe): vertex indices (0-based, negatives
    resolved against the vertices read so far) and the matching ``vt`` indices (-1: none).
    Returns (tri, tri_uv, bad line index or -1, kind: 1 syntax, 2 out of range, 3 short)."""
    cap = 2 * fs.size + 16
    tri = np.empty((cap, 3), np.int32)
    tuv = np.empty((cap, 3), np.int32)
    cv = np.empty(64, np.int64)
    ct = np.empty(64, np.int64)
    i = 0
    m = 0
    while True:
        i, m, status, kind = _faces_run(buf, fs, fe, nv_before, nt_before, n_v, n_t, i, m,
                                        tri, tuv, cv, ct)
        if status == 0:
            return tri[:m], tuv[:m], -1, 0
        if status == 1:
            return tri[:0], tuv[:0], i, kind
        if status == 2:  # more triangles than room: twice the room
            cap = 2 * cap
            t2 = np.empty((cap, 3), np.int32)
            u2 = np.empty((cap, 3), np.int32)
            t2[:m] = tri[:m]
            u2[:m] = tuv[:m]
            tri, tuv = t2, u2
        else:  # a polygon with more corners than the scratch holds
            cv = np.empty(2 * cv.size, np.int64)
            ct = np.empty(2 * ct.size, np.int64)


def read_obj_mesh(
    path: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """A whole OBJ frame: positions (V, 3) float64, fan-triangulated faces (F, 3) int32
    (0-based; negative indices resolved), per-vertex colours (V, 3) float64 in [0, 1] or
    None, per-vertex UVs (V, 2) float64 or None.

    Colours are the 4th-6th numbers of ``v`` lines when every ``v`` line has them (values
    above 1 are taken as 0-255). UVs come from the faces' ``v/vt`` corners (a vertex used
    with several ``vt``, a seam, keeps the last). InputError naming the file and line for a
    malformed vertex or face line or a face index out of range."""
    path = Path(path)
    buf = _view(_read_bytes(path))
    _check_text(buf, path)
    vs, ve = _lines(buf, b"v")
    ts, tl = dtext.line_tokens(buf, vs, ve, (0, 1, 2, 3, 4, 5))
    short = np.flatnonzero((tl[:, :3] == 0).any(axis=1))
    if short.size:
        raise InputError("vertex line with fewer than three coordinates", file=path,
                         where=f"line {_line_number(buf, int(vs[short[0]]))}")
    value, bad = dtext.parse_floats(buf, ts[:, :3], tl[:, :3])
    _raise_bad(buf, bad, ts[:, :3], tl[:, :3], path)
    pos = value.reshape(-1, 3)
    colours = None
    if vs.size and bool((tl[:, 3:] > 0).all()):
        cval, cbad = dtext.parse_floats(buf, ts[:, 3:], tl[:, 3:])
        if not cbad.any():
            colours = cval.reshape(-1, 3)
            if colours.max(initial=0.0) > 1.0:
                colours = colours / 255.0
    uvs = None
    ts_, te_ = _lines(buf, b"vt")
    uv_all = np.zeros((0, 2))
    if ts_.size:
        us, ul = dtext.line_tokens(buf, ts_, te_, (0, 1))
        ul = np.where(ul == 0, 0, ul)
        uval, ubad = dtext.parse_floats(buf, us, ul)
        uval[ul.ravel() == 0] = 0.0
        if ubad.any() and not (ul.ravel()[ubad] == 0).all():
            k = int(np.flatnonzero(ubad & (ul.ravel() > 0))[0])
            raise InputError("texture coordinate is not a number", file=path,
                             where=f"line {_line_number(buf, int(us.ravel()[k]))}")
        uv_all = uval.reshape(-1, 2)
    fs, fe = _lines(buf, b"f")
    nv_before = np.searchsorted(vs, fs).astype(np.int64)
    nt_before = np.searchsorted(ts_, fs).astype(np.int64)
    tri, tuv, bad_line, kind = _faces_kernel(buf, fs, fe, nv_before, nt_before, pos.shape[0],
                                             uv_all.shape[0])
    if bad_line >= 0:
        what = {1: "face corner is not a vertex index (v, v/vt, v//vn or v/vt/vn)",
                2: "face refers to a vertex or texture coordinate that does not exist",
                3: "face with fewer than three corners"}[kind]
        raise InputError(what, file=path, where=f"line {_line_number(buf, int(fs[bad_line]))}")
    if uv_all.shape[0] and tri.size and (tuv >= 0).any():
        uvs = np.zeros((pos.shape[0], 2))
        has = tuv.ravel() >= 0
        uvs[tri.ravel()[has]] = uv_all[tuv.ravel()[has]]
    return pos, tri, colours, uvs


def obj_has_vertices(path: Path, chunk_bytes: int = 1 << 16) -> bool:
    """Cheap check: does the OBJ contain a ``v`` line? Reads the file in chunks until one
    is found (normally within the first chunk). Raises InputError for binary data or an
    unreadable file."""
    pat = re.compile(rb"(?m)^[ \t]*v[ \t]")
    fh = _open_input(path)
    with fh:
        tail = b""
        first = True
        while True:
            try:
                chunk = fh.read(chunk_bytes)
            except OSError as exc:
                raise InputError(f"cannot read the frame ({exc.strerror or exc})",
                                 file=path) from exc
            if first and b"\x00" in chunk[:65536]:
                raise InputError("not an OBJ file (binary data)", file=path)
            first = False
            if not chunk:
                return False
            buf = tail + chunk
            if pat.search(buf):
                return True
            cut = buf.rfind(b"\n")
            tail = buf[cut:] if cut >= 0 else buf[-4096:]


# ---------------------------------------------------------------- translate


def translate_obj_bytes(
    data: bytes, src: Path, offset: Offset, yaw: float = 0.0, up: int = 1,
    digits: tuple[int, int] | None = None,
) -> np.ndarray | bytes:
    """The bytes of OBJ ``data`` (read from ``src``, named in errors) moved by ``offset``
    and turned by ``yaw`` about ``up`` (see :func:`translate_obj`); ``digits``: the
    significant digits of the frame's numbers (:func:`frame_digits`; None: of ``data``)."""
    yaw, up = check_turn(yaw, up)
    o = check_offset(offset)
    buf = _view(data)
    _check_text(buf, src)
    if yaw != 0.0:
        return _turned(buf, src, o, yaw, up, digits)
    if o == (0.0, 0.0, 0.0):
        return data
    uniq, oidx = np.unique(np.array(o), return_inverse=True)
    table = dtext.offset_table(uniq)
    if not table[-1].any():
        moved = np.array([c != 0.0 for c in o])
        for extra in (buf.size // 4, 4 * buf.size):
            out = np.empty(buf.size + extra + 4096, np.uint8)
            n, ok = _fast_translate(buf, moved, oidx.astype(np.int64),
                                    *table[:-1], out)
            if ok:
                return out[:n]
    ts, tl = _keyword_spans(buf, src)
    if ts.shape[0] == 0:
        return data
    axes = [a for a in range(3) if o[a] != 0.0]
    t_s = np.ascontiguousarray(ts[:, axes]).ravel()  # file order: line-major, axis-minor
    t_l = np.ascontiguousarray(tl[:, axes]).ravel()
    offs = np.tile(np.array([o[a] for a in axes]), ts.shape[0])
    texts, bad = dtext.moved_texts(buf, t_s, t_l, offs)
    _raise_bad(buf, bad, t_s, t_l, src)
    return dtext.splice(buf, buf.size, t_s, t_l, texts)


def translate_obj(src: Path, dst: Path, offset: Offset, yaw: float = 0.0, up: int = 1, *,
                  tail: Tail | None = None) -> None:
    """Write ``src`` moved by ``offset`` (file units) to ``dst``, atomically (spec, step 6
    "Apply to the 3D video").

    Only the first three numbers of ``v`` lines change (exact decimal sum, see the module
    docstring); a coordinate whose offset is 0 keeps its text; all other bytes are copied. A
    zero offset copies the file unchanged. Raises InputError (naming ``src``) for unreadable
    or malformed input and OutputError when ``dst`` cannot be written.

    ``yaw`` (radians) != 0: first turn about axis ``up`` through the file's origin, p' =
    yaw_matrix(yaw, up) @ p + offset, and turn the ``vn`` normals by the same matrix (module
    docstring); ``yaw == 0`` is the plain translate above, byte for byte.

    ``tail``: where the root-track read found the last ``v``/``vn`` line's end
    (:class:`kinesync.io.files.Tail`); only the bytes before it are read and rewritten, the
    rest (the faces) is copied by the kernel. The output is the same byte for byte; a file
    changed since (size, modification time) is read whole."""
    y, u = check_turn(yaw, up)
    src, dst = Path(src), Path(dst)
    if y == 0.0 and check_offset(offset) == (0.0, 0.0, 0.0):
        if not src.is_file():
            _read_bytes(src)  # raises the right InputError
        _atomic_copy(src, dst)
        return
    head = _read_head(src, tail) if tail is not None else None
    if head is not None and tail is not None:
        data = head
        rest: list = [_FileRange(src, tail.start, tail.size - tail.start)]
    else:
        data, rest = _read_bytes(src), []
    if y != 0.0 and len(data) > 2 * TURN_BLOCK_BYTES:
        _atomic_write_parts(dst, itertools.chain(_turned_blocks(data, src, offset, y, u), rest))
        return
    _atomic_write(dst, translate_obj_bytes(data, src, offset, y, u), *rest)


#: Text per block of a turned rewrite. Turning writes every vertex anew, and its temporaries
#: (token spans, float64 values, their texts) are several times the text they come from;
#: taken block by block (a turn is line-local) and streamed to the file, a frame's rewrite
#: needs the frame plus a few blocks of memory, whatever the frame's size.
TURN_BLOCK_BYTES = 1 << 22


def _line_blocks(data: bytes, block: int) -> list[tuple[int, int]]:
    """(start, end) of consecutive pieces of ``data`` of about ``block`` bytes, each ending
    after a newline (the last at the end of the data)."""
    out, start, n = [], 0, len(data)
    while start < n:
        cut = data.find(b"\n", min(start + block, n - 1))
        end = n if cut < 0 else cut + 1
        out.append((start, end))
        start = end
    return out


def _turned_blocks(data: bytes, src: Path, offset: Offset, yaw: float, up: int):
    """The turned rewrite of ``data`` block by block (see :data:`TURN_BLOCK_BYTES`); a bad
    line is reported from the whole frame, so its message names the frame's line number."""
    whole = memoryview(data)
    digits = frame_digits(_view(data))   # the frame's, for every block alike
    for a, b in _line_blocks(data, TURN_BLOCK_BYTES):
        try:
            yield translate_obj_bytes(whole[a:b], src, offset, yaw, up,  # type: ignore[arg-type]
                                      digits)
        except InputError:
            translate_obj_bytes(data, src, offset, yaw, up)  # raises with the frame's line
            raise


def _turned(buf: np.ndarray, src: Path, o: tuple[float, float, float], yaw: float,
            up: int, digits: tuple[int, int] | None = None) -> np.ndarray:
    r = yaw_matrix(yaw, up)
    if digits is None:
        digits = frame_digits(buf)
    out = _fast_turned(buf, src, o, r, up, digits)
    if out is not None:
        return out
    return _turned_general(buf, src, o, r, up, digits)


def frame_digits(buf: np.ndarray) -> tuple[int, int]:
    """The most significant digits of any ``v`` line's three numbers, and of any ``vn``
    line's, in the frame ``buf`` (at least :data:`MIN_DIGITS`, :func:`carried_digits`): the
    precision its writer gave them, which the turned numbers carry (the samba's 6, not
    float64's 17)."""
    sv, sn = _frame_digits_kernel(buf)
    return carried_digits(int(sv)), carried_digits(int(sn))


@_jit
def _frame_digits_kernel(buf):
    buf = borrow(buf)
    size = buf.size
    sv = 0
    sn = 0
    p = 0
    while p < size:
        q = p
        while q < size and (buf[q] == 32 or buf[q] == 9):
            q += 1
        kind = 0
        if q < size and buf[q] == 118:
            if q + 1 == size or buf[q + 1] <= 32:
                kind = 1
            elif buf[q + 1] == 110 and (q + 2 == size or buf[q + 2] <= 32):
                kind = 2
        r = q
        if kind:
            r = q + kind
            for _k in range(3):
                while r < size and buf[r] <= 32 and buf[r] != 10:
                    r += 1
                if r >= size or buf[r] == 10:
                    break
                s0 = r
                while r < size and buf[r] > 32:
                    r += 1
                d = fltx.sig_digits(buf, s0, r)
                if kind == 1:
                    if d > sv:
                        sv = d
                elif d > sn:
                    sn = d
        while r < size and buf[r] != 10:
            r += 1
        p = r + 1
    return sv, sn


def _fast_turned(buf: np.ndarray, src: Path, o: tuple[float, float, float], r: np.ndarray,
                 up: int, digits: tuple[int, int] = (0, 0)) -> np.ndarray | None:
    """The turn by the one-pass kernel :func:`_fast_turn`; the lines it left out get their
    tokens from the general path (:func:`rigid.turned_texts`, which also names a bad
    token). None when the general path must take the whole buffer."""
    a, b = (up + 1) % 3, (up + 2) % 3
    table = dtext.offset_table(np.array([o[up]]))
    if table[-1][0]:
        return None
    size = buf.size
    mcap = min(size // 8 + 1, 1 << 16)
    pl_ts = np.empty((mcap, 3), np.int64)
    pl_tl = np.empty((mcap, 3), np.int64)
    pl_pos = np.empty((mcap, 3), np.int64)
    pl_kind = np.empty(mcap, np.int8)
    # a turned token takes at most 24 bytes, a v line at least 8 (its 3 tokens 3 of them)
    for cap in (2 * size + 4096, 12 * size + 4096):
        out = np.empty(cap, np.uint8)
        w, status, m = _fast_turn(
            buf, r, up, o[a], o[b], o[up] != 0.0, 0, *table[:-1], dtext.P10,
            fltx._I10, out, pl_ts, pl_tl, pl_pos, pl_kind, digits[0], digits[1])
        if status != 2:
            break
    if status != 0:
        return None
    out = out[:w]
    if m == 0:
        return out
    pos: list[np.ndarray] = []
    texts: list[dtext.Texts] = []
    for kind, oo, what in ((1, o, "vertex coordinate"), (2, (0.0, 0.0, 0.0), "normal component")):
        sig = digits[kind - 1]
        sel = np.flatnonzero(pl_kind[:m] == kind)
        if sel.size == 0:
            continue

        def bad(bad: np.ndarray, ts: np.ndarray, tl: np.ndarray, what: str = what) -> None:
            _raise_bad(buf, bad, ts, tl, src, what)

        p = pl_pos[sel]
        groups = turned_texts(buf, pl_ts[sel], pl_tl[sel], r, up, oo, bad, sig)
        for g, where in zip(groups, (p[:, [a, b]].ravel(), p[:, up]), strict=False):
            keep = where >= 0
            text, t_s, t_l = g[2]
            pos.append(where[keep])
            texts.append((text, t_s[keep], t_l[keep]))
    at = np.concatenate(pos)
    return dtext.splice(out, w, at, np.zeros(at.size, np.int64), dtext.concat_texts(texts))


def _turned_general(buf: np.ndarray, src: Path, o: tuple[float, float, float],
                    r: np.ndarray, up: int, digits: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The turn by span tables (the reference of :func:`_fast_turned`; it names the line of
    a short or bad vertex/normal line)."""
    vs, vl, ns, nl, ok = _fast_spans(buf)
    if not ok:  # a short line: the general scan names it
        vs, vl = _keyword_spans(buf, src)
        ns, nl = _keyword_spans(buf, src, b"vn", "normal line with fewer than three components")

    def bad_v(bad: np.ndarray, ts: np.ndarray, tl: np.ndarray) -> None:
        _raise_bad(buf, bad, ts, tl, src)

    def bad_n(bad: np.ndarray, ts: np.ndarray, tl: np.ndarray) -> None:
        _raise_bad(buf, bad, ts, tl, src, "normal component")

    groups = turned_texts(buf, vs, vl, r, up, o, bad_v, digits[0])
    groups += turned_texts(buf, ns, nl, r, up, (0.0, 0.0, 0.0), bad_n, digits[1])
    return splice_groups(buf, buf.size, groups)


def keyword_lines(data: bytes, keyword: bytes) -> list[tuple[int, int]]:
    """(start after the keyword, end of line) of every line of ``data`` whose first token
    is ``keyword`` (e.g. ``b"mtllib"``): one numba pass that releases the GIL, so frames
    can be scanned in parallel threads."""
    s, e = _lines(_view(data), keyword)
    return list(zip(s.tolist(), e.tolist(), strict=True))
