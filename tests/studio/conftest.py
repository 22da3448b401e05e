"""Fixtures of the studio tests: the CMU handshake (18_01 / 19_01) as a separately captured
pair (``kinesync make-benchmark``, B turned, shifted and retimed), in a hand-written scene
with comments that only has its first and last keyframe (what a user starts from)."""

from __future__ import annotations

import http.client
import json
import shutil
from pathlib import Path

import pytest

SCENE = """\
# The CMU handshake, authored in the studio (comments must survive a save).
[scene]
up = "y"            # CMU files are Y-up
output_fps = 120    # as the capture

[[performers]]
name = "A"
bvh = "A.bvh"       # subject 18
units = "cmu"
keyframes = [0, 302]   # first and last frame

[[performers]]
name = "B"
bvh = "B.bvh"       # subject 19, captured "separately"
units = "cmu"
keyframes = [0, 290]

# where B should be relative to A at the end
[[relations]]
keyframe = 2
offset = [0.05, 0.0, -1.0]   # metres
"""


@pytest.fixture(scope="session")
def handshake_inputs(built_once, data_dir) -> Path:
    from kinesync.cli import main

    def build(folder: Path) -> None:
        d = data_dir / "cmu" / "interaction_18_19"
        assert main(["make-benchmark", str(d / "18_01.bvh"), str(d / "19_01.bvh"), "--seed",
                     "1", "--out", str(folder / "bm"), "--trim-first", "1"]) == 0

    return built_once("handshake", build) / "bm"


@pytest.fixture
def handshake(handshake_inputs, tmp_path) -> Path:
    """A private copy: scene.toml (the text above) beside A.bvh and B.bvh."""
    dst = tmp_path / "handshake"
    dst.mkdir()
    for f in ("A.bvh", "B.bvh"):
        shutil.copy(handshake_inputs / f, dst / f)
    (dst / "scene.toml").write_text(SCENE, encoding="utf-8")
    return dst / "scene.toml"


class Client:
    def __init__(self, url: str) -> None:
        rest = url.split("//", 1)[1]
        self.hostport, q = rest.split("/", 1)
        self.token = q.split("token=", 1)[1]
        self.port = int(self.hostport.split(":")[1])

    def call(self, method: str, path: str, body=None, token: bool = True,
             headers: dict | None = None) -> tuple[int, dict | bytes]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        h = {"Host": self.hostport, **(headers or {})}
        if token:
            h["X-Kinesync-Token"] = self.token
        data = None if body is None else json.dumps(body).encode()
        if data is not None:
            h["Content-Type"] = "application/json"
        conn.request(method, path, body=data, headers=h)
        r = conn.getresponse()
        raw = r.read()
        conn.close()
        if r.getheader("Content-Type", "").startswith("application/json"):
            return r.status, json.loads(raw)
        return r.status, raw


@pytest.fixture
def studio_client():
    """The test client of a studio URL (``studio_client(url).call(method, path, body)``)."""
    return Client
