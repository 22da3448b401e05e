"""Browser viewer of a result folder: the composed scene before and after the edit.

``kinesync view result/`` serves a three.js page (vendored, no network needed) on loopback;
``kinesync view result/ --export scene.html`` writes one self-contained HTML file.
Public API: :func:`load_scene_data`, :func:`serve`, :func:`start_server`, :func:`export_html`
(the ``view`` command's arguments are parsed in :mod:`kinesync.cli`).
"""

from __future__ import annotations

from kinesync.viewer.scene_data import INLINE_FLOATS, load_scene_data
from kinesync.viewer.server import export_html, serve, start_server

__all__ = ["INLINE_FLOATS", "export_html", "load_scene_data", "serve", "start_server"]

