"""Offscreen rendering of the two rig cameras: colour, depth and segmentation labels.

One OpenGL context and one MuJoCo render context serve both cameras (built on the same
primitives as `mujoco.Renderer`: `mujoco.GLContext`, `mujoco.MjrContext`), because on a
software rasteriser every context and every extra pass costs:

- colour pass: lights, no shadows, reflections, skybox or multisampling
  (``offsamples=0`` in the scene), read straight into a reused buffer and flipped and
  swapped to BGR by OpenCV in one pass;
- truth pass: the foreground groups only (hand, objects), flat segmentation colours,
  colour and depth read together in one ``mjr_readPixels``, optionally only inside a
  rectangle around the hand (see `scene` for why the background can be left out).

Depth is metres along the optical axis (the OpenCV camera z). Labels follow
``SceneLayout.geom_labels`` (0 = nothing of interest). Close the renderer (``with``) to
free the GL context; OSMesa complains at exit otherwise.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from handbridge.closing import Closeable
from handbridge.errors import GLBackendError, RenderError
from handbridge.render.scene import BACKGROUND_GROUP, HAND_GROUP, OBJECT_GROUP

if TYPE_CHECKING:
    from handbridge.render.scene import Scene


class PixelRect(NamedTuple):
    """An image rectangle in OpenCV pixel indices: columns x0:x1, rows y0:y1."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        """Columns [px]."""
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        """Rows [px]."""
        return self.y1 - self.y0


class TruthImages(NamedTuple):
    """Foreground labels and depth of one camera inside ``rect`` (full image if None).

    Attributes:
        labels: (h, w) int32 label per pixel (0 = background).
        depth: (h, w) float32 depth [m] along the optical axis (far plane where empty).
        rect: the region they cover in the full image.
    """

    labels: np.ndarray
    depth: np.ndarray
    rect: PixelRect


class StereoRenderer(Closeable):
    """Renders a `Scene`'s cameras offscreen, reusing one GL context and its buffers.

    Args:
        scene: the compiled scene (its model must not change afterwards). Cameras of
            its rig with lens distortion are rendered as pinhole images and warped
            (`DistortionWarp`), so every output is in the rig's own pixels.

    Raises:
        GLBackendError: when no OpenGL context can be made (names MUJOCO_GL choices).
    """

    def __init__(self, scene: Scene) -> None:
        import mujoco

        from handbridge.render.camera import DistortionWarp

        self._mj = mujoco
        self.scene = scene
        model = scene.model
        self._cams = scene.layout.cameras
        self._cam_ids = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, c.name) for c in self._cams
        ]
        self._warps = tuple(
            DistortionWarp(c) if c.has_distortion else None
            for c in (scene.rig.left, scene.rig.right)
        )
        width = max(c.width for c in self._cams)
        height = max(c.height for c in self._cams)
        self._gl = None
        self._ctx = None
        try:
            self._gl = mujoco.GLContext(width, height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        except Exception as exc:  # mujoco raises FatalError / RuntimeError / AttributeError
            self.close()
            from handbridge.glbackend import BACKENDS, DEBIAN_PACKAGES

            hint = "; ".join(
                f"MUJOCO_GL={b}: apt-get install {p}" for b, p in DEBIAN_PACKAGES.items()
            )
            raise GLBackendError(
                f"cannot create an offscreen OpenGL context ({type(exc).__name__}: {exc}); "
                f"valid MUJOCO_GL backends: {', '.join(BACKENDS)} ({hint})"
            ) from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scn = mujoco.MjvScene(model, maxgeom=max(100, 2 * model.ngeom + 10))
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._opt_rgb = mujoco.MjvOption()
        self._opt_truth = mujoco.MjvOption()
        for opt, groups in (
            (self._opt_rgb, (HAND_GROUP, OBJECT_GROUP, BACKGROUND_GROUP)),
            (self._opt_truth, (HAND_GROUP, OBJECT_GROUP)),
        ):
            opt.geomgroup[:] = 0
            for g in groups:
                opt.geomgroup[g] = 1
        self._pert = mujoco.MjvPerturb()
        near = model.vis.map.znear * model.stat.extent
        far = model.vis.map.zfar * model.stat.extent
        self._near, self._far = float(near), float(far)
        self._raw = [np.empty((c.height, c.width, 3), dtype=np.uint8) for c in self._cams]
        self._labels = scene.layout.geom_labels
        self._lut_cache: dict[tuple[int, int, int], np.ndarray] = {}

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Free the render and GL contexts (idempotent)."""
        if self._ctx is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # interpreter shutdown: nothing left to free
            self.close()

    # ------------------------------------------------------------------ passes
    def distorted(self, cam: int) -> bool:
        """Whether camera ``cam`` has lens distortion (its render is warped)."""
        return self._warps[cam] is not None

    def _check_open(self) -> None:
        if self._ctx is None:
            raise RenderError("the renderer is closed")
        if self._gl is not None:
            # Several renderers may live at once; each pass renders in its own context.
            self._gl.make_current()

    def _update(self, cam: int, truth: bool, everything: bool = False) -> None:
        mj = self._mj
        self._cam.fixedcamid = self._cam_ids[cam]
        opt = self._opt_truth if truth and not everything else self._opt_rgb
        mj.mjv_updateScene(
            self.scene.model, self.scene.data, opt, self._pert, self._cam,
            mj.mjtCatBit.mjCAT_ALL, self._scn,
        )  # fmt: skip
        flags = self._scn.flags
        flags[mj.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mj.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mj.mjtRndFlag.mjRND_SKYBOX] = 0
        flags[mj.mjtRndFlag.mjRND_HAZE] = 0
        flags[mj.mjtRndFlag.mjRND_SEGMENT] = int(truth)
        flags[mj.mjtRndFlag.mjRND_IDCOLOR] = int(truth)

    def rgb(self, cam: int, out: np.ndarray | None = None) -> np.ndarray:
        """Colour image of camera ``cam`` (0 left, 1 right): (H, W, 3) uint8 BGR.

        ``out`` (the image's shape) is filled and returned when given, except for a
        camera with lens distortion (a new array then).

        Uses the scene's current state (call ``scene.forward()`` after posing).
        """
        return self.rgb_depth(cam, None, out)[0]

    def rgb_depth(
        self, cam: int, rect: PixelRect | None, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None, PixelRect | None]:
        """Colour image and, inside ``rect``, the depth [m] of the same render.

        The depth comes from the colour pass's own depth buffer (no second pass), so it
        is the full scene's nearest surface. Returns ``(image, depth (h, w) float32 or
        None, the clipped rect or None)``; ``rect`` is None or for a distorted camera
        gives no depth.
        """
        self._check_open()
        mj = self._mj
        c = self._cams[cam]
        self._update(cam, truth=False)
        full = mj.MjrRect(0, 0, c.width, c.height)
        mj.mjr_render(full, self._scn, self._ctx)
        raw = self._raw[cam]
        mj.mjr_readPixels(raw, None, full, self._ctx)
        depth = None
        warp = self._warps[cam]
        if rect is not None and warp is None:
            rect = self._clip(rect, c.width, c.height)
            if rect.width > 0 and rect.height > 0:
                zbuf = np.empty((rect.height, rect.width), dtype=np.float32)
                gl_rect = mj.MjrRect(rect.x0, c.height - rect.y1, rect.width, rect.height)
                mj.mjr_readPixels(None, zbuf, gl_rect, self._ctx)
                depth = self._metres(zbuf[::-1])
        import cv2

        cv2.flip(raw, 0, dst=raw)
        if warp is not None:
            return warp.apply(cv2.cvtColor(raw, cv2.COLOR_RGB2BGR)), None, None
        if out is None:
            out = np.empty((c.height, c.width, 3), dtype=np.uint8)
        cv2.cvtColor(raw, cv2.COLOR_RGB2BGR, dst=out)
        return out, depth, rect if depth is not None else None

    @staticmethod
    def _clip(rect: PixelRect, width: int, height: int) -> PixelRect:
        return PixelRect(
            max(0, rect.x0), max(0, rect.y0), min(width, rect.x1), min(height, rect.y1)
        )

    def _metres(self, zbuf: np.ndarray) -> np.ndarray:
        """Depth [m] along the optical axis from a ZEROFAR depth buffer (1 near, 0 far)."""
        n, f = self._near, self._far
        return (n * f / (zbuf.astype(np.float64) * (f - n) + n)).astype(np.float32)

    def truth(self, cam: int, rect: PixelRect | None = None) -> TruthImages:
        """Foreground labels and depth of camera ``cam`` (inside ``rect`` if given).

        ``rect`` is ignored for a camera with lens distortion (the warp needs the whole
        image).
        """
        self._check_open()
        mj = self._mj
        c = self._cams[cam]
        warp = self._warps[cam]
        if rect is None or warp is not None:
            rect = PixelRect(0, 0, c.width, c.height)
        rect = self._clip(rect, c.width, c.height)
        if rect.width <= 0 or rect.height <= 0:
            empty = np.zeros((0, 0), dtype=np.int32)
            return TruthImages(empty, np.zeros((0, 0), dtype=np.float32), rect)
        self._update(cam, truth=True)
        self._crop_frustum(rect, c.width, c.height)
        # Only the rectangle is rasterised: the frustum is cut to it, the viewport shrunk.
        view = mj.MjrRect(0, 0, rect.width, rect.height)
        mj.mjr_render(view, self._scn, self._ctx)
        raw = np.empty((rect.height, rect.width, 3), dtype=np.uint8)
        zbuf = np.empty((rect.height, rect.width), dtype=np.float32)
        mj.mjr_readPixels(raw, zbuf, view, self._ctx)
        raw = raw[::-1]
        zbuf = zbuf[::-1]
        labels = self._decode(raw)
        depth = self._metres(zbuf)
        if warp is not None:
            labels = warp.apply(labels, nearest=True)
            depth = warp.apply(depth, nearest=True)
        return TruthImages(labels, depth, rect)

    def _crop_frustum(self, rect: PixelRect, width: int, height: int) -> None:
        """Cut the scene cameras' frustum to the pixels of ``rect`` (exact sub-image).

        Pixel column i spans [i, i + 1) of the near-plane width, row 0 is the top.
        """
        if (rect.x0, rect.y0, rect.x1, rect.y1) == (0, 0, width, height):
            return
        for i in range(2):
            g = self._scn.camera[i]
            left = g.frustum_center - g.frustum_width
            span_x = 2.0 * g.frustum_width
            top, span_y = g.frustum_top, g.frustum_top - g.frustum_bottom
            new_left = left + span_x * rect.x0 / width
            new_right = left + span_x * rect.x1 / width
            g.frustum_center = 0.5 * (new_left + new_right)
            g.frustum_width = 0.5 * (new_right - new_left)
            g.frustum_top = top - span_y * rect.y0 / height
            g.frustum_bottom = top - span_y * rect.y1 / height

    def _decode(self, raw: np.ndarray) -> np.ndarray:
        """Labels of a segmentation image (colour = scene geom index + 1, 24-bit RGB)."""
        lut = self._segment_lut()
        if len(lut) <= 256:
            # Fewer than 255 geoms drawn: the index is all in the red byte.
            return np.asarray(lut[raw[..., 0]])
        code = (
            raw[..., 0].astype(np.int32)
            | (raw[..., 1].astype(np.int32) << 8)
            | (raw[..., 2].astype(np.int32) << 16)
        )
        return np.asarray(lut[np.minimum(code, len(lut) - 1)])

    def _segment_lut(self) -> np.ndarray:
        """Label of each segmentation colour code (code = scene geom index + 1).

        Cached per scene layout: for a fixed model and option set `mjv_updateScene`
        adds the same geoms in the same order every frame.
        """
        mj = self._mj
        ngeom = self._scn.ngeom
        key = (ngeom, self._scn.geoms[0].objid if ngeom else -1,
               self._scn.geoms[ngeom - 1].objid if ngeom else -1)  # fmt: skip
        cached = self._lut_cache.get(key)
        if cached is not None:
            return cached
        lut = np.zeros(256 if ngeom < 255 else ngeom + 2, dtype=np.int32)
        for i in range(ngeom):
            g = self._scn.geoms[i]
            if g.segid >= 0 and g.objtype == mj.mjtObj.mjOBJ_GEOM and g.objid >= 0:
                lut[g.segid + 1] = self._labels[g.objid]
        self._lut_cache[key] = lut
        return lut

    def segmentation(self, cam: int) -> np.ndarray:
        """Full-scene labels of camera ``cam`` (all groups, background included): (H, W).

        Slower than `truth`; used to check that the foreground-only pass is exact.
        """
        self._check_open()
        mj = self._mj
        c = self._cams[cam]
        self._update(cam, truth=True, everything=True)
        rect = mj.MjrRect(0, 0, c.width, c.height)
        mj.mjr_render(rect, self._scn, self._ctx)
        raw = np.empty((c.height, c.width, 3), dtype=np.uint8)
        mj.mjr_readPixels(raw, None, rect, self._ctx)
        labels = self._decode(raw[::-1])
        warp = self._warps[cam]
        return warp.apply(labels, nearest=True) if warp is not None else labels


__all__ = ["PixelRect", "StereoRenderer", "TruthImages"]
