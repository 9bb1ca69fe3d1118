"""`HandPose`: the output of the human hand IK (wrist pose + named joint angles)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandModelError, choices
from handbridge.hand.joints import FINGERS, JOINT_INDEX, JOINT_NAMES, SIDES, Side
from handbridge.jit import njit
from handbridge.readonly import readonly
from handbridge.serial import array_from_record, array_to_record

RIGID_TOLERANCE: Final = 1e-6
"""How far from orthonormal (max abs entry of R^T R - I) a wrist rotation may be."""


@njit
def is_rigid(m: np.ndarray) -> bool:
    """Whether the (4, 4) float64 `m` is a finite proper rigid transform (compiled).

    Finite entries, the last row (0, 0, 0, 1) and ``R^T R = I`` within `RIGID_TOLERANCE`,
    ``det R > 0``. `check_rigid_transform` names what is wrong when this is False.
    """
    for i in range(4):
        for j in range(4):
            if not math.isfinite(m[i, j]):
                return False
    last = max(abs(m[3, 0]), abs(m[3, 1]), abs(m[3, 2]), abs(m[3, 3] - 1.0))
    err, det = _rotation_error(m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2],
                               m[2, 0], m[2, 1], m[2, 2])  # fmt: skip
    return last <= RIGID_TOLERANCE and err <= RIGID_TOLERANCE and det >= 0.0


@njit
def _rotation_error(a: float, b: float, c: float, d: float, e: float, f: float, g: float,
                    h: float, i: float) -> tuple[float, float]:  # fmt: skip
    """``(max |R^T R - I|, det R)`` of the row-major 3x3 ``R = (a b c; d e f; g h i)``."""
    # R^T R - I, entry by entry (columns (a, d, g), (b, e, h), (c, f, i)).
    err = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return err, det


def check_rigid_transform(matrix: ArrayLike, what: str = "transform") -> np.ndarray:
    """A (4, 4) rigid transform as a float64 copy, or `HandModelError` naming what is wrong.

    Checks shape, finiteness, a proper orthonormal rotation (det +1, within
    `RIGID_TOLERANCE`) and the last row (0, 0, 0, 1) with the compiled `is_rigid`: it
    sits on the single-hand IK path, where numpy's per-call overhead would dominate.
    """
    m = np.array(matrix, dtype=np.float64, order="C")
    if m.shape != (4, 4):
        raise HandModelError(f"{what} must be a (4, 4) matrix, got shape {m.shape}")
    if is_rigid(m):
        return m
    raise_not_rigid(m, what)


def raise_not_rigid(m: np.ndarray, what: str) -> NoReturn:
    """Raise the `HandModelError` that says why the (4, 4) `m` fails `is_rigid`."""
    if not np.isfinite(m).all():
        raise HandModelError(f"{what} has non-finite entries")
    last = m[3].tolist()
    if max(abs(last[0]), abs(last[1]), abs(last[2]), abs(last[3] - 1.0)) > RIGID_TOLERANCE:
        raise HandModelError(f"{what} last row must be (0, 0, 0, 1), got {last}")
    err, det = _rotation_error(*m[:3, :3].ravel().tolist())
    raise HandModelError(
        f"{what} rotation is not a proper rotation (|R^T R - I| = {err:.2e}, det = {det:.3f})"
    )


@dataclass(frozen=True, eq=False)
class HandPose:
    """One hand configuration: where the hand is and how its joints are bent.

    Attributes:
        side: ``"right"`` or ``"left"``.
        wrist_pose: (4, 4) ``hand_to_ref``: maps hand-frame coordinates [m] into the
            reference frame (the left camera frame for tracked poses, the world for
            rendered ones). The hand frame: origin at the wrist keypoint, +z toward the
            middle-finger MCP, +y across the palm toward the index/thumb side, x = y × z
            (the palm normal, volar side, for a right hand; a left hand is the mirror
            x -> -x, so there +x is the back of the hand).
        angles: (20,) joint angles [rad] in `JOINT_NAMES` order.
        residuals: (5,) per finger, the distance [m] from the asked-for fingertip to the
            model's fingertip (0 for an exact solution or a pose made by hand).
        clamped: (5,) per finger, True when the asked-for tip was unreachable or needed a
            joint beyond its range, so the joints were clamped to the limits.
    """

    side: Side
    wrist_pose: np.ndarray
    angles: np.ndarray
    residuals: np.ndarray = field(default_factory=lambda: np.zeros(5))
    clamped: np.ndarray = field(default_factory=lambda: np.zeros(5, dtype=bool))

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise HandModelError(f"side must be one of {choices(SIDES)}, got {self.side!r}")
        wrist = check_rigid_transform(self.wrist_pose, "HandPose.wrist_pose")
        angles = np.array(self.angles, dtype=np.float64)
        if angles.shape != (20,):
            raise HandModelError(f"HandPose.angles must have shape (20,), got {angles.shape}")
        if not np.all(np.isfinite(angles)):
            bad = [JOINT_NAMES[i] for i in np.flatnonzero(~np.isfinite(angles))]
            raise HandModelError(f"HandPose.angles are not finite for joints {bad}")
        residuals = np.array(self.residuals, dtype=np.float64)
        if residuals.shape != (5,):
            raise HandModelError(f"HandPose.residuals must have shape (5,), got {residuals.shape}")
        clamped = np.array(self.clamped, dtype=bool)
        if clamped.shape != (5,):
            raise HandModelError(f"HandPose.clamped must have shape (5,), got {clamped.shape}")
        object.__setattr__(self, "wrist_pose", readonly(wrist))
        object.__setattr__(self, "angles", readonly(angles))
        object.__setattr__(self, "residuals", readonly(residuals))
        object.__setattr__(self, "clamped", readonly(clamped))

    @classmethod
    def _trusted(
        cls,
        side: Side,
        wrist_pose: np.ndarray,
        angles: np.ndarray,
        residuals: np.ndarray,
        clamped: np.ndarray,
    ) -> HandPose:
        """A pose from values the IK made and already checked (skips ``__post_init__``).

        Arrays must be fresh float64 (bool for `clamped`) arrays of the right shapes;
        they are made read-only here.
        """
        wrist_pose.setflags(write=False)
        angles.setflags(write=False)
        residuals.setflags(write=False)
        clamped.setflags(write=False)
        pose = object.__new__(cls)
        # Fill the instance dict directly: the frozen dataclass's __setattr__ refuses,
        # and object.__setattr__ per field costs a microsecond on the single-hand path.
        pose.__dict__.update(side=side, wrist_pose=wrist_pose, angles=angles,
                             residuals=residuals, clamped=clamped)  # fmt: skip
        return pose

    def angle(self, name: str) -> float:
        """The angle [rad] of the joint called `name` (one of `JOINT_NAMES`)."""
        try:
            return float(self.angles[JOINT_INDEX[name]])
        except KeyError:
            raise HandModelError(f"unknown joint {name!r}; valid: {choices(JOINT_NAMES)}") from None

    def as_dict(self) -> dict[str, float]:
        """Joint name -> angle [rad], in `JOINT_NAMES` order."""
        return {name: float(a) for name, a in zip(JOINT_NAMES, self.angles, strict=True)}

    def finger_angles(self, finger: str) -> np.ndarray:
        """(4,) the angles [rad] of one finger: abduction, flexion, middle, coupled joint."""
        if finger not in FINGERS:
            raise HandModelError(f"unknown finger {finger!r}; valid: {choices(FINGERS)}")
        f = FINGERS.index(finger)
        return self.angles[4 * f : 4 * f + 4].copy()

    def with_wrist_pose(self, wrist_pose: ArrayLike) -> HandPose:
        """The same joint angles with another wrist pose (4, 4) ``hand_to_ref``."""
        return HandPose(self.side, np.asarray(wrist_pose), self.angles, self.residuals,
                        self.clamped)  # fmt: skip

    @property
    def residual(self) -> float:
        """The largest fingertip residual [m]."""
        return float(np.max(self.residuals))

    def to_record(self) -> dict[str, Any]:
        """A JSON-able dict; `HandPose.from_record` restores it bit-exactly."""
        return {
            "type": "HandPose",
            "side": self.side,
            "wrist_pose": array_to_record(self.wrist_pose),
            "angles": array_to_record(self.angles),
            "joint_names": list(JOINT_NAMES),
            "residuals": array_to_record(self.residuals),
            "clamped": array_to_record(self.clamped),
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> HandPose:
        """The pose stored by `to_record`; raises `HandModelError` on a malformed record."""
        if not isinstance(record, dict) or record.get("type") != "HandPose":
            raise HandModelError(f"not a HandPose record: {record!r:.80}")
        names = record.get("joint_names")
        if names is not None and tuple(names) != JOINT_NAMES:
            raise HandModelError(
                "HandPose record has other joint names than this version "
                f"({len(names)} names, first {names[:2]})"
            )
        try:
            return cls(
                side=record["side"],
                wrist_pose=array_from_record(record["wrist_pose"]),
                angles=array_from_record(record["angles"]),
                residuals=array_from_record(record["residuals"]),
                clamped=array_from_record(record["clamped"]),
            )
        except KeyError as exc:
            raise HandModelError(f"HandPose record lacks the key {exc.args[0]!r}") from None


def random_rigid_transforms(
    rng: np.random.Generator, n: int, translation_std: float = 0.5
) -> np.ndarray:
    """(n, 4, 4) random rigid transforms: rotations uniform on SO(3), translations normal.

    Args:
        rng: the generator to draw from.
        n: how many transforms.
        translation_std: standard deviation of each translation component [m].
    """
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    # Fix QR's sign freedom so the rotation is Haar-uniform, then make det = +1.
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1.0
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = q
    out[:, :3, 3] = rng.normal(scale=translation_std, size=(n, 3))
    return out


__all__ = [
    "RIGID_TOLERANCE",
    "HandPose",
    "check_rigid_transform",
    "is_rigid",
    "raise_not_rigid",
    "random_rigid_transforms",
]
