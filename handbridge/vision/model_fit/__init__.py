"""Model-based refinement: fit the capsule hand model to both hand silhouettes.

Where the contour-curvature tracker measures no fingertips (fingers touching, a fist, a
hand seen edge-on), the hand model can still be fitted to what both cameras see. The fit
optimises the wrist pose (hand_to_left, 6 DOF) and 15 free joint angles (per finger
abduction, flexion and the middle joint; the distal joint follows the model's coupling)
so that, in each image,

- points along every projected bone axis and on the palm lie inside the hand mask, at
  least ``inside_margin`` of their projected radius from its edge (residual: the signed
  distance transform of the mask sampled bilinearly at the projected point, one-sided;
  pixels marked as a possible occluder count as inside, so a finger hidden behind an
  object is not pushed out of it),
- every (sub-sampled) silhouette contour point lies on the projected surface of some
  primitive (residual: min over the projected capsules of the point-to-segment distance
  minus the capsule's projected radius, signed; contour points on an occluder's edge
  are left out),

plus weak priors toward the initial (predicted) pose and, where the tracker measured some
tips, 3D residuals to those tips (``tip_sigma`` in a warm fit, where the tracker keeps
only tips within ``anchor_gate`` of the prediction; the stronger ``cold_tip_sigma`` in
a cold search, where they guide the generic postures). The silhouette residuals take a Cauchy loss
(``loss_scale_px``) so that a stretch of contour the model cannot explain (an object
edge, a skin-coloured background patch) does not drag the whole hand.

The solver is a small Levenberg-Marquardt with box bounds on the angles, compiled with
numba (`handbridge.jit.njit`): one kernel returns the residuals and their Jacobian
(analytic in the image terms, forward differences of the cheap model geometry), so a
warm-started fit of ``max_nfev`` iterations costs well under a millisecond. A warm fit
still above ``search_rms_px`` tries a grid of angles finger by finger (fixes e.g. a
thumb caught on the wrong side); above ``restart_rms_px`` a retry from the last fit (the
prior's centre: the prediction's velocity may be what missed), then a cold retry: the
generic postures (`SilhouetteFitter.hypotheses`: four flexions, three of them also with
the thumb opposed) at the start and at its half turn about the hand's long axis, ranked
by their starting cost, up to ``cold_per_frame`` refined in turn (stopping at the first
within ``restart_stop_rms_px``), the best polished where it beats the warm fit. Without
a previous fit, `fit_starts` runs one step of a cold search spread over frames: the
caller's starts (the tracker's: last fit, IK of its tips, palm estimate and turns of it,
``cold_rolls`` turns about the blob's long axis both ways and the other axis-aligned
orientations of the blob frame, each posture's silhouette centre,
`SilhouetteFitter.centre_offsets`, at the triangulated blob centroids) ranked by their
starting cost on every ``screen_stride``-th contour point; the ``cold_screen`` best not
yet tried run ``screen_nfev`` iterations each (the starting cost ranks the few starts
that converge poorly, a few iterations well), the ``cold_per_frame`` best after them are
refined in turn (only these count as tried), and the step stops at the first refined
within ``cold_stop_rms_px`` (polished and accepted); when even the best screened start
stays above ``cold_hopeless_px`` (no hand the starts come near) none is refined. The
signed distance is sampled on a half-resolution grid (``sdf_scale``), the contour term
at full resolution. Fits above ``max_rms_px`` are rejected (nothing output) unless they
pass as partial fits of a hand partly hidden by an object (`SilhouetteFitter.partial`:
rms within ``partial_rms_px``, the palm's contour points fitted, the triangulated
contour on the model's surface): then only the palm and the fingers whose own contour
points fit are used. Beside an object a fitted tip counts as seen only where it forms
the hand's own outline and the triangulated contour agrees
(`SilhouetteFitter.tip_evidence`). The capsule geometry follows the hand model (the same
keypoints, ``finger_radii``, ``palm_half_thickness``); segment radii use the renderer's
documented ratios as plain numbers (the vision stage never imports the renderer). A
`FitShape` takes the user's own outline: finger radii and the palm's margin scaled, the
palm's width at the wrist (`handbridge.vision.hand_shape` measures it online).

Fitted tips are estimates, not measurements: the tracker reports them with
`MODEL_FIT_CONFIDENCE` (measured tips have 1.0, Kalman-held ones 0.3; fitted tips that the
images do not support, `MODEL_HIDDEN_CONFIDENCE`, flagged not seen) and a timing key
``"model_fit"``. Units: metres, radians, pixels.

Modules, in the order a fit uses them:

- `config`: the settings, five small configs held by `ModelFitConfig`.
- `silhouette`: a view's mask and contour prepared for the fit (`prepare_silhouette`).
- `geometry`: the capsule model, its parameters and its projection into the cameras.
- `residuals`: the compiled residuals and Jacobian; kernel inputs as named tuples
  (`FitTerms`, `FitViews`, and `geometry`'s `CapsuleModel`, `Cameras`).
- `solver`: the compiled Levenberg-Marquardt.
- `evidence`: what the images say about a fit (tips seen, partial fits).
- `fitter`: `SilhouetteFitter`, which drives them (warm fits, searches, cold starts).
"""

from handbridge.vision.model_fit.config import (
    ColdSearchConfig,
    ModelFitConfig,
    PartialFitConfig,
    ResidualConfig,
    SolverConfig,
    TipEvidenceConfig,
)
from handbridge.vision.model_fit.evidence import PartialFit
from handbridge.vision.model_fit.fit_types import ColdStep, FitResult
from handbridge.vision.model_fit.fitter import (
    MODEL_FIT_CONFIDENCE,
    MODEL_HIDDEN_CONFIDENCE,
    MODEL_OUTLINED_CONFIDENCE,
    SilhouetteFitter,
)
from handbridge.vision.model_fit.geometry import (
    SEGMENT_RADIUS_SCALE,
    THUMB_METACARPAL_SCALE,
    WRIST_SPLIT,
    FitShape,
)
from handbridge.vision.model_fit.silhouette import (
    Silhouette,
    off_occluder,
    prepare_silhouette,
    sample_sdf,
)

__all__ = [
    "MODEL_FIT_CONFIDENCE",
    "MODEL_HIDDEN_CONFIDENCE",
    "MODEL_OUTLINED_CONFIDENCE",
    "SEGMENT_RADIUS_SCALE",
    "THUMB_METACARPAL_SCALE",
    "WRIST_SPLIT",
    "ColdSearchConfig",
    "ColdStep",
    "FitResult",
    "FitShape",
    "ModelFitConfig",
    "PartialFit",
    "PartialFitConfig",
    "ResidualConfig",
    "Silhouette",
    "SilhouetteFitter",
    "SolverConfig",
    "TipEvidenceConfig",
    "off_occluder",
    "prepare_silhouette",
    "sample_sdf",
]
