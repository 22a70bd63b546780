"""Scene folders (docs/SCENE_FORMAT.md) and the project's sample scene.

A scene is what one planning cycle sees: one image per camera, the rig's calibration and the ego
state. `write_sample_scene` renders a synthetic street for any rig by casting every pixel's ray
against the ground plane and a few boxes (vehicles, buildings); `read_scene` loads a folder back
(PNG images exactly as stored).

The renderer uses only IEEE basic operations and square roots per pixel (no transcendental
functions, no BLAS), so its pixels do not depend on the machine's numerical libraries.
"""

import dataclasses
import json
import math
import os
import re

import numpy as np

from dvr_model import png, rng
from dvr_model.reference.config import Camera

COMMANDS = ("left", "straight", "right", "unknown")
HISTORY_FRAMES = 3
CALIBRATION_FILE = "calibration.json"
EGO_FILE = "ego.json"
CAMERA_DIR = "cameras"
DRIVABLE_DIR = "drivable"
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")

# ----------------------------------------------------------------------------------------------
# Ego state


def sample_ego():
    """The sample scene's ego state: cruising at ~8 m/s in the right-hand lane, gently
    accelerating, told to go straight."""
    return {
        "current": {"velocity": [8.0, 0.05], "acceleration": [0.3, -0.02], "command": "straight"},
        "history": [
            {"velocity": [7.85, 0.04], "acceleration": [0.28, -0.01], "command": "straight"},
            {"velocity": [7.71, 0.02], "acceleration": [0.27, 0.0], "command": "straight"},
            {"velocity": [7.58, 0.0], "acceleration": [0.25, 0.01], "command": "unknown"},
        ],
    }


def ego_status(ego):
    """ego.json content -> f32 [32]: for t, t-1, t-2, t-3: one-hot command (left, straight, right,
    unknown), velocity (vx, vy), acceleration (ax, ay)."""
    frames = [ego["current"]] + list(ego["history"])
    if len(frames) != 1 + HISTORY_FRAMES:
        raise ValueError(f"ego state needs the current frame and {HISTORY_FRAMES} past frames, "
                         f"got {len(frames)} frames")
    out = []
    for i, f in enumerate(frames):
        if f["command"] not in COMMANDS:
            raise ValueError(f"frame {i}: command '{f['command']}' is not one of "
                             f"{', '.join(COMMANDS)}")
        out += [1.0 if f["command"] == c else 0.0 for c in COMMANDS]
        for key in ("velocity", "acceleration"):
            v = f[key]
            if len(v) != 2:
                raise ValueError(f"frame {i}: {key} needs 2 values, got {len(v)}")
            out += [float(x) for x in v]
    return np.array(out, dtype=np.float32)


# ----------------------------------------------------------------------------------------------
# Calibration


def _f32_list(a):
    return [float(x) + 0.0 for x in np.asarray(a, dtype=np.float32).reshape(-1)]  # no -0.0


def _dump_json(doc, f):
    """JSON with every list of numbers on one line (matrices one row per line)."""
    text = json.dumps(doc, indent=2)
    text = re.sub(r"\[\s*([-0-9.e+,\s]*?)\s*\]",
                  lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text)
    text = re.sub(r"\[\s*(\[[^\[\]]*\](?:,\s*\[[^\[\]]*\])*)\s*\]",
                  lambda m: "[" + re.sub(r",\s*\[", ", [", m.group(1)) + "]", text)
    f.write(text + "\n")


def calibration_json(cameras):
    cams = []
    for c in cameras:
        cams.append({
            "name": c.name, "width": int(c.width), "height": int(c.height),
            "intrinsics": [_f32_list(r) for r in c.intrinsics],
            "rotation_c2e": [_f32_list(r) for r in c.rotation_c2e],
            "translation_c2e": _f32_list(c.translation_c2e),
        })
    return {"cameras": cams}


def cameras_from_json(doc):
    out = []
    for c in doc["cameras"]:
        K = np.array(c["intrinsics"], dtype=np.float32)
        R = np.array(c["rotation_c2e"], dtype=np.float32)
        t = np.array(c["translation_c2e"], dtype=np.float32)
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"camera {c['name']}: intrinsics and rotation_c2e must be 3x3, "
                             "translation_c2e 3 values")
        out.append(Camera(c["name"], int(c["width"]), int(c["height"]), K, R, t))
    return out


# ----------------------------------------------------------------------------------------------
# Reading and writing scene folders


@dataclasses.dataclass
class Scene:
    images: dict           # camera name -> u8 [h, w, 3] RGB at the calibrated size
    cameras: dict          # camera name -> Camera
    ego: dict              # ego.json content
    drivable_masks: dict   # camera name -> bool [h, w] (optional, may be empty)

    @property
    def ego_status(self):
        return ego_status(self.ego)


def write_scene(out_dir, scene):
    os.makedirs(os.path.join(out_dir, CAMERA_DIR), exist_ok=True)
    for name, img in scene.images.items():
        png.write(os.path.join(out_dir, CAMERA_DIR, f"{name}.png"), img)
    if scene.drivable_masks:
        os.makedirs(os.path.join(out_dir, DRIVABLE_DIR), exist_ok=True)
        for name, mask in scene.drivable_masks.items():
            png.write(os.path.join(out_dir, DRIVABLE_DIR, f"{name}.png"),
                      np.where(mask, 255, 0).astype(np.uint8))
    with open(os.path.join(out_dir, CALIBRATION_FILE), "w") as f:
        _dump_json(calibration_json(scene.cameras.values()), f)
    with open(os.path.join(out_dir, EGO_FILE), "w") as f:
        _dump_json(scene.ego, f)


def _read_png(scene_dir, folder, name):
    path = os.path.join(scene_dir, folder, f"{name}.png")
    if not os.path.isfile(path):
        for ext in IMAGE_EXTENSIONS[1:]:
            if os.path.isfile(os.path.join(scene_dir, folder, name + ext)):
                raise ValueError(f"{scene_dir}: {folder}/{name}{ext}: the Python tools read PNG "
                                 "only")
        return None, path
    return png.read(path), path


def read_scene(scene_dir, names=None):
    """Loads a scene folder; `names` selects cameras (default: every calibrated camera)."""
    with open(os.path.join(scene_dir, CALIBRATION_FILE)) as f:
        cameras = {c.name: c for c in cameras_from_json(json.load(f))}
    with open(os.path.join(scene_dir, EGO_FILE)) as f:
        ego = json.load(f)
    ego_status(ego)  # validates
    images, masks = {}, {}
    for name in (names if names is not None else cameras):
        if name not in cameras:
            raise ValueError(f"{scene_dir}: camera {name} has no calibration")
        c = cameras[name]
        img, path = _read_png(scene_dir, CAMERA_DIR, name)
        if img is None:
            raise ValueError(f"{scene_dir}: {CAMERA_DIR}/{name}.png is missing")
        if img.shape != (c.height, c.width, 3):
            raise ValueError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, the calibration "
                             f"says {c.width}x{c.height}")
        images[name] = img
        mask, _ = _read_png(scene_dir, DRIVABLE_DIR, name)
        if mask is not None:
            masks[name] = mask[:, :, 0] > 127
    return Scene(images, cameras, ego, masks)


# ----------------------------------------------------------------------------------------------
# The sample street, in the ego frame (x forward, y left, z up, metres)

# Lanes 3.5 m wide; the ego drives in the lane centred on y = 0, a second lane in its direction on
# the right, two oncoming lanes on the left.
ROAD_RIGHT_M, ROAD_LEFT_M = -5.25, 8.75
KERB_M = 0.3
SIDEWALK_M = 2.5
SOLID_WHITE_Y = (ROAD_RIGHT_M + 0.2, ROAD_LEFT_M - 0.2)
DASHED_WHITE_Y = (-1.75, 5.25)
DOUBLE_YELLOW_Y = (1.62, 1.88)
LINE_HALF_WIDTH_M = 0.075
DASH_M, DASH_PERIOD_M = 3.0, 9.0
CROSSWALK_X = (22.0, 26.0)
CROSSWALK_BAR_M = 0.6

ASPHALT = (76.0, 77.0, 80.0)
WHITE = (232.0, 232.0, 226.0)
YELLOW = (226.0, 186.0, 48.0)
KERB = (196.0, 196.0, 190.0)
SIDEWALK = (166.0, 162.0, 152.0)
GRASS = (72.0, 118.0, 52.0)
SKY_HORIZON = (206.0, 218.0, 230.0)
SKY_ZENITH = (88.0, 138.0, 206.0)
GLASS = (38.0, 48.0, 60.0)
HAZE_M = 160.0

# (x, y, heading_rad, length, width, height, rgb, windows)
BOXES = (
    (14.0, 0.2, 0.02, 4.6, 1.9, 1.5, (178.0, 34.0, 30.0), True),        # lead car
    (6.5, -3.5, 0.0, 4.5, 1.8, 1.45, (40.0, 72.0, 160.0), True),        # car on the right
    (-11.0, 0.1, 0.0, 4.7, 1.9, 1.55, (92.0, 110.0, 96.0), True),       # follower
    (-5.5, -3.4, -0.03, 4.4, 1.8, 1.45, (46.0, 46.0, 50.0), True),      # right rear
    (28.0, 3.5, math.pi, 4.7, 1.9, 1.5, (220.0, 220.0, 214.0), True),   # oncoming
    (46.0, 7.0, math.pi, 9.0, 2.5, 3.2, (214.0, 170.0, 40.0), False),   # oncoming truck
    (9.0, 10.3, 0.0, 5.0, 2.0, 1.9, (120.0, 120.0, 128.0), True),       # parked van
    (20.0, -22.0, 0.0, 40.0, 12.0, 12.0, (170.0, 150.0, 128.0), False),  # buildings
    (-25.0, -20.0, 0.0, 30.0, 10.0, 8.0, (150.0, 140.0, 140.0), False),
    (30.0, 24.0, 0.0, 50.0, 12.0, 15.0, (140.0, 146.0, 160.0), False),
    (-20.0, 22.0, 0.0, 26.0, 10.0, 9.0, (176.0, 160.0, 140.0), False),
)
# Unit light direction (towards the sun): (-0.4, 0.3, sqrt(0.75)).
LIGHT = (-0.4, 0.3, math.sqrt(0.75))
ROWS_PER_CHUNK = 96


def _noise(x, y, cell_m, salt):
    """World-anchored value noise in [-1, 1): a hash of the cell index (SplitMix64)."""
    ix = np.floor(x / cell_m).astype(np.int64).view(np.uint64)
    iy = np.floor(y / cell_m).astype(np.int64).view(np.uint64)
    with np.errstate(over="ignore"):
        key = (ix * np.uint64(0x9E3779B97F4A7C15)) ^ iy ^ np.uint64(salt)
    h = rng.mix64_array(key)
    return (h >> np.uint64(40)).astype(np.float64) * 2.0 ** -23 - 1.0


def _ground_colour(x, y):
    """[n, 3] colour of the ground at ego (x, y)."""
    n = x.shape[0]
    c = np.empty((n, 3))
    road = (y >= ROAD_RIGHT_M) & (y <= ROAD_LEFT_M)
    kerb = ((y < ROAD_RIGHT_M) & (y >= ROAD_RIGHT_M - KERB_M)) | (
        (y > ROAD_LEFT_M) & (y <= ROAD_LEFT_M + KERB_M))
    walk = ~road & ~kerb & ((y >= ROAD_RIGHT_M - KERB_M - SIDEWALK_M)
                            & (y <= ROAD_LEFT_M + KERB_M + SIDEWALK_M))
    fine = _noise(x, y, 0.25, 0x51)[:, None]
    coarse = _noise(x, y, 2.0, 0x52)[:, None]
    c[:] = np.array(GRASS) + 14.0 * fine + 10.0 * coarse  # grass wherever nothing else is
    c[walk] = (np.array(SIDEWALK) + 6.0 * fine + 4.0 * coarse)[walk]
    c[kerb] = np.array(KERB)
    c[road] = (np.array(ASPHALT) + 6.0 * fine + 3.0 * coarse)[road]
    line = np.zeros(n, bool)
    for yl in SOLID_WHITE_Y:
        line |= np.abs(y - yl) <= LINE_HALF_WIDTH_M
    dash = (x - np.floor(x / DASH_PERIOD_M) * DASH_PERIOD_M) < DASH_M
    for yl in DASHED_WHITE_Y:
        line |= (np.abs(y - yl) <= LINE_HALF_WIDTH_M) & dash
    bars = (np.floor((y - ROAD_RIGHT_M) / CROSSWALK_BAR_M).astype(np.int64) % 2) == 0
    line |= road & (x >= CROSSWALK_X[0]) & (x <= CROSSWALK_X[1]) & bars
    yellow = np.zeros(n, bool)
    for yl in DOUBLE_YELLOW_Y:
        yellow |= np.abs(y - yl) <= LINE_HALF_WIDTH_M
    c[line & road] = np.array(WHITE) + 4.0 * fine[line & road]
    c[yellow & ~line] = np.array(YELLOW)
    return c


def _intersect_box(ox, oy, oz, dx, dy, dz, box):
    """Ray parameter of the first hit (inf when none), the hit face's axis (0 x, 1 y, 2 z in the
    box frame) and the sign of its normal, for rays starting outside the box (slab method)."""
    bx, by, heading, length, width, height = box[:6]
    ch, sh = math.cos(heading), math.sin(heading)
    # Into the box frame: rotate by -heading around z.
    px, py = ox - bx, oy - by
    origin = (ch * px + sh * py, -sh * px + ch * py, oz)
    direction = (ch * dx + sh * dy, -sh * dx + ch * dy, dz)
    lo = (-0.5 * length, -0.5 * width, 0.0)
    hi = (0.5 * length, 0.5 * width, height)
    nears, t_far = [], None
    for k in range(3):
        # A zero component becomes a tiny one: the slab then either contains the whole ray
        # (t1, t2 of opposite signs, huge) or none of it (same signs), as the limit says.
        d = np.where(direction[k] == 0.0, 1e-300, direction[k])
        inv = 1.0 / d
        t1 = (lo[k] - origin[k]) * inv
        t2 = (hi[k] - origin[k]) * inv
        nears.append(np.minimum(t1, t2))
        far = np.maximum(t1, t2)
        t_far = far if t_far is None else np.minimum(t_far, far)
    n0, n1, n2 = nears
    x_first = (n0 >= n1) & (n0 >= n2)  # ties go to the lower axis
    y_first = ~x_first & (n1 >= n2)
    axis = np.where(x_first, 0, np.where(y_first, 1, 2))
    t_near = np.maximum(np.maximum(n0, n1), n2)
    d_axis = np.where(x_first, direction[0], np.where(y_first, direction[1], direction[2]))
    sign = np.where(d_axis > 0.0, -1.0, 1.0)  # entering through the low face: normal -1
    hit = (t_near <= t_far) & (t_near > 0.0)
    return np.where(hit, t_near, np.inf), axis, sign


def _box_colour(box, axis, sign, hit_z, hit_along):
    """Lambert-shaded colour of a box face, with a dark window band on the sides of vehicles."""
    heading, height, rgb, windows = box[2], box[5], box[6], box[7]
    ch, sh = math.cos(heading), math.sin(heading)
    nx = np.where(axis == 0, sign * ch, np.where(axis == 1, -sign * sh, 0.0))
    ny = np.where(axis == 0, sign * sh, np.where(axis == 1, sign * ch, 0.0))
    nz = np.where(axis == 2, sign, 0.0)
    lambert = np.maximum(nx * LIGHT[0] + ny * LIGHT[1] + nz * LIGHT[2], 0.0)
    c = np.array(rgb)[None, :] * (0.45 + 0.55 * lambert)[:, None]
    if windows:
        band = (axis != 2) & (hit_z > 0.55 * height) & (hit_z < 0.9 * height) & hit_along
        c[band] = np.array(GLASS)[None, :] * (0.7 + 0.3 * lambert[band])[:, None]
    return c


def _box_corners(box):
    bx, by, heading, length, width, height = box[:6]
    ch, sh = math.cos(heading), math.sin(heading)
    out = []
    for a in (-0.5 * length, 0.5 * length):
        for b in (-0.5 * width, 0.5 * width):
            for z in (0.0, height):
                out.append((bx + ch * a - sh * b, by + sh * a + ch * b, z))
    return np.array(out)


def _box_pixel_rect(camera, box):
    """(row0, row1, col0, col1) holding every pixel whose ray can hit the box: the bounds of its
    projected corners plus a pixel of margin; the whole image when a corner is not in front."""
    u, v, z = camera.project(_box_corners(box))
    if not (z > 0.1).all():
        return 0, camera.height, 0, camera.width
    c0 = int(max(np.floor(u.min() * camera.width) - 1, 0))
    c1 = int(min(np.ceil(u.max() * camera.width) + 1, camera.width))
    r0 = int(max(np.floor(v.min() * camera.height) - 1, 0))
    r1 = int(min(np.ceil(v.max() * camera.height) + 1, camera.height))
    return r0, max(r1, r0), c0, max(c1, c0)


def render(camera):
    """The sample street as seen by `camera`: u8 [height, width, 3] RGB, and the drivable-area
    mask bool [height, width]: pixels whose ray meets the carriageway before anything else."""
    K = camera.intrinsics.astype(np.float64)
    R = camera.rotation_c2e.astype(np.float64)
    ox, oy, oz = (float(v) for v in camera.translation_c2e)
    h, w = camera.height, camera.width
    out = np.empty((h, w, 3), np.uint8)
    drivable = np.empty((h, w), bool)
    cols = np.arange(w, dtype=np.float64) + 0.5
    rects = [_box_pixel_rect(camera, box) for box in BOXES]
    for r0 in range(0, h, ROWS_PER_CHUNK):
        r1 = min(h, r0 + ROWS_PER_CHUNK)
        rows = np.arange(r0, r1, dtype=np.float64) + 0.5
        # Camera-frame direction (xc, yc, 1) through the pixel centre: K^-1 (col, row, 1).
        yc = np.repeat(((rows - K[1, 2]) / K[1, 1])[:, None], w, axis=1)
        xc = (cols[None, :] - K[0, 2] - K[0, 1] * yc) / K[0, 0]
        dx = R[0, 0] * xc + R[0, 1] * yc + R[0, 2]
        dy = R[1, 0] * xc + R[1, 1] * yc + R[1, 2]
        dz = R[2, 0] * xc + R[2, 1] * yc + R[2, 2]
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        dx, dy, dz = dx / norm, dy / norm, dz / norm

        with np.errstate(divide="ignore"):
            t_best = np.where(dz < 0.0, -oz / dz, np.inf)
        what = np.full(dx.shape, -1, np.int64)  # -1: ground or sky; k: box k
        axis = np.zeros(dx.shape, np.int64)
        sign = np.zeros(dx.shape)
        for k, box in enumerate(BOXES):
            br0, br1, bc0, bc1 = rects[k]
            rs, re = max(br0, r0) - r0, min(br1, r1) - r0
            if rs >= re or bc0 >= bc1:
                continue
            win = (slice(rs, re), slice(bc0, bc1))
            t, a, s = _intersect_box(ox, oy, oz, dx[win], dy[win], dz[win], box)
            closer = t < t_best[win]
            t_best[win][closer] = t[closer]
            what[win][closer] = k
            axis[win][closer] = a[closer]
            sign[win][closer] = s[closer]

        dx, dy, dz = dx.reshape(-1), dy.reshape(-1), dz.reshape(-1)
        t_best, what = t_best.reshape(-1), what.reshape(-1)
        axis, sign = axis.reshape(-1), sign.reshape(-1)
        up = np.maximum(dz, 0.0)
        sky = np.array(SKY_HORIZON)[None, :] + (np.array(SKY_ZENITH) - np.array(SKY_HORIZON))[
            None, :] * np.sqrt(up)[:, None]
        colour = sky.copy()
        finite = np.isfinite(t_best)
        t_hit = np.where(finite, t_best, 0.0)
        hx, hy, hz = ox + t_hit * dx, oy + t_hit * dy, oz + t_hit * dz
        ground = finite & (what < 0)
        if ground.any():
            colour[ground] = _ground_colour(hx[ground], hy[ground])
        for k, box in enumerate(BOXES):
            sel = what == k
            if sel.any():
                bx, by, heading, length, width = box[:5]
                ch, sh = math.cos(heading), math.sin(heading)
                lx = ch * (hx[sel] - bx) + sh * (hy[sel] - by)
                ly = -sh * (hx[sel] - bx) + ch * (hy[sel] - by)
                along = np.where(axis[sel] == 1, np.abs(lx) < 0.4 * length,
                                 np.abs(ly) < 0.4 * width)
                colour[sel] = _box_colour(box, axis[sel], sign[sel], hz[sel], along)
        haze = (t_hit / (t_hit + HAZE_M))[:, None]
        colour = colour * (1.0 - haze) + sky * haze
        px = np.clip(np.floor(colour + 0.5), 0, 255).astype(np.uint8)
        out[r0:r1] = px.reshape(r1 - r0, w, 3)
        drivable[r0:r1] = (ground & (hy >= ROAD_RIGHT_M) & (hy <= ROAD_LEFT_M)).reshape(r1 - r0, w)
    return out, drivable


def sample_scene(cameras):
    """The sample street for every camera of a rig (images and drivable masks) with the sample
    ego state."""
    images, masks = {}, {}
    for c in cameras:
        images[c.name], masks[c.name] = render(c)
    return Scene(images, {c.name: c for c in cameras}, sample_ego(), masks)


def write_sample_scene(out_dir, cameras):
    s = sample_scene(cameras)
    write_scene(out_dir, s)
    return s


def main(args):
    import argparse
    from dvr_model.reference.config import CONFIG_NAMES, config
    p = argparse.ArgumentParser(prog="scripts/dvr-model scene",
                                description="Render the sample scene for a config's camera rig "
                                            "(docs/SCENE_FORMAT.md).")
    p.add_argument("--config", required=True, choices=CONFIG_NAMES)
    p.add_argument("--out", required=True, help="scene folder to write")
    a = p.parse_args(args)
    write_sample_scene(a.out, config(a.config).rig)
    print(f"wrote {a.out}")
    return 0
