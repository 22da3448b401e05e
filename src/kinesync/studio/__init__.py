"""Browser studio: author a scene (keyframes, relations) and recompose it live.

``kinesync studio scene.toml`` serves a page on 127.0.0.1 built on the viewer's drawing code;
the page talks to :mod:`kinesync.studio.server`'s JSON API; :class:`Session` holds the scene,
validates it as the CLI does, composes it with :func:`kinesync.compose` and saves it with
its comments and layout kept.
"""

from __future__ import annotations

from .server import serve, start_server
from .session import Session

__all__ = ["Session", "serve", "start_server"]
