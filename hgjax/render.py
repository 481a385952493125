"""The hand and the object at a trial's final grasp, drawn by MuJoCo's offscreen renderer.

Headless machines render through EGL (GPU machines) or OSMesa (CPU ones): MuJoCo picks
its OpenGL backend from `MUJOCO_GL` when it is first imported, so a command that draws
calls `choose_gl` before anything imports `mujoco`; a value the user set is kept. When
no backend works, `render_grasp` says why in one line instead of drawing.

A trial's record keeps its contacts, not its joint angles, so the hand's pose is solved
again here in MuJoCo C (`scenes.scene.dls_ik`, the iteration of the rollout's IK, in
float64): the staged closing onto the first touch, then from probe to probe onto each
contact, warm-started as the trial's own IK is. The fingertips end on the final contacts;
the links' angles are MuJoCo C's solution of the trial's IK problems, not its own
float32 numbers.
"""

from __future__ import annotations

import glob
import os

import numpy as np

GL = "MUJOCO_GL"
SIZE = (400, 560)
"""Height, width of a rendered view (pixels)."""
CAMERAS = (
    {"lookat": (0.0, 0.0, 0.012), "distance": 0.165, "azimuth": 55.0, "elevation": -16.0},
    {"lookat": (0.0, 0.0, 0.012), "distance": 0.165, "azimuth": 125.0, "elevation": -16.0},
)
"""MuJoCo's free camera, a little above the object: in front and to the left finger's side
(−x), then to the right finger's (+x), each seeing that fingertip's contact."""
BACKGROUND = 255
SHADOW_MAP = 1024
"""Pixels a side of the light's shadow map (MuJoCo's default 4,096)."""
OBJECT_RGBA = (0.35, 0.55, 0.85, 1.0)
_NORMAL_MM = 25.0
MARK_RGBA = (0.84, 0.37, 0.0, 1.0)  # vermillion, as the figure's final contacts
_EYE = np.eye(3).ravel()


def default_gl() -> str:
    """`egl` where an NVIDIA GPU is present, `osmesa` elsewhere (CPU rendering)."""
    return "egl" if glob.glob("/dev/nvidia[0-9]*") else "osmesa"


def choose_gl() -> str:
    """Set `MUJOCO_GL` for headless rendering unless the user has; returns its value.
    Only effective before `mujoco` is first imported."""
    return os.environ.setdefault(GL, default_gl())


def grasp_pose(scene, x: np.ndarray) -> np.ndarray:
    """Joint angles (nq,) of the hand at the end of a trial whose contacts were `x`
    (P, k, 3) probe by probe (index 0 the first touch), solved as the module says."""
    import mujoco

    from hgjax.trial.kinematics import IK_DAMPING, IK_ITERATIONS, PITCH_WEIGHT
    from scenes.scene import APPROACH_STAGES, dls_ik, hand_info, open_points, open_pose

    m = scene.model
    d, info = mujoco.MjData(m), hand_info(m)
    q = open_pose().copy()
    start = open_points()[:, -1]
    for j in range(1, APPROACH_STAGES + 1):
        target = start + j / APPROACH_STAGES * (x[0] - start)
        q = dls_ik(m, d, info, q, target, IK_ITERATIONS, IK_DAMPING, np.pi / 2, PITCH_WEIGHT)
    moved = np.r_[True, np.any(np.abs(np.diff(x, axis=0)) > 0, axis=(1, 2))]
    for target in x[moved]:
        q = dls_ik(m, d, info, q, target, IK_ITERATIONS, IK_DAMPING)
    return q


def render_grasp(
    scene, quat, pos, q, contacts, normals, cameras=CAMERAS, size=SIZE
) -> tuple[list[np.ndarray], str | None]:
    """The hand at joint angles q holding the object at its pose (quat wxyz, pos), the
    final contacts (k, 3) and their outward normals marked, from each of `cameras`:
    (H, W, 3) uint8 images on white, and None; or no image and the one-line reason.

    One render a view: its colour and depth buffers are read together, and the pixels
    the depth buffer holds at the far plane (nothing drawn) are made white."""
    try:
        import mujoco
    except ImportError as err:  # a broken install, or MUJOCO_GL set to a bad value
        return [], f"MuJoCo cannot render here ({_why(err)})"
    backend = os.environ.get(GL, "").lower() or "glfw"
    m = _render_model(scene.model)
    d = mujoco.MjData(m)
    d.qpos[:] = q
    d.mocap_pos[0], d.mocap_quat[0] = pos, quat
    mujoco.mj_kinematics(m, d)
    height, width = size
    m.vis.global_.offwidth, m.vis.global_.offheight = max(width, 640), max(height, 480)
    try:
        gl = mujoco.GLContext(m.vis.global_.offwidth, m.vis.global_.offheight)
        gl.make_current()
    except Exception as err:  # each backend fails its own way (ImportError, RuntimeError...)
        return [], f"MuJoCo's {backend} renderer is unavailable ({_why(err)}){_hint(backend)}"
    images, context = [], None
    try:
        context = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
        # Reversed depth: the far plane, where nothing was drawn, reads exactly 0.
        context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        scn, option = mujoco.MjvScene(m, maxgeom=1000), mujoco.MjvOption()
        rect = mujoco.MjrRect(0, 0, width, height)
        rgb = np.empty((height, width, 3), np.uint8)
        depth = np.empty((height, width), np.float32)
        for view in cameras:
            camera = mujoco.MjvCamera()
            camera.lookat[:] = view["lookat"]
            camera.distance, camera.azimuth = view["distance"], view["azimuth"]
            camera.elevation = view["elevation"]
            mujoco.mjv_updateScene(m, d, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, scn)
            _mark(scn, contacts, normals)
            mujoco.mjr_render(rect, scn, context)
            mujoco.mjr_readPixels(rgb, depth, rect, context)
            image = np.flipud(rgb).copy()  # OpenGL's rows run bottom to top
            image[np.flipud(depth) <= 0] = BACKGROUND
            images.append(image)
    finally:  # the context's GL objects first, while its GL context is current
        if context is not None:
            context.free()
        gl.free()
    return images, None


def _render_model(model):
    """A copy of the scene's model as it should look: the object in its material's colour
    (the hand's default geom colour would override it) and a brighter headlight."""
    import copy

    import mujoco

    m = copy.deepcopy(model)
    obj = m.geom_bodyid == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    m.geom_rgba[obj] = OBJECT_RGBA
    m.geom_matid[obj] = -1
    m.vis.headlight.ambient[:] = 0.35
    m.vis.headlight.diffuse[:] = 0.55
    # The figure shows a view at about half its pixels, through an antialiasing filter:
    # that smooths its edges, so the render takes no multisampling, and its light's
    # shadow map need not be finer than the view.
    m.vis.quality.offsamples = 0
    m.vis.quality.shadowsize = SHADOW_MAP
    return m


def _mark(scn, contacts, normals) -> None:
    """Spheres at the contacts, arrows along their outward normals."""
    import mujoco

    rgba = np.array(MARK_RGBA, np.float32)
    for x, n in zip(np.asarray(contacts, float), np.asarray(normals, float), strict=True):
        if scn.ngeom + 2 > scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, 2.5e-3), x, _EYE, rgba)
        scn.ngeom += 1
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), _EYE, rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 1.5e-3, x, x + _NORMAL_MM * 1e-3 * n)
        scn.ngeom += 1


def _hint(backend: str) -> str:
    if backend == "osmesa":
        return "; install OSMesa (Debian: apt-get install libosmesa6)"
    if backend == "glfw":
        return f"; headless machines need {GL}=egl or {GL}=osmesa"
    return ""


def _why(err: Exception) -> str:
    lines = str(err).strip().splitlines()
    text = f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__
    return text if len(text) <= 160 else text[:157] + "..."
