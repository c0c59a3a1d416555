"""The mast camera's renderer: :class:`mujoco.Renderer`'s interface (``update_scene``, ``render``,
depth and segmentation modes, ``close``) on an OpenGL and MuJoCo render context that the cells of
one thread share, plus :meth:`CameraRenderer.render_rgbd`, the colour and the depth image of one
render pass.

Building MuJoCo's render context (``MjrContext``: fonts, textures, the built-in geoms' buffers)
costs about 1.6 s under software OpenGL, and every trial of the disinfection cell is a new model.
The context depends on the model's assets only (textures, meshes, height fields, skins, the
offscreen buffer's size and the render quality), which are the same for every layout of the cell,
so models with the same assets share one context; the scene (``MjvScene``) is each model's own.
A depth image read in the same pass as the colour image is the one a second, depth-only pass
renders (the geometry is the same): one pass instead of two.
"""

from __future__ import annotations

import hashlib
import threading

import numpy as np

__all__ = ["CameraRenderer"]

_LOCAL = threading.local()


def _asset_key(model) -> str:
    h = hashlib.sha1()
    for arr in (model.tex_data, model.tex_width, model.tex_height, model.tex_type, model.mesh_vert,
                model.mesh_face, model.hfield_data, model.skin_vert):
        h.update(np.ascontiguousarray(arr).tobytes())
    q, g = model.vis.quality, model.vis.global_
    h.update(repr((model.ntex, model.nmesh, model.nhfield, model.nskin, q.offsamples, q.numslices, q.numstacks,
                   q.numquads, q.shadowsize, g.offwidth, g.offheight)).encode())
    return h.hexdigest()


class _Context:
    """One thread's OpenGL context and the MuJoCo render contexts built in it, by asset key."""

    def __init__(self, width: int, height: int) -> None:
        from mujoco.rendering.classic import gl_context

        self.gl = gl_context.GLContext(width, height) if gl_context.GLContext is not None else None
        self.mjr: dict[str, object] = {}

    def make_current(self) -> None:
        if self.gl is not None:
            self.gl.make_current()

    def mjr_for(self, model):
        import mujoco

        key = _asset_key(model)
        ctx = self.mjr.get(key)
        if ctx is None:
            self.make_current()
            ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, ctx)
            ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
            if len(self.mjr) >= 4:  # a bounded cache: the oldest context goes
                self.mjr.pop(next(iter(self.mjr))).free()
            self.mjr[key] = ctx
        return ctx


def _context(width: int, height: int) -> _Context:
    ctx = getattr(_LOCAL, "ctx", None)
    if ctx is None:
        ctx = _LOCAL.ctx = _Context(max(width, 640), max(height, 480))
    return ctx


class CameraRenderer:
    """A renderer of ``model`` at ``height`` x ``width`` on this thread's shared render context (use
    it from the thread that made it)."""

    def __init__(self, model, height: int, width: int) -> None:
        import mujoco

        self._mj = mujoco
        self._model = model
        self._height, self._width = height, width
        self._ctx = _context(width, height)
        self._mjr = self._ctx.mjr_for(model)
        self._scene = mujoco.MjvScene(model=model, maxgeom=max(1000, 4 * model.ngeom))
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._depth = self._segmentation = False
        self._closed = False

    def enable_depth_rendering(self) -> None:
        self._segmentation, self._depth = False, True

    def disable_depth_rendering(self) -> None:
        self._depth = False

    def enable_segmentation_rendering(self) -> None:
        self._segmentation, self._depth = True, False

    def disable_segmentation_rendering(self) -> None:
        self._segmentation = False

    def update_scene(self, data, camera: str | int = -1) -> None:
        mj = self._mj
        cam = mj.MjvCamera()
        cid = mj.mj_name2id(self._model, mj.mjtObj.mjOBJ_CAMERA.value, camera) if isinstance(camera, str) else camera
        if cid < 0 and isinstance(camera, str):
            raise ValueError(f'The camera "{camera}" does not exist.')
        cam.fixedcamid = cid
        cam.type = mj.mjtCamera.mjCAMERA_FIXED if cid >= 0 else mj.mjtCamera.mjCAMERA_FREE
        if cid < 0:
            mj.mjv_defaultFreeCamera(self._model, cam)
        mj.mjv_updateScene(self._model, data, self._option, None, cam, mj.mjtCatBit.mjCAT_ALL.value, self._scene)

    def _linear_depth(self, buf: np.ndarray) -> np.ndarray:
        """The depth buffer to metres along the optical axis (as :class:`mujoco.Renderer` does)."""
        m = self._model
        extent = m.stat.extent
        zfar, znear = np.float32(m.vis.map.zfar * extent), np.float32(m.vis.map.znear * extent)
        c_coef = -(zfar + znear) / (zfar - znear)
        d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
        d_coef = np.float32(-0.5) * d_coef
        return (d_coef / (buf.astype(np.float64) + c_coef)).astype(np.float32)

    def _pass(self, rgb: bool, depth: bool):
        mj = self._mj
        if self._closed:
            raise RuntimeError("render cannot be called after close.")
        self._ctx.make_current()
        flags = self._scene.flags.copy()
        try:
            if self._segmentation:
                self._scene.flags[mj.mjtRndFlag.mjRND_SEGMENT] = True
                self._scene.flags[mj.mjtRndFlag.mjRND_IDCOLOR] = True
            mj.mjr_render(self._rect, self._scene, self._mjr)
            img = np.empty((self._height, self._width, 3), np.uint8) if rgb else None
            z = np.empty((self._height, self._width), np.float32) if depth else None
            mj.mjr_readPixels(img, z, self._rect, self._mjr)
        finally:
            np.copyto(self._scene.flags, flags)
        return (np.flipud(img) if img is not None else None), (np.flipud(self._linear_depth(z)) if z is not None else None)

    def render_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        """The colour image (H, W, 3, uint8) and the depth (H, W, float32 m) of one render pass."""
        img, z = self._pass(True, True)
        return np.ascontiguousarray(img), np.ascontiguousarray(z)

    def render(self) -> np.ndarray:
        """What :meth:`mujoco.Renderer.render` returns in the current mode."""
        if self._depth:
            return np.ascontiguousarray(self._pass(False, True)[1])
        img = np.ascontiguousarray(self._pass(True, False)[0])
        if not self._segmentation:
            return img
        seg = img.astype(np.uint32)
        ids = seg[..., 0] + seg[..., 1] * (2 ** 8) + seg[..., 2] * (2 ** 16)
        n = self._scene.ngeom
        lut = np.full((n + 1, 2), -1, np.int32)
        geoms = [g for g in self._scene.geoms[:n] if g.segid != -1]
        lut[np.array([g.segid + 1 for g in geoms], np.int32), 0] = np.array([g.objid for g in geoms], np.int32)
        lut[np.array([g.segid + 1 for g in geoms], np.int32), 1] = np.array([g.objtype for g in geoms], np.int32)
        return lut[ids]

    def close(self) -> None:
        """Forget this renderer (the shared context stays for the thread's next cell)."""
        self._closed = True
