"""`HandModel`: the kinematic human hand of thesis 4.1 with forward and inverse kinematics.

The hand frame (the frame of `HandPose.wrist_pose`): origin at the wrist keypoint, +z
toward the middle-finger MCP, +y across the palm from the little-finger side toward the
index/thumb side, x = y × z. For a right hand +x is the palm normal on the palm (volar)
side. A left hand is the mirror image (x -> -x in the hand frame): the same joint angles
give the mirrored keypoints, so +x is the back of a left hand.

The palm is rigid: the finger bases (thumb CMC, index..little MCP) sit at fixed
`base_positions` in the hand frame. Each finger is a chain of three links with four
joints (`handbridge.hand.ik` has the frames and equations):

- index..little: ``<f>_mcp_abd`` about the palm normal (positive toward the thumb side,
  +y), ``<f>_mcp_flex``, ``<f>_pip`` and ``<f>_dip`` (positive toward the palm, +x;
  ``dip = K * pip``). At zero the finger is straight and continues its metacarpal: the
  line through the MCP from the point where the metacarpal axes meet, proximal of the
  wrist (the fingers fan out slightly, the middle finger along +z).
- thumb (thesis Fig. 4.5): the base is the CMC; the links are the metacarpal (CMC->MCP),
  proximal (MCP->IP) and distal (IP->tip) phalanges. The first axis (``thumb_cmc_abd``)
  is fixed, parallel to the line from the thumb base to the opposite palm corner (the
  little-finger MCP); positive turns the thumb out of the palm plane toward the palm side
  (palmar abduction). ``thumb_cmc_flex``, ``thumb_mcp`` and ``thumb_ip`` (coupled,
  ``= K * thumb_mcp``) bend the thumb toward that corner (opposition). At zero the thumb
  lies in the palm plane, perpendicular to that line, pointing radially and distally.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import HandModelError, choices
from handbridge.hand import anthropometry
from handbridge.hand.ik import FingerIK, check_monotone_reach, finger_points, solve_fingers
from handbridge.hand.ik_compiled import (
    FINGER_PLANE,
    LEFT_HAND,
    SOLVE_BAD_PALM,
    SOLVE_OK,
    USE_PREVIOUS,
    finger_table,
    solve_hand,
    solve_hands,
)
from handbridge.hand.joints import (
    BONES,
    FINGER_KEYPOINTS,
    FINGERS,
    JOINT_INDEX,
    JOINT_NAMES,
    PALM_INDICES,
    SIDES,
    Side,
)
from handbridge.hand.palm import fit_rigid_batch
from handbridge.hand.pose import HandPose, raise_not_rigid
from handbridge.readonly import readonly

FitMode = Literal["scale", "segments"]
FIT_MODES: tuple[FitMode, ...] = ("scale", "segments")

_MIRROR = np.array([-1.0, 1.0, 1.0])
_PIP_ROWS = np.array([4 * f + 2 for f in range(5)])
_DIP_ROWS = _PIP_ROWS + 1
_CHAINS = np.array(FINGER_KEYPOINTS)  # (5, 4) keypoint indices, base to tip


class IKBatch(NamedTuple):
    """Batched IK result.

    Attributes:
        angles: (N, 20) joint angles [rad] in `JOINT_NAMES` order.
        residuals: (N, 5) per finger, asked-for tip to model tip [m].
        clamped: (N, 5) per finger, True where the tip was out of reach (clamped).
    """

    angles: np.ndarray
    residuals: np.ndarray
    clamped: np.ndarray


class KeypointIK(NamedTuple):
    """Batched IK from keypoint sets.

    Attributes:
        palm_poses: (N, 4, 4) ``hand_to_ref`` fitted to wrist and finger bases.
        angles: (N, 20) joint angles [rad].
        residuals: (N, 5) fingertip residuals [m].
        clamped: (N, 5) tips out of reach.
        joint_clamped: (N, 20) joints held at a limit (the unclamped value lay beyond).
    """

    palm_poses: np.ndarray
    angles: np.ndarray
    residuals: np.ndarray
    clamped: np.ndarray
    joint_clamped: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def finger_base_rotations(right_base_positions: ArrayLike, hand_length: float) -> np.ndarray:
    """(5, 3, 3) rotations ``finger_base_to_hand`` (columns x_f, y_f, z_f), right hand.

    Fingers: x_f is the palm normal +x; z_f, the straight finger at zero abduction,
    points along the line from the metacarpal convergence point (on -z,
    `anthropometry.METACARPAL_CONVERGENCE` hand lengths proximal of the wrist) through
    the MCP, in the palm plane. Thumb: x_f points from the thumb CMC to the little-finger
    MCP (the opposite palm corner, thesis Fig. 4.5), z_f = x_f × (+x) lies in the palm
    plane, radial-distal.
    """
    p = np.asarray(right_base_positions, dtype=np.float64)
    ex = np.array([1.0, 0.0, 0.0])
    apex = np.array([0.0, 0.0, -anthropometry.METACARPAL_CONVERGENCE * hand_length])
    out = np.empty((5, 3, 3))
    for f in range(5):
        if f == 0:
            x = _unit(p[4] - p[0])
            z = _unit(np.cross(x, ex))
        else:
            x = ex
            d = p[f] - apex
            z = _unit(d - np.dot(d, ex) * ex)
        y = np.cross(z, x)
        out[f] = np.column_stack([x, y, z])
    return out


def check_keypoints(keypoints: ArrayLike, what: str = "keypoints") -> np.ndarray:
    """Keypoints as float64 (N, 21, 3) (a (21, 3) set becomes N = 1), or `HandModelError`."""
    raw = np.asarray(keypoints)
    if raw.dtype.names is not None or raw.dtype.kind not in "biuf":
        raise HandModelError(f"{what} must be real numbers [m], got dtype {raw.dtype}")
    kp = raw.astype(np.float64)
    if kp.ndim == 2:
        kp = kp[None]
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise HandModelError(f"{what} must have shape (21, 3) or (N, 21, 3), got {kp.shape}")
    return kp


@dataclass(frozen=True, eq=False)
class HandModel:
    """A kinematic human hand (see the module docstring for frames and joint signs).

    Build one with `HandModel.default` or `HandModel.build`; the fields are the model's
    geometry, validated in ``__post_init__``.

    Attributes:
        side: ``"right"`` or ``"left"`` (the mirror of the right).
        hand_length: wrist to the tip of the extended middle finger [m].
        link_lengths: (5, 3) the three links of each finger [m] (thumb: metacarpal,
            proximal, distal; others: proximal, middle, distal phalanx).
        right_base_positions: (5, 3) finger bases [m] in the frame of the right hand
            (`base_positions` gives them for this model's side).
        limits: (20, 2) lower/upper joint limits [rad]; a coupled joint's row is K times
            the row of the joint it follows.
        couplings: (5,) K per finger (``dip = K pip``; thumb: ``ip = K mcp``), in [0, 1].
        finger_radii: (5,) fingertip sphere radius per finger [m] (rendering).
        palm_half_thickness: half the palm thickness [m] (rendering).
    """

    side: Side
    hand_length: float
    link_lengths: np.ndarray
    right_base_positions: np.ndarray
    limits: np.ndarray
    couplings: np.ndarray
    finger_radii: np.ndarray
    palm_half_thickness: float
    _rotations: np.ndarray = field(init=False, repr=False)
    _table: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise HandModelError(f"side must be one of {choices(SIDES)}, got {self.side!r}")
        if not (np.isfinite(self.hand_length) and self.hand_length > 0.0):
            raise HandModelError(
                f"hand_length must be a positive length [m], got {self.hand_length}"
            )
        arrays = {
            "link_lengths": (self.link_lengths, (5, 3)),
            "right_base_positions": (self.right_base_positions, (5, 3)),
            "limits": (self.limits, (20, 2)),
            "couplings": (self.couplings, (5,)),
            "finger_radii": (self.finger_radii, (5,)),
        }
        for name, (value, shape) in arrays.items():
            a = np.array(value, dtype=np.float64)
            if a.shape != shape:
                raise HandModelError(f"HandModel.{name} must have shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise HandModelError(f"HandModel.{name} has non-finite entries")
            object.__setattr__(self, name, readonly(a))
        object.__setattr__(self, "hand_length", float(self.hand_length))
        object.__setattr__(self, "palm_half_thickness", float(self.palm_half_thickness))
        if np.any(self.link_lengths <= 0.0):
            raise HandModelError(f"link lengths must be positive [m], got {self.link_lengths}")
        if np.any(self.finger_radii <= 0.0) or self.palm_half_thickness <= 0.0:
            raise HandModelError("finger_radii and palm_half_thickness must be positive [m]")
        for f, k in enumerate(self.couplings):
            if not 0.0 <= k <= 1.0:
                raise HandModelError(
                    f"coupling of the {FINGERS[f]} must lie in [0, 1] (dip = K pip), got {k}"
                )
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        for i in np.flatnonzero(~(lo < hi) & ~np.isin(np.arange(20), _DIP_ROWS)):
            raise HandModelError(
                f"limits of {JOINT_NAMES[i]} must have lower < upper, got {self.limits[i]}"
            )
        abd = self.limits[0::4]
        if np.any(np.abs(abd) >= np.pi / 2):
            raise HandModelError("abduction limits must lie inside (-90, 90) deg")
        flex = self.limits[1::4]
        if np.any(flex < -np.pi) or np.any(flex > np.pi):
            raise HandModelError("flexion limits must lie inside [-180, 180] deg")
        coupled = np.sort(self.couplings[:, None] * self.limits[_PIP_ROWS], axis=1)
        if not np.allclose(coupled, self.limits[_DIP_ROWS], rtol=0.0, atol=1e-12):
            raise HandModelError(
                "the limits of a coupled joint (<f>_dip, thumb_ip) must be K times the "
                "limits of the joint it follows; build models with HandModel.build"
            )
        for f in range(5):
            b_max = float(np.max(np.abs(self.limits[4 * f + 2])))
            check_monotone_reach(self.link_lengths[f], float(self.couplings[f]), b_max)
        rotations = finger_base_rotations(self.right_base_positions, self.hand_length)
        object.__setattr__(self, "_rotations", readonly(rotations))
        table = finger_table(self.link_lengths, self.couplings, self.limits.reshape(5, 4, 2),
                             self.right_base_positions, rotations)  # fmt: skip
        object.__setattr__(self, "_table", table)

    # --- construction ----------------------------------------------------------------

    @classmethod
    def build(
        cls,
        *,
        side: Side = "right",
        link_lengths: ArrayLike,
        base_positions: ArrayLike,
        coupling: float | ArrayLike = 2.0 / 3.0,
        joint_ranges: Mapping[str, tuple[float, float]] | None = None,
        hand_length: float | None = None,
        finger_radii: ArrayLike | None = None,
        palm_half_thickness: float | None = None,
    ) -> HandModel:
        """A model from explicit geometry (right-hand frame) [m] and ranges [rad].

        Args:
            side: which hand to model; the geometry is always given for the right.
            link_lengths: (5, 3) [m].
            base_positions: (5, 3) finger bases in the right-hand frame [m].
            coupling: K for all fingers, or five values (thumb..little).
            joint_ranges: name -> (lower, upper) [rad] overriding
                `anthropometry.JOINT_RANGES_DEG`; coupled joints are derived, not read.
            hand_length: [m]; default: |middle MCP| + the middle finger's links.
            finger_radii: (5,) [m]; default from `anthropometry.FINGERTIP_RADIUS`.
            palm_half_thickness: [m]; default from `anthropometry.PALM_HALF_THICKNESS`.
        """
        links = np.asarray(link_lengths, dtype=np.float64)
        bases = np.asarray(base_positions, dtype=np.float64)
        if hand_length is None:
            hand_length = float(np.linalg.norm(bases[2]) + np.sum(links[2]))
        try:
            ks = np.asarray(coupling, dtype=np.float64)
        except (TypeError, ValueError):
            raise HandModelError(
                f"coupling must be numbers in [0, 1], got {coupling!r:.60}"
            ) from None
        if ks.shape not in ((), (1,), (5,)):
            raise HandModelError(
                f"coupling must be one number or five (thumb..little) in [0, 1], got "
                f"{np.asarray(coupling).tolist()!r:.80}"
            )
        ks = np.broadcast_to(ks.reshape(-1), (5,)).copy()
        ranges = anthropometry.joint_ranges()
        if joint_ranges is not None:
            unknown = set(joint_ranges) - set(JOINT_NAMES)
            if unknown:
                raise HandModelError(
                    f"unknown joint(s) {sorted(unknown)} in joint_ranges; valid: "
                    f"{choices(JOINT_NAMES)}"
                )
            ranges.update({k: (float(v[0]), float(v[1])) for k, v in joint_ranges.items()})
        limits = np.array([ranges[name] for name in JOINT_NAMES], dtype=np.float64)
        limits[_DIP_ROWS] = np.sort(ks[:, None] * limits[_PIP_ROWS], axis=1)
        if finger_radii is None:
            finger_radii = hand_length * np.array(
                [anthropometry.FINGERTIP_RADIUS[f] for f in FINGERS]
            )
        if palm_half_thickness is None:
            palm_half_thickness = hand_length * anthropometry.PALM_HALF_THICKNESS
        return cls(
            side=side,
            hand_length=hand_length,
            link_lengths=links,
            right_base_positions=bases,
            limits=limits,
            couplings=ks,
            finger_radii=np.asarray(finger_radii, dtype=np.float64),
            palm_half_thickness=float(palm_half_thickness),
        )

    @classmethod
    def default(
        cls,
        side: Side = "right",
        hand_length: float = anthropometry.DEFAULT_HAND_LENGTH,
        coupling: float | Sequence[float] = 2.0 / 3.0,
        joint_ranges: Mapping[str, tuple[float, float]] | None = None,
    ) -> HandModel:
        """The thesis model scaled from `hand_length` [m] with Buchholz et al. (1992).

        Args:
            side: ``"right"`` or ``"left"``.
            hand_length: wrist to extended middle fingertip [m].
            coupling: K (``dip = K pip``, thumb ``ip = K mcp``), one value or five.
            joint_ranges: optional overrides, name -> (lower, upper) [rad].
        """
        lo, hi = anthropometry.HAND_LENGTH_RANGE
        if not (isinstance(hand_length, int | float) and lo <= hand_length <= hi):
            raise HandModelError(
                f"hand_length must be a length in [{lo}, {hi}] m, got {hand_length!r}"
            )
        return cls.build(
            side=side,
            link_lengths=anthropometry.segment_lengths(hand_length),
            base_positions=anthropometry.base_positions(hand_length),
            coupling=coupling,
            joint_ranges=joint_ranges,
            hand_length=hand_length,
        )

    def _replace(self, **changes: object) -> HandModel:
        values: dict[str, object] = {
            "side": self.side,
            "hand_length": self.hand_length,
            "link_lengths": self.link_lengths,
            "right_base_positions": self.right_base_positions,
            "limits": self.limits,
            "couplings": self.couplings,
            "finger_radii": self.finger_radii,
            "palm_half_thickness": self.palm_half_thickness,
        }
        values.update(changes)
        return HandModel(**values)  # type: ignore[arg-type]

    def mirror(self) -> HandModel:
        """The same hand for the other side."""
        return self._replace(side="left" if self.side == "right" else "right")

    def scaled(self, hand_length: float) -> HandModel:
        """The same model with every length scaled to `hand_length` [m]."""
        if not (np.isfinite(hand_length) and hand_length > 0.0):
            raise HandModelError(f"hand_length must be a positive length [m], got {hand_length}")
        s = hand_length / self.hand_length
        return self._replace(
            hand_length=float(hand_length),
            link_lengths=self.link_lengths * s,
            right_base_positions=self.right_base_positions * s,
            finger_radii=self.finger_radii * s,
            palm_half_thickness=self.palm_half_thickness * s,
        )

    def fit(self, keypoints: ArrayLike, mode: FitMode = "scale") -> HandModel:
        """This model fitted to a measured hand (keypoints of one or many frames).

        Args:
            keypoints: (21, 3) or (T, 21, 3) [m] in any frame (frames with a
                non-finite value are ignored).
            mode: ``"scale"``: one hand length, the least-squares scale of all 20
                bone lengths (their per-bone medians over the frames), the Buchholz
                proportions kept. ``"segments"``: every link length and the palm layout
                measured from the keypoints (medians over frames), the hand frame
                rebuilt from the median palm; joint ranges and couplings kept.

        Returns:
            A new `HandModel` of the same side.
        """
        if mode not in FIT_MODES:
            raise HandModelError(f"unknown fit mode {mode!r}; valid: {choices(FIT_MODES)}")
        kp = check_keypoints(keypoints)
        kp = kp[np.all(np.isfinite(kp), axis=(1, 2))]
        if kp.shape[0] == 0:
            raise HandModelError("no frame with finite keypoints to fit the hand model to")
        bones = np.array(BONES)
        measured = np.median(np.linalg.norm(kp[:, bones[:, 1]] - kp[:, bones[:, 0]], axis=-1), 0)
        if mode == "scale":
            model = _model_bone_lengths(self)
            s = float(model @ measured / (model @ model))
            return self.scaled(self.hand_length * s)
        links = measured.reshape(5, 4)[:, 1:]
        # The palm in the frame of this model's scaled fit, then made a hand frame again.
        fitted = self.fit(kp, "scale")
        palm = fitted.palm_pose_from_keypoints_batch(kp)
        local = np.einsum(
            "nji,nkj->nki", palm[:, :3, :3], kp[:, PALM_INDICES] - palm[:, None, :3, 3]
        )
        if self.side == "left":
            local = local * _MIRROR
        med = np.median(local, axis=0)  # (6, 3): wrist, thumb CMC, index..little MCP
        med = med - med[0]
        # The hand frame as in ../shared/data: z to the middle MCP, the index MCP in y-z.
        z = _unit(med[3])
        y = _unit(med[2] - np.dot(med[2], z) * z)
        frame = np.column_stack([np.cross(y, z), y, z])
        bases = med[1:] @ frame
        return HandModel.build(
            side=self.side,
            link_lengths=links,
            base_positions=bases,
            coupling=self.couplings,
            joint_ranges={n: (float(lo), float(hi)) for n, (lo, hi) in
                          zip(JOINT_NAMES, self.limits, strict=True)},
        )  # fmt: skip

    # --- geometry -------------------------------------------------------------------

    @property
    def mirror_sign(self) -> np.ndarray:
        """(3,) the factors that take right-hand-frame coordinates to this side's."""
        return _MIRROR.copy() if self.side == "left" else np.ones(3)

    @property
    def base_positions(self) -> np.ndarray:
        """(5, 3) finger bases (thumb CMC, index..little MCP) in this side's hand frame [m]."""
        return self.right_base_positions * self.mirror_sign

    @property
    def finger_frames(self) -> np.ndarray:
        """(5, 4, 4) ``finger_base_to_hand`` for this side (see `handbridge.hand.ik`).

        For a left hand these are the mirrored frames ``M T M`` (M = diag(-1, 1, 1)):
        positive joint angles turn the opposite way about their axes than on the right.
        """
        out = np.zeros((5, 4, 4))
        m = np.diag(self.mirror_sign)
        out[:, :3, :3] = m @ self._rotations @ m
        out[:, :3, 3] = self.base_positions
        out[:, 3, 3] = 1.0
        return out

    @property
    def bone_lengths(self) -> np.ndarray:
        """(20,) length [m] of every bone of `BONES` (wrist->base, then the links)."""
        return _model_bone_lengths(self)

    def joint_limits(self, name: str) -> tuple[float, float]:
        """(lower, upper) [rad] of the joint called `name`."""
        if name not in JOINT_INDEX:
            raise HandModelError(f"unknown joint {name!r}; valid: {choices(JOINT_NAMES)}")
        lo, hi = self.limits[JOINT_INDEX[name]]
        return float(lo), float(hi)

    # --- poses ----------------------------------------------------------------------

    def neutral_pose(self, wrist_pose: ArrayLike | None = None) -> HandPose:
        """Every joint at 0 (clipped into its range): a flat hand, fingers extended."""
        angles = np.clip(np.zeros(20), self.limits[:, 0], self.limits[:, 1])
        return HandPose(
            self.side, np.eye(4) if wrist_pose is None else np.asarray(wrist_pose), angles
        )

    def random_angles(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 20) angles [rad] uniform within the ranges, coupled joints = K × leader."""
        if not isinstance(rng, np.random.Generator):
            raise HandModelError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise HandModelError(f"n must be a count >= 0, got {n!r}")
        q = rng.uniform(self.limits[:, 0], self.limits[:, 1], size=(n, 20))
        q[:, _DIP_ROWS] = q[:, _PIP_ROWS] * self.couplings
        return q

    def random_pose(
        self, rng: np.random.Generator, wrist_pose: ArrayLike | None = None
    ) -> HandPose:
        """A pose with angles uniform within the ranges (coupled joints follow)."""
        return HandPose(
            self.side,
            np.eye(4) if wrist_pose is None else np.asarray(wrist_pose),
            self.random_angles(rng, 1)[0],
        )

    def violations(self, angles: ArrayLike, tol: float = 1e-9) -> np.ndarray:
        """(..., 20) True where an angle [rad] lies outside its range by more than `tol`."""
        q = np.asarray(angles, dtype=np.float64)
        return (q < self.limits[:, 0] - tol) | (q > self.limits[:, 1] + tol)

    # --- forward kinematics ---------------------------------------------------------

    def forward_hand(self, angles: ArrayLike) -> np.ndarray:
        """Keypoints in the hand frame.

        Args:
            angles: (20,) or (N, 20) joint angles [rad] (coupled joints used as given).

        Returns:
            (21, 3) or (N, 21, 3) keypoints [m] in MediaPipe order, hand frame.
        """
        q = np.asarray(angles, dtype=np.float64)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.shape[1:] != (20,):
            raise HandModelError(f"angles must have shape (20,) or (N, 20), got {q.shape}")
        n = q.shape[0]
        pts = finger_points(q.reshape(n, 5, 4), self.link_lengths)  # (N, 5, 3, 3)
        hand = np.matmul(pts, self._rotations.transpose(0, 2, 1)[None])  # R_f p per point
        hand += self.right_base_positions[None, :, None, :]
        kp = np.empty((n, 21, 3))
        kp[:, 0] = 0.0
        kp[:, _CHAINS[:, 0]] = self.right_base_positions
        kp[:, _CHAINS[:, 1:].ravel()] = hand.reshape(n, 15, 3)
        if self.side == "left":
            kp *= _MIRROR
        return kp[0] if single else kp

    def forward_batch(self, wrist_poses: ArrayLike, angles: ArrayLike) -> np.ndarray:
        """(N, 21, 3) keypoints [m] in the reference frame of ``wrist_poses`` (N, 4, 4)."""
        w = np.asarray(wrist_poses, dtype=np.float64)
        q = np.asarray(angles, dtype=np.float64)
        if w.ndim != 3 or w.shape[1:] != (4, 4) or q.shape != (w.shape[0], 20):
            raise HandModelError(
                f"forward_batch wants wrist_poses (N, 4, 4) and angles (N, 20), got "
                f"{w.shape} and {q.shape}"
            )
        kp = self.forward_hand(q)
        return np.matmul(kp, w[:, :3, :3].transpose(0, 2, 1)) + w[:, None, :3, 3]

    def forward(self, pose: HandPose) -> np.ndarray:
        """(21, 3) keypoints [m] of `pose` in its reference frame (``pose.wrist_pose``)."""
        if not isinstance(pose, HandPose):
            raise HandModelError(
                f"forward takes a HandPose, got {type(pose).__name__}; for joint angles "
                "use forward_hand(angles) or forward_batch(wrist_poses, angles)"
            )
        self._check_side(pose.side)
        kp = self.forward_hand(pose.angles)
        r, t = pose.wrist_pose[:3, :3], pose.wrist_pose[:3, 3]
        return kp @ r.T + t

    def _check_side(self, side: str) -> None:
        if side != self.side:
            raise HandModelError(
                f"a {side!r} pose given to a {self.side!r} hand model; use model.mirror()"
            )

    # --- inverse kinematics ---------------------------------------------------------

    def _to_finger_frames(self, points_hand: np.ndarray) -> np.ndarray:
        """(N, 5, P, 3) points in this side's hand frame -> each finger's base frame."""
        v = points_hand - (self.right_base_positions * self.mirror_sign)[None, :, None]
        if self.side == "left":
            v[..., 0] *= -1.0
        # local = R_f^T v for row vectors: v @ R_f (batched matmul; einsum is slow here).
        return np.matmul(v, self._rotations[None])

    @staticmethod
    def _to_hand_frame(points: np.ndarray, palm_poses: np.ndarray) -> np.ndarray:
        """(N, P, 3) reference-frame points -> hand frame, R^T (p - t) for (N, 4, 4) poses."""
        # Row vectors times R is R^T applied to each point (batched matmul, fast here).
        return np.matmul(points - palm_poses[:, None, :3, 3], palm_poses[:, :3, :3])

    def _solve_hand_frame(
        self,
        tips_hand: np.ndarray,
        previous: np.ndarray | None,
        plane_hand: np.ndarray | None = None,
    ) -> FingerIK:
        """Solve with tips (N, 5, 3) (and plane points (N, 5, P, 3)) in the hand frame."""
        local = self._to_finger_frames(tips_hand[:, :, None])[:, :, 0]
        plane = None if plane_hand is None else self._to_finger_frames(plane_hand)
        prev = None if previous is None else previous.reshape(-1, 5, 4)
        return solve_fingers(local, self.link_lengths, self.couplings,
                             self.limits.reshape(5, 4, 2), prev, plane)  # fmt: skip

    def inverse_batch(
        self, tips: ArrayLike, palm_poses: ArrayLike, previous: ArrayLike | None = None
    ) -> IKBatch:
        """Joint angles from fingertips and palm poses, batched (one compiled loop).

        The compiled `solve_hands`; `solve_fingers` is the same solution in numpy (the
        tests hold them together; `inverse_keypoints_batch` uses it).

        Args:
            tips: (N, 5, 3) fingertips [m] in the reference frame, `FINGERS` order.
            palm_poses: (N, 4, 4) ``hand_to_ref`` (rigid; not re-validated here).
            previous: optional (N, 20) previous angles [rad] to pick the nearest root.

        Returns:
            `IKBatch` (angles (N, 20), residuals (N, 5) [m], clamped (N, 5)).
        """
        # C order, as `solve_hands` is compiled for it (another layout compiles anew).
        p = np.ascontiguousarray(tips, dtype=np.float64)
        w = np.ascontiguousarray(palm_poses, dtype=np.float64)
        if p.ndim != 3 or p.shape[1:] != (5, 3) or w.shape != (p.shape[0], 4, 4):
            raise HandModelError(
                f"inverse_batch wants tips (N, 5, 3) and palm_poses (N, 4, 4), got "
                f"{p.shape} and {w.shape}"
            )
        if not np.all(np.isfinite(p)):
            raise HandModelError(
                "inverse_batch: tips have non-finite values (mask lost tips first)"
            )
        n = p.shape[0]
        flags = LEFT_HAND if self.side == "left" else 0
        prev = np.zeros((1, 20))  # not read without USE_PREVIOUS
        if previous is not None:
            prev = np.ascontiguousarray(previous, dtype=np.float64)
            if prev.shape != (n, 20):
                raise HandModelError(f"previous must have shape (N, 20), got {prev.shape}")
            flags |= USE_PREVIOUS
        angles = np.empty((n, 20))
        residuals = np.empty((n, 5))
        clamped = np.empty((n, 5), dtype=np.bool_)
        solve_hands(p.reshape(n, 5, 1, 3), w, prev, flags, self._table, angles, residuals,
                    clamped)  # fmt: skip
        return IKBatch(angles, residuals, clamped)

    def inverse(
        self, tips: ArrayLike, palm_pose: ArrayLike, previous: HandPose | None = None
    ) -> HandPose:
        """The pose whose fingertips best match `tips` with the palm at `palm_pose`.

        Args:
            tips: (5, 3) fingertips [m] in the reference frame, `FINGERS` order.
            palm_pose: (4, 4) ``hand_to_ref`` (the hand frame of this model's side).
            previous: an earlier pose; among equivalent roots the nearest is taken.

        Returns:
            A `HandPose` with ``wrist_pose = palm_pose``, residuals and clamped flags.
        """
        # C order, as `solve_hand` is compiled for it (another layout compiles anew).
        p = np.ascontiguousarray(tips, dtype=np.float64)
        if p.shape != (5, 3):
            raise HandModelError(f"tips must have shape (5, 3), got {p.shape}")
        w = np.array(palm_pose, dtype=np.float64, order="C")  # a copy: the pose keeps it
        if w.shape != (4, 4):
            raise HandModelError(f"palm_pose must be a (4, 4) matrix, got shape {w.shape}")
        return self._solve_one(p.reshape(5, 1, 3), w, previous, False, "palm_pose")

    def _solve_one(
        self,
        points: np.ndarray,
        palm: np.ndarray,
        previous: HandPose | None,
        plane: bool,
        palm_what: str,
    ) -> HandPose:
        """The same solution as the batch path, compiled, for one hand (`solve_hand`).

        Args:
            points: (5, P, 3) float64 per finger, points [m] in the reference frame, the
                tip last (with ``plane``, all of them join the abduction fit).
            palm: (4, 4) float64 ``hand_to_ref``, owned by the result (checked here).
            previous: an earlier pose or None.
            plane: abduction from the finger's plane (see `solve_fingers`).
            palm_what: how an error message names ``palm``.
        """
        out = np.empty(25)  # angles, then residuals
        clamped = np.empty(5, dtype=np.bool_)
        flags = (LEFT_HAND if self.side == "left" else 0) | (FINGER_PLANE if plane else 0)
        # Without a previous pose the kernel reads no previous angles: pass any (20+,)
        # float array. A writable copy otherwise (numba is slower on read-only arrays).
        prev = out
        if previous is not None:
            self._check_side(previous.side)
            prev = np.array(previous.angles, dtype=np.float64)
            flags |= USE_PREVIOUS
        status = solve_hand(points, palm, prev, flags, self._table, out, clamped)
        if status != SOLVE_OK:
            if status == SOLVE_BAD_PALM:
                raise_not_rigid(palm, palm_what)
            raise HandModelError("inverse: tips have non-finite values (mask lost tips first)")
        return HandPose._trusted(self.side, palm, out[:20], out[20:], clamped)

    def palm_pose_from_keypoints_batch(self, keypoints: ArrayLike) -> np.ndarray:
        """(N, 4, 4) ``hand_to_ref`` fitted to the wrist and finger bases (Kabsch).

        Args:
            keypoints: (N, 21, 3) [m] in the reference frame.
        """
        kp = check_keypoints(keypoints)
        model_pts = np.vstack([np.zeros((1, 3)), self.base_positions])  # PALM_INDICES order
        return fit_rigid_batch(model_pts, kp[:, PALM_INDICES])

    def palm_pose_from_keypoints(self, keypoints: ArrayLike) -> np.ndarray:
        """(4, 4) ``hand_to_ref`` fitted to the wrist and finger bases of (21, 3) keypoints."""
        kp = np.asarray(keypoints, dtype=np.float64)
        if kp.shape != (21, 3):
            raise HandModelError(f"keypoints must have shape (21, 3), got {kp.shape}")
        return self.palm_pose_from_keypoints_batch(kp[None])[0]

    def inverse_keypoints_batch(
        self,
        keypoints: ArrayLike,
        previous: ArrayLike | None = None,
        finger_plane: bool = True,
    ) -> KeypointIK:
        """IK for keypoint sets: palm pose from wrist + bases, angles from the tips.

        Args:
            keypoints: (N, 21, 3) [m], finite.
            previous: optional (N, 20) angles [rad] to pick the nearest root.
            finger_plane: take each finger's abduction from the plane that best fits
                its middle keypoints and tip (see `solve_fingers`), not from the tip
                alone; the flexion angles come from the tip either way (eq. 4.11).
        """
        kp = check_keypoints(keypoints)
        if not np.all(np.isfinite(kp)):
            raise HandModelError("keypoints have non-finite values")
        palm = self.palm_pose_from_keypoints_batch(kp)
        hand = self._to_hand_frame(kp, palm)
        tips_hand = hand[:, _CHAINS[:, 3]]
        plane_hand = hand[:, _CHAINS[:, 1:3]] if finger_plane else None
        prev = None if previous is None else np.asarray(previous, dtype=np.float64)
        sol = self._solve_hand_frame(tips_hand, prev, plane_hand)
        n = kp.shape[0]
        return KeypointIK(palm, sol.angles.reshape(n, 20), sol.residuals, sol.clamped,
                          sol.joint_clamped.reshape(n, 20))  # fmt: skip

    def inverse_keypoints(
        self, keypoints: ArrayLike, previous: HandPose | None = None, finger_plane: bool = True
    ) -> HandPose:
        """The pose for one (21, 3) keypoint set [m] (palm pose from wrist + bases).

        See `inverse_keypoints_batch` for `finger_plane`.
        """
        kp = np.asarray(keypoints, dtype=np.float64)
        if kp.shape != (21, 3):
            raise HandModelError(f"keypoints must have shape (21, 3), got {kp.shape}")
        if not np.isfinite(kp).all():
            raise HandModelError("keypoints have non-finite values")
        palm = self.palm_pose_from_keypoints_batch(kp[None])[0]
        points = kp[_CHAINS[:, 1:] if finger_plane else _CHAINS[:, 3:]]  # (5, P, 3)
        return self._solve_one(points, palm, previous, finger_plane, "palm pose")


def _model_bone_lengths(model: HandModel) -> np.ndarray:
    wrist_to_base = np.linalg.norm(model.right_base_positions, axis=1)
    return np.column_stack([wrist_to_base, model.link_lengths]).ravel()


__all__ = [
    "FIT_MODES",
    "FitMode",
    "HandModel",
    "IKBatch",
    "KeypointIK",
    "check_keypoints",
    "finger_base_rotations",
]
