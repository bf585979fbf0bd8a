"""Domain randomisation: at each episode's start, a new look of the scene drawn from a task's
``[randomise]`` table (``diagrams.config.RandomiseConfig``), set in the running context.

What changes, and how Drake lets it change without building the diagram again. Every
``reconfigure_every`` episodes (as ManiSkill's reconfiguration: each costs a renderer):
  - the light: a new RenderEngineVtk in the context (a renderer's lights are fixed when it is
    made);
  - the floor's colour or texture, the arm links' and the target's colours: each geometry's
    perception role removed and assigned again with new properties (they cannot be replaced in
    place: drake#19123), while no renderer is there, so that the new one registers each once;
  - the target's size: ``SceneGraph.ChangeShape`` in the context.
Every episode:
  - the distractors' places: each block's weld to the world moved (its frame's pose is a
    parameter: the blocks add no degrees of freedom to the plant, and no cost to its steps);
  - the camera's pose: ``RgbdSensor.SetX_PB`` in the context;
  - pixel noise and blur: the greyscale converter's parameters.
The targets are not drawn here: a seed draws the same targets with randomisation on or off.
Each quantity has its own RNG stream, seeded from the env's reset seed, so one seed gives the
same frames.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    Box,
    Cylinder,
    GeometryId,
    PerceptionProperties,
    Rgba,
    Role,
    SceneGraph,
    Shape,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import FixedOffsetFrame
from pydrake.systems.framework import Context
from pydrake.systems.sensors import ImageIo

import sdf
from diagrams.builder import ReachDiagram
from diagrams.camera import (
    RENDERER,
    GreyscaleImage,
    camera_pose,
    make_renderer,
    randomised_lights,
)
from diagrams.config import RandomiseConfig, TaskConfig
from diagrams.shifts import BELOW, has_floor

STREAMS = ("light", "floor", "arm", "target", "camera", "distractors", "pixels")
# The blocks on a floor at z = 0, and on a floor added under the arm (BELOW).
DISTRACTORS_SDF = {False: "distractors_random.sdf", True: "distractors_random_below.sdf"}
AWAY = 100.0  # m along x: a block out of every camera's view
CONTRAST, REDRAWS = 0.15, 20  # the least grey difference of floor and target; draws to find it


def randomised_scene(task: TaskConfig) -> TaskConfig:
    """``task`` with what randomisation needs in its scene: the distractor blocks (out of view
    until an episode places them) and, where it has no floor and a texture may be drawn, a
    floor under the arm. A plain floor needs none: the background's colour is the renderer's
    (a textured floor under the planar arm costs 3.4 ms a frame, a plain one 0.6 ms, on
    llvmpipe; BENCHMARKS.md, "Randomisation")."""
    config = task.randomise
    if config is None:
        raise ValueError(f"task {task.name} has no [randomise] table: it cannot be randomised")
    scene = list(task.scene_sdfs)
    below = not has_floor(task)
    if below and set(config.floors) - {"plain"}:  # a texture needs a floor to lie on
        scene.append(BELOW["floor_plain.sdf"])
    if config.distractors[1] > 0:
        scene.append(DISTRACTORS_SDF[below])
    return task.replace(scene_sdfs=tuple(scene))


@dataclass(frozen=True)
class Appearance:
    """A reconfiguration's draws: light, colours and the target's size."""

    light: tuple[float, float, float]  # intensity, tilt and azimuth (degrees)
    floor: str | None  # "plain" or a texture; None: as built
    floor_grey: float
    link_tints: np.ndarray  # (link geometries, 3)
    target_tint: np.ndarray  # (3,)
    target_size: float


@dataclass(frozen=True)
class Look:
    """One episode's draws (what ``SceneRandomiser`` set)."""

    appearance: Appearance | None  # drawn at this episode's start; None: the last one's kept
    camera_shift: np.ndarray  # (3,) metres
    camera_tilt: np.ndarray  # (2,) degrees, about the camera's x and y
    distractors: np.ndarray  # (k, 3): x, y, yaw (degrees) of each block in view
    noise: float
    blur: bool


def _uniform(rng: np.random.Generator, bounds: tuple[float, float], size=None) -> np.ndarray:
    return rng.uniform(bounds[0], bounds[1], size)


def luma(rgb: np.ndarray) -> float:
    """ITU-R 601 luma of an RGB colour in [0, 1] (the camera's grey)."""
    return float(np.dot([0.299, 0.587, 0.114], rgb))


@functools.cache
def texture_luma(name: str) -> float:
    """A floor texture's mean grey, in [0, 1]; a plain floor's is 1 (its grey is its tint)."""
    if name == "plain":
        return 1.0
    return luma(np.asarray(ImageIo().Load(str(sdf.path(name))).data)[..., :3].mean((0, 1)) / 255)


def draw_appearance(
    config: RandomiseConfig,
    streams: dict[str, np.random.Generator],
    links: int,
    target_rgb: np.ndarray,
) -> Appearance:
    """A reconfiguration's light, colours and target size, each from its own stream. A floor
    whose grey comes within ``CONTRAST`` of the target's is drawn again (at most ``REDRAWS``
    times), so that the target stays visible on it."""
    rng = streams["light"]
    intensity, tilt = _uniform(rng, config.light_intensity), _uniform(rng, config.light_tilt)
    light = (float(intensity), float(tilt), float(rng.uniform(0.0, 360.0)))
    link_tints = _uniform(streams["arm"], config.link_tint, (links, 3))
    rng = streams["target"]
    target_tint, target_size = (
        _uniform(rng, config.target_tint, 3),
        _uniform(rng, config.target_size),
    )
    target = luma(np.clip(target_rgb + target_tint, 0.0, 1.0))
    rng = streams["floor"]
    floor, floor_grey = None, float(_uniform(rng, config.floor_grey))
    if config.floors:
        for _ in range(REDRAWS):
            floor = str(config.floors[rng.integers(len(config.floors))])
            floor_grey = float(_uniform(rng, config.floor_grey))
            if abs(floor_grey * texture_luma(floor) - target) >= CONTRAST:
                break
    return Appearance(light, floor, floor_grey, link_tints, target_tint, float(target_size))


def draw(
    config: RandomiseConfig,
    streams: dict[str, np.random.Generator],
    appearance: Appearance | None,
    view_half_width: float,
) -> Look:
    """One episode's look: ``appearance`` (or None), and its own camera, blocks and pixels."""
    rng = streams["camera"]
    shift, tilt = _uniform(rng, config.camera_shift, 3), _uniform(rng, config.camera_tilt, 2)
    rng = streams["distractors"]
    count = int(rng.integers(config.distractors[0], config.distractors[1] + 1))
    reach = 0.85 * view_half_width  # inside the view, clear of its border
    blocks = np.column_stack(
        [rng.uniform(-reach, reach, (count, 2)), rng.uniform(0.0, 180.0, count)]
    )
    rng = streams["pixels"]
    noise, blur = float(_uniform(rng, config.noise)), bool(rng.uniform() < config.blur)
    return Look(appearance, shift, tilt, blocks, noise, blur)


class SceneRandomiser:
    """Draws an episode's look and sets it in a ``ReachDiagram``'s context (the diagram built
    from ``randomised_scene``, with its camera)."""

    def __init__(self, reach: ReachDiagram) -> None:
        config = reach.config.randomise
        if config is None:
            raise ValueError(f"task {reach.config.name} has no [randomise] table")
        self.config = config
        self._reach = reach
        diagram, plant = reach.diagram, reach.plant
        self._scene_graph: SceneGraph = diagram.GetSubsystemByName("scene_graph")
        self._camera = diagram.GetSubsystemByName("camera")
        self._grey: GreyscaleImage = diagram.GetSubsystemByName("greyscale")
        self._source = plant.get_source_id()
        inspector = self._scene_graph.model_inspector()

        def visuals(instance) -> list[GeometryId]:
            bodies = map(plant.get_body, plant.GetBodyIndices(instance))
            return [g for body in bodies for g in plant.GetVisualGeometriesForBody(body)]

        def named(name: str) -> list[GeometryId]:
            if not plant.HasModelInstanceNamed(name):
                return []
            return visuals(plant.GetModelInstanceByName(name))

        self._links = visuals(reach.robot)
        self._target = visuals(reach.target)
        self._floor = named("floor")
        self._blocks: list[FixedOffsetFrame] = []  # each block's weld to the world, its frame
        if plant.HasModelInstanceNamed("distractors"):
            blocks = plant.GetModelInstanceByName("distractors")
            self._blocks = [
                plant.GetJointByName(f"block{i}_place", blocks).frame_on_parent()
                for i in range(len(named("distractors")))
            ]
        if config.distractors[1] > len(self._blocks):
            raise ValueError(
                f"randomise.distractors asks for up to {config.distractors[1]} blocks; the scene "
                f"has {len(self._blocks)} (build it from randomised_scene)"
            )
        ids = (*self._links, *self._target, *self._floor)
        self._properties = {
            g: PerceptionProperties(inspector.GetPerceptionProperties(g)) for g in ids
        }
        self._shapes: dict[GeometryId, Shape] = {g: inspector.GetShape(g) for g in ids}
        self._poses = {g: inspector.GetPoseInFrame(g) for g in ids}
        for g in self._target:
            if not isinstance(self._shapes[g], Box | Cylinder | Sphere):
                raise ValueError(
                    f"randomise.target_size scales box, cylinder and sphere targets; "
                    f"{reach.config.target_sdf} has a {type(self._shapes[g]).__name__}"
                )
        self._target_rgb = self._rgb(self._target[0])
        self._streams: dict[str, np.random.Generator] = {}
        self._episode = 0
        self.seed(None)

    def seed(self, seed: int | None) -> None:
        """New streams from ``seed`` (None: from fresh entropy); the next episode reconfigures."""
        root = np.random.SeedSequence(seed)
        self._streams = {
            name: np.random.default_rng(child)
            for name, child in zip(STREAMS, root.spawn(len(STREAMS)), strict=True)
        }
        self._episode = 0

    def start_episode(self, root: Context) -> Look:
        """Draw this episode's look and set it in ``root`` (the diagram's root context)."""
        every = self.config.reconfigure_every
        appearance = None
        if every > 0 and self._episode % every == 0:
            appearance = draw_appearance(
                self.config, self._streams, len(self._links), self._target_rgb
            )
        half_width = self._reach.config.camera.view_half_width
        look = draw(self.config, self._streams, appearance, half_width)
        self._episode += 1
        graph_context = self._scene_graph.GetMyMutableContextFromRoot(root)
        if appearance is not None:
            self._reconfigure(graph_context, appearance)
        self._place_blocks(self._reach.plant.GetMyMutableContextFromRoot(root), look.distractors)
        camera = self._reach.config.camera
        moved = dataclasses.replace(
            camera, offset=tuple(camera.offset + look.camera_shift),
            tilt=tuple(camera.tilt + look.camera_tilt),
        )  # fmt: skip
        self._camera.SetX_PB(self._camera.GetMyMutableContextFromRoot(root), camera_pose(moved))
        seed = int(self._streams["pixels"].integers(2**31))
        grey = self._grey.GetMyMutableContextFromRoot(root)
        self._grey.set_pixels(grey, look.noise, look.blur, seed)
        return look

    def _reconfigure(self, context: Context, appearance: Appearance) -> None:
        """Set ``appearance``: the geometries' new properties while no renderer is there, then
        a renderer with the new light, which registers each geometry once."""
        self._scene_graph.RemoveRenderer(context, RENDERER)
        camera = self._reach.config.camera
        if appearance.floor is not None:
            grey = np.full(3, appearance.floor_grey)
            for g in self._floor:
                self._recolour(context, g, grey, appearance.floor, absolute=True)
            if not self._floor:  # no floor: the background is the floor
                camera = dataclasses.replace(camera, clear_color=tuple(grey))
        for g, tint in zip(self._links, appearance.link_tints, strict=True):
            self._recolour(context, g, tint)
        for g in self._target:
            self._recolour(context, g, appearance.target_tint)
            shape = _scaled(self._shapes[g], appearance.target_size)
            self._scene_graph.ChangeShape(context, self._source, g, shape, self._poses[g])
        renderer = make_renderer(camera, randomised_lights(*appearance.light))
        self._scene_graph.AddRenderer(context, RENDERER, renderer)

    def _rgb(self, geometry: GeometryId) -> np.ndarray:
        """``geometry``'s colour as built (a default grey where it has none)."""
        colour = self._properties[geometry].GetPropertyOrDefault(
            "phong", "diffuse", Rgba(0.9, 0.9, 0.9, 1.0)
        )
        return np.array([colour.r(), colour.g(), colour.b()])

    def _recolour(
        self,
        context: Context,
        geometry: GeometryId,
        tint: np.ndarray,
        floor: str | None = None,
        absolute: bool = False,
    ) -> None:
        """Assign ``geometry`` its original perception properties with its colour moved by
        ``tint`` (set to it, if ``absolute``) and, for a floor, its texture (or none)."""
        properties = PerceptionProperties(self._properties[geometry])
        rgb = np.clip(tint if absolute else self._rgb(geometry) + tint, 0.0, 1.0)
        alpha = properties.GetPropertyOrDefault("phong", "diffuse", Rgba(1, 1, 1, 1)).a()
        properties.UpdateProperty("phong", "diffuse", Rgba(*rgb, alpha))
        if floor is not None:
            if properties.HasProperty("phong", "diffuse_map"):
                properties.RemoveProperty("phong", "diffuse_map")
            if floor != "plain":
                properties.AddProperty("phong", "diffuse_map", str(sdf.path(floor)))
        self._scene_graph.RemoveRole(context, self._source, geometry, Role.kPerception)
        self._scene_graph.AssignRole(context, self._source, geometry, properties)

    def _place_blocks(self, plant_context: Context, blocks: np.ndarray) -> None:
        for i, frame in enumerate(self._blocks):
            x, y, yaw = blocks[i] if i < len(blocks) else (AWAY + i, 0.0, 0.0)
            turn = RotationMatrix.MakeZRotation(np.radians(yaw))
            frame.SetPoseInParentFrame(plant_context, RigidTransform(turn, [x, y, 0.0]))

    def state(self) -> dict:
        """The streams' states and the episode count (for a checkpoint)."""
        streams = {name: rng.bit_generator.state for name, rng in self._streams.items()}
        return {"episode": self._episode, "streams": streams}

    def set_state(self, state: dict) -> None:
        """Streams and episode count as ``state`` gave them (a ValueError if malformed)."""
        try:
            streams = {}
            for name in STREAMS:
                rng = np.random.Generator(np.random.PCG64())
                rng.bit_generator.state = state["streams"][name]
                streams[name] = rng
            episode = state["episode"]
            if not isinstance(episode, int) or episode < 0:
                raise ValueError(f"episode count {episode!r}")
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"malformed randomisation state: {error}") from error
        self._streams, self._episode = streams, episode


def _scaled(shape: Shape, factor: float) -> Shape:
    """``shape`` ``factor`` times as wide (its height kept)."""
    if isinstance(shape, Cylinder):
        return Cylinder(shape.radius() * factor, shape.length())
    if isinstance(shape, Sphere):
        return Sphere(shape.radius() * factor)
    width, depth, height = shape.size()
    return Box(width * factor, depth * factor, height)
