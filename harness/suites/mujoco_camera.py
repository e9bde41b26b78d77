"""One-pass RGB + metric depth from a MuJoCo camera, and the env base every MuJoCo-based suite
(Meta-World, robosuite, Adroit) builds on.

Two details decide whether depth is metric to the millimetre (both checked against MuJoCo ray casts
in tests/test_metaworld_suite.py):
- multisampling is off (``vis.quality.offsamples = 0``): a resolved MSAA depth buffer mixes
  sub-pixel samples and was 4-8 mm off on slanted surfaces at 128x128; without it depth matches
  ray casts to ~1e-6 m and rendering is ~2x faster (at the cost of anti-aliased edges in RGB);
- the depth buffer is read in MuJoCo's reversed-Z mode (``mjDEPTH_ZEROFAR``), whose float precision
  holds at a metre or two, and converted with the model's near/far clip planes.
"""

from __future__ import annotations

import atexit
import math

import numpy as np

from harness import gl
from harness.errors import HarnessError
from harness.suites.base import CameraModel, RenderingSuiteEnv, SuiteConfig
from harness.suites.pointcloud import PointCloudSpec, point_clouds


def reversed_zbuffer_to_metres(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Reversed-Z depth-buffer values (1 at the near plane, 0 at the far plane) to metres along
    the optical axis: the inverse of the perspective projection near*far / (z*(far-near) + near)."""
    z = zbuffer.astype(np.float64)
    return (near * far / (z * (far - near) + near)).astype(np.float32)


class MujocoRGBDCamera:
    def __init__(self, model, data, camera_id: int, height: int, width: int,
                 visible_geom_groups: tuple[int, ...] | None = None):
        import mujoco

        self._mujoco = mujoco
        self._model, self._data = model, data
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.height, self.width = height, width
        self.near = float(model.vis.map.znear * model.stat.extent)
        self.far = float(model.vis.map.zfar * model.stat.extent)
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=10_000)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id
        self._option = mujoco.MjvOption()
        if visible_geom_groups is not None:  # e.g. robosuite: visual meshes only, not collision geoms
            self._option.geomgroup[:] = [int(g in visible_geom_groups) for g in range(len(self._option.geomgroup))]
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._zbuffer = np.empty((height, width), dtype=np.float32)
        # Free the GL context before MuJoCo's own exit hook terminates the EGL display.
        atexit.register(self.close)

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 (H, W, 3), depth float32 metres (H, W)), row 0 at the top of the image."""
        mj = self._mujoco
        self._gl.make_current()
        mj.mjv_updateScene(self._model, self._data, self._option, None, self._camera,
                           mj.mjtCatBit.mjCAT_ALL, self._scene)
        mj.mjr_render(self._rect, self._scene, self._context)
        mj.mjr_readPixels(self._rgb, self._zbuffer, self._rect, self._context)
        # OpenGL rows run bottom-up.
        return self._rgb[::-1].copy(), reversed_zbuffer_to_metres(self._zbuffer[::-1], self.near, self.far)

    def gl_strings(self) -> dict[str, str]:
        """The OpenGL implementation that renders the frames (vendor, renderer, version strings)."""
        from OpenGL import GL

        self._gl.make_current()
        return {name.lower(): GL.glGetString(getattr(GL, f"GL_{name}")).decode()
                for name in ("VENDOR", "RENDERER", "VERSION")}

    def close(self) -> None:
        if self._gl is not None:
            self._context.free()
            self._gl.free()
            self._gl = None


def fixed_camera_model(model, data, camera_id: int, name: str, height: int, width: int, *,
                       rotate_180: bool = False) -> CameraModel:
    """The pinhole model of a fixed MuJoCo camera as rendered by `MujocoRGBDCamera` (square pixels,
    vertical field of view `cam_fovy`), in the OpenCV convention; ``rotate_180`` for frames a suite
    turns upright with ``img[::-1, ::-1]``. Needs ``mj_forward`` to have run (for ``cam_xpos``)."""
    # math.tan, not np.tan: numpy's AVX-512 tan is 1 ULP off at 30 degrees (Meta-World's fovy 60), so
    # the focal length, the point clouds and the stores' hashes depended on the host's CPU.
    fovy = math.radians(float(model.cam_fovy[camera_id]))
    focal = 0.5 * height / math.tan(0.5 * fovy)
    intrinsics = np.array([[focal, 0.0, (width - 1) / 2.0],
                           [0.0, focal, (height - 1) / 2.0],
                           [0.0, 0.0, 1.0]])
    # MuJoCo cameras look along -z with +y up; OpenCV looks along +z with +y down.
    rotation = data.cam_xmat[camera_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    if rotate_180:
        rotation = rotation @ np.diag([-1.0, -1.0, 1.0])
    cam_to_world = np.eye(4)
    cam_to_world[:3, :3] = rotation
    cam_to_world[:3, 3] = data.cam_xpos[camera_id]
    return CameraModel(name, height, width, intrinsics, cam_to_world)


class MujocoSuiteEnv(RenderingSuiteEnv):
    """What every MuJoCo suite env shares: its model and data, one fixed camera's upright RGB and
    metric depth (0 = no return) with the point clouds of the suite's crops, the observation keys,
    the camera model, and closing. A subclass wraps its simulator env in ``_env``, calls
    `_init_mujoco` once, and adds a frame to each observation with `_with_frame`."""

    _renderer: MujocoRGBDCamera | None = None

    def _init_mujoco(self, model, data, config: SuiteConfig, task: str, *, render: bool, camera: str,
                     image_size: tuple[int, int], visible_geom_groups: tuple[int, ...] | None = None) -> None:
        import mujoco

        self.task = task
        self.max_episode_steps = config.max_episode_steps
        self.success_rule = config.success_rule
        self._model, self._data = model, data
        if not config.shadows:
            model.light_castshadow[:] = 0
        if not render:
            return
        if camera not in config.cameras:
            raise HarnessError(f"unknown camera {camera!r}; known: {', '.join(config.cameras)}")
        spec = config.cameras[camera]
        # A camera entry may name the XML camera it moves (`model_camera`) and its new position
        # (`pos`), e.g. 3D Diffusion Policy's placement of Meta-World's corner2, and ask for frames
        # turned upright (`rotate_180`).
        model_camera = spec.get("model_camera", camera)
        camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, model_camera)
        if camera_id < 0:
            raise HarnessError(f"camera {model_camera!r} is not in the {task} model")
        if "pos" in spec:
            model.cam_pos[camera_id] = np.asarray(spec["pos"], dtype=np.float64)
        self._rotate_180 = bool(spec.get("rotate_180", False))
        self._max_depth = config.max_valid_depth_m
        self._point_clouds = PointCloudSpec.from_config(config.point_cloud) if config.point_cloud else None
        height, width = image_size
        mujoco.mj_forward(model, data)
        self._camera_model = fixed_camera_model(model, data, camera_id, camera, height, width,
                                                rotate_180=self._rotate_180)  # a fixed camera: once
        try:
            self._renderer = MujocoRGBDCamera(model, data, camera_id, height, width,
                                              visible_geom_groups=visible_geom_groups)
            self._renderer.render()
        except Exception as exc:
            raise HarnessError(f"offscreen rendering failed with MUJOCO_GL={gl.ensure_backend()} ({exc}); "
                               "run `harness doctor`") from exc

    @property
    def model(self):
        """The MuJoCo model (for geometry checks such as ray casts against rendered depth)."""
        return self._model

    @property
    def data(self):
        return self._data

    def _with_frame(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """obs plus the current frame (rgb, depth, point clouds) when the env renders and its caller
        reads a frame (`observe_only`)."""
        if self._renderer is None or not self._frames_wanted:
            return obs
        rgb, depth = self._renderer.render()
        depth[depth > self._max_depth] = 0.0
        if self._rotate_180:
            rgb, depth = rgb[::-1, ::-1], depth[::-1, ::-1]
        obs["rgb"] = np.ascontiguousarray(rgb)
        obs["depth"] = np.ascontiguousarray(depth)
        if self._point_clouds is not None:
            obs.update(point_clouds(obs["depth"], self._camera_model, self._point_clouds))
        return obs

    @property
    def renders(self) -> bool:
        return self._renderer is not None

    def camera_model(self) -> CameraModel | None:
        return self._camera_model if self._renderer is not None else None

    def renderer_info(self) -> dict[str, str] | None:
        if self._renderer is None:
            return None
        try:
            return self._renderer.gl_strings()
        except Exception:  # provenance only: never lose a collection over it
            return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._env.close()
