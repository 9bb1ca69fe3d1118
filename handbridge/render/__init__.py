"""Synthetic stereo rendering with exact ground truth.

The human hand model as MuJoCo geometry (`HandGeometry`), a scene with the rig's two
cameras (`Scene`, camera conversion in `handbridge.render.camera` only), scripted
sequences (`make_motion`), sensor effects (`SensorEffects`), offscreen rendering
(`StereoRenderer`) and per-frame ground truth (`GroundTruth`), put together as a frame
source (`SyntheticSource`). Two hands in one scene: `BimanualSource` (sequences in
`handbridge.render.bimanual_sequences`, hand axis 0 = the user's left hand). Units:
metres, radians, seconds, pixels.
"""

from handbridge.hand.joints import HAND_SIDES
from handbridge.render.bimanual import (
    HAND_PREFIXES,
    BimanualConfig,
    BimanualSource,
    BimanualTruth,
)
from handbridge.render.bimanual_sequences import (
    BIMANUAL_OBJECT,
    BIMANUAL_SEQUENCES,
    BimanualMotion,
    BimanualSample,
    make_bimanual_motion,
)
from handbridge.render.camera import (
    OPENCV_TO_MUJOCO_CAMERA,
    DistortionWarp,
    MujocoCamera,
    mujoco_camera,
    rig_cameras,
)
from handbridge.render.effects import EffectsState, SensorEffects
from handbridge.render.hand_mjcf import SKIN_TONES, HandGeometry, parse_skin_tone
from handbridge.render.pick import PICK_OBJECTS, PickScript
from handbridge.render.renderer import PixelRect, StereoRenderer, TruthImages
from handbridge.render.scene import (
    BACKGROUNDS,
    OBJECT_KINDS,
    Scene,
    SceneConfig,
    SceneObject,
)
from handbridge.render.sequences import OBJECT_FOR, SEQUENCES, Motion, MotionSample, make_motion
from handbridge.render.source import SyntheticConfig, SyntheticSource, load_rig
from handbridge.render.truth import NPZ_KEYS, GroundTruth, load_groundtruth, save_groundtruth

__all__ = [
    "BACKGROUNDS",
    "BIMANUAL_OBJECT",
    "BIMANUAL_SEQUENCES",
    "HAND_PREFIXES",
    "HAND_SIDES",
    "NPZ_KEYS",
    "OBJECT_FOR",
    "OBJECT_KINDS",
    "OPENCV_TO_MUJOCO_CAMERA",
    "PICK_OBJECTS",
    "SEQUENCES",
    "SKIN_TONES",
    "BimanualConfig",
    "BimanualMotion",
    "BimanualSample",
    "BimanualSource",
    "BimanualTruth",
    "DistortionWarp",
    "EffectsState",
    "GroundTruth",
    "HandGeometry",
    "Motion",
    "MotionSample",
    "MujocoCamera",
    "PickScript",
    "PixelRect",
    "Scene",
    "SceneConfig",
    "SceneObject",
    "SensorEffects",
    "StereoRenderer",
    "SyntheticConfig",
    "SyntheticSource",
    "TruthImages",
    "load_groundtruth",
    "load_rig",
    "make_bimanual_motion",
    "make_motion",
    "mujoco_camera",
    "parse_skin_tone",
    "rig_cameras",
    "save_groundtruth",
]
