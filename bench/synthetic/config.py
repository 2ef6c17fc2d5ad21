"""Sizes and settings of the built-in synthetic benchmark: SyntheticConfig's defaults are
the full benchmark; the shipped synthetic/*.yaml configs (methods/configs/) say how the
quick one and the ScanNet-sized one differ from them."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from bench.synthetic.sensor import DEPTH_MODELS, ToFModel
from methods.config import load_config

SPLITS = ("train", "val", "test")
# scene seed = seed * SEED_STRIDE + SPLIT_OFFSET[split] + index (index < SPLIT_STRIDE):
# train, val and test never share a scene seed, for any base seed
SPLIT_STRIDE = 300_000
SEED_STRIDE = len(SPLITS) * SPLIT_STRIDE
SPLIT_OFFSET = {name: i * SPLIT_STRIDE for i, name in enumerate(SPLITS)}

# fields added after generator version 2, with their defaults: at those values they stay
# out of VERSION (bench.synthetic.writer.version_text), so data written before is current
LATER_FIELDS = {
    "pose_decimals": 9, "depth_noise": 0.0, "depth_holes": 0.0,
    # wider training data (issue 22.4): per-scene spacing, low texture, cameras, depth models
    "key_translation_range_m": (), "key_rotation_range_deg": (), "low_texture": 0.0, "cameras": (),
    "depth_models": {}, "tof": dataclasses.asdict(ToFModel()),
}


@dataclass
class CameraProfile:
    """A sensor a scene may be shot with (SyntheticConfig.cameras): its colour and depth
    image sizes and its horizontal field of view, given as hfov_deg or as fx_px (the colour
    focal length in pixels at color_hw). `scale` renders it smaller (0.5: half the width
    and height), keeping its aspect ratio and field of view, which is what a network sees
    after resizing, at a fraction of the rendering cost."""

    name: str
    color_hw: tuple[int, int]
    depth_hw: tuple[int, int]
    hfov_deg: float = 0.0
    fx_px: float = 0.0
    scale: float = 1.0

    def __post_init__(self):
        self.color_hw = tuple(int(x) for x in self.color_hw)
        self.depth_hw = tuple(int(x) for x in self.depth_hw)
        if (self.hfov_deg > 0) == (self.fx_px > 0):
            raise ValueError(f"camera {self.name!r}: give one of hfov_deg and fx_px")
        if not 0 < self.scale <= 1 or min(self.render_hw("color") + self.render_hw("depth")) < 8:
            raise ValueError(f"camera {self.name!r}: scale must be in (0, 1] and leave images of at least 8 pixels")
        if not 1 < self.hfov() < 170:
            raise ValueError(f"camera {self.name!r}: horizontal field of view {self.hfov():.1f} deg is not a camera's")

    def hfov(self) -> float:
        """Horizontal field of view, degrees."""
        if self.hfov_deg > 0:
            return float(self.hfov_deg)
        return math.degrees(2 * math.atan(self.color_hw[1] / 2 / self.fx_px))

    def render_hw(self, image: str) -> tuple[int, int]:
        """(H, W) the colour or depth image is rendered at: its size times scale."""
        h, w = self.color_hw if image == "color" else self.depth_hw
        return max(1, round(h * self.scale)), max(1, round(w * self.scale))


@dataclass
class SyntheticConfig:
    seed: int = 0
    train_scenes: int = 100
    val_scenes: int = 10
    test_scenes: int = 8
    frames: int = 50                  # key frames per scene
    color_hw: tuple[int, int] = (480, 640)   # ScanNet colour as Atlas resizes it (968 x 1296 raw)
    depth_hw: tuple[int, int] = (240, 320)   # ScanNet depth is 480 x 640; halved for CPU
    hfov_deg: float = 58.0            # ScanNet's colour camera: fx 1170 px at 1296 px wide
    key_translation_m: float = 0.1    # key frames as Atlas / NeuralRecon select ScanNet's:
    key_rotation_deg: float = 15.0    # 0.1 m translation or 15 degrees rotation
    kinds: tuple[str, ...] = ("room", "lshape", "corridor")  # cycled over a split's scenes
    gt_max_edge_m: float = 0.05       # GT mesh tessellation (Atlas scores mesh vertices)
    gt_depth_max: float = 3.0         # surfaces beyond the GT fusion's depth_max are not "scanned"
    gt_ray_hw: tuple[int, int] = (480, 640)  # ray grid of the GT mesh's visibility test
    jpeg_quality: int = 92
    noise_sigma: float = 1.5          # colour sensor noise, in 8-bit levels
    exposure_spread: float = 0.08     # per-frame auto-exposure drift (log gain std)
    pose_decimals: int = 9            # digits of the pose files (ScanNet's exporter prints 6, `%f`)
    depth_noise: float = 0.0          # Kinect-like axial depth noise, scale of kinect_sigma (0 = exact depth)
    depth_holes: float = 0.0          # fraction of depth pixels dropped in blobs, plus edge shadows (0 = none)
    # Wider training data (issue 22.4); at these defaults every scene is as before.
    # Per-scene key-frame spacing, log-uniform in [lo, hi] from the scene seed (empty: the fixed values above)
    key_translation_range_m: tuple[float, ...] = ()
    key_rotation_range_deg: tuple[float, ...] = ()
    low_texture: float = 0.0          # probability that a material of a scene becomes flat paint (textures.FLAT_NOISE)
    cameras: tuple[CameraProfile, ...] = ()  # one drawn per scene (uniformly), in place of color_hw, depth_hw, hfov_deg
    # depth model per scene: probabilities of "exact", "kinect" (depth_noise, depth_holes) and "tof" (the
    # tof model); empty: kinect where depth_noise or depth_holes is > 0, else exact
    depth_models: dict[str, float] = field(default_factory=dict)
    tof: ToFModel = field(default_factory=ToFModel)

    def __post_init__(self):
        from bench.synthetic.layout import KINDS

        for name in ("color_hw", "depth_hw", "gt_ray_hw"):
            hw = tuple(getattr(self, name))
            if len(hw) != 2 or min(hw) < 8:
                raise ValueError(f"synthetic config: {name} must be (height, width) of at least 8 pixels, got {hw}")
            setattr(self, name, (int(hw[0]), int(hw[1])))
        if self.frames < 1:
            raise ValueError(f"synthetic config: frames must be >= 1, got {self.frames}")
        for split in SPLITS:
            if getattr(self, f"{split}_scenes") < 0:
                raise ValueError(f"synthetic config: {split}_scenes must be >= 0")
        unknown = set(self.kinds) - set(KINDS)
        if not self.kinds or unknown:
            raise ValueError(f"synthetic config: kinds must be some of {', '.join(KINDS)}, got {list(self.kinds)}")
        if not 1 <= self.pose_decimals <= 17:
            raise ValueError(f"synthetic config: pose_decimals must be 1..17, got {self.pose_decimals}")
        if self.depth_noise < 0 or not 0 <= self.depth_holes < 1:
            raise ValueError("synthetic config: depth_noise must be >= 0 and depth_holes in [0, 1)")
        if self.key_translation_m <= 0 or self.key_rotation_deg <= 0 or self.gt_max_edge_m <= 0:
            raise ValueError("synthetic config: key_translation_m, key_rotation_deg and gt_max_edge_m must be > 0")
        for name in ("key_translation_range_m", "key_rotation_range_deg"):
            lo_hi = tuple(float(x) for x in getattr(self, name) or ())
            if lo_hi and not (len(lo_hi) == 2 and 0 < lo_hi[0] <= lo_hi[1]):
                raise ValueError(f"synthetic config: {name} must be empty or [lo, hi] with 0 < lo <= hi, got {list(lo_hi)}")
            setattr(self, name, lo_hi)
        if not 0 <= self.low_texture <= 1:
            raise ValueError(f"synthetic config: low_texture is a probability, got {self.low_texture}")
        self.cameras = tuple(c if isinstance(c, CameraProfile) else CameraProfile(**c) for c in self.cameras)
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"synthetic config: camera names must be unique, got {names}")
        self.depth_models = {k: float(v) for k, v in (self.depth_models or {}).items()}
        unknown = set(self.depth_models) - set(DEPTH_MODELS)
        if unknown or min(self.depth_models.values(), default=0) < 0 or (self.depth_models and sum(self.depth_models.values()) <= 0):
            raise ValueError(f"synthetic config: depth_models maps some of {', '.join(DEPTH_MODELS)} to probabilities, "
                             f"got {self.depth_models}")
        if self.depth_models.get("kinect", 0) > 0 and self.depth_noise == 0 and self.depth_holes == 0:
            raise ValueError("synthetic config: depth_models draws kinect, whose depth_noise and depth_holes are both 0")
        if isinstance(self.tof, dict):
            self.tof = ToFModel(**self.tof)

    def scenes(self, split: str) -> int:
        check_split(split)
        return getattr(self, f"{split}_scenes")


def check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown synthetic split {split!r}; known: {', '.join(SPLITS)}")


def scene_seed(seed: int, split: str, index: int) -> int:
    """The seed of scene `index` of a split: disjoint across splits and base seeds."""
    check_split(split)
    if not 0 <= index < SPLIT_STRIDE:
        raise ValueError(f"scene index {index} out of range (0..{SPLIT_STRIDE - 1})")
    return seed * SEED_STRIDE + SPLIT_OFFSET[split] + index


def scene_name(split: str, index: int) -> str:
    return f"synth_{split}_{index:04d}"


QUICK_CONFIG = "synthetic/quick.yaml"  # the shipped config of `--quick`


def load_synthetic_config(quick: bool = False, path=None, overrides=()) -> SyntheticConfig:
    """The defaults (or the shipped quick config), or the config of `path`, with key=value
    overrides."""
    if path is None and quick:
        path = QUICK_CONFIG
    return load_config(SyntheticConfig, path, overrides)
