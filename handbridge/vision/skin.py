"""Skin colour: a histogram classifier with Bayes' rule, hysteresis and online adaptation.

Thesis 4.3 / 5.2. Two colour histograms are counted offline from labelled images, one of
skin pixels and one of the rest; Bayes' rule turns them into P(skin | colour), stored as a
look-up table that a compiled per-pixel look-up applies to an image's YCrCb (the values of
OpenCV's back-projection, at about half its cost). Hysteresis keeps pixels
with P >= ``t_max`` (certainly skin) and those with P >= ``t_min`` connected to one.
Online adaptation blends the offline histograms with histograms of the last frames'
segmented hand (skin) and its surroundings (not skin), so a slow illumination drift is
followed.

Histograms are two-dimensional, over the chroma channels (Cr, Cb) of YCrCb, each
quantised to ``bins``; leaving luma out makes the model insensitive to brightness
(shading, exposure), and the adaptation handles white-balance drift. Both histograms are
smoothed in chroma (``SkinModel.smooth`` bins) before Bayes' rule: a training set of a
few renders per skin tone leaves empty bins between skin bins, and a colour next to skin
colours is likely skin (under a drift, the hand's colours move into such bins before the
adaptation has seen them). Probabilities in images are uint8, 0..255 for P in 0..1.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, VisionError, check_fractions
from handbridge.jit import njit
from handbridge.resources import data_path

ColourSpace = Literal["ycrcb"]
COLOUR_SPACES: tuple[str, ...] = ("ycrcb",)
_CHANNELS = [1, 2]  # Cr, Cb
_FORMAT_VERSION = 1


@dataclass(frozen=True)
class SkinConfig:
    """Settings of the skin classifier."""

    t_max: float = 0.6
    """P(skin) at or above which a pixel is certainly skin (hysteresis high)."""
    t_min: float = 0.15
    """P(skin) at or above which a pixel is skin when connected to a certain one."""
    adapt_rate: float = 0.5
    """Weight of the newest frame in the running histogram of recent frames (exponential
    forgetting, 0 disables adaptation). High, so that a drift is followed within a few adaptation
    steps (the tracker adapts only on confidently tracked frames, every few frames)."""
    adapt_weight: float = 0.8
    """Weight of the recent-frames histogram against the offline one in the blended model (0 =
    offline only, 1 = recent only)."""
    min_adapt_pixels: int = 200
    """A frame with fewer segmented skin pixels does not adapt."""

    def __post_init__(self) -> None:
        if not 0.0 < self.t_min <= self.t_max < 1.0:
            raise ConfigError(
                f"skin thresholds need 0 < t_min <= t_max < 1, got t_min={self.t_min}, "
                f"t_max={self.t_max}"
            )
        check_fractions(self, ("adapt_rate", "adapt_weight"), "skin ")
        if self.min_adapt_pixels < 1:
            raise ConfigError(f"skin min_adapt_pixels must be >= 1, got {self.min_adapt_pixels}")


def _to_space(image: np.ndarray, space: str) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2YCrCb)


def _check_bgr(image: np.ndarray, what: str = "image") -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or a.size == 0:
        raise VisionError(
            f"{what} must be a non-empty (H, W, 3) uint8 BGR image, got shape {a.shape} "
            f"dtype {a.dtype}"
        )
    return a


@dataclass(frozen=True, eq=False)
class SkinModel:
    """Offline skin/non-skin colour histograms and the Bayes look-up table.

    Attributes:
        skin_hist: (b_cr, b_cb) float64 counts of skin pixels per chroma bin.
        nonskin_hist: (b_cr, b_cb) float64 counts of the other pixels.
        colour_space: "ycrcb" (axes Cr, Cb).
        prior: P(skin) used in Bayes' rule; by default the fraction in the training set.
        smooth: Gaussian smoothing of both histograms over the chroma bins before Bayes'
            rule, sigma [bins] (0: none).
    """

    skin_hist: np.ndarray
    nonskin_hist: np.ndarray
    colour_space: ColourSpace = "ycrcb"
    prior: float = 0.2
    smooth: float = 0.7
    lut: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.colour_space not in COLOUR_SPACES:
            raise ConfigError(f"skin colour space {self.colour_space!r} unknown; valid: 'ycrcb'")
        s = np.array(self.skin_hist, dtype=np.float64)
        n = np.array(self.nonskin_hist, dtype=np.float64)
        if s.ndim != 2 or s.shape != n.shape or min(s.shape) < 1:
            raise ConfigError(
                f"skin histograms must be two equal 2-D arrays, got {s.shape}, {n.shape}"
            )
        if not (np.isfinite(s).all() and np.isfinite(n).all()) or s.min() < 0 or n.min() < 0:
            raise ConfigError("skin histograms must be finite and non-negative")
        if s.sum() <= 0 or n.sum() <= 0:
            raise ConfigError("skin histograms must each hold at least one sample")
        if not 0.0 < self.prior < 1.0:
            raise ConfigError(f"skin prior must be in (0, 1), got {self.prior}")
        if not 0.0 <= self.smooth <= 4.0:
            raise ConfigError(f"skin smooth must be in [0, 4] bins, got {self.smooth}")
        for a in (s, n):
            a.setflags(write=False)
        object.__setattr__(self, "skin_hist", s)
        object.__setattr__(self, "nonskin_hist", n)
        object.__setattr__(self, "lut", bayes_lut(s, n, self.prior, self.smooth))

    @property
    def bins(self) -> tuple[int, int]:
        """Bins per chroma channel (Cr, Cb)."""
        b0, b1 = self.skin_hist.shape
        return int(b0), int(b1)

    # -- training -------------------------------------------------------------------------
    @classmethod
    def train(
        cls,
        samples: Iterable[tuple[ArrayLike, ArrayLike]],
        bins: tuple[int, int] = (64, 64),
        colour_space: ColourSpace = "ycrcb",
        prior: float | None = None,
    ) -> SkinModel:
        """Count histograms from (BGR image (H,W,3) uint8, mask (H,W) bool) pairs.

        Args:
            samples: labelled images; mask True on skin.
            bins: bins per chroma channel (Cr, Cb).
            colour_space: histogram colour space.
            prior: P(skin); the training set's skin fraction when None.
        """
        if colour_space not in COLOUR_SPACES:
            raise ConfigError(f"skin colour space {colour_space!r} unknown; valid: 'ycrcb'")
        if len(bins) != 2 or any(not 1 <= int(b) <= 256 for b in bins):
            raise ConfigError(f"skin bins must be two integers in 1..256, got {bins}")
        s = np.zeros(tuple(int(b) for b in bins), np.float64)
        n = np.zeros_like(s)
        for image, mask in samples:
            img = _check_bgr(np.asarray(image), "training image")
            m = np.asarray(mask).astype(bool)
            if m.shape != img.shape[:2]:
                raise VisionError(
                    f"training mask shape {m.shape} differs from image {img.shape[:2]}"
                )
            sp = _to_space(img, colour_space)
            s += _hist(sp, m.astype(np.uint8), bins)
            n += _hist(sp, (~m).astype(np.uint8), bins)
        if s.sum() <= 0 or n.sum() <= 0:
            raise VisionError("skin training needs images with both skin and non-skin pixels")
        p = float(s.sum() / (s.sum() + n.sum())) if prior is None else float(prior)
        return cls(s, n, colour_space, min(max(p, 1e-3), 1 - 1e-3))

    # -- files ------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write the model as .npz (plain arrays, loads with allow_pickle=False)."""
        np.savez_compressed(
            Path(path),
            version=np.int64(_FORMAT_VERSION),
            skin_hist=self.skin_hist,
            nonskin_hist=self.nonskin_hist,
            colour_space=np.array(self.colour_space),
            prior=np.float64(self.prior),
            smooth=np.float64(self.smooth),
        )

    @classmethod
    def load(cls, path: str | Path) -> SkinModel:
        """Read a model written by `save`.

        Raises:
            VisionError: when the file is missing or malformed.
        """
        p = Path(path)
        if not p.is_file():
            raise VisionError(f"skin model file {str(p)!r} does not exist")
        try:
            with np.load(p, allow_pickle=False) as z:
                version = int(z["version"])
                if version != _FORMAT_VERSION:
                    raise VisionError(
                        f"skin model {str(p)!r} has format version {version}; "
                        f"valid: {_FORMAT_VERSION}"
                    )
                space = str(z["colour_space"])
                if space != "ycrcb":
                    raise VisionError(
                        f"skin model {str(p)!r} has colour space {space!r}; valid: 'ycrcb'"
                    )
                # files written before the smoothing existed get the default
                smooth = float(z["smooth"]) if "smooth" in z.files else cls.smooth
                return cls(z["skin_hist"], z["nonskin_hist"], "ycrcb", float(z["prior"]), smooth)
        except (KeyError, ValueError, OSError) as exc:
            if isinstance(exc, VisionError):
                raise
            raise VisionError(f"skin model {str(p)!r} is not a valid skin model: {exc}") from None

    @classmethod
    def default(cls) -> SkinModel:
        """The shipped model ``data/skin_default.npz`` (see ``handbridge skin train``)."""
        return cls.load(default_model_path())

    # -- use ------------------------------------------------------------------------------
    def probability(self, image: np.ndarray, lut: np.ndarray | None = None) -> np.ndarray:
        """P(skin | colour) of every pixel as (H, W) uint8 (255 = 1)."""
        img = _check_bgr(image)
        return back_project(_to_space(img, self.colour_space), self.lut if lut is None else lut)

    def segment(self, image: np.ndarray, config: SkinConfig | None = None) -> np.ndarray:
        """Skin mask (H, W) bool of a BGR image with hysteresis (no adaptation)."""
        cfg = config or SkinConfig()
        return hysteresis(self.probability(image), cfg.t_max, cfg.t_min)


def default_model_path() -> Path:
    """Path of the shipped default skin model (``handbridge/data/skin_default.npz``)."""
    return data_path("skin_default.npz")


def chroma_histogram(image: np.ndarray, mask: np.ndarray, bins: tuple[int, int]) -> np.ndarray:
    """(b_cr, b_cb) float64 counts of the (Cr, Cb) chroma of the pixels of a BGR uint8
    image under an (H, W) bool mask (the histograms `SkinModel.train` counts)."""
    img = _check_bgr(image)
    m = np.asarray(mask, bool)
    if m.shape != img.shape[:2]:
        raise VisionError(f"histogram mask shape {m.shape} differs from image {img.shape[:2]}")
    return _hist(_to_space(img, "ycrcb"), m.view(np.uint8), bins)


def _hist(space_img: np.ndarray, mask: np.ndarray, bins: tuple[int, ...]) -> np.ndarray:
    h = cv2.calcHist([space_img], _CHANNELS, mask, [int(b) for b in bins], [0, 256, 0, 256])
    return h.astype(np.float64)


def bayes_lut(
    skin: np.ndarray, nonskin: np.ndarray, prior: float, smooth: float = 0.0
) -> np.ndarray:
    """P(skin | colour) per bin, float32 scaled to 0..255, from two count histograms.

    Both histograms are first smoothed over the bins with a Gaussian of sigma ``smooth``
    [bins] (0: none; mass beyond the table's edge is lost). Bins empty in both (after
    smoothing) get P = 0 (colours never seen are not skin); a small Laplace term avoids
    certainty from a handful of samples.
    """
    if smooth > 0:
        size = 2 * int(np.ceil(2.0 * smooth)) + 1
        skin = cv2.GaussianBlur(skin, (size, size), smooth, borderType=cv2.BORDER_CONSTANT)
        nonskin = cv2.GaussianBlur(nonskin, (size, size), smooth, borderType=cv2.BORDER_CONSTANT)
    ps = skin / max(skin.sum(), 1e-12)
    pn = nonskin / max(nonskin.sum(), 1e-12)
    eps = 0.5 / max(nonskin.sum(), 1.0)
    num = ps * prior
    den = num + (pn + eps) * (1.0 - prior)
    p = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)
    return (p * 255.0).astype(np.float32)


def back_project(space_img: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Apply a (b_cr, b_cb) float32 0..255 table to a YCrCb uint8 image -> (H, W) uint8."""
    return cv2.calcBackProject([space_img], _CHANNELS, lut, [0, 256, 0, 256], 1.0)


@njit
def _masked_hists_kernel(
    image: np.ndarray, inner: np.ndarray, outer: np.ndarray, b0: int, b1: int
) -> tuple[np.ndarray, np.ndarray]:
    """(b0, b1) float64 chroma histograms of the pixels of a BGR uint8 image under two
    masks (OpenCV's 14-bit fixed-point YCrCb: Y = 0.299 R + 0.587 G + 0.114 B,
    Cr = 0.713 (R - Y) + 128, Cb = 0.564 (B - Y) + 128, each rounded; equal to ``calcHist`` on
    ``cvtColor`` with those masks)."""
    hs = np.zeros((b0, b1))
    hn = np.zeros((b0, b1))
    h, w = inner.shape
    for i in range(h):
        for j in range(w):
            a = inner[i, j]
            o = outer[i, j]
            if not (a or o):
                continue
            b = int(image[i, j, 0])
            g = int(image[i, j, 1])
            r = int(image[i, j, 2])
            y = (b * 1868 + g * 9617 + r * 4899 + 8192) >> 14
            cr = min(max(((r - y) * 11682 + 2105344) >> 14, 0), 255)
            cb = min(max(((b - y) * 9241 + 2105344) >> 14, 0), 255)
            i0 = (cr * b0) >> 8
            i1 = (cb * b1) >> 8
            if a:
                hs[i0, i1] += 1.0
            if o:
                hn[i0, i1] += 1.0
    return hs, hn


def byte_table(lut: np.ndarray) -> np.ndarray:
    """(256, 256) uint8: a (b_cr, b_cb) float32 0..255 look-up table as `back_project`
    writes it (rounded half to even, saturated), per (Cr, Cb) value rather than bin (each
    of b uniform bins holds 256 / b values)."""
    return _byte_table_kernel(np.ascontiguousarray(lut, dtype=np.float32))


@njit
def _byte_table_kernel(lut: np.ndarray) -> np.ndarray:
    """`byte_table` compiled (a numpy expansion of the bins costs ~3x more)."""
    b0, b1 = lut.shape
    small = np.empty((b0, b1), np.uint8)
    for a in range(b0):
        for c in range(b1):
            small[a, c] = min(max(np.rint(lut[a, c]), 0.0), 255.0)
    out = np.empty((256, 256), np.uint8)
    for a in range(256):
        row = (a * b0) >> 8
        for c in range(256):
            out[a, c] = small[row, (c * b1) >> 8]
    return out


@njit
def _lookup_kernel(space_img: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(H, W) uint8: each pixel of a YCrCb uint8 image (H, W, 3) looked up by its
    (Cr, Cb) in ``table`` (256, 256) uint8 (`byte_table`): `back_project`'s bits at about
    half its cost."""
    h, w = space_img.shape[0], space_img.shape[1]
    out = np.empty((h, w), np.uint8)
    for i in range(h):
        for j in range(w):
            out[i, j] = table[space_img[i, j, 1], space_img[i, j, 2]]
    return out


def hysteresis(prob: np.ndarray, t_max: float, t_min: float) -> np.ndarray:
    """Pixels with P >= t_max, plus those with P >= t_min connected (8-neighbour) to one.

    Args:
        prob: (H, W) uint8 probability image (255 = 1).
    Returns:
        (H, W) bool mask.
    """
    hi = int(np.ceil(t_max * 255.0))
    lo = int(np.ceil(t_min * 255.0))
    low = (prob >= lo).astype(np.uint8)
    n, labels_mat = cv2.connectedComponents(low, connectivity=8)
    labels = np.asarray(labels_mat, dtype=np.int32)
    if n <= 1:
        return np.zeros(prob.shape, bool)
    seeded = np.zeros(n, bool)
    seeded[np.unique(labels[prob >= hi])] = True
    seeded[0] = False
    return seeded[labels]


class AdaptiveSkin:
    """The offline model blended online with the histograms of recent frames.

    Stateful (one per camera): `update(image, skin_mask, nonskin_mask)` after each frame's
    segmentation adds that frame's histograms to the running ones (exponential forgetting
    with ``adapt_rate``) and rebuilds the look-up table as the blend
    ``(1 - w) * offline + w * recent`` of the normalised histograms, w = ``adapt_weight``.
    """

    def __init__(self, model: SkinModel, config: SkinConfig | None = None) -> None:
        self.model = model
        self.config = config or SkinConfig()
        self._skin_recent: np.ndarray | None = None
        self._non_recent: np.ndarray | None = None
        self._offline: tuple[np.ndarray, np.ndarray, float, float] | None = None
        self.lut = model.lut
        # (the table, it per chroma value as bytes: `byte_table`) for `probability`
        self._table: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the recent frames (back to the offline model)."""
        self._skin_recent = None
        self._non_recent = None
        self.lut = self.model.lut

    @property
    def adapted(self) -> bool:
        """Whether recent frames currently change the model."""
        return self._skin_recent is not None

    def probability(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8 P(skin) with the current (adapted) table (`back_project`'s values,
        compiled)."""
        lut = self.lut
        if self._table is None or self._table[0] is not lut:
            self._table = (lut, byte_table(lut))
        return _lookup_kernel(_to_space(image, self.model.colour_space), self._table[1])

    def segment(self, image: np.ndarray) -> np.ndarray:
        """(H, W) bool skin mask with hysteresis and the current table."""
        return hysteresis(self.probability(image), self.config.t_max, self.config.t_min)

    def update(self, image: np.ndarray, skin_mask: np.ndarray, nonskin_mask: np.ndarray) -> None:
        """Learn from one segmented frame (masks (H, W) bool, both within ``image``)."""
        cfg = self.config
        if cfg.adapt_rate <= 0.0 or cfg.adapt_weight <= 0.0:
            return
        if int(np.count_nonzero(skin_mask)) < cfg.min_adapt_pixels:
            return
        img = _check_bgr(image)
        sm = np.asarray(skin_mask, dtype=bool)
        nm = np.asarray(nonskin_mask, dtype=bool)
        if sm.shape != img.shape[:2] or nm.shape != img.shape[:2]:
            raise VisionError(
                f"adaptation masks {sm.shape}, {nm.shape} differ from the image {img.shape[:2]}"
            )
        hs, hn = _masked_hists_kernel(img, sm, nm, *self.model.bins)
        hs /= max(hs.sum(), 1.0)
        hn /= max(hn.sum(), 1.0)
        r = cfg.adapt_rate
        if self._skin_recent is None or self._non_recent is None:
            self._skin_recent, self._non_recent = hs, hn
        else:
            self._skin_recent = (1 - r) * self._skin_recent + r * hs
            self._non_recent = (1 - r) * self._non_recent + r * hn
        w = cfg.adapt_weight
        m = self.model
        off_s, off_n, sum_s, sum_n = self._offline_terms()
        s = off_s + w * self._skin_recent
        n = off_n + w * self._non_recent
        # counts scale for the Laplace term: keep the offline sample size
        self.lut = bayes_lut(s * sum_s, n * sum_n, m.prior, m.smooth)

    def _offline_terms(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The offline share of the blend, ``(1 - w) * hist / hist.sum()`` for skin and
        non-skin, and the two sums (computed once: they do not change)."""
        if self._offline is None:
            m, w = self.model, self.config.adapt_weight
            self._offline = (
                (1 - w) * m.skin_hist / m.skin_hist.sum(),
                (1 - w) * m.nonskin_hist / m.nonskin_hist.sum(),
                float(m.skin_hist.sum()),
                float(m.nonskin_hist.sum()),
            )
        return self._offline


def precision_recall(predicted: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Pixel precision and recall of a predicted mask against a true mask (both bool)."""
    p = np.asarray(predicted, bool)
    t = np.asarray(truth, bool)
    tp = float(np.count_nonzero(p & t))
    npred = float(np.count_nonzero(p))
    ntrue = float(np.count_nonzero(t))
    return (tp / npred if npred else 1.0 if not ntrue else 0.0), (tp / ntrue if ntrue else 1.0)
