"""Configurations of the E2E branch (weights/E2E.md), the camera rigs and the vocabulary.

Every number here is a hyper-parameter the exporter writes into the model file; the runtime reads
them back. The calibration is kept in float32 (as stored), and every computation on it uses those
float32 values.
"""

import dataclasses
import math
import os

import numpy as np

NAVSIM_CAMERAS = ("CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0")
METRICS = ("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC")
RANKING_WEIGHTS = (4.0, 0.8, 6.0, 0.0, 0.01, 0.1, 0.04, 0.0)
IMAGENET_MEAN = (123.675, 116.28, 103.53)
IMAGENET_STD = (58.395, 57.12, 57.375)
_REPO_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), *[os.pardir] * 4))
VOCAB_DIR = os.environ.get("DVR_VOCAB_DIR",
                           os.path.join(_REPO_ROOT, os.pardir, "shared", "data", "vocab"))

# Native NAVSIM-like rig, 1920 x 1080: (name, yaw_deg, pitch_down_deg, position_m, focal_px).
# Roof-mounted ring around the rear-axle origin; ~70 degree horizontal field of view
# (f = 960 / tan 35 deg), the rear camera wider (~100 degrees).
_NATIVE_W, _NATIVE_H = 1920, 1080
_RIG = {
    "CAM_F0": (0.0, 1.5, (1.80, 0.00, 1.75), 1371.0),
    "CAM_L0": (55.0, 1.0, (1.62, 0.48, 1.72), 1371.0),
    "CAM_L1": (90.0, 1.0, (0.95, 0.84, 1.70), 1371.0),
    "CAM_L2": (125.0, 1.0, (0.10, 0.76, 1.68), 1371.0),
    "CAM_R0": (-55.0, 1.0, (1.62, -0.48, 1.72), 1371.0),
    "CAM_R1": (-90.0, 1.0, (0.95, -0.84, 1.70), 1371.0),
    "CAM_R2": (-125.0, 1.0, (0.10, -0.76, 1.68), 1371.0),
    "CAM_B0": (180.0, 2.0, (-0.92, 0.00, 1.80), 806.0),
}
_PRINCIPAL = (960.0, 560.0)


@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera, OpenCV axes (x right, y down, z forward):
    p_cam = R_c2e^T (p_ego - t_c2e)."""

    name: str
    width: int
    height: int
    intrinsics: np.ndarray     # float32 [3, 3]
    rotation_c2e: np.ndarray   # float32 [3, 3], columns: the camera's axes in the ego frame
    translation_c2e: np.ndarray  # float32 [3], the camera centre in the ego frame (m)

    def project(self, points_ego):
        """Ego points [..., 3] -> (u, v) normalised by the image size, and camera depth z, all
        float64 computed from the float32 calibration."""
        K = self.intrinsics.astype(np.float64)
        R = self.rotation_c2e.astype(np.float64)
        t = self.translation_c2e.astype(np.float64)
        pc = (np.asarray(points_ego, dtype=np.float64) - t) @ R   # R^T (p - t), row vectors
        kp = pc @ K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            u = kp[..., 0] / kp[..., 2] / self.width
            v = kp[..., 1] / kp[..., 2] / self.height
        return u, v, pc[..., 2]


def _rotation_c2e(yaw_deg, pitch_down_deg):
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_down_deg)
    forward = np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch),
                        -math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.cross(forward, right)
    r = np.stack([right, down, forward], axis=1)
    r[np.abs(r) < 1e-12] = 0.0  # cos(90 deg) and friends: exact zeros
    return r


def rig_camera(name, width=_NATIVE_W, height=_NATIVE_H):
    """Camera `name` of the NAVSIM-like rig, its intrinsics scaled to an image of width x height
    (as resizing the native image would)."""
    yaw, pitch, pos, f = _RIG[name]
    sx, sy = width / _NATIVE_W, height / _NATIVE_H
    K = np.array([[f * sx, 0.0, _PRINCIPAL[0] * sx], [0.0, f * sy, _PRINCIPAL[1] * sy],
                  [0.0, 0.0, 1.0]])
    return Camera(name, width, height, K.astype(np.float32),
                  _rotation_c2e(yaw, pitch).astype(np.float32), np.array(pos, dtype=np.float32))


@dataclasses.dataclass(frozen=True)
class E2EConfig:
    name: str
    rig: tuple                  # Camera, the rig (cameras.*)
    e2e_cameras: tuple          # names, the subset the branch uses, in order
    input_size: tuple           # (h, w)
    dim: int
    stem_channels: tuple
    stem_strides: tuple
    stage_channels: tuple
    stage_out_channels: tuple
    stage_layers: tuple
    stage_blocks: tuple
    stage_downsample: tuple
    out_stages: tuple
    bev_size: tuple             # (rows, columns)
    bev_extent_m: float
    encoder_layers: int
    encoder_heads: int
    encoder_self_points: int
    encoder_cross_points: int
    pillar_z_m: tuple
    encoder_ffn_dim: int
    agent_queries: int
    agent_layers: int
    agent_heads: int
    agent_points: int
    agent_ffn_dim: int
    seg_classes: int
    vocab_size: int
    plan_heads: int
    plan_ffn_dim: int
    drivable_input_size: tuple  # (h, w)
    drivable_channels: tuple
    drivable_camera: str
    ground_z_m: float = 0.0
    topk: int = 8
    image_mean: tuple = IMAGENET_MEAN
    image_std: tuple = IMAGENET_STD
    metrics: tuple = METRICS
    ranking_weights: tuple = RANKING_WEIGHTS

    @property
    def levels(self):
        return len(self.out_stages)

    def camera(self, name):
        for c in self.rig:
            if c.name == name:
                return c
        raise KeyError(f"camera {name} is not in the {self.name} rig")

    def level_channels(self):
        return tuple(self.stage_out_channels[s] for s in self.out_stages)

    def level_shapes(self):
        """(H_l, W_l) of each neck level for the branch input size."""
        h, w = self.input_size
        for s in self.stem_strides:
            h, w = (h - 1) // s + 1, (w - 1) // s + 1  # 3x3, padding 1
        shapes = []
        for s in range(len(self.stage_channels)):
            if self.stage_downsample[s]:
                h, w = _pool_ceil(h), _pool_ceil(w)
            shapes.append((h, w))
        return tuple(shapes[s] for s in self.out_stages)


def _pool_ceil(n):
    """Output size of max-pool 3x3 / 2, padding 0, ceil_mode (the last window starts inside)."""
    out = -(-(n - 3) // 2) + 1
    if (out - 1) * 2 >= n:
        out -= 1
    return out


_FULL = dict(
    e2e_cameras=NAVSIM_CAMERAS,
    input_size=(256, 704),
    dim=256,
    stem_channels=(64, 64, 128),
    stem_strides=(2, 1, 2),
    stage_channels=(128, 160, 192, 224),
    stage_out_channels=(256, 512, 768, 1024),
    stage_layers=(5, 5, 5, 5),
    stage_blocks=(1, 3, 9, 3),
    stage_downsample=(0, 1, 1, 1),
    out_stages=(1, 2, 3),
    bev_size=(128, 128),
    bev_extent_m=32.0,
    encoder_layers=3,
    encoder_heads=8,
    encoder_self_points=4,
    encoder_cross_points=8,
    pillar_z_m=(-1.0, 0.5, 2.0, 3.5),
    encoder_ffn_dim=512,
    agent_queries=32,
    agent_layers=3,
    agent_heads=8,
    agent_points=4,
    agent_ffn_dim=512,
    seg_classes=7,
    vocab_size=8192,
    plan_heads=8,
    plan_ffn_dim=512,
    drivable_input_size=(128, 352),
    drivable_channels=(32, 64, 128),
    drivable_camera="CAM_F0",
)

_MEDIUM = dict(_FULL, e2e_cameras=("CAM_F0", "CAM_B0"), input_size=(64, 176),
               stage_blocks=(1, 1, 1, 1), encoder_layers=1, agent_layers=1)

_TINY = dict(
    _FULL,
    e2e_cameras=("CAM_F0", "CAM_B0"),
    input_size=(32, 64),
    dim=32,
    stem_channels=(8, 8, 16),
    stage_channels=(8, 16, 16),
    stage_out_channels=(16, 32, 48),
    stage_layers=(2, 2, 2),
    stage_blocks=(1, 1, 1),
    stage_downsample=(0, 1, 1),
    out_stages=(1, 2),
    bev_size=(16, 16),
    encoder_layers=1,
    encoder_heads=2,
    encoder_self_points=2,
    encoder_cross_points=2,
    pillar_z_m=(-1.0, 2.0),
    encoder_ffn_dim=64,
    agent_queries=4,
    agent_layers=1,
    agent_heads=2,
    agent_points=2,
    agent_ffn_dim=64,
    vocab_size=32,
    plan_heads=2,
    plan_ffn_dim=64,
    drivable_input_size=(32, 64),
    drivable_channels=(4, 8),
)

CONFIG_NAMES = ("tiny", "medium", "full")


def config(name):
    if name == "full":
        return E2EConfig(name, tuple(rig_camera(n) for n in NAVSIM_CAMERAS), **_FULL)
    if name == "medium":
        return E2EConfig(name, tuple(rig_camera(n) for n in _MEDIUM["e2e_cameras"]), **_MEDIUM)
    if name == "tiny":
        return E2EConfig(name, tuple(rig_camera(n, 256, 128) for n in _TINY["e2e_cameras"]),
                         **_TINY)
    raise ValueError(f"unknown config '{name}' (one of {', '.join(CONFIG_NAMES)})")


# ----------------------------------------------------------------------------------------------
# Vocabulary


def vocabulary_file(size, vocab_dir=None):
    """The path of the NAVSIM K-means set `trajectory_anchors_<size>.npy` in the vocabulary
    folder (DVR_VOCAB_DIR, default ../shared/data/vocab), whether or not it exists."""
    vocab_dir = VOCAB_DIR if vocab_dir is None else vocab_dir
    return os.path.join(vocab_dir, f"trajectory_anchors_{size}.npy")


def vocabulary(size, vocab_dir=None):
    """The trajectory vocabulary [size, 8, 3] float32 and its source: the NAVSIM K-means set
    `trajectory_anchors_<size>.npy` when the folder has it, else a generated fan."""
    path = vocabulary_file(size, vocab_dir)
    if os.path.isfile(path):
        v = np.load(path).astype(np.float32)
        if v.shape != (size, 8, 3):
            raise ValueError(f"{path} has shape {v.shape}, expected ({size}, 8, 3)")
        return v, f"navsim-kmeans-{size}"
    return generated_vocabulary(size), "generated"


def generated_vocabulary(size):
    """A deterministic fan of constant-speed, constant-yaw-rate trajectories: speeds 1..16 m/s,
    yaw rates spread evenly over +-min(0.5 rad/s, 3 m/s^2 / speed) (a lateral acceleration
    limit), poses at t = 0.5 .. 4 s; double precision, rounded to float32."""
    n_speed = 1 << (max(size, 1).bit_length() - 1) // 2
    n_yaw = -(-size // n_speed)
    i = np.arange(size)
    speed = 1.0 + 15.0 * (i // n_yaw) / max(n_speed - 1, 1)
    spread = -1.0 + 2.0 * (i % n_yaw) / max(n_yaw - 1, 1)
    yaw_rate = spread * np.minimum(0.5, 3.0 / speed)
    t = 0.5 * np.arange(1, 9)
    heading = yaw_rate[:, None] * t
    straight = np.abs(yaw_rate) < 1e-9
    w = np.where(straight, 1.0, yaw_rate)[:, None]
    x = np.where(straight[:, None], speed[:, None] * t, speed[:, None] * np.sin(heading) / w)
    y = np.where(straight[:, None], 0.0, speed[:, None] * (1.0 - np.cos(heading)) / w)
    return np.stack([x, y, heading], axis=-1).astype(np.float32)
