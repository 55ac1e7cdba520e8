"""Stereo calibration of the left/right event cameras and its rectification (OpenCV)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ._errors import CalibrationError

#: Distortion models understood here and the names other tools use for them.
_MODEL_ALIASES = {
    "radtan": "radtan",
    "plumb_bob": "radtan",
    "radial_tangential": "radtan",
    "radialtangential": "radtan",
    "pinhole-radtan": "radtan",
    "none": "radtan",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
    "pinhole-equidistant": "equidistant",
}
_DIST_LENGTHS = {"radtan": (4, 5, 8, 12, 14), "equidistant": (4,)}

#: Rectified rigs of the paper's datasets (DESIGN §3): Active-Event-Stereo real
#: (DAVIS346 pair) and RealSense-Event-Sim; use with :meth:`StereoCalibration.ideal`
#: or :func:`disparity_to_depth`.
PAPER_RIGS = {
    "real": {"focal_px": 340.608, "baseline_m": 0.059428},
    "sim": {"focal_px": 638.06, "baseline_m": 0.049938},
}


def canonical_distortion_model(name: str, *, source: str = "distortion_model") -> str:
    """Map a distortion-model name (Kalibr, ROS, DSEC, DV spellings) to ``"radtan"`` or ``"equidistant"``."""
    key = str(name).strip().lower()
    if key not in _MODEL_ALIASES:
        raise CalibrationError(
            f"{source}: unknown distortion model {name!r}; expected one of {sorted(_MODEL_ALIASES)}"
        )
    return _MODEL_ALIASES[key]


def _matrix(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != shape:
        if arr.size == int(np.prod(shape)) and arr.ndim <= 2:
            arr = arr.reshape(shape)
        else:
            raise CalibrationError(f"{name}: expected shape {shape}, found {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{name}: contains non-finite values {arr.tolist()}")
    arr.flags.writeable = False
    return arr


def _camera_matrix(name: str, value) -> np.ndarray:
    K = _matrix(name, value, (3, 3))
    if not (K[0, 0] > 0 and K[1, 1] > 0) or K[2, 2] != 1.0 or K[1, 0] or K[2, 0] or K[2, 1]:
        raise CalibrationError(
            f"{name}: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, found {K.tolist()}"
        )
    return K


def _distortion(name: str, value, model: str) -> np.ndarray:
    arr = np.array(value if value is not None else [], dtype=np.float64).ravel()
    if arr.size == 0:
        arr = np.zeros(4)
    if arr.size not in _DIST_LENGTHS[model]:
        raise CalibrationError(
            f"{name}: the {model} model takes {' or '.join(map(str, _DIST_LENGTHS[model]))} coefficients, "
            f"found {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{name}: contains non-finite values {arr.tolist()}")
    arr.flags.writeable = False
    return arr


def _rotation(name: str, value) -> np.ndarray:
    R = _matrix(name, value, (3, 3))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or not np.linalg.det(R) > 0:
        raise CalibrationError(f"{name}: not a rotation matrix (R·Rᵀ ≠ I or det ≤ 0): {R.tolist()}")
    return R


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


def q_from_projections(P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """OpenCV's disparity-to-depth matrix Q of a horizontal rectified pair.

    ``Q = [[1, 0, 0, -cx1], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, -1/Tx, (cx1 - cx2)/Tx]]``
    with ``Tx = P2[0, 3] / P2[0, 0]`` (negative when the right camera is on the right).
    """
    f, cx1, cy = P1[0, 0], P1[0, 2], P1[1, 2]
    cx2 = P2[0, 2]
    tx = P2[0, 3] / P2[0, 0]
    return np.array(
        [[1.0, 0.0, 0.0, -cx1], [0.0, 1.0, 0.0, -cy], [0.0, 0.0, 0.0, f], [0.0, 0.0, -1.0 / tx, (cx1 - cx2) / tx]]
    )


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Calibration of a stereo pair of event cameras and its rectification.

    Conventions (OpenCV ``stereoCalibrate``): the left camera is the reference;
    a point ``X_left`` (metres, left camera frame) is ``X_right = R @ X_left + T`` in
    the right camera frame, so a right camera mounted ``B`` metres to the right
    has ``T ≈ (-B, 0, 0)``. Pixel coordinates: x = column, y = row.

    The rectification (``R1, R2, P1, P2, Q``) is computed with ``cv2.stereoRectify``
    (``cv2.fisheye.stereoRectify`` for the equidistant model) with
    ``CALIB_ZERO_DISPARITY``, so both rectified views share the principal point and
    a left pixel (x, y) with disparity d matches right pixel (x − d, y) (DESIGN §2).
    Pass all five to keep a stored rectification instead (files that carry one,
    e.g. DSEC's ``cam_to_cam.yaml``). An ideal rig (no distortion, R = I, equal
    intrinsics, T along −x) is rectified exactly (R1 = R2 = I), without OpenCV.

    Parameters
    ----------
    K_left, K_right : ndarray, shape (3, 3)
        Camera matrices in pixels.
    dist_left, dist_right : ndarray, shape (k,)
        Distortion coefficients in OpenCV order: ``radtan`` k1, k2, p1, p2[, k3, ...]
        (4, 5, 8, 12 or 14 values); ``equidistant`` k1..k4.
    R : ndarray, shape (3, 3)
        Rotation from the left to the right camera frame.
    T : ndarray, shape (3,)
        Translation from the left to the right camera frame, metres.
    width, height : int
        Image size in pixels of both cameras (and of the rectified views).
    distortion_model : {"radtan", "equidistant"}
        Aliases such as ``"plumb_bob"`` and ``"fisheye"`` are accepted.
    alpha : float
        ``stereoRectify`` free scaling (0: only valid pixels are visible, so events
        near the border may leave the image; 1: every raw pixel is kept; -1: OpenCV
        default). For the equidistant model it is passed as ``balance`` (0..1).
    R1, R2 : ndarray, shape (3, 3), optional
        Rectifying rotations of the left and right camera.
    P1, P2 : ndarray, shape (3, 4), optional
        Rectified projections; ``P2[0, 3] = -focal_px · baseline_m``.
    Q : ndarray, shape (4, 4), optional
        Disparity-to-depth matrix (see ``cv2.reprojectImageTo3D``).
    """

    K_left: np.ndarray
    dist_left: np.ndarray
    K_right: np.ndarray
    dist_right: np.ndarray
    R: np.ndarray
    T: np.ndarray
    width: int
    height: int
    distortion_model: str = "radtan"
    alpha: float = 0.0
    R1: np.ndarray | None = None
    R2: np.ndarray | None = None
    P1: np.ndarray | None = None
    P2: np.ndarray | None = None
    Q: np.ndarray | None = None

    def __post_init__(self):
        def setf(name, value):  # fields are normalised once here; the instance stays frozen afterwards
            object.__setattr__(self, name, value)

        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 0 < int(v) <= 65535:
                raise CalibrationError(f"{name} must be an integer in [1, 65535] pixels, got {v!r}")
            setf(name, int(v))
        model = canonical_distortion_model(self.distortion_model)
        setf("distortion_model", model)
        if not np.isscalar(self.alpha) or not np.isfinite(self.alpha) or not -1.0 <= float(self.alpha) <= 1.0:
            raise CalibrationError(f"alpha must be in [-1, 1], got {self.alpha!r}")
        setf("alpha", float(self.alpha))
        setf("K_left", _camera_matrix("K_left", self.K_left))
        setf("K_right", _camera_matrix("K_right", self.K_right))
        setf("dist_left", _distortion("dist_left", self.dist_left, model))
        setf("dist_right", _distortion("dist_right", self.dist_right, model))
        setf("R", _rotation("R", self.R))
        T = _matrix("T", np.ravel(np.asarray(self.T, dtype=np.float64)), (3,))
        if not np.linalg.norm(T) > 0:
            raise CalibrationError("T: the baseline is zero; the cameras must be apart")
        setf("T", T)

        given = [getattr(self, k) is not None for k in ("R1", "R2", "P1", "P2", "Q")]
        if any(given) and not all(given):
            missing = [k for k, g in zip(("R1", "R2", "P1", "P2", "Q"), given) if not g]
            raise CalibrationError(f"a stored rectification needs R1, R2, P1, P2 and Q; missing {missing}")
        if all(given):
            R1, R2 = _rotation("R1", self.R1), _rotation("R2", self.R2)
            P1, P2 = _matrix("P1", self.P1, (3, 4)), _matrix("P2", self.P2, (3, 4))
            Q = _matrix("Q", self.Q, (4, 4))
        else:
            R1, R2, P1, P2, Q = self._rectify()
            if not all(np.all(np.isfinite(m)) for m in (R1, R2, P1, P2, Q)):
                raise CalibrationError(
                    "stereoRectify returned non-finite matrices; check K (principal point inside the image), "
                    "R and T"
                )
        if abs(P2[1, 3]) > 1e-9 * max(1.0, abs(P2[0, 3])) or abs(P2[2, 3]) > 1e-12:
            raise CalibrationError(
                f"P2 = {P2.tolist()}: the rectified pair is not horizontal (vertical stereo is not supported)"
            )
        if not P2[0, 3] < 0:
            raise CalibrationError(
                f"P2[0, 3] = {P2[0, 3]!r}: the right camera must be to the right of the left one "
                "(T[0] < 0); swap the cameras"
            )
        for k, v in (("R1", R1), ("R2", R2), ("P1", P1), ("P2", P2), ("Q", Q)):
            setf(k, _readonly(v))

    # ------------------------------------------------------------------ rectification
    @property
    def is_rectified(self) -> bool:
        """True for an ideal rig: no distortion, R = I, equal intrinsics, T along −x."""
        return bool(
            not np.any(self.dist_left)
            and not np.any(self.dist_right)
            and np.array_equal(self.R, np.eye(3))
            and np.array_equal(self.K_left, self.K_right)
            and self.K_left[0, 1] == 0
            and self.T[1] == 0
            and self.T[2] == 0
            and self.T[0] < 0
        )

    def _rectify(self):
        if self.is_rectified:
            K = self.K_left
            P1 = np.hstack([K, np.zeros((3, 1))])
            P2 = P1.copy()
            P2[0, 3] = K[0, 0] * self.T[0]
            return np.eye(3), np.eye(3), P1, P2, q_from_projections(P1, P2)
        import cv2

        size = (self.width, self.height)
        if self.distortion_model == "equidistant":
            R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
                self.K_left, self.dist_left.reshape(4, 1), self.K_right, self.dist_right.reshape(4, 1), size,
                self.R, self.T.reshape(3, 1), cv2.fisheye.CALIB_ZERO_DISPARITY, newImageSize=size,
                balance=max(self.alpha, 0.0),
            )
        else:
            R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
                self.K_left, self.dist_left, self.K_right, self.dist_right, size, self.R, self.T.reshape(3, 1),
                flags=cv2.CALIB_ZERO_DISPARITY, alpha=self.alpha,
            )
        return R1, R2, P1, P2, Q

    # ------------------------------------------------------------------ rectified rig
    @property
    def focal_px(self) -> float:
        """Rectified focal length in pixels (``P1[0, 0]``)."""
        return float(self.P1[0, 0])

    @property
    def baseline_m(self) -> float:
        """Rectified baseline in metres (``-P2[0, 3] / P2[0, 0]``)."""
        return float(-self.P2[0, 3] / self.P2[0, 0])

    @property
    def cx_px(self) -> float:
        """Rectified principal point column (both views, ``CALIB_ZERO_DISPARITY``)."""
        return float(self.P1[0, 2])

    @property
    def cy_px(self) -> float:
        """Rectified principal point row."""
        return float(self.P1[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.height, self.width)

    def camera(self, side: str) -> dict:
        """Raw and rectified parameters of one camera.

        Returns
        -------
        dict
            ``K`` (3, 3), ``dist`` (k,), ``R_rect`` (3, 3), ``P_rect`` (3, 4), ``model``.
        """
        if side == "left":
            return {"K": self.K_left, "dist": self.dist_left, "R_rect": self.R1, "P_rect": self.P1,
                    "model": self.distortion_model}
        if side == "right":
            return {"K": self.K_right, "dist": self.dist_right, "R_rect": self.R2, "P_rect": self.P2,
                    "model": self.distortion_model}
        raise CalibrationError(f"camera must be 'left' or 'right', got {side!r}")

    def rectified(self) -> "StereoCalibration":
        """The ideal calibration of the rectified views (what rectified events obey)."""
        return StereoCalibration.ideal(
            width=self.width, height=self.height, focal_px=self.focal_px, baseline_m=self.baseline_m,
            cx=self.cx_px, cy=self.cy_px, focal_y_px=float(self.P1[1, 1]),
        )

    def reproject(self, disparity_px) -> np.ndarray:
        """3D points (rectified left frame, metres) of a left-view disparity map via ``Q``.

        Parameters
        ----------
        disparity_px : array_like, shape (H, W)
            Disparity in pixels, NaN or ≤ 0 invalid.

        Returns
        -------
        points_m : ndarray, shape (H, W, 3), float32
            NaN where the disparity is invalid.
        """
        d = np.asarray(disparity_px, dtype=np.float64)
        if d.ndim != 2:
            raise CalibrationError(f"disparity_px: expected [H, W], found shape {d.shape}")
        yy, xx = np.mgrid[0:d.shape[0], 0:d.shape[1]].astype(np.float64)
        hom = np.stack([xx, yy, d, np.ones_like(d)], axis=-1) @ self.Q.T
        valid = np.isfinite(d) & (d > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            pts = hom[..., :3] / hom[..., 3:4]
        pts[~valid] = np.nan
        return pts.astype(np.float32)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def ideal(cls, width: int = 346, height: int = 260, focal_px: float = 340.0, baseline_m: float = 0.059,
              cx: float | None = None, cy: float | None = None, *, focal_y_px: float | None = None
              ) -> "StereoCalibration":
        """An ideal rectified rig: no distortion, identity R, right camera ``baseline_m`` to the right.

        ``cx``, ``cy`` default to the image centre ``((width − 1)/2, (height − 1)/2)``;
        ``focal_y_px`` defaults to ``focal_px``.

        Examples
        --------
        >>> c = StereoCalibration.ideal(**PAPER_RIGS["real"])
        >>> round(c.focal_px * c.baseline_m / 20.0, 4)  # depth (m) at 20 px disparity
        1.0121
        """
        for name, v in (("focal_px", focal_px), ("baseline_m", baseline_m)):
            if not np.isscalar(v) or not np.isfinite(v) or not float(v) > 0:
                raise CalibrationError(f"{name} must be a positive finite number, got {v!r}")
        cx = (width - 1) / 2.0 if cx is None else float(cx)
        cy = (height - 1) / 2.0 if cy is None else float(cy)
        fy = float(focal_px) if focal_y_px is None else float(focal_y_px)
        K = np.array([[float(focal_px), 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(K_left=K, dist_left=np.zeros(5), K_right=K, dist_right=np.zeros(5), R=np.eye(3),
                   T=np.array([-float(baseline_m), 0.0, 0.0]), width=width, height=height)

    def replace(self, **changes) -> "StereoCalibration":
        """A copy with some fields changed; the rectification is recomputed unless given."""
        rect = ("R1", "R2", "P1", "P2", "Q")
        if not any(k in changes for k in rect):
            changes.update({k: None for k in rect})
        return dataclasses.replace(self, **changes)

    def allclose(self, other: "StereoCalibration", *, rtol: float = 1e-9, atol: float = 1e-9) -> bool:
        """True when every matrix and setting agrees within tolerance."""
        if not isinstance(other, StereoCalibration):
            return False
        if (self.width, self.height, self.distortion_model) != (other.width, other.height, other.distortion_model):
            return False
        for f in ("K_left", "dist_left", "K_right", "dist_right", "R", "T", "R1", "R2", "P1", "P2", "Q"):
            a, b = getattr(self, f), getattr(other, f)
            if a.shape != b.shape or not np.allclose(a, b, rtol=rtol, atol=atol):
                return False
        return True

    def __repr__(self) -> str:
        return (f"StereoCalibration({self.width}x{self.height}, {self.distortion_model}, "
                f"focal_px={self.focal_px:.3f}, baseline_m={self.baseline_m:.6f}, rectified={self.is_rectified})")

    # ------------------------------------------------------------------ files
    def to_yaml(self, path) -> None:
        """Write a DSEC-style ``cam_to_cam.yaml`` (left = ``cam0``, right = ``cam1``); see :mod:`._files`."""
        from ._files import write_cam_to_cam

        write_cam_to_cam(self, path)

    def to_dv_calibration(self, path, *, names=("left", "right")) -> None:
        """Write a dv-processing ``CalibrationSet`` JSON, as DV writes it (cameras named ``names``, e.g. serials);
        needs ``dv_processing``; :meth:`from_dv_calibration` reads it back."""
        from ._files import write_dv_calibration

        write_dv_calibration(self, path, names=names)

    @classmethod
    def from_yaml(cls, path, *, left: str = "cam0", right: str = "cam1") -> "StereoCalibration":
        """Read a DSEC-style ``cam_to_cam.yaml``.

        Our files use ``cam0`` = left, ``cam1`` = right. For DSEC's own files the
        event cameras are ``left="cam0", right="cam3"`` (the frame cameras are 1, 2);
        the extrinsics ``T_10, T_21, T_32`` are chained to get left → right.
        """
        from ._files import read_cam_to_cam

        return read_cam_to_cam(path, left=left, right=right)

    @classmethod
    def from_kalibr(cls, path, *, left: str = "cam0", right: str = "cam1", alpha: float = 0.0
                    ) -> "StereoCalibration":
        """Read a Kalibr camchain YAML (``intrinsics [fu, fv, pu, pv]``, ``T_cn_cnm1``)."""
        from ._files import read_kalibr

        return read_kalibr(path, left=left, right=right, alpha=alpha)

    @classmethod
    def from_dv_calibration(cls, path, *, left: str | None = None, right: str | None = None,
                            alpha: float = 0.0) -> "StereoCalibration":
        """Read a DV / dv-processing calibration file (``CalibrationSet`` JSON or DV's XML)."""
        from ._files import read_dv_calibration

        return read_dv_calibration(path, left=left, right=right, alpha=alpha)
