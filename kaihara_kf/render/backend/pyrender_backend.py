"""pyrender on OSMesa or EGL: the only module that touches OpenGL.

Distribution: ``pyrender2==0.2.2`` (a maintained fork of pyrender that works with
numpy 2 and PyOpenGL >= 3.1.9; upstream 0.1.45 does not). It is pinned in the
``render`` extra.

PyOpenGL picks its platform from ``PYOPENGL_PLATFORM`` once, when OpenGL is first
imported. :func:`resolve_platform` therefore sets it here and only here, right
before that import, and refuses a value that was already set to something else
(or an OpenGL already loaded for another platform) with a message that says what
to do. A missing system library becomes one :class:`RenderBackendError` line
naming the Debian package to install.
"""

from __future__ import annotations

import os
import sys
import threading
import types
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import RenderBackendError

__all__ = ["PLATFORMS", "resolve_platform", "PyrenderRenderer"]

PLATFORMS = ("osmesa", "egl")
_INSTALL = {
    "osmesa": "install the OSMesa library (Debian/Ubuntu: apt-get install libosmesa6) or try the egl backend",
    "egl": "install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) "
           "or try the osmesa backend",
}
#: ``mesh.vert`` (pyrender's) and ``mesh.frag`` (specialised) for the sheet's draws.
SHADER_DIR = Path(__file__).resolve().parent / "shaders"
_loaded_platform: str | None = None  # the platform OpenGL was imported with in this process


def resolve_platform(backend: str | None) -> str:
    """Which platform a request gets; raises on a conflict with the environment."""
    env = os.environ.get("PYOPENGL_PLATFORM")
    if backend is None:
        backend = _loaded_platform or (env if env in PLATFORMS else None) or "osmesa"
        if env and env not in PLATFORMS:
            raise RenderBackendError(
                f"PYOPENGL_PLATFORM={env} is set but offscreen rendering needs osmesa or egl: "
                f"unset it or set it to osmesa or egl")
    if backend not in PLATFORMS:
        raise RenderBackendError(f"unknown OpenGL backend '{backend}'; choose osmesa or egl")
    if env and env != backend:
        raise RenderBackendError(
            f"PYOPENGL_PLATFORM={env} conflicts with the requested backend {backend}: "
            f"unset PYOPENGL_PLATFORM or choose the {env} backend", option="backend")
    if _loaded_platform and _loaded_platform != backend:
        raise RenderBackendError(
            f"OpenGL is already loaded for {_loaded_platform} in this process; "
            f"one process renders with one backend (run another process for {backend})")
    if "OpenGL" in sys.modules and _loaded_platform is None and not env:
        raise RenderBackendError(
            "OpenGL was imported before kaihara_kf chose a platform; "
            f"set PYOPENGL_PLATFORM={backend} before importing OpenGL")
    return backend


def _import_pyrender(platform: str):
    global _loaded_platform
    resolve_platform(platform)
    if _loaded_platform is None:
        os.environ["PYOPENGL_PLATFORM"] = platform  # before the first OpenGL import, by design
        _loaded_platform = platform
    if "pyrender" not in sys.modules and "pyrender.viewer" not in sys.modules:
        # pyrender's package __init__ imports its pyglet window viewer (~0.15 s and a
        # display dependency); offscreen rendering never uses it.
        stub = types.ModuleType("pyrender.viewer")

        class Viewer:  # noqa: D401 - placeholder
            def __init__(self, *a, **k):
                raise RuntimeError("the interactive viewer is disabled in kaihara_kf")

        stub.Viewer = Viewer  # type: ignore[attr-defined]  # a module made at run time
        sys.modules["pyrender.viewer"] = stub
    _defer_import("trimesh")
    _defer_import("networkx")
    try:
        import pyrender
        import pyrender.scene
        from OpenGL import GL  # noqa: F401  - loads the platform library now
    except ImportError as exc:
        if getattr(exc, "name", "") in ("pyrender", "OpenGL", "trimesh"):
            raise RenderBackendError(
                f"rendering needs the 'render' extra: pip install 'kaihara_kf[render]' ({exc.name} is missing)") from exc
        raise RenderBackendError(f"cannot load OpenGL for {platform}: {_INSTALL[platform]}", option="backend") from exc
    except Exception as exc:  # PyOpenGL raises assorted errors when the shared library is absent
        raise RenderBackendError(f"cannot load OpenGL for {platform}: {_INSTALL[platform]}", option="backend") from exc
    if _scene_graph_known(pyrender):
        pyrender.scene.nx = _SCENE_GRAPHS  # its node tree without networkx
    return pyrender


def _defer_import(name: str) -> None:
    """Put package ``name`` in ``sys.modules`` unexecuted: it runs when first asked for a name.

    ``import pyrender`` runs ``import trimesh`` (every trimesh module, ~0.1 s) and
    ``import networkx`` (all of it, ~0.25 s: a sixth of a thumbnail), though offscreen
    drawing of prebuilt primitives uses only ``trimesh.transformations`` and, through
    :class:`_ParentGraph`, no networkx. A deferred package is its real package: importing
    a submodule loads just that submodule, and the first other name asked of it
    (``trimesh.Trimesh``, ``from trimesh import creation``, ``networkx.DiGraph``) runs
    the package as usual, once, into the same module object. Nothing is done when the
    package is already imported or not installed.
    """
    if name in sys.modules:
        return
    import importlib.util

    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None or not spec.submodule_search_locations:
        return
    package = importlib.util.module_from_spec(spec)
    loader = spec.loader

    def __getattr__(attr: str):  # any name not there yet, ``__version__`` included
        del vars(package)["__getattr__"]
        try:
            loader.exec_module(package)
        except BaseException:
            sys.modules.pop(name, None)  # as a failed import leaves it: absent
            raise
        return getattr(package, attr)

    vars(package)["__getattr__"] = __getattr__  # a module's own __getattr__ (PEP 562)
    sys.modules[name] = package


class _ParentGraph:
    """What pyrender's ``Scene`` asks of ``networkx.DiGraph``: a forest of child -> parent edges.

    ``Scene`` adds each node once with one edge to its parent (or to ``'world'``), asks
    ``neighbors`` (its parent), removes nodes children first, and walks
    ``shortest_path(graph, node, 'world')``, which in a forest is the chain of parents.
    """

    def __init__(self):
        self._parent: dict = {}

    def add_node(self, node) -> None:
        self._parent.setdefault(node, None)

    def add_edge(self, child, parent) -> None:
        self.add_node(parent)
        self._parent[child] = parent

    def neighbors(self, node):
        parent = self._parent[node]
        return iter(() if parent is None else (parent,))

    def remove_node(self, node) -> None:
        del self._parent[node]
        for child, parent in self._parent.items():
            if parent is node:
                self._parent[child] = None

    def path(self, source, target) -> list:
        out = [source]
        while out[-1] is not target and out[-1] != target:
            parent = self._parent.get(out[-1])
            if parent is None:
                raise ValueError(f"no path from {source!r} to {target!r}")
            out.append(parent)
        return out


_SCENE_GRAPHS = types.SimpleNamespace(DiGraph=_ParentGraph, shortest_path=lambda g, a, b: g.path(a, b))


def _scene_graph_known(pyrender) -> bool:
    """pyrender2 0.2.x: the releases whose ``Scene`` asks no more of networkx than
    :class:`_ParentGraph` answers (tests compare the two). Another release keeps networkx.

    The module's own version string, not the distribution's metadata: reading that costs
    ~35 ms of every rendering process's start (upstream pyrender is 0.1.x).
    """
    return str(getattr(pyrender, "__version__", "")).startswith("0.2.")


_context_keys: dict = {}  # context address -> the one pointer object PyOpenGL keys it by


def _stable_context_keys() -> None:
    """Make PyOpenGL key its per-context data by context address (once per process).

    PyOpenGL keeps a reference to every array handed to a pointer call (pyrender's
    ``glVertexAttribPointer``: six per primitive, 36 per tile here) in the module-global
    ``OpenGL.contextdata.storedPointers``, keyed by ``contextdata.getContext()``. Under
    OSMesa and EGL that is a fresh ctypes pointer object on every call, hashed by the
    context address but compared by identity, so every call added a new top-level
    entry to one ever-longer hash chain: memory grew ~0.7 MB per sheet, each lookup
    walked all earlier entries (a sheet went from 0.6 s to 2.2 s after ~800 tiles), and
    a new context only started a new chain, leaving the old one's memory behind.
    pyrender's shader cache uses the same key, so it missed and recompiled every draw.
    Interning the pointer per address makes one context one key again.
    """
    import ctypes

    from OpenGL import contextdata

    if getattr(contextdata.getContext, "_kaihara_stable", False):
        return
    original = contextdata.getContext

    def getContext(context=None):
        context = original(context)
        try:
            address = ctypes.cast(context, ctypes.c_void_p).value
        except (TypeError, ctypes.ArgumentError):  # not a pointer: already a stable key
            return context
        return _context_keys.setdefault(address, context)

    getContext._kaihara_stable = True  # type: ignore[attr-defined]  # the mark that it is installed
    contextdata.getContext = getContext


def _forget_current_context() -> None:
    """Drop PyOpenGL's stored references for the current context, which is about to go."""
    import ctypes

    from OpenGL import contextdata

    key = contextdata.getContext()
    for storage in contextdata.STORAGES:
        storage.pop(key, None)
    # A later context may get the same address; it must not inherit this one's key.
    _context_keys.pop(ctypes.cast(key, ctypes.c_void_p).value, None)


def _sheet_shaders():
    """pyrender's shader cache, reading ``mesh.vert``/``mesh.frag`` from :data:`SHADER_DIR`."""
    from pyrender.shader_program import ShaderProgramCache

    class SheetShaders(ShaderProgramCache):
        def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            # Everything else (flat, depth, normals) stays pyrender's own.
            ours = (vertex_shader, fragment_shader) == ("mesh.vert", "mesh.frag") and geometry_shader is None
            self.shader_dir = str(SHADER_DIR) if ours else self._stock_dir
            return super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)

    cache = SheetShaders()
    cache._stock_dir = cache.shader_dir
    if not all((SHADER_DIR / n).is_file() for n in ("mesh.vert", "mesh.frag")):
        return ShaderProgramCache()  # an install without the package data: pyrender's (slower) shaders
    return cache


def _srgb_to_linear(rgb) -> list:
    # pyrender's shader gamma-encodes its output; base colours are linear.
    return [float(c) ** 2.2 for c in rgb]


def _look_pose(direction: np.ndarray) -> np.ndarray:
    """A node pose whose +z points along ``direction`` (a light shines along its −z)."""
    z = direction / np.linalg.norm(direction)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    return m


class PyrenderRenderer:
    """One OpenGL context, reused for every tile; instanced unit meshes per colour.

    pyrender's ``OffscreenRenderer`` recreates an OSMesa context (and recompiles
    every shader) whenever the viewport size changes, and reads OSMesa's front
    buffer without alpha or multisampling. So this class drives pyrender's public
    ``Renderer`` on a platform context itself and always renders into pyrender's
    own 4× multisampled framebuffer (Mesa's OSMesa supports framebuffer objects):
    any tile size, antialiased, with a real alpha channel, one context.
    """

    def __init__(self, platform: str = "osmesa"):
        self.name = platform
        self._pr = _import_pyrender(platform)
        self._platform: Any = None  # a pyrender platform (untyped) while open
        self._renderer: Any = None
        self._materials: dict = {}
        self._unit = None
        self._lock = threading.Lock()  # one context: one tile at a time, from any thread
        self.calls = 0
        try:
            if platform == "egl":
                from pyrender.platforms import egl

                device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
                plat = egl.EGLPlatform(64, 64, device=device)
            else:
                from pyrender.platforms.osmesa import OSMesaPlatform

                plat = OSMesaPlatform(64, 64)
            plat.init_context()
            plat.make_current()
            self._platform = plat
            _stable_context_keys()
            self._renderer = self._pr.Renderer(64, 64)
            # pyrender's shaders with its general mesh.frag replaced by a specialised copy
            # (shaders/mesh.frag): the same lighting, ~4x cheaper per pixel on llvmpipe.
            self._renderer._program_cache = _sheet_shaders()
            # The sheet uses colour only: skip pyrender's depth blit, read and conversion.
            self._renderer._read_main_framebuffer = self._read_colour
        except Exception as exc:
            raise RenderBackendError(
                f"cannot create an offscreen OpenGL context with {platform} ({type(exc).__name__}): "
                f"{_INSTALL[platform]}", option="backend") from None

    def _material(self, rgb, flat: bool = False):
        key = tuple(round(c, 6) for c in rgb)
        mat = self._materials.get((key, flat))
        if mat is None:
            # The flat shader writes the base colour as it is (no gamma): give it sRGB.
            base = list(key) if flat else _srgb_to_linear(key)
            mat = self._pr.MetallicRoughnessMaterial(baseColorFactor=base + [1.0], metallicFactor=0.0,
                                                     roughnessFactor=0.75)
            self._materials[(key, flat)] = mat
        return mat

    def build_scene(self, request):
        pr = self._pr
        cam = request.camera
        amb = float(request.ambient)
        scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[amb, amb, amb])
        from ..figures import mesh_arrays

        # One instanced primitive per (mesh, colour) for all figures together: a sheet
        # is a handful of draws, not a handful per tile. Groups keep first-seen order.
        groups: dict = {}
        for fig in request.figures:
            for key, rgb, transforms in fig.parts(request.detail):
                groups.setdefault((key, tuple(round(c, 6) for c in rgb)), []).append(transforms)
        prims = []
        flat = bool(getattr(request, "flat", False))
        # Spheres before cylinders: limb fragments inside a joint then fail the depth
        # test before shading (fewer shaded fragments; the picture is the same).
        for (key, rgb), parts in sorted(groups.items(), key=lambda g: g[0][0][0] != "sphere"):
            v, n, f = mesh_arrays(key)
            poses = np.concatenate(parts, axis=0) if len(parts) > 1 else np.asarray(parts[0], np.float64)
            prims.append(pr.Primitive(positions=v, normals=n, indices=f, material=self._material(rgb, flat),
                                      poses=poses))
        # One mesh node holding every primitive: pyrender draws a mesh's primitives in list
        # order, but separate mesh nodes in set (memory address) order, and where two
        # surfaces meet at equal depth that order picks the pixel: bytes would vary by run.
        if prims:
            scene.add(pr.Mesh(primitives=prims))
        view = cam.view
        # Content lies within distance ± (distance - 1) / 2 of the camera (camera.frame_tiles).
        camera = pr.OrthographicCamera(xmag=cam.half_width, ymag=cam.half_height,
                                       znear=0.5, zfar=cam.distance * 2.0 + 1.0)
        scene.add(camera, pose=cam.pose(request.tile))
        key_dir = view.back + 0.9 * view.up - 0.6 * view.right
        fill_dir = view.back + 0.8 * view.right + 0.1 * view.up
        scene.add(pr.DirectionalLight(color=np.ones(3), intensity=float(request.key)), pose=_look_pose(key_dir))
        scene.add(pr.DirectionalLight(color=np.ones(3), intensity=float(request.fill)), pose=_look_pose(fill_dir))
        return scene

    def render(self, request) -> np.ndarray:
        if self._renderer is None:
            raise RenderBackendError("this renderer was closed; call get_renderer() again")
        cam = request.camera
        scene = self.build_scene(request)
        flags = self._pr.RenderFlags.OFFSCREEN | self._pr.RenderFlags.RGBA
        if getattr(request, "flat", False):
            flags |= self._pr.RenderFlags.FLAT
        with self._lock:
            if self._renderer is None:
                raise RenderBackendError("this renderer was closed; call get_renderer() again")
            self._platform.make_current()
            self._renderer.viewport_width, self._renderer.viewport_height = int(cam.width), int(cam.height)
            color, _ = self._renderer.render(scene, flags)
            self.calls += 1
        return np.ascontiguousarray(color, dtype=np.uint8)

    def _read_colour(self, scene, flags):
        """pyrender's ``_read_main_framebuffer`` for RGBA colour only (no depth buffer)."""
        from OpenGL import GL

        r = self._renderer
        width, height = r._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, r._main_fb_ms)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, r._main_fb)
        GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, r._main_fb)
        buf = GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE)
        colour = np.frombuffer(buf, dtype=np.uint8).reshape(height, width, 4)[::-1]
        return colour, None

    def close(self) -> None:
        with self._lock:
            if self._renderer is None:
                return
            renderer, self._renderer = self._renderer, None
            try:
                self._platform.make_current()
                renderer.delete()
                _forget_current_context()
            finally:
                self._platform.delete_context()
                self._platform = None
