"""6-DoF pose from tracked marker centres (cv2.solvePnP) and pose-error measures."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: RANSAC is used once there are this many points (fewer cannot out-vote an outlier).
RANSAC_MIN_POINTS = 6
RANSAC_REPROJ_PX = 2.0


@dataclass
class Pose:
    """Camera-from-body rotation (Rodrigues vector) and translation (metres)."""

    rvec: np.ndarray
    tvec: np.ndarray
    n_points: int = 0
    n_inliers: int = 0
    reproj_rms_px: float = float("nan")

    def project(self, xyz: np.ndarray, camera_matrix: np.ndarray, dist: np.ndarray) -> np.ndarray:
        pts, _ = cv2.projectPoints(np.asarray(xyz, np.float64).reshape(-1, 1, 3), self.rvec, self.tvec,
                                   camera_matrix, dist)
        return pts.reshape(-1, 2)


def solve_pose(object_xyz: np.ndarray, image_xy: np.ndarray, camera_matrix: np.ndarray, dist: np.ndarray,
               guess: Pose | None = None) -> Pose | None:
    """The body pose from >= 4 correspondences; RANSAC from 6 points; None if it fails.

    With a previous pose the iterative solver starts from it (robust to the planar-ish
    layouts of a store's visible side, and fast); the final pose is refined with
    Levenberg-Marquardt on the inliers.
    """
    obj = np.asarray(object_xyz, np.float64).reshape(-1, 3)
    img = np.asarray(image_xy, np.float64).reshape(-1, 2)
    n = len(obj)
    if n < 4:
        return None
    inliers = np.arange(n)
    use_guess = guess is not None
    # (3, 1) float64: OpenCV 5.1 returns uninitialised memory for (3,) guesses.
    r0 = (guess.rvec if use_guess else np.zeros(3)).astype(np.float64).reshape(3, 1).copy()
    t0 = (guess.tvec if use_guess else np.zeros(3)).astype(np.float64).reshape(3, 1).copy()
    if n >= RANSAC_MIN_POINTS:
        ok, rvec, tvec, idx = cv2.solvePnPRansac(obj, img, camera_matrix, dist, r0.copy(), t0.copy(),
                                                 useExtrinsicGuess=use_guess, iterationsCount=100,
                                                 reprojectionError=RANSAC_REPROJ_PX, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or idx is None or len(idx) < 4:
            return None
        inliers = idx.reshape(-1)
    else:
        flags = cv2.SOLVEPNP_ITERATIVE if use_guess else cv2.SOLVEPNP_SQPNP
        ok, rvec, tvec = cv2.solvePnP(obj, img, camera_matrix, dist, r0.copy(), t0.copy(),
                                      useExtrinsicGuess=use_guess, flags=flags)
        if not ok:
            return None
    rvec, tvec = cv2.solvePnPRefineLM(obj[inliers], img[inliers], camera_matrix, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj[inliers].reshape(-1, 1, 3), rvec, tvec, camera_matrix, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img[inliers]) ** 2, axis=1))))
    return Pose(rvec.reshape(3), tvec.reshape(3), n, len(inliers), rms)


def rotation_error_deg(rvec_a: np.ndarray, rvec_b: np.ndarray) -> float:
    """Angle of the rotation between two orientations, in degrees."""
    ra, _ = cv2.Rodrigues(np.asarray(rvec_a, np.float64).reshape(3))
    rb, _ = cv2.Rodrigues(np.asarray(rvec_b, np.float64).reshape(3))
    c = (np.trace(ra @ rb.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def translation_error_mm(tvec_a: np.ndarray, tvec_b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(tvec_a, np.float64) - np.asarray(tvec_b, np.float64)) * 1000.0)
