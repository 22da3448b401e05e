"""The layout of a result folder: the one place that names its files.

Every writer and reader asks this module (the report's ``files`` tables hold the same
names, relative to the folder); ``docs/usage.md`` lists what each file holds.

====================  =====================================================================
``report.json``       the composition's serialisation (:mod:`kinesync.contract`)
``timeline.csv``      output frame -> source frame of every performer
``.kinesync-result``  the marker: ``--force`` replaces only a folder that has it
``report.html``       the human report, with ``scene.png``, ``clearance.png`` and
                      ``performer_<name>.png``
``<name>.bvh``        the edited skeleton (``<name>_before.bvh``: the takes as captured)
``<name>_root.csv``   the edited root per output frame
``<name>/``           a mesh performer's rewritten frames and ``timeline.json``
                      (with ``--materialize``, ``frames/``: a constant-rate sequence)
``<name>.wav``        a performer's sound on the edited timeline
``scene.wav``         the mix (``scene_before.wav``: the takes as captured; ``music.wav``)
====================  =====================================================================
"""

from __future__ import annotations

REPORT = "report.json"
TIMELINE = "timeline.csv"
MARKER = ".kinesync-result"
REPORT_HTML = "report.html"
SCENE_PNG = "scene.png"
CLEARANCE_PNG = "clearance.png"
#: a mesh performer's timeline, inside its folder (:func:`mesh_dir`)
MESH_TIMELINE = "timeline.json"
#: with ``--materialize``: the constant-rate sequence inside a mesh performer's folder
MATERIALIZED = "frames"
MIX = "scene.wav"
MIX_BEFORE = "scene_before.wav"
MUSIC = "music.wav"
#: the USD stage ``kinesync batch --usd`` writes into each scene's folder
BATCH_USD = "scene.usdc"

#: The folder's own files, which no performer's output may be named as (compared ignoring
#: case, :func:`kinesync.scene.output_name_clash`).
RESULT_FILES = (TIMELINE, REPORT, REPORT_HTML, SCENE_PNG, MARKER)
#: The scene's sound files (the mix, the unedited mix, the music).
SOUND_FILES = (MIX, MIX_BEFORE, MUSIC)


def bvh(name: str) -> str:
    """The edited skeleton of performer ``name``."""
    return f"{name}.bvh"


def bvh_before(name: str) -> str:
    """The skeleton of performer ``name`` as captured (the unedited scene)."""
    return f"{name}_before.bvh"


def root_csv(name: str) -> str:
    """The edited root of performer ``name`` per output frame."""
    return f"{name}_root.csv"


def mesh_dir(name: str) -> str:
    """The folder of performer ``name``'s rewritten mesh frames."""
    return name


def mesh_timeline(name: str) -> str:
    """Performer ``name``'s mesh timeline, relative to the result folder."""
    return f"{mesh_dir(name)}/{MESH_TIMELINE}"


def audio(name: str) -> str:
    """Performer ``name``'s sound on the edited timeline."""
    return f"{name}.wav"


def performer_png(name: str) -> str:
    """The report's figure of performer ``name``."""
    return f"performer_{name}.png"


def performer_outputs(name: str) -> tuple[str, ...]:
    """Every name that performer ``name``'s outputs take in the folder (its sound apart:
    :data:`SOUND_FILES` is checked against it on its own)."""
    return (bvh(name), bvh_before(name), root_csv(name), mesh_dir(name), performer_png(name))
