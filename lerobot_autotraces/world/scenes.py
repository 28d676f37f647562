"""Seeded scene families: walls, static obstacles, pedestrians with their own routes, a robot start and goals.

Every family draws its layout from one seed, so an episode is reproducible from (families, seed, index),
and any family can be left out of a corpus to test on scenes of a kind never seen in training.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .shapes import RGB, Obstacle, ObstacleField, box, cylinder

Point = tuple[float, float]


@dataclass(frozen=True)
class PedestrianSpec:
    """A pedestrian who walks from `start` to `goal` and back again, at its own pace."""

    # Where its walk begins (m).
    start: Point
    # Where it turns back (m).
    goal: Point
    # Its position at t = 0, part way from start to goal (m).
    position: Point
    # Preferred walking speed (m/s).
    speed: float
    # Body radius (m).
    radius: float
    # Standing height (m).
    height: float
    # Shirt colour (RGB).
    shirt: RGB
    # Trousers colour (RGB).
    trousers: RGB
    # Skin colour (RGB).
    skin: RGB


@dataclass(frozen=True)
class FloorPatch:
    """A painted rectangle of floor (road, lawn, lane marking, rug): seen by the camera, no obstacle."""

    # Centre (x, y) in metres.
    center: Point
    # Half extents (m).
    size: Point
    # Colour (RGB).
    colour: RGB


@dataclass(frozen=True)
class Scene:
    """Everything static about one episode's world, plus where its pedestrians and the robot start."""

    # Scene family ("corridor", "plaza", "office", "street").
    family: str
    # Seed the layout was drawn from.
    seed: int
    # Walkable area (xmin, ymin, xmax, ymax) in metres; leaving it counts as a collision.
    bounds: tuple[float, float, float, float]
    # Walls and static obstacles.
    obstacles: tuple[Obstacle, ...]
    # Pedestrians.
    pedestrians: tuple[PedestrianSpec, ...]
    # Robot start pose (x, y, yaw).
    robot_start: tuple[float, float, float]
    # Goals the robot visits in order; reaching the last ends the episode.
    robot_goals: tuple[Point, ...]
    # The two alternating floor tile colours (RGB).
    floor_colours: tuple[RGB, RGB]
    # Floor tile size (m).
    tile_m: float
    # Colour above the walls: sky outdoors, ceiling indoors (RGB).
    sky: RGB
    # Painted floor areas drawn over the tiles.
    floor_patches: tuple[FloorPatch, ...] = field(default=())

    @cached_property
    def obstacle_field(self) -> ObstacleField:
        return ObstacleField(self.obstacles, self.bounds)


def _colour(rng: np.random.Generator, base: Sequence[int], spread: int = 25) -> RGB:
    """`base` made lighter or darker by up to `spread` and tinted by a third of it, so greys stay grey."""
    tint = rng.integers(-(spread // 3), spread // 3 + 1, 3)
    values = np.clip(np.asarray(base) + rng.integers(-spread, spread + 1) + tint, 0, 255)
    return int(values[0]), int(values[1]), int(values[2])


# Base colours by obstacle kind (jittered per instance) and of people's clothes.
_KIND_COLOURS = {
    "wall": (200, 195, 180),
    "crate": (150, 110, 70),
    "bench": (120, 85, 50),
    "plant": (60, 130, 60),
    "cabinet": (170, 170, 175),
    "pillar": (185, 180, 170),
    "bin": (70, 90, 80),
    "desk": (190, 160, 120),
    "lamp": (60, 60, 65),
    "tree": (100, 70, 45),
    "table": (200, 200, 195),
    "sign": (220, 60, 40),
    "fountain": (150, 160, 170),
    "kiosk": (90, 120, 170),
    "curb": (150, 150, 145),
}
_CLOTHES = [(200, 40, 40), (40, 70, 180), (230, 200, 40), (40, 150, 70), (240, 240, 240), (30, 30, 30)]
_SKIN = [(241, 194, 167), (224, 172, 130), (198, 134, 96), (141, 85, 54), (92, 58, 38)]
_CAR_COLOURS = [(180, 30, 30), (30, 60, 140), (220, 220, 220), (40, 40, 40), (120, 120, 130)]


class _Builder:
    """Collects one scene's obstacles and checks free space against them as they are added."""

    def __init__(self, rng: np.random.Generator, bounds: tuple[float, float, float, float]) -> None:
        self.rng = rng
        self.bounds = bounds
        self.obstacles: list[Obstacle] = []
        self.patches: list[FloorPatch] = []

    def clearance(self, points: np.ndarray) -> np.ndarray:
        return ObstacleField(self.obstacles, self.bounds).clearance(points)

    def add(self, kind: str, center: Point, size: Point | float, height: float, angle: float = 0.0) -> None:
        """Add a box (size = half extents) or, with a scalar size, a cylinder of that radius."""
        kind = str(kind)
        colour = _colour(self.rng, _KIND_COLOURS[kind])
        if isinstance(size, tuple):
            self.obstacles.append(box(kind, center, size, height, colour, angle))
        else:
            self.obstacles.append(cylinder(kind, center, size, height, colour))

    def place(self, kind: str, size: Point | float, height: float, margin: float, tries: int = 30) -> None:
        """Add an obstacle at a random spot at least `margin` from everything else, if one is found."""
        xmin, ymin, xmax, ymax = self.bounds
        extent = max(size) if isinstance(size, tuple) else size
        for _ in range(tries):
            center = (self.rng.uniform(xmin + 1, xmax - 1), self.rng.uniform(ymin + 1, ymax - 1))
            if self.clearance(np.array([center]))[0] >= margin + extent:
                self.add(kind, center, size, height, float(self.rng.uniform(0, math.pi)))
                return

    def facade(self, start: Point, stop: Point, depth: float, heights: tuple[float, float]) -> None:
        """A row of building fronts (boxes of varied height and colour) from `start` to `stop`, its back side
        `depth` to the right of the direction of travel (outside the walkable area)."""
        (x0, y0), (x1, y1) = start, stop
        length, angle = math.hypot(x1 - x0, y1 - y0), math.atan2(y1 - y0, x1 - x0)
        along, right = (
            np.array([math.cos(angle), math.sin(angle)]),
            np.array([math.sin(angle), -math.cos(angle)]),
        )
        position = 0.0
        while position < length:
            width = min(self.rng.uniform(6, 12), length - position)
            center = np.array(start) + along * (position + width / 2) + right * depth / 2
            colour = _colour(self.rng, (190, 160, 130), 60)
            height = self.rng.uniform(*heights)
            self.obstacles.append(box("facade", center, (width / 2, depth / 2), height, colour, angle))
            position += width

    def free_point(self, margin: float, tries: int = 100) -> Point | None:
        xmin, ymin, xmax, ymax = self.bounds
        for _ in range(tries):
            point = (self.rng.uniform(xmin, xmax), self.rng.uniform(ymin, ymax))
            if self.clearance(np.array([point]))[0] >= margin:
                return point
        return None

    def line_is_clear(self, a: Point, b: Point, margin: float) -> bool:
        steps = max(2, int(math.dist(a, b) / 0.2) + 1)
        points = np.linspace(a, b, steps)
        return bool((self.clearance(points) >= margin).all())

    def pedestrians(
        self, count: int, endpoints: Callable[[], tuple[Point, Point]], robot_start: Point, min_length: float
    ) -> tuple[PedestrianSpec, ...]:
        """Up to `count` pedestrians on straight, obstacle-free routes, none starting near the robot or each
        other (the social-force model only has to handle people and the robot, not to find paths)."""
        people: list[PedestrianSpec] = []
        for _ in range(count):
            for _ in range(40):
                radius = float(self.rng.uniform(0.2, 0.27))
                a, b = endpoints()
                if math.dist(a, b) < min_length or not self.line_is_clear(a, b, radius + 0.15):
                    continue
                position = tuple(np.array(a) + self.rng.uniform(0, 0.8) * (np.array(b) - np.array(a)))
                if math.dist(position, robot_start) < 3.0 or any(
                    math.dist(position, other.position) < 1.0 for other in people
                ):
                    continue
                people.append(
                    PedestrianSpec(
                        start=(float(a[0]), float(a[1])),
                        goal=(float(b[0]), float(b[1])),
                        position=(float(position[0]), float(position[1])),
                        speed=float(np.clip(self.rng.normal(1.25, 0.15), 0.8, 1.6)),
                        radius=radius,
                        height=float(self.rng.uniform(1.55, 1.9)),
                        shirt=_colour(self.rng, _CLOTHES[self.rng.integers(len(_CLOTHES))], 30),
                        trousers=_colour(self.rng, _CLOTHES[self.rng.integers(len(_CLOTHES))], 20),
                        skin=_colour(self.rng, _SKIN[self.rng.integers(len(_SKIN))], 10),
                    )
                )
                break
        return tuple(people)

    def goals(self, start: Point, count: int, spacing: float, margin: float) -> tuple[Point, ...]:
        """`count` free goal points, each at least `spacing` from the one before."""
        goals: list[Point] = []
        previous = start
        for _ in range(200):
            if len(goals) == count:
                break
            point = self.free_point(margin)
            if point is not None and math.dist(point, previous) >= spacing:
                goals.append((float(point[0]), float(point[1])))
                previous = point
        return tuple(goals)


def _corridor(rng: np.random.Generator) -> dict:
    """A long indoor corridor; crates, benches, plants and cabinets against the walls, now and then a pillar
    in the middle, people walking both ways: the robot weaves between them."""
    length, width = rng.uniform(50, 80), rng.uniform(3.0, 4.2)
    half = width / 2
    b = _Builder(rng, (0.0, -half, length, half))
    for side in (-1, 1):
        b.add("wall", (length / 2, side * (half + 0.1)), (length / 2 + 0.2, 0.1), 2.6)
    for end in (-0.1, length + 0.1):
        b.add("wall", (end, 0.0), (0.1, half + 0.2), 2.6)
    x = rng.uniform(5, 8)
    while x < length - 5:
        side = rng.choice([-1.0, 1.0])
        kind = str(rng.choice(["crate", "bench", "plant", "cabinet", "bin", "pillar"]))
        if kind == "pillar" and half - 1.3 < 0.35:
            kind = "crate"  # too narrow to pass a pillar in the middle
        if kind == "pillar":
            b.add("pillar", (x, rng.uniform(-0.2, 0.2)), min(rng.uniform(0.15, 0.3), half - 1.5), 2.6)
        elif kind in ("plant", "bin"):
            radius = min(rng.uniform(0.25, 0.4), (width - 1.5) / 2)
            b.add(kind, (x, side * (half - radius - 0.05)), radius, rng.uniform(0.8, 1.4))
        else:
            along, depth, height = {
                "crate": (0.4, 0.45, 0.8),
                "bench": (0.8, 0.22, 0.45),
                "cabinet": (0.5, 0.25, 1.8),
            }[kind]
            depth = min(depth * rng.uniform(0.7, 1.3), (width - 1.5) / 2)
            height *= rng.uniform(0.7, 1.3) if kind == "crate" else 1.0
            b.add(kind, (x, side * (half - depth - 0.05)), (along * rng.uniform(0.7, 1.3), depth), height)
        x += rng.uniform(5, 9)
    start = (1.5, float(rng.uniform(-0.3, 0.3)))

    def endpoints() -> tuple[Point, Point]:
        lane = half - 0.45
        return (
            (rng.uniform(1, length - 1), rng.uniform(-lane, lane)),
            (rng.uniform(1, length - 1), rng.uniform(-lane, lane)),
        )

    return dict(
        builder=b,
        pedestrians=b.pedestrians(int(rng.integers(3, 8)), endpoints, start, 12.0),
        robot_start=(*start, 0.0),
        robot_goals=((length - 1.5, float(rng.uniform(-0.4, 0.4))),),
        floor_colours=((175, 170, 160), (150, 146, 138)),
        tile_m=0.6,
        sky=(235, 235, 228),
    )


def _street(rng: np.random.Generator) -> dict:
    """A city sidewalk between shop fronts and a curb with parked cars; lamp posts, trees, café tables and
    benches line it, and people walk both ways."""
    length, width = rng.uniform(55, 85), rng.uniform(4.0, 6.0)
    b = _Builder(rng, (0.0, 0.0, length, width))
    b.facade((length + 5, width), (-5, width), 1.0, (4.0, 12.0))
    b.add("curb", (length / 2, -0.1), (length / 2 + 5, 0.1), 0.15)
    b.patches.append(FloorPatch((length / 2, -4.4), (length / 2 + 40, 4.2), (70, 70, 75)))
    for x in np.arange(-5, length + 5, 4.0):
        b.patches.append(FloorPatch((float(x), -4.4), (1.0, 0.07), (235, 235, 235)))
    x = rng.uniform(-3, 3)
    while x < length + 5:
        if rng.random() < 0.7:
            colour = _CAR_COLOURS[rng.integers(len(_CAR_COLOURS))]
            b.obstacles.append(box("car", (x, -1.3), (2.2, 0.9), 1.45, _colour(rng, colour, 15)))
        x += rng.uniform(5.5, 8)
    for x in np.arange(rng.uniform(3, 8), length - 2, rng.uniform(10, 15)):
        b.add(
            rng.choice(["lamp", "tree"]), (float(x), 0.4), float(rng.uniform(0.08, 0.2)), rng.uniform(3, 4.5)
        )
    x = rng.uniform(5, 9)
    while x < length - 5:
        kind = rng.choice(["table", "bench", "sign", "bin", "plant"])
        if kind in ("table", "bin"):
            radius = rng.uniform(0.3, 0.45) if kind == "table" else 0.25
            b.add(kind, (x, width - radius - 0.1), radius, 0.75 if kind == "table" else 0.9)
        elif kind == "sign":  # a sandwich board out on the pavement
            b.add("sign", (x, rng.uniform(1.5, width - 1.5)), (0.3, 0.15), 1.0, rng.uniform(-0.3, 0.3))
        else:
            depth = rng.uniform(0.25, 0.45)
            b.add(
                kind,
                (x, width - depth - 0.1),
                (rng.uniform(0.4, 0.9), depth),
                0.45 if kind == "bench" else 0.7,
            )
        x += rng.uniform(4, 8)
    start = (1.5, float(rng.uniform(1.2, width - 1.2)))

    def endpoints() -> tuple[Point, Point]:
        return (
            (rng.uniform(1, length - 1), rng.uniform(0.6, width - 0.6)),
            (rng.uniform(1, length - 1), rng.uniform(0.6, width - 0.6)),
        )

    return dict(
        builder=b,
        pedestrians=b.pedestrians(int(rng.integers(6, 13)), endpoints, start, 12.0),
        robot_start=(*start, 0.0),
        robot_goals=((length - 1.5, float(rng.uniform(1.2, width - 1.2))),),
        floor_colours=((185, 180, 170), (160, 158, 152)),
        tile_m=0.5,
        sky=(170, 200, 235),
    )


def _plaza(rng: np.random.Generator) -> dict:
    """An open square ringed by buildings, with a fountain, trees, benches and kiosks; people cross it in all
    directions while the robot visits three or four points."""
    size = rng.uniform(24, 32)
    b = _Builder(rng, (0.0, 0.0, size, size))
    corners = [(0.0, 0.0), (size, 0.0), (size, size), (0.0, size)]
    for a, c in zip(corners, corners[1:] + corners[:1], strict=True):
        b.facade(a, c, 1.0, (5.0, 14.0))
    centre = size / 2 + rng.uniform(-3, 3, 2)
    b.add("fountain", (float(centre[0]), float(centre[1])), float(rng.uniform(1.5, 2.5)), 0.7)
    for _ in range(int(rng.integers(1, 4))):
        point = rng.uniform(3, size - 3, 2)
        half = rng.uniform(1, 3, 2)
        b.patches.append(
            FloorPatch((float(point[0]), float(point[1])), (float(half[0]), float(half[1])), (80, 140, 70))
        )
    for _ in range(int(rng.integers(5, 11))):
        b.place(
            rng.choice(["tree", "pillar", "lamp"]), float(rng.uniform(0.15, 0.35)), rng.uniform(3, 5), 2.0
        )
    for _ in range(int(rng.integers(3, 8))):
        b.place("bench", (0.8, 0.25), 0.45, 1.8)
    for _ in range(int(rng.integers(1, 4))):
        half = rng.uniform(0.5, 1.2, 2)
        b.place("kiosk", (float(half[0]), float(half[1])), rng.uniform(1.2, 2.5), 2.0)
    for _ in range(50):  # a start by the buildings with room around it
        side, along = int(rng.integers(4)), float(rng.uniform(3, size - 3))
        start = [(along, 1.5), (size - 1.5, along), (along, size - 1.5), (1.5, along)][side]
        if b.clearance(np.array([start]))[0] >= 1.0:
            break
    goals = b.goals(start, int(rng.integers(3, 5)), 12.0, 1.2)

    def endpoints() -> tuple[Point, Point]:
        return tuple(rng.uniform(0.8, size - 0.8, 2)), tuple(rng.uniform(0.8, size - 0.8, 2))

    return dict(
        builder=b,
        pedestrians=b.pedestrians(int(rng.integers(8, 17)), endpoints, start, 8.0),
        robot_start=(float(start[0]), float(start[1]), _heading(start, goals[0])),
        robot_goals=goals,
        floor_colours=((200, 190, 170), (175, 165, 150)),
        tile_m=1.0,
        sky=(165, 195, 235),
    )


def _office(rng: np.random.Generator) -> dict:
    """An open-plan office: clusters of desks with aisles between them, cabinets and plants along the walls,
    colleagues walking the aisles; the robot delivers to four or five points."""
    width, depth = rng.uniform(20, 26), rng.uniform(14, 18)
    b = _Builder(rng, (0.0, 0.0, width, depth))
    for x, y, hx, hy in [
        (width / 2, -0.1, width / 2 + 0.2, 0.1),
        (width / 2, depth + 0.1, width / 2 + 0.2, 0.1),
        (-0.1, depth / 2, 0.1, depth / 2 + 0.2),
        (width + 0.1, depth / 2, 0.1, depth / 2 + 0.2),
    ]:
        b.add("wall", (x, y), (hx, hy), 2.7)
    aisle = rng.uniform(1.9, 2.5)
    for x in np.arange(2.5 + 1.6, width - 2.5 - 1.6, 3.2 + aisle):
        for y in np.arange(2.5 + 0.8, depth - 2.5 - 0.8, 1.6 + aisle):
            if rng.random() < 0.75:
                b.add("desk", (float(x), float(y)), (1.6, 0.8), 0.75)
            elif rng.random() < 0.5:
                b.add("pillar", (float(x), float(y)), (0.3, 0.3), 2.7)
    for _ in range(int(rng.integers(2, 6))):
        along = rng.uniform(2, width - 2)
        wall_y, offset = (0.0, 0.3) if rng.random() < 0.5 else (depth, -0.3)
        b.add("cabinet", (along, wall_y + offset), (rng.uniform(0.4, 0.9), 0.25), rng.uniform(1.2, 2.0))
    for corner in [(0.5, 0.5), (width - 0.5, 0.5), (0.5, depth - 0.5), (width - 0.5, depth - 0.5)]:
        if rng.random() < 0.6:
            b.add("plant", corner, 0.3, rng.uniform(0.9, 1.5))
    b.patches.append(FloorPatch((width / 2, depth / 2), (width / 2 - 1.0, depth / 2 - 1.0), (110, 118, 135)))
    start = (1.2, float(rng.uniform(2, depth - 2)))
    goals = b.goals(start, int(rng.integers(4, 6)), 8.0, 1.0)

    def endpoints() -> tuple[Point, Point]:
        return tuple(rng.uniform(0.6, (width - 0.6, depth - 0.6))), tuple(
            rng.uniform(0.6, (width - 0.6, depth - 0.6))
        )

    return dict(
        builder=b,
        pedestrians=b.pedestrians(int(rng.integers(4, 9)), endpoints, start, 6.0),
        robot_start=(*start, _heading(start, goals[0])),
        robot_goals=goals,
        floor_colours=((125, 130, 145), (112, 118, 132)),
        tile_m=0.5,
        sky=(238, 238, 232),
    )


def _heading(a: Point, b: Point) -> float:
    return float(math.atan2(b[1] - a[1], b[0] - a[0]))


FAMILIES: dict[str, Callable[[np.random.Generator], dict]] = {
    "corridor": _corridor,
    "plaza": _plaza,
    "office": _office,
    "street": _street,
}


def make_scene(family: str, seed: int) -> Scene:
    """The scene of `family` drawn from `seed`."""
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; known: {', '.join(FAMILIES)}")
    parts = FAMILIES[family](np.random.default_rng(seed))
    builder: _Builder = parts.pop("builder")
    return Scene(
        family=family,
        seed=seed,
        bounds=tuple(float(v) for v in builder.bounds),
        obstacles=tuple(builder.obstacles),
        floor_patches=tuple(builder.patches),
        **parts,
    )


def corpus_scene_seed(seed: int, index: int) -> int:
    """The 32-bit scene seed of episode `index` of the corpus of seed `seed`."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def episode_scene(families: Sequence[str], seed: int, index: int) -> Scene:
    """Episode `index` of a corpus: families taken in turn, each episode with its own seed derived from
    (seed, index), so an episode does not depend on how many others are generated or by which worker."""
    if not families:
        raise ValueError("need at least one scene family")
    return make_scene(families[index % len(families)], corpus_scene_seed(seed, index))
