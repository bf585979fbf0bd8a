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
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem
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
    sun = LightParameter(
        type="directional", frame="world", direction=[0.35, 0.25, -1.0], intensity=0.85
    )
    fill = LightParameter(type="directional", frame="camera", direction=[0, 0, 1], intensity=0.35)
    return [sun, fill]


def camera_pose(config: CameraConfig) -> RigidTransform:
    """X_WC: above the origin looking down -z, image x along world +x, image rows along -y."""
    return RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, config.height])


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


def add_top_down_camera(
    builder: DiagramBuilder, scene_graph: SceneGraph, config: CameraConfig
) -> RgbdSensor:
    """Add the renderer and a top-down RgbdSensor; render headless through EGL."""
    params = RenderEngineVtkParams(
        backend="EGL",
        default_clear_color=list(config.clear_color),
        lights=_lights(config),
    )
    scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(params))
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


class GreyscaleImage(LeafSystem):
    """RGBA8 in, 8-bit grey (ITU-R 601 luma) out; optionally a 3x3 Gaussian blur."""

    def __init__(self, width: int, height: int, blur: bool = False) -> None:
        super().__init__()
        self._blur = blur
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self.DeclareAbstractOutputPort(
            "image", lambda: AbstractValue.Make(ImageGrey8U(width, height)), self._calc
        )

    def _calc(self, context: Context, output: AbstractValue) -> None:
        rgb = self.get_input_port(0).Eval(context).data[..., :3].astype(np.uint16)
        # Integer luma weights 77, 150, 29 (sum 256) for 0.299, 0.587, 0.114.
        grey = (rgb[..., 0] * 77 + rgb[..., 1] * 150 + rgb[..., 2] * 29) >> 8
        if self._blur:
            grey = _gaussian_3x3(grey)
        output.get_mutable_value().mutable_data[..., 0] = grey


def _gaussian_3x3(image: np.ndarray) -> np.ndarray:
    """Separable [1, 2, 1] / 4 blur with edge padding (integer arithmetic)."""
    padded = np.pad(image.astype(np.uint16), 1, mode="edge")
    rows = padded[:-2] + 2 * padded[1:-1] + padded[2:]
    return (rows[:, :-2] + 2 * rows[:, 1:-1] + rows[:, 2:] + 8) >> 4
