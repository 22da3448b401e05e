"""Bounds on what kinesync accepts as plausible input (docs/usage.md, the scene file's limits).

Values outside these bounds are refused with an InputError before any large array is
allocated: a typo such as ``Frame Time: 100`` or ``output_fps = 1e7`` would otherwise run
for minutes and end out of memory. File-size limits are in ``io.files.MAX_BYTES``.
"""

from __future__ import annotations

#: Source frame rates (BVH ``Frame Time``, a mesh performer's ``fps``), frames per second.
MIN_FPS = 1.0
MAX_FPS = 10_000.0
#: ``scene.output_fps``, frames per second.
MIN_OUTPUT_FPS = 1.0
MAX_OUTPUT_FPS = 1_000.0
#: Output frames a scene may imply (duration x output fps): about 55 min at 60 fps.
MAX_OUTPUT_FRAMES = 200_000
#: Source frames of one take.
MAX_SOURCE_FRAMES = 1_000_000
#: Metres per input unit (``units``).
MIN_METRES_PER_UNIT = 1e-6
MAX_METRES_PER_UNIT = 1e3
#: Largest coordinate (metres) of a position, offset or translation: 100 km.
MAX_COORD_M = 1e5
#: Performer names: letters, digits, '_' and '-', at most this many characters.
MAX_NAME_CHARS = 64
#: A path given in the scene file, characters.
MAX_PATH_CHARS = 4096
