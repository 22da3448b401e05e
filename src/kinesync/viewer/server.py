"""Serve a result folder to the browser viewer, or export it as one self-contained HTML file.

Routes (all GET, served by :mod:`kinesync.web`): ``/`` the page; ``/static/...`` its files
(three.js and Spark vendored in ``static/vendor``); ``/api/scene`` the scene JSON
(:func:`load_scene_data`, with the server's ``topology_session``); ``/api/pos/...``,
``/api/mesh/...`` and ``/api/splat/...`` the streamed frames (:mod:`kinesync.viewer.frames`:
joint positions of takes above the inline frame budget, KMF1 mesh frames, each topology's
faces sent once, KSP1 splat frames).
Errors are JSON ``{"error": "..."}`` naming the file, shown by the page as a banner.
"""

from __future__ import annotations

import base64
import json
import re
import sys
import threading
import webbrowser
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from kinesync.errors import InputError, OutputError
from kinesync.io.files import check_output_file, write_output
from kinesync.viewer.frames import FrameStream, encode_frame, mesh_file
from kinesync.viewer.scene_data import SceneArrays, load_view
from kinesync.web import (
    TYPES,
    HTTPError,
    Request,
    Response,
    Route,
    Site,
    WebServer,
    is_loopback,
    static_route,
)

__all__ = ["encode_frame", "export_html", "read_export", "serve", "start_server"]

STATIC = Path(__file__).resolve().parent / "static"
#: the export inlines mesh frames up to this many deflated bytes in all (base64 adds a third).
EXPORT_MESH_BYTES = 24_000_000
_IMPORTMAP_DEV = ('{"imports": {"three": "./static/vendor/three/three.module.min.js", '
                  '"three/addons/OrbitControls.js": "./static/vendor/three/OrbitControls.js", '
                  '"@sparkjsdev/spark": "./static/vendor/spark/spark.module.min.js"}}')


def _routes(data: dict[str, Any], arrays: SceneArrays) -> list[Route]:
    """The viewer's route table (all GET): the page, its static files, the scene data, the
    streamed frames (:class:`~kinesync.viewer.frames.FrameStream`)."""
    stream = FrameStream(lambda: arrays)
    scene_json = json.dumps({**data, "topology_session": stream.session}).encode("utf-8")

    def page(req: Request) -> Response:
        return Response(200, (STATIC / "index.html").read_bytes(), TYPES[".html"])

    return [
        Route("GET", "/", page),
        Route("GET", "/index.html", page),
        Route("GET", "/favicon.ico", lambda req: Response(204, b"", "image/x-icon")),
        static_route(STATIC),
        Route("GET", "/api/scene", lambda req: Response(200, scene_json, "application/json")),
        *sound_routes(lambda mode: _sound_file(arrays, mode)),
        *stream.routes(),
    ]


def _sound_file(arrays: SceneArrays, mode: str) -> bytes:
    """The bytes of a view's mix, read from the result folder (its size bounded)."""
    from kinesync.io.files import read_bytes

    path = arrays.sound.get(mode)
    if path is None:
        raise HTTPError(404, "this result has no sound")
    return read_bytes(path, "sound", "sound")


def sound_routes(wav_of: Callable[[str], bytes]) -> list[Route]:
    """``GET /api/sound/after`` and ``/api/sound/before``: the mix of the composition and of
    the unedited takes (WAV), as ``wav_of(mode)`` gives it."""
    def one(mode: str) -> Callable[[Request], Response]:
        return lambda req: Response(200, wav_of(mode), "audio/wav")

    return [Route("GET", f"/api/sound/{m}", one(m)) for m in ("after", "before")]


def start_server(result_dir: Path, host: str = "127.0.0.1",
                 port: int = 0) -> tuple[str, Callable[[], None]]:
    """Serve ``result_dir`` in a background thread; returns ``(url, stop)``.

    Raises InputError (bad result folder) before binding, OutputError when the port is taken.
    """
    data, arrays = load_view(Path(result_dir))
    site = Site("viewer", _routes(data, arrays), host_refused=(
        "this viewer answers only on its own address (Host header refused: DNS rebinding "
        "protection)"))
    httpd = WebServer(site, host, port)
    return httpd.url, httpd.start()


def _block() -> None:
    """Wait until Ctrl-C (a function so that tests can replace it)."""
    threading.Event().wait()


def serve(result_dir: Path, host: str = "127.0.0.1", port: int = 0,
          open_browser: bool = False) -> None:
    """Serve the viewer until Ctrl-C; prints the address (and a warning off loopback).
    Ctrl-C stops the server and goes on as KeyboardInterrupt (``kinesync view`` exits 130,
    as every command interrupted)."""
    url, stop = start_server(result_dir, host, port)
    if not is_loopback(host):
        print(f"warning: listening on {host}, not loopback: anyone who can reach this machine "
              f"on the network can see this scene", file=sys.stderr, flush=True)
    print(f"kinesync viewer for {Path(result_dir)} at {url}  (Ctrl-C to stop)", flush=True)
    if open_browser:
        webbrowser.open(url)
    try:
        _block()
    finally:
        stop()


def _data_url(text: str) -> str:
    return "data:text/javascript;base64," + base64.b64encode(text.encode()).decode("ascii")


def _inline_meshes(data: dict[str, Any], arrays: SceneArrays,
                   progress: Callable[[str, int, int], None] | None = None) -> None:
    """Put mesh frames into the data: KMF1 frames, deflated, base64; each distinct face list
    once (``topologies``); a splat performer's frames as the live server's KSP1 frames
    (:func:`~kinesync.viewer.frames.splat_frame`), deflated, base64. Over
    :data:`EXPORT_MESH_BYTES` (all mesh performers together) every k-th shown source frame
    is kept, and the page says so."""
    from .frames import splat_frame
    from .meshframe import after_to_before, delta_faces, encode, frame_parts

    perfs = [p for p in data["performers"] if p.get("mesh")]
    budget = EXPORT_MESH_BYTES // max(1, len(perfs))
    for p in perfs:
        name = p["name"]
        m = p["mesh"]
        info = arrays.mesh[name]
        frames = {"after": sorted({s for s in m["after"] if s is not None}),
                  "before": sorted({s for s in m["before"] if s is not None})}
        topo_ids: dict[str, int] = {}
        topologies: dict[str, str] = {}
        topo_bits: dict[str, int] = {}
        splat = bool(m.get("splat"))
        what = "splat" if splat else "mesh"

        def one(mode: str, s: int) -> tuple[bytes, int]:
            path, off, yaw = mesh_file(arrays, name, mode, s)  # noqa: B023
            if splat:  # noqa: B023
                ksp = splat_frame(path, info.metres_per_unit, off, arrays.up, yaw)  # noqa: B023
                return zlib.compress(ksp, 6), 0
            f = frame_parts(path, info.metres_per_unit, off, arrays.up, yaw)  # noqa: B023
            v, c, t, key = f.positions, f.colours, f.faces, f.topology
            if key not in topo_ids:  # noqa: B023
                topo_ids[key] = len(topo_ids)  # noqa: B023
                topologies[str(topo_ids[key])] = base64.b64encode(  # noqa: B023
                    zlib.compress(delta_faces(t, len(v)), 6)).decode("ascii")
                topo_bits[str(topo_ids[key])] = 16 if len(v) < 65536 else 32  # noqa: B023
            blob = zlib.compress(encode(v, c, t, topo_ids[key]), 6)  # noqa: B023
            return blob, len(topologies[str(topo_ids[key])]) * 3 // 4  # noqa: B023

        # size of a frame (and its faces, in case every frame has its own) from the first ones
        est = 0
        shown = set(frames["after"])
        for mode, fr in frames.items():
            n = len(fr) if mode == "after" else sum(1 for s in fr if s not in shown)
            if fr and n:
                try:
                    blob, faces = one(mode, fr[0])
                    n_topo = len(topo_ids)
                    if len(fr) > 1:
                        one(mode, fr[len(fr) // 2])
                    # faces once when the sequence repeats them, else with every frame
                    est += len(blob) * n + faces * (n if len(topo_ids) > n_topo else 1)
                except (FileNotFoundError, InputError, OSError):
                    pass
        stride = max(1, -(-est // budget)) if est else 1
        inline: dict[str, dict[str, str]] = {"after": {}, "before": {}}
        missing: list[str] = []
        not_read: list[str] = []
        # a before frame whose source frame the edit also shows: the edited frame, moved
        kept_after = set(frames["after"][::stride])
        moved = {str(s): after_to_before(info.after_yaw_deg, info.after_offset_m[s],
                                         info.before_yaw_deg, info.before_offset_m, arrays.up
                                         ).round(9).reshape(-1).tolist()
                 for s in frames["before"][::stride] if s in kept_after}
        todo = sum(len(fr[::stride]) for fr in frames.values()) - len(moved)
        done = 0
        for mode, fr in frames.items():
            for s in fr[::stride]:
                if mode == "before" and str(s) in moved:
                    continue
                if progress:
                    progress(f"{what} frames of {name}", done, todo)
                done += 1
                try:
                    inline[mode][str(s)] = base64.b64encode(one(mode, s)[0]).decode("ascii")
                except FileNotFoundError as e:
                    missing.append(str(e.filename or e))
                    if mode == "after":
                        kept_after.discard(s)
                except InputError as e:
                    if mode == "after":
                        raise
                    not_read.append(str(e))   # an input frame not the one the edit read
        m["before_from_after"] = {k: v for k, v in moved.items() if k in inline["after"]}
        if progress:
            progress(f"{what} frames of {name}", done, todo)
        m["inline"] = inline
        m["inline_stride"] = stride
        m["topologies"] = topologies  # id -> deflated, delta-coded face list
        m["topology_bits"] = topo_bits
        m["compressed"] = "deflate"
        if stride > 1:
            kept = sum(len(v) for v in inline.values()) + len(m["before_from_after"])
            total = sum(len(fr) for fr in frames.values())
            data["warnings"].append(
                f"performer '{name}': this file holds 1 {what} frame in {stride} ({kept} of "
                f"{total}) to stay under {EXPORT_MESH_BYTES // 1_000_000} MB; the page shows "
                f"the nearest one kept. 'kinesync view' (the live viewer) shows every frame")
        if missing:
            data["warnings"].append(f"performer '{name}': {len(missing)} {what} frame file(s) "
                                    f"missing from the export, e.g. {missing[0]}")
        if not_read:
            data["warnings"].append(f"performer '{name}': {len(not_read)} unedited {what} "
                                    f"frame(s) left out of the export: {not_read[0]}")


#: the export inlines the two mixes (FLAC) up to this many bytes together (base64 adds a
#: third); over it they go at a lower rate, then in mono, else they are left out (said).
EXPORT_SOUND_BYTES = 8_000_000
#: (rate at most, channels at most) the export tries in turn to fit the sound's budget
_SOUND_STEPS = ((None, None), (None, 1), (22_050, 1), (16_000, 1), (8_000, 1))


def _inline_sound(data: dict[str, Any], arrays: SceneArrays) -> None:
    """Put the two mixes into the page as FLAC ``data:`` URLs, within
    :data:`EXPORT_SOUND_BYTES` (:data:`_SOUND_STEPS`: the full rate and channels first);
    when even the smallest does not fit, the page has no sound and says so."""
    from fractions import Fraction

    from scipy.signal import resample_poly

    from kinesync.io.sound import encode, read_sound

    if "sound" not in data:
        return
    mixes = {m: read_sound(arrays.sound[m]) for m in ("after", "before")}
    seconds = max(len(x) / info.rate for x, info in mixes.values())
    for top, chans in _SOUND_STEPS:
        blobs = {}
        for m, (x, info) in mixes.items():
            rate = info.rate if top is None else min(top, info.rate)
            y = x if chans is None or x.shape[1] <= chans else x.mean(axis=1, keepdims=True)
            if rate != info.rate:
                r = Fraction(rate, info.rate).limit_denominator(10_000)
                y = resample_poly(y.astype(np.float64), r.numerator, r.denominator, axis=0)
                y = np.clip(y, -1.0, 1.0)
            blobs[m] = (encode(y, rate, fmt="FLAC"), rate, y.shape[1])
        size = sum(len(b) for b, _, _ in blobs.values())
        if size <= EXPORT_SOUND_BYTES:
            for m, (b, rate, c) in blobs.items():
                data["sound"][m] = {"data": "data:audio/flac;base64,"
                                            + base64.b64encode(b).decode("ascii"),
                                    "rate": rate, "channels": c, "bytes": len(b)}
            (x0, info0) = mixes["after"]
            if blobs["after"][1] != info0.rate or blobs["after"][2] != x0.shape[1]:
                data["warnings"].append(
                    f"this file holds the sound at {blobs['after'][1]} Hz"
                    f"{', mono' if blobs['after'][2] == 1 < x0.shape[1] else ''} to stay "
                    f"under {EXPORT_SOUND_BYTES // 1_000_000} MB; 'kinesync view' plays it "
                    f"as written ({info0.rate} Hz)")
            return
    del data["sound"]
    data["warnings"].append(
        f"this file holds no sound: {seconds:.0f} s of it do not fit in "
        f"{EXPORT_SOUND_BYTES // 1_000_000} MB even at 8 kHz mono; 'kinesync view' plays it, "
        "or listen to scene.wav in the result folder")


def _first_frames(mesh: dict[str, Any]) -> set[tuple[str, int]]:
    """(mode, source frame) of the inline frames the page draws at output frame 0, after and
    before (as ``MeshSource.sourceFrame`` picks them: the kept frame nearest to the one
    shown, the first of ties; a before frame held as a moved edited frame is that one)."""
    inline, moved = mesh["inline"], mesh.get("before_from_after") or {}
    keys = {"after": sorted(int(k) for k in inline["after"]),
            "before": sorted({*map(int, inline["before"]), *map(int, moved)})}
    lists = {"after": mesh["after"][:mesh.get("after_n") or len(mesh["after"])],
             "before": mesh["before"]}
    out: set[tuple[str, int]] = set()
    for mode in ("after", "before"):
        shown = lists[mode]
        if not shown or shown[0] is None or not keys[mode]:
            continue
        s = min(keys[mode], key=lambda k: abs(k - shown[0]))  # noqa: B023
        out.add(("after", s) if mode == "before" and str(s) in moved else (mode, s))
    return out


def _frames_apart(data: dict[str, Any]) -> list[str]:
    """Take the inline mesh frames out of the scene data but for those drawn first: the
    rest become ``<script type="application/octet-stream" id="kmf-P-MODE-S">`` elements
    (base64 of the deflated frame) placed after the page's script, so the page draws its
    first frame while the browser is still reading the rest of a big file."""
    tags: list[str] = []
    for i, p in enumerate(data["performers"]):
        m = p.get("mesh")
        if not m or not m.get("inline"):
            continue
        first = _first_frames(m)
        m["export_id"] = i
        m["inline_keys"] = {mode: sorted(int(k) for k in fr) for mode, fr in m["inline"].items()}
        for mode, fr in m["inline"].items():
            for k in [k for k in fr if (mode, int(k)) not in first]:
                tags.append(f'<script type="application/octet-stream" id="kmf-{i}-{mode}-{k}">'
                            f'{fr.pop(k)}</script>')
    return tags


def read_export(html_file: Path) -> dict[str, Any]:
    """The scene data of a page written by :func:`export_html`, its mesh frames merged back
    into each performer's ``mesh.inline`` (what the page reads, for tests and tools)."""
    text = Path(html_file).read_text(encoding="utf-8")
    m = re.search(r'<script id="kinesync-data" type="application/json">(.*?)</script>', text,
                  re.S)
    if m is None:
        raise InputError("not a page written by 'kinesync view --export'", file=html_file)
    data = json.loads(m.group(1))
    for i, mode, k, b64 in re.findall(
            r'<script type="application/octet-stream" id="kmf-(\d+)-(after|before)-(\d+)">'
            r'([^<]*)</script>', text):
        data["performers"][int(i)]["mesh"]["inline"][mode][k] = b64
    return data


def export_html(result_dir: Path, out_file: Path,
                progress: Callable[[str, int, int], None] | None = None, *,
                force: bool = False) -> Path:
    """Write one self-contained HTML file (three.js, Spark where a splat performer needs it,
    page code and data inlined);
    ``progress(what, done, total)`` is called as mesh frames are encoded. The file goes
    through :func:`kinesync.io.files.write_output` (checked first: never inside the result,
    never a device or folder, an existing file only with ``force``)."""
    out = Path(out_file)
    if out.is_dir():
        raise OutputError(f"{out} is a folder; give the HTML file to write, e.g. {out}/scene.html")
    data, arrays = load_view(Path(result_dir), export=True)  # the folder checked first
    out.parent.mkdir(parents=True, exist_ok=True)
    check_output_file(out, force=force, inputs=[result_dir], where="--export")
    _inline_meshes(data, arrays, progress)
    _inline_sound(data, arrays)
    data["exported"] = True
    rest = _frames_apart(data)
    page = (STATIC / "index.html").read_text(encoding="utf-8")
    three = (STATIC / "vendor" / "three" / "three.module.min.js").read_text(encoding="utf-8")
    orbit = (STATIC / "vendor" / "three" / "OrbitControls.js").read_text(encoding="utf-8")
    viewer = (STATIC / "viewer.js").read_text(encoding="utf-8")
    css = (STATIC / "viewer.css").read_text(encoding="utf-8")
    imports = {"three": _data_url(three), "three/addons/OrbitControls.js": _data_url(orbit)}
    if any((p.get("mesh") or {}).get("splat") for p in data["performers"]):
        # the splat renderer, only where a performer needs it (its WebAssembly and sort
        # worker are inlined in it: nothing is fetched from the network)
        imports["@sparkjsdev/spark"] = _data_url(
            (STATIC / "vendor" / "spark" / "spark.module.min.js").read_text(encoding="utf-8"))
    imap = json.dumps({"imports": imports})
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    repl = {
        _IMPORTMAP_DEV: imap,
        '<link rel="stylesheet" href="./static/viewer.css">': f"<style>\n{css}\n</style>",
        '<script type="module" src="./static/viewer.js"></script>':
            f'<script id="kinesync-data" type="application/json">{blob}</script>\n'
            f'<script type="module" async src="{_data_url(viewer)}"></script>\n'
            + "\n".join(rest),
    }
    for old, new in repl.items():
        if old not in page:
            raise RuntimeError(f"viewer index.html lacks the export marker {old!r}")
        page = page.replace(old, new)
    write_output(out, page.encode("utf-8"), force=force, inputs=[result_dir],
                 where="--export")
    return out
