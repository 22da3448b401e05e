"""``io/`` is codecs: per-file functions only; no module there fans work out, so
none imports the parallel map, its pools, the mesh fan-out or the run value."""

from __future__ import annotations

import ast
from pathlib import Path

import kinesync.io

IO = Path(kinesync.io.__file__).resolve().parent
ABOVE = {"kinesync.parallel", "kinesync.pool", "kinesync.meshjobs", "kinesync.run",
         "kinesync.cluster"}


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (``from kinesync import parallel`` as
    ``kinesync.parallel``; relative imports resolved from kinesync.io)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = ["kinesync", "io"][: max(0, 2 - node.level + 1)]
                base = ".".join([*pkg, *([base] if base else [])])
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return out


def test_no_io_module_imports_the_fan_out() -> None:
    found = {p.name: sorted(_imports(p) & ABOVE) for p in sorted(IO.glob("*.py"))}
    assert len(found) > 5
    assert {name: mods for name, mods in found.items() if mods} == {}


def test_the_check_sees_an_import_of_the_map(tmp_path: Path) -> None:
    for text in ("from kinesync import parallel\n", "from .. import pool\n",
                 "import kinesync.meshjobs\n", "from ..run import Run\n"):
        f = tmp_path / "m.py"
        f.write_text(text)
        assert _imports(f) & ABOVE, text
