"""render: offscreen pictures of robots (preview PNG, walk GIF, mesh export) through OSMesa.

Owns the scenes built from what sim/ produces (morphology, environment mesh,
trajectory), the one reusable offscreen OpenGL context per process
(``render.context``), the still preview (``render.stills``), the walk
animation (``render.animation``) and the mesh export (``render.mesh_export``).
Reads sim/, never the reverse.

The public functions are importable from here; the OpenGL stack loads only
when one of them is first used, so importing render (or its CLI) stays cheap
and works without libOSMesa::

    from evorobogami.render import preview, preview_png_bytes, animate, animation_frames, save_animation, export_mesh

``warm_up()`` creates the context and compiles its shaders ahead of the first picture.
"""

from __future__ import annotations

import os

from evorobogami import lazy_getattr
from evorobogami.render.errors import OSMesaUnavailableError, RenderError

# Before anything in the process imports OpenGL or starts Mesa, unless the user chose otherwise (see render.context).
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("LP_NUM_THREADS", "0")

_PUBLIC = {
    "preview": "evorobogami.render.stills",
    "preview_png_bytes": "evorobogami.render.stills",
    "warm_up": "evorobogami.render.stills",
    "animate": "evorobogami.render.animation",
    "animation_frames": "evorobogami.render.animation",
    "iter_animation_frames": "evorobogami.render.animation",
    "save_animation": "evorobogami.render.animation",
    "frame_count": "evorobogami.render.animation",
    "frame_captions": "evorobogami.render.animation",
    "fell_over": "evorobogami.render.animation",
    "recorded_fitness_text": "evorobogami.render.animation",
    "export_mesh": "evorobogami.render.mesh_export",
    "offscreen_context": "evorobogami.render.context",
}

__all__ = ["OSMesaUnavailableError", "RenderError", *_PUBLIC]  # noqa: PLE0604  (_PUBLIC's keys: names)


__getattr__ = lazy_getattr(__name__, _PUBLIC)
