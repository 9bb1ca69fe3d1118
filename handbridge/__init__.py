"""handbridge: a bare human hand, seen by two ordinary cameras, drives a robot hand.

Stages (one subpackage each), in data-flow order:

- `handbridge.stereo`: camera model, `StereoRig`, calibration, triangulation, `StereoFrame`.
- `handbridge.hand`: human hand model, forward and closed-form inverse kinematics, `HandPose`.
- `handbridge.vision`: skin model, hand tracking, fingertips, stereo contour matching.
- `handbridge.render`: synthetic stereo renders of the hand model with exact ground truth.
- `handbridge.retarget`: robot hands, joint-space and fingertip retargeting with limits.
- `handbridge.sim`: MuJoCo simulation of the robot hand and grasp quality.
- `handbridge.io`: frame sources, recorder, network bridge.
- `handbridge.pipeline`: the wiring.

Importing this package imports nothing heavy; import the stage you need.
"""

from handbridge.errors import HandbridgeError

__version__ = "0.1.0"

__all__ = ["HandbridgeError", "__version__"]
