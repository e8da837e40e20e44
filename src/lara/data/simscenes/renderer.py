"""A small OpenCV rasteriser for SimScenes: flat-shaded boxes on a flat ground, per camera.

Per camera: every convex quad (ground quads, box faces) goes to camera space, is culled when it
lies wholly outside a widened view frustum, clipped (Sutherland-Hodgman) against the near plane
when it crosses it (so nothing behind the camera is ever drawn), and projected with the pinhole model. Quads are filled with
cv2.fillConvexPoly into ONE face-index buffer with the painter's algorithm: the ground first
(it lies under everything and the cameras are above it), then the objects far to near (distance
from the camera to each object's footprint), the parts of an object bottom to top. Colours,
object ids and visibility are then read from that buffer with array lookups.

Depth: every drawn quad is planar, so the depth of a pixel is where its ray meets the plane of the
quad the buffer names, clipped to the depths of its corners (no z-buffer; used only as a pretraining
target of the encoder).

Visibility: an object's visible pixels are counted in the id buffer; its unoccluded pixels by
drawing it alone into a scratch buffer within its bounding rectangle. Both are summed over the
cameras, as the nuScenes annotation counts visibility over all 6 images.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lara.data.simscenes.scene import CompiledScene, Scene, compile_scene

NEAR = 0.1  # m: near clipping plane
FRUSTUM_MARGIN = 0.5  # the side clipping planes lie this many image widths/heights outside the image
SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly
MAX_HAZE = 0.8
MAX_COORD = 2.0**30  # fixed-point pixel coordinates stay well inside int32


@dataclass
class Rendering:
    images: np.ndarray  # [C, H, W, 3] uint8 RGB
    ids: np.ndarray  # [C, H, W] int32: object index + 1; 0 = ground or sky
    visible_pixels: np.ndarray  # [N] pixels of each object in the images, over all cameras
    unoccluded_pixels: np.ndarray  # [N] pixels it would cover if nothing hid it (vehicles, or all if asked)
    depth: np.ndarray | None = None  # [C, H, W] float32 camera-space depth z (m) of each pixel's surface, inf = sky
                                     # (render(..., depth=True) only: a pretraining target, not BEV data)


def _planes(k: np.ndarray, h: int, w: int) -> np.ndarray:
    """Clipping planes (n, d) in camera space, kept side n . p + d >= 0: [5, 4]."""
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    mw, mh = FRUSTUM_MARGIN * w, FRUSTUM_MARGIN * h
    return np.array(
        [
            [0.0, 0.0, 1.0, -NEAR],
            [fx, 0.0, cx + mw, 0.0],  # u >= -mw
            [-fx, 0.0, (w - 1 + mw) - cx, 0.0],  # u <= w - 1 + mw
            [0.0, fy, cy + mh, 0.0],  # v >= -mh
            [0.0, -fy, (h - 1 + mh) - cy, 0.0],  # v <= h - 1 + mh
        ]
    )


def clip_polygon(poly: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clipping of a convex polygon [K, 3] to the half-spaces n . p + d >= 0."""
    for plane in planes:
        if len(poly) == 0:
            break
        s = poly @ plane[:3] + plane[3]
        out = []
        for i in range(len(poly)):
            j = (i + 1) % len(poly)
            if s[i] >= 0:
                out.append(poly[i])
            if (s[i] >= 0) != (s[j] >= 0):
                t = s[i] / (s[i] - s[j])
                out.append(poly[i] + t * (poly[j] - poly[i]))
        poly = np.asarray(out).reshape(-1, 3)
    return poly


def _project_quads(quads_cam: np.ndarray, k: np.ndarray, planes: np.ndarray):
    """Clip and project camera-space quads [N, 4, 3]: returns (kept index list, int32 pixel polygons)."""
    if len(quads_cam) == 0:
        return [], []
    s = quads_cam @ planes[:, :3].T + planes[:, 3]  # [N, 4, 5]
    outside = (s < 0).all(axis=1).any(axis=1)  # wholly beyond one plane
    # Only the near plane must be clipped exactly; the side planes only cull (OpenCV fills
    # polygons that reach far outside the image correctly while the coordinates fit int32).
    crossing = (s[:, :, 0] < 0).any(axis=1) & ~outside
    inside = ~outside & ~crossing
    fixed = 1 << SHIFT
    polys: list = [None] * len(quads_cam)
    idx = np.nonzero(inside)[0]
    if len(idx):
        q = quads_cam[idx]
        uv = (q @ k.T)[..., :2] / q[..., 2:3]
        pts = np.round(np.clip(uv * fixed, -MAX_COORD, MAX_COORD)).astype(np.int32)
        for n, i in enumerate(idx):
            polys[i] = pts[n]
    for i in np.nonzero(crossing)[0]:
        poly = clip_polygon(quads_cam[i], planes[:1])
        if len(poly) >= 3:
            uv = (poly @ k.T)[:, :2] / poly[:, 2:3]
            if np.abs(uv).max() * fixed > MAX_COORD:  # very near and wide: clip to the widened frustum too
                poly = clip_polygon(poly, planes[1:])
                if len(poly) < 3:
                    continue
                uv = (poly @ k.T)[:, :2] / poly[:, 2:3]
            polys[i] = np.round(uv * fixed).astype(np.int32)
    kept = [i for i in range(len(quads_cam)) if polys[i] is not None]
    return kept, polys


def _footprint_distances(footprints: np.ndarray, point_xy: np.ndarray) -> np.ndarray:
    """Distance [N] from a point to each rectangle footprint [N, 4, 2] (0 inside)."""
    if len(footprints) == 0:
        return np.zeros(0)
    centre = footprints.mean(axis=1)
    a = footprints[:, 0] - footprints[:, 1]  # length edge
    b = footprints[:, 1] - footprints[:, 2]  # width edge
    la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    ua, ub = a / la[:, None], b / lb[:, None]
    d = point_xy - centre
    pa = np.clip((d * ua).sum(1), -la / 2, la / 2)
    pb = np.clip((d * ub).sum(1), -lb / 2, lb / 2)
    closest = centre + pa[:, None] * ua + pb[:, None] * ub
    return np.linalg.norm(point_xy - closest, axis=1)


def _row_geometry(k: np.ndarray, cam_to_ego: np.ndarray, h: int):
    """Per image row: elevation (rad) of the ray through the principal column, ground distance (m)."""
    rows = np.arange(h, dtype=np.float64)
    rays = np.stack([np.zeros(h), (rows - k[1, 2]) / k[1, 1], np.ones(h)], axis=1)  # camera space
    ego = rays @ cam_to_ego[:3, :3].T
    horizontal = np.linalg.norm(ego[:, :2], axis=1)
    elevation = np.arctan2(ego[:, 2], horizontal)
    height = max(cam_to_ego[2, 3], 0.1)
    with np.errstate(divide="ignore"):
        ground = np.where(ego[:, 2] < 0, height * horizontal / np.maximum(-ego[:, 2], 1e-9), np.inf)
    return elevation, ground


def _surface_depth(buffer: np.ndarray, k: np.ndarray, rot: np.ndarray, origin: np.ndarray,
                   plane_normals: np.ndarray, plane_offsets: np.ndarray, z_range: np.ndarray) -> np.ndarray:
    """Depth z [H, W] of each pixel's surface, from the face-index buffer and the planes of what it
    indexes (ego frame, n . x = d; index 0 = sky, a zero normal): inf where nothing is drawn.

    z_range [Q, 2]: the least and greatest depth of each indexed quad's corners. A point of a convex
    quad lies between them, so the ray's depth is clipped to them: a pixel that the rasteriser gives
    to a face seen edge-on has a centre ray that meets the face's plane far away or behind the camera.
    """
    h, w = buffer.shape
    v, u = np.mgrid[0:h, 0:w]
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(k).T  # [H, W, 3], camera space, z = 1
    normals_cam = plane_normals @ rot  # [Q, 3]: each normal in camera space
    offsets_cam = plane_offsets - plane_normals @ origin  # [Q]: the planes seen from the camera centre
    den = (normals_cam[buffer] * rays).sum(axis=-1)
    lo, hi = z_range[buffer, 0], z_range[buffer, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = offsets_cam[buffer] / den
    z = np.clip(np.where(np.isnan(z) | (z < 0), hi, z), lo, hi)
    return np.where(buffer > 0, z, np.inf).astype(np.float32)


def _corner_depth_range(compiled: CompiledScene, rot: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """[Q, 2] least and greatest corner depth of every buffer index (0 = sky: inf), at least the near plane."""
    corners = np.concatenate([compiled.ground_quads, compiled.face_quads]) - origin  # [Q - 1, 4, 3], ego frame
    corner_z = corners @ rot[:, 2]  # camera z of each corner
    z_range = np.concatenate([[[np.inf, np.inf]], np.stack([corner_z.min(1), corner_z.max(1)], 1)])
    return np.maximum(z_range, NEAR)


def render(
    scene: Scene | CompiledScene,
    intrinsics: np.ndarray,
    cam_to_ego: np.ndarray,
    image_hw: tuple[int, int],
    rng: np.random.Generator | None = None,
    lighting=None,
    count_all: bool = False,
    depth: bool = False,
) -> Rendering:
    """Render a scene (ego frame) into C cameras: intrinsics [C, 3, 3], cam_to_ego [C, 4, 4].

    `rng` drives the ground grain and sensor noise; None renders noise-free images.
    Unoccluded pixels are counted for vehicles, or for every object with `count_all`.
    `depth`: also each pixel's depth (Rendering.depth).
    """
    if isinstance(scene, Scene):
        lighting = scene.lighting
        compiled = compile_scene(scene)
    else:
        compiled = scene
        if lighting is None:
            raise ValueError("render: a CompiledScene needs its `lighting`")
    h, w = image_hw
    g = len(compiled.ground_quads)
    n_obj = len(compiled.footprints)
    sun = np.asarray(lighting.sun, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    shade = lambda normals: lighting.exposure * (  # noqa: E731
        lighting.ambient + lighting.diffuse * np.clip(normals @ sun, 0.0, None))
    ground_rgb = compiled.ground_colours * shade(np.array([0.0, 0.0, 1.0]))
    face_rgb = compiled.face_colours * shade(compiled.face_normals)[:, None]
    horizon = np.asarray(lighting.sky_horizon, dtype=np.float64)
    sky_top = np.asarray(lighting.sky_top, dtype=np.float64)
    # Face index -> object id + 1 (0 for sky and ground).
    object_lut = np.concatenate([np.zeros(1 + g, dtype=np.int32), compiled.face_object.astype(np.int32) + 1])
    face_centres = compiled.face_quads.mean(axis=1) if len(compiled.face_quads) else np.zeros((0, 3))
    # The plane of every buffer index (0 sky, ground quads at z = 0, faces), for the depth.
    plane_normals = np.concatenate([np.zeros((1, 3)), np.tile([0.0, 0.0, 1.0], (g, 1)), compiled.face_normals])
    plane_offsets = np.concatenate([np.zeros(1 + g), (compiled.face_normals * face_centres).sum(axis=1)])

    num_cams = len(intrinsics)
    images = np.empty((num_cams, h, w, 3), dtype=np.uint8)
    ids = np.empty((num_cams, h, w), dtype=np.int32)
    depths = np.empty((num_cams, h, w), dtype=np.float32) if depth else None
    visible = np.zeros(n_obj, dtype=np.int64)
    unoccluded = np.zeros(n_obj, dtype=np.int64)
    scratch = np.zeros((h, w), dtype=np.uint8)
    for c in range(num_cams):
        k, pose = np.asarray(intrinsics[c], dtype=np.float64), np.asarray(cam_to_ego[c], dtype=np.float64)
        rot, origin = pose[:3, :3], pose[:3, 3]
        planes = _planes(k, h, w)
        buffer = np.zeros((h, w), dtype=np.int32)  # 0 sky, 1..g ground quads, g+1+f face f

        kept, polys = _project_quads((compiled.ground_quads - origin) @ rot, k, planes)
        for i in kept:
            cv2.fillConvexPoly(buffer, polys[i], int(1 + i), shift=SHIFT)

        # Back-face culling, then painter's order: far objects first, parts bottom to top.
        facing = ((face_centres - origin) * compiled.face_normals).sum(axis=1) < 0
        faces = np.nonzero(facing)[0]
        kept, polys = _project_quads((compiled.face_quads[faces] - origin) @ rot, k, planes)
        kept_faces = faces[kept]
        dist = _footprint_distances(compiled.footprints, origin[:2])
        order = np.lexsort((compiled.face_order[kept_faces], -dist[compiled.face_object[kept_faces]]))
        per_object: dict[int, list] = {}
        for n in order:
            f = kept_faces[n]
            poly = polys[kept[n]]
            cv2.fillConvexPoly(buffer, poly, int(1 + g + f), shift=SHIFT)
            obj = int(compiled.face_object[f])
            if count_all or compiled.vehicle[obj]:
                per_object.setdefault(obj, []).append(poly)

        ids[c] = object_lut[buffer]
        if depth:
            depths[c] = _surface_depth(buffer, k, rot, origin, plane_normals, plane_offsets,
                                       _corner_depth_range(compiled, rot, origin))
        visible += np.bincount(ids[c].ravel(), minlength=n_obj + 1)[1:]
        for obj, obj_polys in per_object.items():
            pts = np.concatenate(obj_polys) >> SHIFT
            u0, v0 = np.clip(pts.min(axis=0), 0, [w - 1, h - 1])
            u1, v1 = np.clip(pts.max(axis=0) + 2, 0, [w, h])
            for poly in obj_polys:
                cv2.fillConvexPoly(scratch, poly, 1, shift=SHIFT)
            unoccluded[obj] += int(scratch[v0:v1, u0:u1].sum())
            scratch[v0:v1, u0:u1] = 0

        images[c] = _shade_image(buffer, g, ground_rgb, face_rgb, face_centres - origin, k, pose, h, w,
                                 horizon, sky_top, lighting, rng)
    return Rendering(images=images, ids=ids, depth=depths, visible_pixels=visible, unoccluded_pixels=unoccluded)


def _shade_image(buffer, g, ground_rgb, face_rgb, face_offsets, k, pose, h, w, horizon, sky_top, lighting, rng):
    """Colours of one camera from its face-index buffer: sky gradient, hazed ground and faces, noise."""
    elevation, ground_dist = _row_geometry(k, pose, h)
    t = np.clip(elevation / 0.4, 0.0, 1.0)[:, None]
    sky = horizon * (1 - t) + sky_top * t  # [H, 3]
    face_haze = np.minimum(1 - np.exp(-np.linalg.norm(face_offsets, axis=1) / lighting.haze_distance), MAX_HAZE)
    faces = face_rgb * (1 - face_haze[:, None]) + horizon * face_haze[:, None]
    table = np.concatenate([np.zeros((1, 3)), ground_rgb, faces]).astype(np.float32)
    img = table[buffer]  # [H, W, 3]
    sky_pixels = buffer == 0
    img[sky_pixels] = np.broadcast_to(sky[:, None, :], (h, w, 3))[sky_pixels]
    ground_pixels = (buffer >= 1) & (buffer <= g)
    row_haze = np.minimum(1 - np.exp(-ground_dist / lighting.haze_distance), MAX_HAZE).astype(np.float32)
    haze = np.where(ground_pixels, row_haze[:, None], 0.0)[..., None]
    img = img * (1 - haze) + horizon.astype(np.float32) * haze
    if rng is not None:
        grain = cv2.resize(rng.standard_normal((h // 4 + 1, w // 4 + 1), dtype=np.float32), (w, h),
                           interpolation=cv2.INTER_LINEAR)
        img *= (1 + 0.08 * grain * ground_pixels)[..., None]
        img += rng.standard_normal((h, w, 3), dtype=np.float32) * lighting.noise
    return np.clip(img, 0, 255).astype(np.uint8)
