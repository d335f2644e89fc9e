"""Scene, camera, trajectory and ground truth of the ``store-separation`` video dataset.

Everything here is geometry in metres and radians; ``store_render`` turns it into pixels and
``store_separation`` into a dataset. See ``store_separation``'s docstring for the contract.

Frames (all right-handed):

* airframe A: x forward, y starboard (outboard along the right wing), z down; origin on the
  wing's lower surface (z = 0) at the fuselage side (y = 0), at the pylon's mid station
  (x = 0). The wing, the pylon and the camera mount are static in A.
* wing body frame = A.
* pylon body frame: A translated to the centre of the pylon's bottom face (axes parallel).
* store body frame S: origin on the store's axis at its reference point (the CG station),
  x toward the nose, y starboard, z down when attached; attached, S = A translated to
  ``STORE_ATTACHED``.
* camera C: OpenCV's (x right, y down, z along the optical axis).

A pose "camera-from-body" is (R, t) with X_C = R X_B + t (what solvePnP returns).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# -- scene constants (part of version "1": changing any changes the bytes) ---------------

PYLON_Y = 3.0  # spanwise station of the pylon and store axis (m)
PYLON_X = (-0.55, 0.55)
PYLON_HALF_WIDTH = 0.06
PYLON_DEPTH = 0.32  # pylon bottom face at z = PYLON_DEPTH
WING_X = (-1.7, 1.5)  # the wing panel (lower surface, z = 0)
WING_Y = (0.3, 8.0)
STORE_RADIUS = 0.18
STORE_TAIL_X = -1.30  # store frame: tail base
STORE_NOSE_X = 0.80  # start of the nose cone
STORE_TIP_X = 1.30  # blunt tip
STORE_TIP_RADIUS = 0.03
STORE_SIDES = 64  # facets around the polyhedral store (inscribed in the cylinder)
STORE_ATTACHED = np.array([0.0, PYLON_Y, PYLON_DEPTH + STORE_RADIUS])  # S origin in A, attached

CAMERA_POSITION = np.array([-0.95, 0.05, 1.55])  # fuselage mount below and inboard (A)
CAMERA_TARGET = np.array([0.05, PYLON_Y, 0.95])  # the optical axis passes through this point (A)
# Intrinsics at the reference width 1280 px; they scale with the frame width.
REF_WIDTH = 1280
FOCAL_REF = 760.0
PRINCIPAL_OFFSET = (0.004, -0.003)  # (cx, cy) offset from the image centre, in frame widths / heights
DIST_COEFFS = np.array([-0.10, 0.02, 0.0006, -0.0004, 0.0])  # k1, k2, p1, p2, k3 (OpenCV order)

ALBEDO = {"wing": 0.50, "pylon": 0.38, "store": 0.42, "marker_dark": 0.05, "marker_bright": 0.85}
VISIBLE_FRACTION = 0.7  # of the disc, unoccluded and inside the frame
FRAME_MARGIN_PX = 2.0  # the centre at least this far inside the image edges (-0.5 and W - 0.5)
MAX_VIEW_ANGLE_DEG = 80.0  # between the marker normal and the direction to the camera
DISC_SAMPLES = 256  # points on the disc for the visible fraction (area-uniform spiral)
REF_TIME = 1.1  # s after release at which the trajectory's "end" values are defined


# -- small rotation helpers ---------------------------------------------------------------

def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def euler_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Body-to-parent rotation R = Rz(yaw) Ry(pitch) Rx(roll) (aerospace; pitch > 0 nose up)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rotvec_matrix(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues), in plain float64 arithmetic."""
    v = np.asarray(v, dtype=np.float64)
    th = math.sqrt(float(v @ v))
    if th < 1e-300:
        return np.eye(3)
    k = v / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * (kx @ kx)


def matrix_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (cv2.Rodrigues)."""
    import cv2

    return cv2.Rodrigues(np.ascontiguousarray(r, dtype=np.float64))[0].reshape(3)


def look_at(position: np.ndarray, target: np.ndarray, down: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """Camera-from-airframe rotation of a camera at ``position`` looking at ``target``, image y ~ ``down``."""
    zc = target - position
    zc = zc / np.linalg.norm(zc)
    xc = np.cross(down, zc)
    xc /= np.linalg.norm(xc)
    yc = np.cross(zc, xc)
    return np.stack([xc, yc, zc])  # rows: camera axes in A


# -- bodies and markers ---------------------------------------------------------------------

@dataclass
class Body:
    """A convex polyhedron (or, for the wing, one planar face) in its own body frame.

    faces: vertex-index lists, counter-clockwise seen from outside; normals (F, 3) outward
    and offsets (F,) with n . x <= d inside.
    """

    name: str
    vertices: np.ndarray
    faces: list[list[int]]
    normals: np.ndarray = field(init=False)
    offsets: np.ndarray = field(init=False)
    solid: bool = True

    def __post_init__(self) -> None:
        ns, ds = [], []
        for f in self.faces:
            p = self.vertices[f]
            n = np.zeros(3)
            for i in range(len(f)):  # Newell's normal
                a, b = p[i], p[(i + 1) % len(f)]
                n += np.cross(a, b)
            n /= np.linalg.norm(n)
            ns.append(n)
            ds.append(float(n @ p.mean(axis=0)))
        self.normals = np.array(ns)
        self.offsets = np.array(ds)


def _box(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> tuple[np.ndarray, list[list[int]]]:
    v = np.array([[x[i & 1], y[(i >> 1) & 1], z[(i >> 2) & 1]] for i in range(8)], dtype=np.float64)
    # index = ix + 2 iy + 4 iz
    faces = [[0, 4, 6, 2], [1, 3, 7, 5],  # x- , x+
             [0, 1, 5, 4], [2, 6, 7, 3],  # y-, y+
             [0, 2, 3, 1], [4, 5, 7, 6]]  # z-, z+
    return v, faces


def make_bodies() -> dict[str, Body]:
    """The wing panel, the pylon box and the polyhedral store, each in its body frame."""
    wing_v = np.array([[WING_X[0], WING_Y[0], 0.0], [WING_X[1], WING_Y[0], 0.0],
                       [WING_X[1], WING_Y[1], 0.0], [WING_X[0], WING_Y[1], 0.0]])
    # Outward normal +z (down, toward the camera): counter-clockwise seen from below.
    wing = Body("wing", wing_v, [[0, 1, 2, 3]], solid=False)
    if wing.normals[0, 2] < 0:
        wing = Body("wing", wing_v, [[3, 2, 1, 0]], solid=False)
    pv, pf = _box(PYLON_X, (-PYLON_HALF_WIDTH, PYLON_HALF_WIDTH), (-PYLON_DEPTH, 0.0))
    pylon = Body("pylon", pv, pf)
    n = STORE_SIDES
    ang = (np.arange(n) + 0.5) * (2 * np.pi / n)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (y, z) on the unit circle
    rings = []
    for x, r in ((STORE_TAIL_X, STORE_RADIUS), (STORE_NOSE_X, STORE_RADIUS), (STORE_TIP_X, STORE_TIP_RADIUS)):
        rings.append(np.column_stack([np.full(n, x), r * ring]))
    sv = np.concatenate(rings)
    faces: list[list[int]] = []
    for k in range(2):
        for i in range(n):
            j = (i + 1) % n
            faces.append([k * n + i, k * n + j, (k + 1) * n + j, (k + 1) * n + i])
    faces.append(list(range(n)))  # tail cap
    faces.append(list(range(3 * n - 1, 2 * n - 1, -1)))  # tip cap
    store = Body("store", sv, faces)
    # Fix orientation so that every normal points outward (away from the centroid).
    c = sv.mean(axis=0)
    fixed = [f if store.normals[k] @ (sv[f].mean(axis=0) - c) > 0 else f[::-1] for k, f in enumerate(faces)]
    store = Body("store", sv, fixed)
    return {"wing": wing, "pylon": pylon, "store": store}


@dataclass(frozen=True)
class Marker:
    """A flat Secchi-disk sticker: centre, in-plane axes u, v and normal n = u x v (body frame)."""

    id: int
    body: str
    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    radius: float


def _sticker(mid: int, body: str, centre, e1, normal, radius: float, angle_deg: float) -> Marker:
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.asarray(e1, float)
    e1 = e1 - (e1 @ n) * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    a = math.radians(angle_deg)
    u = math.cos(a) * e1 + math.sin(a) * e2
    v = -math.sin(a) * e1 + math.cos(a) * e2
    return Marker(mid, body, np.asarray(centre, float), u, v, np.cross(u, v), float(radius))


# Store markers: (x along the axis, circumferential angle phi); phi = 0 points inboard (-y),
# phi > 0 downward (+z). The camera looks from phi ~ +20 deg.
STORE_MARKERS = [(-1.05, -15.0), (-1.00, 42.0), (-0.58, 12.0), (-0.52, 62.0), (-0.12, -28.0),
                 (-0.08, 28.0), (0.32, 2.0), (0.36, 50.0), (0.66, -18.0), (0.70, 35.0)]
STORE_MARKER_RADIUS = 0.040
# Pylon markers: three on the inboard face (x, z in the pylon frame) and one on the bottom face.
PYLON_FACE_MARKERS = [(-0.36, -0.20), (-0.02, -0.10), (0.33, -0.21)]
PYLON_BOTTOM_MARKER = (0.10, 0.0)
PYLON_MARKER_RADIUS = 0.030
# Wing markers on the lower surface (x, y in A): three inboard of the pylon; 203 far outboard
# (the falling store passes in front of it); 204 and 205 behind the attached store.
WING_MARKERS = [(-1.00, 2.10), (0.45, 1.90), (-0.15, 2.45), (0.85, 5.55), (-0.55, 4.05), (0.25, 4.70)]
WING_MARKER_RADIUS = 0.040


def make_markers() -> list[Marker]:
    """The fixed marker layout (ids: store 0.., pylon 100.., wing 200..)."""
    out: list[Marker] = []
    for k, (x, phi) in enumerate(STORE_MARKERS):
        p = math.radians(phi)
        n = np.array([0.0, -math.cos(p), math.sin(p)])
        out.append(_sticker(k, "store", np.array([x, 0.0, 0.0]) + STORE_RADIUS * n, [1, 0, 0], n,
                            STORE_MARKER_RADIUS, 15.0 + 37.0 * k))
    for k, (x, z) in enumerate(PYLON_FACE_MARKERS):
        out.append(_sticker(100 + k, "pylon", [x, -PYLON_HALF_WIDTH, z], [1, 0, 0], [0, -1, 0],
                            PYLON_MARKER_RADIUS, 30.0 + 29.0 * k))
    x, y = PYLON_BOTTOM_MARKER
    out.append(_sticker(100 + len(PYLON_FACE_MARKERS), "pylon", [x, y, 0.0], [1, 0, 0], [0, 0, 1],
                        PYLON_MARKER_RADIUS, 10.0))
    for k, (x, y) in enumerate(WING_MARKERS):
        out.append(_sticker(200 + k, "wing", [x, y, 0.0], [1, 0, 0], [0, 0, 1], WING_MARKER_RADIUS, 20.0 + 23.0 * k))
    return out


PYLON_ORIGIN = np.array([0.0, PYLON_Y, PYLON_DEPTH])  # pylon frame origin in A


# -- camera ------------------------------------------------------------------------------------

def camera_matrix(width: int, height: int) -> np.ndarray:
    """K in the pixel-centre convention, scaled with the frame width."""
    f = FOCAL_REF * width / REF_WIDTH
    cx = 0.5 * (width - 1) + PRINCIPAL_OFFSET[0] * width
    cy = 0.5 * (height - 1) + PRINCIPAL_OFFSET[1] * height
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


# -- seeded sequence parameters -----------------------------------------------------------------

@dataclass(frozen=True)
class SequenceParams:
    """Everything drawn once per split (from block_rng(seed, split, 0)); see ``draw_sequence``."""

    values: dict[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.values[key]


#: Ranges of the per-sequence draws (uniform unless noted), recorded in the manifest.
DISTRIBUTION: dict[str, Any] = {
    "release_s": [0.08, 0.12],
    "ejector_stroke_s": [0.04, 0.06],
    "ejector_velocity_mps": [0.4, 0.9],
    "drop_accel_mps2": [0.4, 1.6],
    "aft_accel_mps2": [0.2, 0.8],
    "lateral_accel_mps2": [-0.3, 0.3],
    "pitch_end_deg": [-14.0, -4.0],
    "pitch_ejector_fraction": [0.2, 0.6],
    "pitch_osc_amp_deg": [0.3, 1.2],
    "pitch_osc_hz": [2.0, 4.0],
    "yaw_end_deg": [-4.0, 4.0],
    "yaw_osc_amp_deg": [0.2, 0.8],
    "yaw_osc_hz": [1.5, 3.5],
    "roll_end_deg": [-6.0, 6.0],
    "roll_osc_amp_deg": [0.3, 1.5],
    "roll_osc_hz": [2.0, 5.0],
    "shake_amp_deg": [0.05, 0.2],
    "shake_hz": [15.0, 45.0],
    "shake_harmonic_ratio": [0.1, 0.4],
    "sun_elevation_deg": [10.0, 50.0],
    "sun_azimuth_deg": [0.0, 360.0],
    "sun_strength": [0.35, 0.75],
    "sky_ambient": [0.45, 0.65],
    "ground_ambient": [0.22, 0.36],
    "gamma": [1.8, 2.6],
    "exposure_scale": [0.9, 1.15],
    "gain_drift_amp": [0.03, 0.12],
    "gain_drift_hz": [0.3, 1.2],
    "gain_slope_per_s": [-0.08, 0.08],
    "gradient_per_frame": [-0.15, 0.15],
    "gradient_rate_per_s": [-0.1, 0.1],
    "noise_sigma_grey": [2.0, 4.0],
    "flicker_sigma": 0.004,
}


def draw_sequence(rng: np.random.Generator) -> SequenceParams:
    """Draw the per-split trajectory, camera shake and lighting, in a fixed order."""
    d = DISTRIBUTION
    v: dict[str, Any] = {}
    for key in ("release_s", "ejector_stroke_s", "ejector_velocity_mps", "drop_accel_mps2", "aft_accel_mps2",
                "lateral_accel_mps2", "pitch_end_deg", "pitch_ejector_fraction", "pitch_osc_amp_deg",
                "pitch_osc_hz", "yaw_end_deg", "yaw_osc_amp_deg", "yaw_osc_hz", "roll_end_deg",
                "roll_osc_amp_deg", "roll_osc_hz"):
        v[key] = float(rng.uniform(*d[key]))
    v["osc_phase"] = rng.uniform(0, 2 * np.pi, 3)  # pitch, yaw, roll oscillation phases
    # Camera shake: per camera axis a fundamental and a second harmonic.
    v["shake_amp_deg"] = rng.uniform(*d["shake_amp_deg"], 3)
    v["shake_hz"] = rng.uniform(*d["shake_hz"], 3)
    v["shake_harmonic_ratio"] = rng.uniform(*d["shake_harmonic_ratio"], 3)
    v["shake_phase"] = rng.uniform(0, 2 * np.pi, (3, 2))
    for key in ("sun_elevation_deg", "sun_azimuth_deg", "sun_strength", "sky_ambient", "ground_ambient", "gamma",
                "exposure_scale", "gain_drift_amp", "gain_drift_hz", "gain_slope_per_s"):
        v[key] = float(rng.uniform(*d[key]))
    v["gain_phase"] = float(rng.uniform(0, 2 * np.pi))
    v["gradient_per_frame"] = rng.uniform(*d["gradient_per_frame"], 2)
    v["gradient_rate_per_s"] = rng.uniform(*d["gradient_rate_per_s"], 2)
    v["noise_sigma_grey"] = float(rng.uniform(*d["noise_sigma_grey"]))
    return SequenceParams(v)


# -- trajectory ---------------------------------------------------------------------------------

def _ejector(tr: float, stroke: float) -> float:
    """Displacement per unit final velocity of a (1 - cos) ejector push of duration ``stroke``."""
    if tr <= 0:
        return 0.0
    if tr < stroke:
        w = 2 * math.pi / stroke
        return (tr * tr / 2 - (1 - math.cos(w * tr)) / (w * w)) / stroke
    return stroke / 2 + (tr - stroke)


def _osc(tr: float, amp: float, hz: float, phase: float) -> float:
    """A sinusoid that starts from zero with zero slope (smooth onset over ~0.1 s)."""
    ramp = 1 - math.exp(-(tr / 0.1) ** 2)
    return amp * ramp * (math.sin(2 * math.pi * hz * tr + phase) - math.sin(phase))


@dataclass(frozen=True)
class StoreState:
    """Store pose relative to its attached pose, in the airframe frame."""

    offset: np.ndarray  # (3,) m: (aft-negative x, lateral y, drop z)
    yaw: float  # rad
    pitch: float  # rad, > 0 nose up
    roll: float  # rad

    @property
    def rotation(self) -> np.ndarray:  # store-to-airframe
        return euler_zyx(self.yaw, self.pitch, self.roll)

    @property
    def position(self) -> np.ndarray:  # store origin in A
        return STORE_ATTACHED + self.offset


def store_state(p: SequenceParams, t: float) -> StoreState:
    """The store's 6-DoF state at time t (s from the first frame); attached before release."""
    tr = t - p["release_s"]
    if tr <= 0:
        return StoreState(np.zeros(3), 0.0, 0.0, 0.0)
    e = _ejector(tr, p["ejector_stroke_s"])
    drop = p["ejector_velocity_mps"] * e + 0.5 * p["drop_accel_mps2"] * tr * tr
    dx = -0.5 * p["aft_accel_mps2"] * tr * tr
    dy = 0.5 * p["lateral_accel_mps2"] * tr * tr
    s = tr / REF_TIME
    f = p["pitch_ejector_fraction"]
    eref = _ejector(REF_TIME, p["ejector_stroke_s"])
    ph = p["osc_phase"]
    pitch = p["pitch_end_deg"] * (f * e / eref + (1 - f) * s * s) + _osc(tr, p["pitch_osc_amp_deg"],
                                                                           p["pitch_osc_hz"], ph[0])
    yaw = p["yaw_end_deg"] * s * s + _osc(tr, p["yaw_osc_amp_deg"], p["yaw_osc_hz"], ph[1])
    roll = p["roll_end_deg"] * s * s + _osc(tr, p["roll_osc_amp_deg"], p["roll_osc_hz"], ph[2])
    return StoreState(np.array([dx, dy, drop]), math.radians(yaw), math.radians(pitch), math.radians(roll))


def camera_from_airframe(p: SequenceParams, t: float, shake: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) taking airframe points to the camera frame at time t, camera shake included.

    The shake is a small rotation of the camera (its mount vibrating) about its own axes:
    per axis a_k (sin(2 pi f_k t + p_k1) + h_k sin(4 pi f_k t + p_k2)), a_k in degrees.
    """
    r0 = look_at(CAMERA_POSITION, CAMERA_TARGET)
    amp, hz, h, ph = p["shake_amp_deg"], p["shake_hz"], p["shake_harmonic_ratio"], p["shake_phase"]
    w = np.array([amp[k] * (math.sin(2 * math.pi * hz[k] * t + ph[k, 0])
                            + h[k] * math.sin(4 * math.pi * hz[k] * t + ph[k, 1])) for k in range(3)])
    rs = rotvec_matrix(np.radians(w) * shake)
    r = rs @ r0
    return r, -r @ CAMERA_POSITION


def body_to_airframe(body: str, state: StoreState) -> tuple[np.ndarray, np.ndarray]:
    if body == "store":
        return state.rotation, state.position
    if body == "pylon":
        return np.eye(3), PYLON_ORIGIN.copy()
    if body == "wing":
        return np.eye(3), np.zeros(3)
    raise KeyError(body)


def camera_from_body(p: SequenceParams, t: float, body: str, shake: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rc, tc = camera_from_airframe(p, t, shake)
    rb, tb = body_to_airframe(body, store_state(p, t))
    return rc @ rb, rc @ tb + tc


def sun_direction(p: SequenceParams) -> np.ndarray:
    """Unit vector toward the sun in A (above the horizon: z < 0)."""
    el, az = math.radians(p["sun_elevation_deg"]), math.radians(p["sun_azimuth_deg"])
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)])


def irradiance(p: SequenceParams, normals_a: np.ndarray) -> np.ndarray:
    """Light on surfaces with unit normals (..., 3) in A: hemispheric sky/ground plus the sun."""
    nz = normals_a[..., 2]
    sun = sun_direction(p)
    direct = np.maximum(normals_a @ sun, 0.0)
    return p["sky_ambient"] * (1 - nz) / 2 + p["ground_ambient"] * (1 + nz) / 2 + p["sun_strength"] * direct


# -- visibility ---------------------------------------------------------------------------------

def disc_samples(n: int = DISC_SAMPLES) -> np.ndarray:
    """(n, 2) area-uniform points on the unit disc (a sunflower spiral), centre excluded."""
    k = np.arange(n) + 0.5
    r = np.sqrt(k / n)
    a = k * (math.pi * (3 - math.sqrt(5)))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def segment_hits_convex(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Whether the segment from the origin (the camera) to each point crosses a convex solid.

    The solid is {x : normals @ x <= offsets} in the same frame as ``points`` (N, 3). The
    segment is s * P for s in (0, 1) (ends excluded, with a small tolerance at the far end so
    that a point lying on the solid's surface does not occlude itself).
    """
    a = points @ normals.T  # (N, F): n . P
    b = offsets[None, :]  # n . (s P) <= d  <=>  s a <= d
    lo = np.zeros(len(points))
    hi = np.full(len(points), 1.0 - 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = b / a
    enter = np.where(a < 0, s, -np.inf)  # s >= d / a when a < 0
    leave = np.where(a > 0, s, np.inf)
    outside_parallel = (a == 0) & (b < 0)
    lo = np.maximum(lo, enter.max(axis=1))
    hi = np.minimum(hi, leave.min(axis=1))
    return (lo < hi) & ~outside_parallel.any(axis=1)


# -- ground truth -------------------------------------------------------------------------------

@dataclass
class Truth:
    """Ground truth of one frame: visible markers and per-marker diagnostics (all markers)."""

    ids: np.ndarray  # (M,) int64, ascending
    points: np.ndarray  # (M, 2) float64 pixels (cv2.projectPoints, pixel-centre convention)
    all_ids: np.ndarray  # (N,) every marker
    all_points: np.ndarray  # (N, 2) projections of every marker centre (NaN behind the camera)
    visible_fraction: np.ndarray  # (N,) unoccluded, in-frame fraction of each disc
    reason: np.ndarray  # (N,) int8: 0 visible, 1 facing away / too oblique, 2 out of frame, 3 occluded


REASON_VISIBLE, REASON_FACING, REASON_FRAME, REASON_OCCLUDED = 0, 1, 2, 3


def ground_truth(p: SequenceParams, t: float, k: np.ndarray, dist: np.ndarray, width: int, height: int,
                 markers: list[Marker], bodies: dict[str, Body], shake: float = 1.0) -> Truth:
    """Which markers are visible at time t and where their centres project.

    A marker is visible iff (1) it faces the camera within MAX_VIEW_ANGLE_DEG, (2) its centre
    projects at least FRAME_MARGIN_PX inside the image edges (-0.5, W - 0.5), (3) the segment
    from the camera to its centre crosses no other solid body, and (4) at least
    VISIBLE_FRACTION of DISC_SAMPLES area-uniform points of its disc are both unoccluded
    and inside the image.
    """
    import cv2

    from markerbench.datasets.synthetic.lens import distort

    poses = {b: camera_from_body(p, t, b, shake) for b in bodies}
    planes = {b: (poses[b][0] @ body.normals.T).T for b, body in bodies.items()}
    offs = {b: body.offsets + planes[b] @ poses[b][1] for b, body in bodies.items()}
    disc = disc_samples()
    cos_max = math.cos(math.radians(MAX_VIEW_ANGLE_DEG))
    n = len(markers)
    all_points = np.full((n, 2), np.nan)
    frac = np.zeros(n)
    reason = np.zeros(n, dtype=np.int8)
    for b in bodies:
        idx = [i for i, m in enumerate(markers) if m.body == b]
        if not idx:
            continue
        r, tv = poses[b]
        obj = np.array([markers[i].centre for i in idx])
        cam = obj @ r.T + tv
        ok = cam[:, 2] > 1e-6
        if ok.any():
            proj, _ = cv2.projectPoints(obj[ok].reshape(-1, 1, 3), matrix_rotvec(r), tv.reshape(3, 1), k, dist)
            all_points[np.array(idx)[ok]] = proj.reshape(-1, 2)
        for j, i in enumerate(idx):
            m = markers[i]
            c = cam[j]
            nc = r @ m.normal
            dist_c = float(np.linalg.norm(c))
            if not (c[2] > 1e-6 and -(nc @ c) / dist_c >= cos_max):
                reason[i] = REASON_FACING
                continue
            x, y = all_points[i]
            pts = np.vstack([c, (m.centre + m.radius * (disc[:, :1] * m.u + disc[:, 1:] * m.v)) @ r.T + tv])
            hidden = np.zeros(len(pts), dtype=bool)
            for ob, body in bodies.items():
                if ob == b or not body.solid:
                    continue
                hidden |= segment_hits_convex(pts, planes[ob], offs[ob])
            front = pts[:, 2] > 1e-6
            u, v = distort(pts[:, 0] / np.where(front, pts[:, 2], 1), pts[:, 1] / np.where(front, pts[:, 2], 1),
                           k, dist)
            inframe = front & (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)
            frac[i] = float(np.mean(~hidden[1:] & inframe[1:]))
            lo = -0.5 + FRAME_MARGIN_PX  # the image edges are at -0.5 and W - 0.5
            if not (lo <= x <= width - 0.5 - FRAME_MARGIN_PX and lo <= y <= height - 0.5 - FRAME_MARGIN_PX):
                reason[i] = REASON_FRAME
            elif hidden[0] or frac[i] < VISIBLE_FRACTION:
                reason[i] = REASON_OCCLUDED if hidden[0] or np.mean(hidden[1:]) > 1 - VISIBLE_FRACTION \
                    else REASON_FRAME
    all_ids = np.array([m.id for m in markers], dtype=np.int64)
    order = np.argsort(all_ids, kind="stable")
    all_ids, all_points, frac, reason = all_ids[order], all_points[order], frac[order], reason[order]
    vis = reason == REASON_VISIBLE
    return Truth(all_ids[vis], all_points[vis].copy(), all_ids, all_points, frac, reason)
