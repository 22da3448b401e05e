"""MTL material libraries, as far as kinesync reads them: which files an OBJ's ``mtllib``
statement names, and which texture files a library references (``map_Kd``, ``bump``, ...,
options such as ``-s 1 1 1`` skipped), so that the rewrite can place them beside its output.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = ["mtl_textures", "mtllib_refs", "texture_refs"]

_TEX_KEYS = {"bump", "disp", "decal", "refl", "norm"}
#: texture statement options and how many arguments each takes (3: one to three numbers)
_TEX_OPTS = {
    "-blendu": 1,
    "-blendv": 1,
    "-boost": 1,
    "-mm": 2,
    "-o": 3,
    "-s": 3,
    "-t": 3,
    "-texres": 1,
    "-clamp": 1,
    "-bm": 1,
    "-imfchan": 1,
    "-type": 1,
    "-cc": 1,
}


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _texture_name(rest: str) -> str | None:
    """File name of an .mtl texture statement after its keyword, options skipped."""
    toks = rest.split()
    i = 0
    while i < len(toks) and toks[i].startswith("-") and toks[i].lower() in _TEX_OPTS:
        n = _TEX_OPTS[toks[i].lower()]
        i += 1
        if n == 3:  # -o/-s/-t take 1 to 3 numbers
            k = 0
            while k < 3 and i < len(toks) - 1 and _is_number(toks[i]):
                i += 1
                k += 1
        else:
            i += n
    name = " ".join(toks[i:]).strip()
    return name or None


def texture_refs(text: str) -> list[str]:
    """The texture file names an .mtl text references (``map_*``, ``bump``, ``disp``,
    ``decal``, ``refl``, ``norm`` statements), in order, as written (relative to the .mtl)."""
    out = []
    for line in text.splitlines():
        parts = line.strip().split(None, 1)
        if len(parts) == 2:
            key = parts[0].lower()
            if key.startswith("map_") or key in _TEX_KEYS:
                name = _texture_name(parts[1])
                if name:
                    out.append(name)
    return out


def mtl_textures(mtl: Path) -> list[str]:
    """:func:`texture_refs` of the .mtl file (none when it cannot be read)."""
    from kinesync.errors import InputError
    from kinesync.io.files import read_bytes

    try:  # a regular file of bounded size (a FIFO named like the .mtl is never waited on)
        text = read_bytes(Path(mtl), "material", "sidecar").decode("utf-8",
                                                                   errors="surrogateescape")
    except InputError:
        return []
    return texture_refs(text)


def mtllib_refs(folder: Path, texts: Iterable[str]) -> list[str]:
    """The .mtl file names of an OBJ's ``mtllib`` statements (``texts``: what follows the
    keyword on each line): the whole text when ``folder`` holds a file of that name (a name
    with spaces), else its space-separated names."""
    out: list[str] = []
    for rest in texts:
        if rest:
            if (Path(folder) / rest).is_file():
                out.append(rest)
            else:
                out.extend(rest.split())
    return out
