"""An egocentric pinhole camera: the textured floor by one homography warp, then walls, obstacles and people
as shaded convex polygons painted far to near (OpenCV drawing on numpy arrays, a few ms per frame).

Every solid is a prism (a box, a many-sided cylinder, a person's legs, torso and head) whose faces turned away
from the camera are dropped, so a solid's own faces never overlap; solids are then painted in order of their
distance from the camera. Long walls are cut into short panels so that this order holds next to them, and
the panels carry doors, windows and posters, which with the floor tiles make the motion visible.
"""

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .scenes import PedestrianSpec, Scene
from .shapes import Obstacle

# Sides of the polygons standing in for cylinders.
_CYLINDER_SIDES = 12
# Length of the panels walls and facades are cut into (m).
_PANEL_M = 1.0
# Horizontal direction the light comes from (unit), and the shading range of vertical faces.
_LIGHT = np.array([0.6, 0.8, 0.0])
_AMBIENT, _DIFFUSE, _TOP = 0.78, 0.3, 1.08
# Widest image the floor is warped at; wider ones scale it up.
_FLOOR_WIDTH = 640
# Sub-pixel bits of the polygon vertices handed to OpenCV, and the bound their coordinates are clipped to.
_SHIFT = 4
_FAR_PX = 2**26


@dataclass(frozen=True)
class Camera:
    """A forward-facing pinhole camera mounted on the robot."""

    # Image width (pixels).
    width: int
    # Image height (pixels).
    height: int
    # Horizontal field of view (degrees); square pixels, principal point at the centre.
    hfov_deg: float = 90.0
    # Height of the optical centre above the floor (m).
    mount_height_m: float = 0.7
    # Downward tilt (degrees).
    pitch_deg: float = 5.0
    # Distance of the optical centre ahead of the robot's centre (m).
    forward_m: float = 0.2
    # Near clipping distance (m).
    near_m: float = 0.05
    # Floor beyond this distance fades into its mean colour, which hides texture aliasing (m).
    fog_m: float = 25.0

    @property
    def focal_px(self) -> float:
        return self.width / 2 / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def intrinsics(self) -> np.ndarray:
        f = self.focal_px
        return np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1.0]])

    def extrinsics(self, robot_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-to-camera rotation (rows: camera x right, y down, z forward) and the optical centre."""
        x, y, yaw = (float(v) for v in robot_pose)
        forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        pitch = math.radians(self.pitch_deg)
        z_axis = math.cos(pitch) * forward - math.sin(pitch) * up
        y_axis = -(math.sin(pitch) * forward + math.cos(pitch) * up)
        centre = np.array([x, y, self.mount_height_m]) + self.forward_m * forward
        return np.stack([-left, y_axis, z_axis]), centre


class _Solids:
    """Faces (F, 4, 3) of prisms (caps split into quads), with outward normals, shaded colours and the index
    of the solid each belongs to, in painting order within a solid; and each solid's centre (for sorting)."""

    def __init__(self) -> None:
        self.faces: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.colours: list[np.ndarray] = []
        self.owner: list[int] = []
        self.centres: list[tuple[float, float]] = []

    def add_solid(self, centre: tuple[float, float]) -> int:
        self.centres.append(centre)
        return len(self.centres) - 1

    def add_prism(
        self,
        solid: int,
        footprint: np.ndarray,
        z0: float,
        z1: float,
        colour,
        top: bool = True,
        bottom: bool = False,
        hidden: tuple[int, ...] = (),
    ) -> None:
        """A vertical prism over a counter-clockwise convex footprint (N, 2), with the caps asked for and
        without the `hidden` sides (side i runs from vertex i to i + 1)."""
        n = len(footprint)
        a, b = footprint, np.roll(footprint, -1, axis=0)
        sides = np.stack(
            [np.column_stack([a, np.full(n, z0)]), np.column_stack([b, np.full(n, z0)])]
            + [np.column_stack([b, np.full(n, z1)]), np.column_stack([a, np.full(n, z1)])],
            axis=1,
        )
        edge = b - a
        normals = np.column_stack([edge[:, 1], -edge[:, 0], np.zeros(n)])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        shown = np.setdiff1d(np.arange(n), hidden)
        self._append(
            solid, sides[shown], normals[shown], colour, _AMBIENT + _DIFFUSE * (normals[shown] @ _LIGHT)
        )
        fan = [(0, i, min(i + 1, n - 1), min(i + 2, n - 1)) for i in range(1, n - 1, 2)]
        for wanted, z, up, shade in ((top, z1, 1.0, _TOP), (bottom, z0, -1.0, _AMBIENT)):
            if wanted:
                cap = np.array([[[*footprint[j], z] for j in quad] for quad in fan])
                self._append(
                    solid, cap, np.tile([0.0, 0.0, up], (len(cap), 1)), colour, np.full(len(cap), shade)
                )

    def add_panel(self, solid: int, corners: np.ndarray, normal: np.ndarray, colour) -> None:
        """A flat quad (4, 3) on a wall face, painted after the wall's own faces."""
        self._append(
            solid, corners[None], normal[None], colour, np.array([_AMBIENT + _DIFFUSE * normal @ _LIGHT])
        )

    def _append(self, solid: int, faces, normals, colour, shade) -> None:
        self.faces.append(np.asarray(faces, np.float64))
        self.normals.append(np.asarray(normals, np.float64))
        self.colours.append(np.clip(np.outer(shade, colour), 0, 255))
        self.owner.extend([solid] * len(faces))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self.faces:
            return np.zeros((0, 4, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int), np.zeros((0, 2))
        return (
            np.concatenate(self.faces),
            np.concatenate(self.normals),
            np.concatenate(self.colours),
            np.asarray(self.owner),
            np.asarray(self.centres, np.float64),
        )


def _footprint(obstacle: Obstacle) -> np.ndarray:
    """Counter-clockwise footprint polygon of an obstacle."""
    cx, cy = obstacle.center
    if obstacle.shape == "cylinder":
        angles = 2 * np.pi * np.arange(_CYLINDER_SIDES) / _CYLINDER_SIDES
        return np.column_stack(
            [cx + obstacle.size[0] * np.cos(angles), cy + obstacle.size[0] * np.sin(angles)]
        )
    hx, hy = obstacle.size
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(obstacle.angle), math.sin(obstacle.angle)
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]


def _panels(solids: _Solids, obstacle: Obstacle, rng: np.random.Generator) -> None:
    """A wall or facade cut into panels along its length, some carrying a door, window or poster."""
    hx, hy = obstacle.size
    c, s = math.cos(obstacle.angle), math.sin(obstacle.angle)
    along, across = np.array([c, s]), np.array([-s, c])
    if hy > hx:
        along, across, hx, hy = across, -along, hy, hx
    count = max(1, math.ceil(2 * hx / _PANEL_M))
    width = 2 * hx / count
    centre = np.asarray(obstacle.center)
    facade = obstacle.kind == "facade"
    for k in range(count):
        middle = centre + along * (-hx + width * (k + 0.5))
        corners = np.array([[-width / 2, -hy], [width / 2, -hy], [width / 2, hy], [-width / 2, hy]])
        footprint = middle + corners[:, :1] * along + corners[:, 1:] * across
        solid = solids.add_solid((float(middle[0]), float(middle[1])))
        joints = (() if k == count - 1 else (1,)) + (() if k == 0 else (3,))  # ends shared with neighbours
        solids.add_prism(solid, footprint, 0.0, obstacle.height, obstacle.colour, hidden=joints)
        kind = str(
            rng.choice(
                ["window", "door", "window", "plain"] if facade else ["door", "poster", "plain", "plain"]
            )
        )
        z0, z1 = {"window": (0.6, 2.4), "door": (0.0, 2.1), "poster": (1.1, 1.8), "plain": (0.0, 0.12)}[kind]
        colour = {"window": (70, 95, 120), "door": (110, 75, 50), "plain": (70, 70, 70)}.get(kind)
        if colour is None:
            colour = tuple(int(v) for v in rng.integers(40, 230, 3))
        inset = 0.0 if kind == "plain" else 0.12 * width
        for side in (-1.0, 1.0):
            base = middle + side * across * (hy + 0.01)
            a, b = base - along * (width / 2 - inset), base + along * (width / 2 - inset)
            quad = np.array([[*a, z0], [*b, z0], [*b, z1], [*a, z1]])
            solids.add_panel(solid, quad, np.array([*(side * across), 0.0]), colour)


def _floor_texture(scene: Scene, px_per_m: float, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The floor seen from above (tiles with grout, per-tile shade, grain, painted patches) and the
    3x3 map from texture pixels to world metres."""
    rng = np.random.default_rng(scene.seed)
    xmin, ymin, xmax, ymax = scene.bounds
    x0, y0 = xmin - margin_m, ymin - margin_m
    cols, rows = int((xmax - xmin + 2 * margin_m) * px_per_m), int((ymax - ymin + 2 * margin_m) * px_per_m)
    # Tile coordinates of the pixel centres along each axis; the image follows by broadcasting.
    fx = (x0 + (np.arange(cols, dtype=np.float32) + 0.5) / px_per_m) / scene.tile_m
    fy = (y0 + (np.arange(rows, dtype=np.float32) + 0.5) / px_per_m) / scene.tile_m
    tx, ty = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    colours = np.asarray(scene.floor_colours, np.float32)
    shade = rng.normal(0, 6, (64, 64)).astype(np.float32)
    texture = colours[(ty[:, None] + tx[None, :]) & 1] + shade[(ty % 64)[:, None], (tx % 64)[None, :], None]
    line = 1.0 / (px_per_m * scene.tile_m)  # grout width in tiles
    grout = ((fy - ty) < line)[:, None] | ((fx - tx) < line)[None, :]
    texture[grout] *= 0.75
    grain = rng.normal(0, 5, (256, 256, 3)).astype(np.float32)
    texture += np.tile(grain, (rows // 256 + 1, cols // 256 + 1, 1))[:rows, :cols]
    # Patches keep the tiles' light and dark, around their own colour.
    detail = texture - texture.mean(axis=(0, 1))
    for patch in scene.floor_patches:
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * patch.size + patch.center
        pixels = ((corners - [x0, y0]) * px_per_m * (1 << _SHIFT)).astype(np.int32)
        mask = np.zeros(texture.shape[:2], np.uint8)
        cv2.fillConvexPoly(mask, pixels, 1, cv2.LINE_8, _SHIFT)
        inside = mask.astype(bool)
        texture[inside] = np.asarray(patch.colour, np.float32) + 0.5 * detail[inside]
    texture = np.clip(texture, 0, 255).astype(np.uint8)
    to_world = np.array([[1 / px_per_m, 0, x0], [0, 1 / px_per_m, y0], [0, 0, 1.0]])
    return texture, to_world


def _person_template(spec: PedestrianSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces, normals and colours of a person facing +x at the origin: legs, torso and head as elliptic
    prisms (shoulders wider than deep)."""
    solids = _Solids()
    solid = solids.add_solid((0.0, 0.0))
    angles = 2 * np.pi * np.arange(_CYLINDER_SIDES) / _CYLINDER_SIDES
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    r, h = spec.radius, spec.height
    # Only the undersides of torso and head can show: people are taller than the camera is high.
    solids.add_prism(solid, ring * [0.55 * r, 0.8 * r], 0.0, 0.48 * h, spec.trousers, top=False)
    solids.add_prism(solid, ring * [0.65 * r, r], 0.48 * h, 0.82 * h, spec.shirt, top=False, bottom=True)
    solids.add_prism(solid, ring * [0.42 * r, 0.38 * r], 0.85 * h, h, spec.skin, top=False, bottom=True)
    faces, normals, colours, _, _ = solids.arrays()
    return faces, normals, colours


def _rows(camera: Camera) -> tuple[int, np.ndarray]:
    """The first image row that looks down at the floor, and the floor's fog weight in each row (H, 1, 1):
    for a camera without roll, the floor's distance depends only on the row."""
    rows = np.arange(camera.height) + 0.5
    k = camera.intrinsics
    pitch = math.radians(camera.pitch_deg)
    # The ray through each row's centre column, as (forward, up) in the robot frame.
    slope = (rows - k[1, 2]) / k[1, 1]
    forward = math.cos(pitch) - slope * math.sin(pitch)
    up = -math.sin(pitch) - slope * math.cos(pitch)
    distance = np.where(up < 0, camera.mount_height_m * forward / np.minimum(up, -1e-9), np.inf)
    fog = np.clip((distance - 0.6 * camera.fog_m) / (0.4 * camera.fog_m), 0, 1)
    return int(np.searchsorted(-up, 0.0)), fog[:, None, None].astype(np.float32)


def _sky(colour: tuple[int, int, int], camera: Camera, horizon: int) -> np.ndarray:
    """The rows above the horizon: sky outdoors, ceiling indoors, a little brighter towards the horizon."""
    rows = np.arange(horizon) + 0.5
    lift = (0.9 + 0.15 * rows / max(horizon, 1))[:, None]
    band = np.clip(np.asarray(colour, np.float32) * lift, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(np.broadcast_to(band[:, None, :], (horizon, camera.width, 3)))


class Renderer:
    """Renders one scene from the robot's camera; built once per scene and camera, then called per frame."""

    def __init__(self, scene: Scene, camera: Camera, floor_px_per_m: float = 20.0) -> None:
        self.scene, self.camera = scene, camera
        self.texture, self.texture_to_world = _floor_texture(scene, floor_px_per_m, margin_m=camera.fog_m)
        solids = _Solids()
        rng = np.random.default_rng(scene.seed + 1)
        for obstacle in scene.obstacles:
            if obstacle.kind in ("wall", "facade"):
                _panels(solids, obstacle, rng)
            else:
                solid = solids.add_solid(obstacle.center)
                solids.add_prism(solid, _footprint(obstacle), 0.0, obstacle.height, obstacle.colour)
        self.faces, self.normals, self.colours, self.owner, self.centres = solids.arrays()
        people = [_person_template(spec) for spec in scene.pedestrians]
        self.person_faces = np.stack([p[0] for p in people]) if people else np.zeros((0, 0, 4, 3))
        self.person_normals = np.stack([p[1] for p in people]) if people else np.zeros((0, 0, 3))
        self.person_colours = np.stack([p[2] for p in people]) if people else np.zeros((0, 0, 3))
        self.horizon, self.fog = _rows(camera)
        self.floor_mean = self.texture.reshape(-1, 3).mean(0)
        self.sky = _sky(scene.sky, camera, self.horizon)

    def render(self, robot_pose: np.ndarray, people: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """The RGB uint8 view from `robot_pose` (x, y, yaw) with people at (P, 2) facing `headings`."""
        cam = self.camera
        rotation, centre = cam.extrinsics(robot_pose)
        k = cam.intrinsics
        image = np.empty((cam.height, cam.width, 3), np.uint8)
        image[: self.horizon] = self.sky
        self._draw_floor(image, rotation, centre, k)
        faces, normals, colours, owner, centres = self._with_people(people, headings)
        self._draw_faces(image, faces, normals, colours, owner, centres, rotation, centre, k)
        return image

    def _draw_floor(self, image: np.ndarray, rotation: np.ndarray, centre: np.ndarray, k: np.ndarray) -> None:
        """The floor plane maps to the image by a homography; rows above the horizon keep the sky. Wide images
        warp the floor at _FLOOR_WIDTH and scale it up: its texture is no sharper than that near the robot."""
        top = self.horizon
        if top >= image.shape[0]:
            return
        plane = np.column_stack([rotation[:, 0], rotation[:, 1], -rotation @ centre])
        shift = np.array([[1, 0, 0], [0, 1, -top], [0, 0, 1.0]])
        size = (image.shape[1], image.shape[0] - top)
        scale = min(1.0, _FLOOR_WIDTH / size[0])
        small = (max(1, round(size[0] * scale)), max(1, round(size[1] * scale)))
        # Pixel centres map as in cv2.resize: small = (full + 0.5) * scale - 0.5.
        shrink = np.array([[scale, 0, 0.5 * scale - 0.5], [0, scale, 0.5 * scale - 0.5], [0, 0, 1.0]])
        floor = cv2.warpPerspective(
            self.texture,
            shrink @ shift @ k @ plane @ self.texture_to_world,
            small,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=tuple(float(v) for v in self.floor_mean),
        )
        if small != size:
            floor = cv2.resize(floor, size, interpolation=cv2.INTER_LINEAR)
        fog = self.fog[top:]
        foggy = int(np.count_nonzero(fog[:, 0, 0] > 0))
        if foggy:
            band = floor[:foggy].astype(np.float32)
            floor[:foggy] = (band + fog[:foggy] * (self.floor_mean - band)).astype(np.uint8)
        image[top:] = floor

    def _with_people(self, people: np.ndarray, headings: np.ndarray):
        """Static faces plus every person's template turned to its heading and moved to its position."""
        if len(self.person_faces) == 0:
            return self.faces, self.normals, self.colours, self.owner, self.centres
        c, s = np.cos(headings)[:, None, None], np.sin(headings)[:, None, None]
        f, n = self.person_faces, self.person_normals
        moved = np.stack(
            [
                c * f[..., 0] - s * f[..., 1] + people[:, 0, None, None],
                s * f[..., 0] + c * f[..., 1] + people[:, 1, None, None],
                f[..., 2],
            ],
            -1,
        )
        c, s = c[..., 0], s[..., 0]
        turned = np.stack([c * n[..., 0] - s * n[..., 1], s * n[..., 0] + c * n[..., 1], n[..., 2]], -1)
        shade = _AMBIENT + _DIFFUSE * (turned @ _LIGHT)
        per_person = f.shape[1]
        owners = len(self.centres) + np.repeat(np.arange(len(people)), per_person)
        return (
            np.concatenate([self.faces, moved.reshape(-1, 4, 3)]),
            np.concatenate([self.normals, turned.reshape(-1, 3)]),
            np.concatenate(
                [self.colours, np.clip(self.person_colours * shade[..., None], 0, 255).reshape(-1, 3)]
            ),
            np.concatenate([self.owner, owners]),
            np.concatenate([self.centres, people]),
        )

    def _draw_faces(self, image, faces, normals, colours, owner, centres, rotation, centre, k) -> None:
        """Faces turned away, behind the camera or out of view are dropped; the rest are painted solid by
        solid, far to near, those crossing the near plane clipped to it."""
        cam = self.camera
        visible = ((centre - faces[:, 0]) * normals).sum(-1) > 1e-9
        camera_points = (faces - centre) @ rotation.T
        depth = camera_points[..., 2]
        visible &= depth.max(1) > cam.near_m
        ids = np.flatnonzero(visible)
        if len(ids) == 0:
            return
        points, whole = camera_points[ids], depth[ids].min(1) > cam.near_m
        with np.errstate(divide="ignore", invalid="ignore"):
            pixels = _project(points, k)
        u, v = pixels[..., 0], pixels[..., 1]
        outside = whole & ((u.max(1) < 0) | (u.min(1) > cam.width) | (v.max(1) < 0) | (v.min(1) > cam.height))
        ids, points, whole, pixels = ids[~outside], points[~outside], whole[~outside], pixels[~outside]
        distance = np.linalg.norm(centres[owner[ids]] - centre[:2], axis=1)
        for i in np.argsort(-distance, kind="stable"):
            polygon = pixels[i] if whole[i] else _project(_clip_near(points[i], cam.near_m), k)
            colour = colours[ids[i]]
            cv2.fillConvexPoly(
                image,
                np.clip(polygon * (1 << _SHIFT), -_FAR_PX, _FAR_PX).astype(np.int32),
                (float(colour[0]), float(colour[1]), float(colour[2])),
                cv2.LINE_8,
                _SHIFT,
            )


def _project(points: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) of camera-frame points (..., 3)."""
    z = points[..., 2]
    return np.stack([k[0, 0] * points[..., 0] / z + k[0, 2], k[1, 1] * points[..., 1] / z + k[1, 2]], -1)


def _clip_near(polygon: np.ndarray, near: float) -> np.ndarray:
    """The part of a camera-frame polygon (N, 3) in front of the near plane (Sutherland-Hodgman)."""
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        a_in, b_in = a[2] > near, b[2] > near
        if a_in:
            out.append(a)
        if a_in != b_in:
            out.append(a + (near - a[2]) / (b[2] - a[2]) * (b - a))
    return np.asarray(out)
