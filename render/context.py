"""One offscreen OpenGL context per process, through OSMesa (software, no display, no GPU).

``offscreen_context()`` returns the process's context, created on first use;
``OffscreenContext.render(scene, width, height)`` draws a pyrender scene into
an RGB array. A lock serialises every use, so any thread may render; the
context is resized in place when a call asks for another size, never rebuilt.

``PYOPENGL_PLATFORM`` is set to ``osmesa`` before OpenGL is first imported,
unless the user has set it (to anything else, which is refused: only OSMesa is
wired here), and ``LP_NUM_THREADS`` to 0 (see ``select_osmesa_platform``).
A process forked after drawing makes a context of its own on first use.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np

from evorobogami.render.errors import OSMesaUnavailableError, RenderError

if TYPE_CHECKING:
    import pyrender

PLATFORM = "osmesa"
RASTERISER_THREADS = "0"  # llvmpipe: rasterise on the calling thread
MISSING_OSMESA_MESSAGE = (
    "the OSMesa offscreen OpenGL library (libOSMesa.so) could not be loaded: "
    "install the Debian package libosmesa6 (sudo apt-get install libosmesa6)"
)
MAX_SIZE_PX = 4096


def select_osmesa_platform() -> None:
    """Point PyOpenGL at OSMesa before it picks a platform, or say why it cannot be.

    Also asks llvmpipe (Mesa's software rasteriser) to draw on the calling
    thread, unless the user set ``LP_NUM_THREADS``: its worker threads do not
    survive ``fork``, so a worker process forked after its parent had drawn
    would hang on its first picture; and for these unlit scenes one thread
    measured as fast as two on this 2-core machine.
    """
    os.environ.setdefault("LP_NUM_THREADS", RASTERISER_THREADS)
    chosen = os.environ.setdefault("PYOPENGL_PLATFORM", PLATFORM)
    if chosen != PLATFORM:
        raise RenderError(
            f"render/ draws offscreen through OSMesa, but PYOPENGL_PLATFORM is set to '{chosen}': unset it or set it "
            f"to '{PLATFORM}'"
        )
    loaded = sys.modules.get("OpenGL.platform")
    if loaded is not None and type(loaded.PLATFORM).__name__ != "OSMesaPlatform":
        raise RenderError(
            f"OpenGL was already imported with the {type(loaded.PLATFORM).__name__} platform before render/ could "
            f"select OSMesa: import render before other OpenGL users, or set PYOPENGL_PLATFORM={PLATFORM}"
        )


def load_osmesa_library() -> None:
    """Load libOSMesa now, so its absence is one clear error rather than a failure deep inside PyOpenGL."""
    select_osmesa_platform()
    from OpenGL import platform as gl_platform

    try:
        # PyOpenGL's POSIX loader returns None when no libOSMesa.so[.N] can be opened; other systems raise.
        library = gl_platform.PLATFORM.GL
    except (ImportError, OSError) as exc:
        raise OSMesaUnavailableError(MISSING_OSMESA_MESSAGE) from exc
    if library is None:
        raise OSMesaUnavailableError(MISSING_OSMESA_MESSAGE)


def _single_context_program_cache() -> Any:
    """pyrender's shader cache, keyed without the GL context.

    pyrender keys cached shader programs on ``OpenGL.contextdata.getContext()``,
    which under OSMesa is a fresh ctypes pointer on every call; pointers compare
    by identity, so every draw of every primitive missed the cache and compiled
    its shaders again (about 12 ms a primitive, and the programs leaked). Each
    renderer here has its own context, so the context adds nothing to the key.
    """
    from pyrender.shader_program import ShaderProgramCache

    class SingleContextProgramCache(ShaderProgramCache):  # type: ignore[misc]  # pyrender has no type hints
        def __init__(self) -> None:
            super().__init__()
            self._by_shaders: dict[tuple[Any, ...], Any] = {}

        def get_program(
            self,
            vertex_shader: str,
            fragment_shader: str,
            geometry_shader: str | None = None,
            defines: dict[str, Any] | None = None,
        ) -> Any:
            key = (vertex_shader, fragment_shader, geometry_shader, tuple(sorted((defines or {}).items())))
            program = self._by_shaders.get(key)
            if program is None:
                program = super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)
                self._by_shaders[key] = program
            return program

        def clear(self) -> None:
            super().clear()
            self._by_shaders = {}

    return SingleContextProgramCache()


def _resizable_osmesa_platform(width: int, height: int) -> Any:
    """pyrender's OSMesa platform with an in-place resize and a real release of the context."""
    from pyrender.platforms.osmesa import OSMesaPlatform

    class ResizableOSMesaPlatform(OSMesaPlatform):  # type: ignore[misc]  # pyrender has no type hints
        def resize(self, new_width: int, new_height: int) -> None:
            # OSMesa renders into client memory; binding a buffer of the new size resizes the framebuffer.
            from OpenGL import arrays

            self.viewport_width, self.viewport_height = new_width, new_height
            self._buffer = arrays.GLubyteArray.zeros((new_height, new_width, 4))

        def make_uncurrent(self) -> None:
            # Unbind, so the next thread to take the lock binds the context afresh to itself.
            from OpenGL.GL import GL_UNSIGNED_BYTE
            from OpenGL.osmesa import OSMesaMakeCurrent

            OSMesaMakeCurrent(None, None, GL_UNSIGNED_BYTE, 0, 0)

    return ResizableOSMesaPlatform(width, height)


class OffscreenContext:
    """An OSMesa context and a pyrender renderer, shared by every render in the process."""

    def __init__(self, width: int = 320, height: int = 240) -> None:
        check_size(width, height)
        load_osmesa_library()
        self._lock = threading.RLock()
        self.pid = os.getpid()
        try:
            import pyrender

            self._platform = _resizable_osmesa_platform(width, height)
            self._platform.init_context()
        except (ImportError, AttributeError) as exc:
            # e.g. a PyOpenGL whose osmesa module lacks OSMesaCreateContextAttribs (3.1.0).
            message = f"cannot create an OSMesa context ({exc}); PyOpenGL >= 3.1.7 is needed"
            raise OSMesaUnavailableError(message) from exc
        if not self._platform._context:
            raise OSMesaUnavailableError("OSMesa could not create an OpenGL 3.3 core context")
        self._platform.make_current()
        self._renderer = pyrender.Renderer(width, height)
        self._renderer._program_cache = _single_context_program_cache()
        self._platform.make_uncurrent()

    def close(self) -> None:
        """Free the context now (at exit, before the interpreter tears down what PyOpenGL needs to do it)."""
        with self._lock:
            if self._platform._context is not None and self.pid == os.getpid():
                self._platform.make_current()
                self._renderer.delete()
                self._platform.delete_context()

    @property
    def size(self) -> tuple[int, int]:
        return self._platform.viewport_width, self._platform.viewport_height

    @contextmanager
    def held(self) -> Iterator[OffscreenContext]:
        """Hold the context across several renders (an animation), so no other thread interleaves."""
        with self._lock:
            yield self

    def render(
        self, scene: pyrender.Scene, width: int, height: int, flags: int = 0, before: Callable[[], None] | None = None
    ) -> np.ndarray:
        """Draw ``scene`` from its main camera with pyrender ``flags``: (height, width, 3) uint8 RGB, a fresh array.

        ``before``: called with the context current, just before drawing (e.g. to update a vertex buffer).
        """
        check_size(width, height)
        with self._lock:
            if (width, height) != self.size:
                self._platform.resize(width, height)
                self._renderer.viewport_width, self._renderer.viewport_height = width, height
            self._platform.make_current()
            try:
                if before is not None:
                    before()
                self._renderer.render(scene, flags)
                colour = self._renderer.read_color_buf()
            finally:
                self._platform.make_uncurrent()
        return np.array(colour, dtype=np.uint8, copy=True)


def check_size(width: int, height: int, limit: int = MAX_SIZE_PX) -> None:
    if not (1 <= width <= limit and 1 <= height <= limit):
        raise RenderError(f"image size must be between 1 and {limit} pixels a side, got {width}x{height}")


_context: OffscreenContext | None = None
_context_lock = threading.Lock()


def offscreen_context() -> OffscreenContext:
    """The process's offscreen context, created on first use (and afresh in a forked child)."""
    global _context  # noqa: PLW0603  (one context a process, made on first use, under the lock)
    with _context_lock:
        if _context is None or _context.pid != os.getpid():
            _context = OffscreenContext()
            atexit.register(_context.close)
        return _context
