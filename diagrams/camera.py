"""The top-down camera: a RenderEngineVtk renderer, an RgbdSensor and a greyscale converter."""

from __future__ import annotations

import os

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    SceneGraph,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageGrey8U, ImageRgba8U, RgbdSensor

from diagrams.config import CameraConfig

RENDERER = "vtk"
# Mesa's llvmpipe renders a 100x100 frame faster on one thread than on several (BENCHMARKS.md).
os.environ.setdefault("LP_NUM_THREADS", "0")


def _lights(config: CameraConfig) -> list[LightParameter]:
    """A headlight for the flat 2D scene; a sun and a soft fill light for the 3D scene.

    No shadows: on the software rasteriser they cost several frames' time (BENCHMARKS.md).
    """
    if not config.sun:
        return []  # RenderEngineVtk's default: one headlight, flat colours seen from above
    return _sun_and_fill([0.35, 0.25, -1.0], 0.85)


def _sun_and_fill(direction: list[float], intensity: float) -> list[LightParameter]:
    """A directional light fixed in the world and a 0.35 headlight that softens its shading."""
    sun = LightParameter(
        type="directional", frame="world", direction=direction, intensity=intensity
    )
    fill = LightParameter(type="directional", frame="camera", direction=[0, 0, 1], intensity=0.35)
    return [sun, fill]


def camera_pose(config: CameraConfig) -> RigidTransform:
    """X_WC: above the origin looking down -z, image x along world +x, image rows along -y;
    moved by the camera's ``offset`` and turned by its ``tilt`` (zero unless a shift sets them)."""
    down = RollPitchYaw(np.pi, 0.0, 0.0).ToRotationMatrix()
    tilt = RollPitchYaw(*np.radians(config.tilt), 0.0).ToRotationMatrix()
    return RigidTransform(down @ tilt, np.array([0.0, 0.0, config.height]) + config.offset)


def camera_info(config: CameraConfig) -> CameraInfo:
    return CameraInfo(width=config.width_px, height=config.height_px, fov_y=config.fov_y)


def project(config: CameraConfig, p_W: np.ndarray) -> np.ndarray:
    """The (column, row) pixel coordinates of the world point ``p_W``."""
    info = camera_info(config)
    p_C = camera_pose(config).inverse() @ np.asarray(p_W, dtype=float)
    return np.array(
        [
            info.focal_x() * p_C[0] / p_C[2] + info.center_x(),
            info.focal_y() * p_C[1] / p_C[2] + info.center_y(),
        ]
    )


def randomised_lights(intensity: float, tilt: float, azimuth: float) -> list[LightParameter]:
    """A directional light ``tilt`` degrees from straight down, from ``azimuth`` degrees, and a
    0.35 headlight (a randomised scene's; ``diagrams.randomise``)."""
    tilt, azimuth = np.radians(tilt), np.radians(azimuth)
    direction = [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)]
    return _sun_and_fill(direction, intensity)


def make_renderer(config: CameraConfig, lights: list[LightParameter] | None = None):
    """A RenderEngineVtk rendering headless through EGL, with ``lights`` (default: the
    camera's own, ``_lights``)."""
    params = RenderEngineVtkParams(
        backend="EGL",
        default_clear_color=list(config.clear_color),
        lights=_lights(config) if lights is None else lights,
    )
    return MakeRenderEngineVtk(params)


def add_top_down_camera(
    builder: DiagramBuilder, scene_graph: SceneGraph, config: CameraConfig
) -> RgbdSensor:
    """Add the renderer and a top-down RgbdSensor; render headless through EGL."""
    scene_graph.AddRenderer(RENDERER, make_renderer(config))
    core = RenderCameraCore(
        RENDERER, camera_info(config), ClippingRange(0.05, config.height + 5.0), RigidTransform()
    )
    # RgbdSensor needs a depth camera too; its port is never evaluated, so it never renders.
    depth = DepthRenderCamera(core, DepthRange(0.06, config.height + 4.0))
    sensor = builder.AddNamedSystem(
        "camera",
        RgbdSensor(
            parent_id=scene_graph.world_frame_id(),
            X_PB=camera_pose(config),
            color_camera=ColorRenderCamera(core, show_window=False),
            depth_camera=depth,
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


NOISE_MARGIN = 64  # the noise field's extra rows and columns, from which each frame's is cut


class GreyscaleImage(LeafSystem):
    """RGBA8 in, 8-bit grey (ITU-R 601 luma) out; optionally a 3x3 Gaussian blur and Gaussian
    pixel noise. Blur and noise are parameters (``set_pixels``): a randomised scene draws them
    per episode. A frame's noise is a window, at an offset hashed from the time, of a field
    drawn once from the noise seed: a function of the seed and the time alone, at a ninth
    of the cost of drawing each frame's anew (0.03 ms against 0.29)."""

    def __init__(self, width: int, height: int, blur: bool = False) -> None:
        super().__init__()
        self._field: tuple[tuple[float, int], np.ndarray] | None = None  # (noise, seed), field
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        # [noise standard deviation (grey levels), blur (0 or 1), noise seed]
        self._pixels = self.DeclareNumericParameter(BasicVector([0.0, float(blur), 0.0]))
        self.DeclareAbstractOutputPort(
            "image", lambda: AbstractValue.Make(ImageGrey8U(width, height)), self._calc
        )

    def set_pixels(self, context: Context, noise: float, blur: bool, seed: int) -> None:
        """This system's noise (grey levels) and blur in ``context``, noise drawn from ``seed``."""
        context.get_mutable_numeric_parameter(self._pixels).SetFromVector(
            [noise, float(blur), seed]
        )

    def _calc(self, context: Context, output: AbstractValue) -> None:
        noise, blur, seed = context.get_numeric_parameter(self._pixels).value()
        rgb = self.get_input_port(0).Eval(context).data[..., :3].astype(np.uint16)
        # Integer luma weights 77, 150, 29 (sum 256) for 0.299, 0.587, 0.114.
        grey = (rgb[..., 0] * 77 + rgb[..., 1] * 150 + rgb[..., 2] * 29) >> 8
        if blur:
            grey = _gaussian_3x3(grey)
        if noise > 0:
            grey = np.clip(
                grey + self._noise(noise, int(seed), context.get_time(), grey.shape), 0, 255
            )
        output.get_mutable_value().mutable_data[..., 0] = grey

    def _noise(self, noise: float, seed: int, time: float, shape: tuple[int, int]) -> np.ndarray:
        """This frame's noise, whole grey levels: a window of the seed's field."""
        if self._field is None or self._field[0] != (noise, seed):
            size = (shape[0] + NOISE_MARGIN, shape[1] + NOISE_MARGIN)
            field = np.rint(np.random.default_rng(seed).normal(0.0, noise, size))
            self._field = ((noise, seed), field.astype(np.int16))
        offset = (round(time * 1e6) * 2654435761 + seed) % NOISE_MARGIN**2  # Knuth's hash
        row, column = divmod(offset, NOISE_MARGIN)
        return self._field[1][row : row + shape[0], column : column + shape[1]]


def _gaussian_3x3(image: np.ndarray) -> np.ndarray:
    """Separable [1, 2, 1] / 4 blur with edge padding (integer arithmetic)."""
    padded = np.pad(image.astype(np.uint16), 1, mode="edge")
    rows = padded[:-2] + 2 * padded[1:-1] + padded[2:]
    return (rows[:, :-2] + 2 * rows[:, 1:-1] + rows[:, 2:] + 8) >> 4
