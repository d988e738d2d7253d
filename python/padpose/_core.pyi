"""Type stub of padpose._core, the C++ core (written by tools/make_stub.py from the built module)."""
from __future__ import annotations

from typing import Any, ClassVar, Sequence, overload

import numpy
import numpy.typing


class Attitude:
    """Vehicle attitude, radians: ZYX Euler of body FRD against local NED."""
    def __init__(self, roll: float, pitch: float, yaw: float = ...) -> None: ...
    pitch: float
    roll: float
    yaw: float


class BoardOptions:
    """Checkerboard: inner corners per row/column, square size (m)."""
    def __init__(self, cols: int = ..., rows: int = ..., square_m: float = ..., subpix_window: int = ..., fast_check: bool = ...) -> None: ...
    cols: int
    fast_check: bool
    rows: int
    square_m: float
    subpix_window: int


class BoardView:
    """Inner corners of one checkerboard view (found, reason, corners Nx2 px)."""
    def __init__(self) -> None: ...
    @property
    def corners(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def found(self) -> bool: ...
    @property
    def height(self) -> int: ...
    @property
    def reason(self) -> str: ...
    @property
    def width(self) -> int: ...


class Border:
    wrap: ClassVar[Border]
    reflect: ClassVar[Border]
    constant: ClassVar[Border]
    value: int
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...


class Box:
    """Axis-aligned box: x, y top-left, w, h, pixels."""
    @overload
    def __init__(self) -> None: ...
    @overload
    def __init__(self, x: float, y: float, w: float, h: float) -> None: ...
    def __repr__(self) -> str: ...
    def as_list(self) -> Sequence[float]: ...
    h: float
    w: float
    x: float
    y: float


class CalibrationOptions:
    """What calibrate_camera holds fixed, and when a view is flagged to retake."""
    def __init__(self) -> None: ...
    aspect_ratio: float
    fix_aspect_ratio: bool
    fix_k3: bool
    fix_principal_point: bool
    retake_factor: float
    retake_px: float
    zero_tangent: bool


class CalibrationResult:
    @property
    def camera(self) -> Camera: ...
    @property
    def n_points(self) -> int: ...
    @property
    def n_views(self) -> int: ...
    @property
    def per_view_rms_px(self) -> list[float]: ...
    @property
    def retake(self) -> list[bool]: ...
    @property
    def rms_px(self) -> float: ...
    @property
    def rvecs(self) -> list[Sequence[float]]: ...
    @property
    def tvecs(self) -> list[Sequence[float]]: ...


class Camera:
    """Pinhole camera with OpenCV k1 k2 p1 p2 k3 distortion; pixels, origin at the top-left pixel's centre."""
    @overload
    def __init__(self) -> None: ...
    @overload
    def __init__(self, fx: float, fy: float, cx: float, cy: float, dist: Sequence[float], width: int, height: int) -> None: ...
    @property
    def K(self) -> numpy.typing.NDArray[Any]: ...
    def __repr__(self) -> str: ...
    cx: float
    cy: float
    dist: Sequence[float]
    def distort(self, arg0: Sequence[float]) -> Sequence[float]:
        """Normalised undistorted (x, y) to distorted pixel (u, v)."""
    fx: float
    fy: float
    height: int
    name: str
    def project(self, arg0: Sequence[float]) -> Sequence[float]:
        """Camera-frame point (m) to distorted pixel (u, v)."""
    response: ToneCurve
    def scaled(self, s: float) -> Camera: ...
    def undistort(self, arg0: Sequence[float]) -> Sequence[float]:
        """Distorted pixel (u, v) to normalised undistorted (x, y)."""
    def validate(self) -> None: ...
    width: int


class CornerMethod:
    lines: ClassVar[CornerMethod]
    paper: ClassVar[CornerMethod]
    sharp: ClassVar[CornerMethod]
    value: int
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...


class CornerOptions:
    def __init__(self) -> None: ...
    attitude_yaw_steps: int
    edge_bias_len_px: float
    edge_bias_per_rms: float
    edge_bias_px: float
    edge_chroma_reach_px: float
    edge_chroma_weight: float
    edge_noise_corr_px: float
    edge_noise_gain: float
    hough_keep: int
    inner_bias_frac: float
    inner_points: bool
    label: bool
    line_error_shared: float
    max_colour_spread: float
    max_edge_rms_px: float
    max_side_kink_px: float
    method: CornerMethod
    min_label_margin: float
    rebuild_corner_px: float
    rebuild_corner_ratio: float
    rebuild_rms_floor_px: float
    refine_iterations: int
    roi_scale: float
    sharp: SharpOptions
    subpixel: bool
    work_max_px: float


class EdgeTrack:
    """What track_edges gives: pose (a PoseEstimate) and the pad's projected corners."""
    def __init__(self) -> None: ...
    @property
    def colour_spread(self) -> float: ...
    @property
    def corners(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def edge_points(self) -> list[int]: ...
    @property
    def found(self) -> bool: ...
    @property
    def label_margin(self) -> float: ...
    @property
    def labelled(self) -> bool: ...
    @property
    def matched(self) -> int: ...
    @property
    def point_edges(self) -> list[int]: ...
    @property
    def points(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def pose(self) -> PoseEstimate: ...
    @property
    def quadrants_seen(self) -> int: ...
    @property
    def range_residual(self) -> float: ...
    @property
    def range_used(self) -> bool: ...
    @property
    def reason(self) -> str: ...
    @property
    def rounds(self) -> int: ...
    @property
    def samples(self) -> int: ...


class EdgeTrackOptions:
    """Options of track_edges (units and ranges: padpose/edgetrack.hpp)."""
    def __init__(self) -> None: ...
    chroma_weight: float
    colour_tolerance: float
    edge_bias_px: float
    end_margin_px: float
    huber_k: float
    max_colour_spread: float
    max_distance_sigma_frac: float
    max_position_sigma_frac: float
    max_range_residual: float
    max_rotation_sigma_deg: float
    max_samples_per_edge: int
    min_contrast: float
    min_edge_points: int
    min_label_margin: float
    min_match_fraction: float
    min_quadrants: int
    outlier_sigmas: float
    plateau_px: float
    refine_search_px: float
    rounds: int
    sample_spacing_px: float
    search_m: float
    search_max_px: float
    search_min_px: float
    solver_iterations: int
    tone: ToneCurve


class MarkerOptions:
    def __init__(self) -> None: ...
    max_edge_rms_px: float
    max_refine_shift_cells: float
    min_decode_px: float
    refine_edges: bool
    roi_scale: float


class PadArtwork:
    @property
    def height_m(self) -> float: ...
    @property
    def image(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def width_m(self) -> float: ...


class PadEdge:
    top: ClassVar[PadEdge]
    right: ClassVar[PadEdge]
    bottom: ClassVar[PadEdge]
    left: ClassVar[PadEdge]
    vertical: ClassVar[PadEdge]
    horizontal: ClassVar[PadEdge]
    value: int
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...


class PadKind:
    quadrant: ClassVar[PadKind]
    aruco: ClassVar[PadKind]
    apriltag: ClassVar[PadKind]
    template: ClassVar[PadKind]
    value: int
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...


class PadModel:
    """Landing pad: size (m) and quadrant colours TL, TR, BL, BR; or a marker or template pad (make_marker_pad, make_template_pad, load_pad)."""
    def __init__(self, width_m: float, height_m: float, quadrants: list[str] = ..., name: str = ...) -> None: ...
    def __repr__(self) -> str: ...
    def corners(self) -> numpy.typing.NDArray[Any]:
        """4 x 3 corners TL TR BR BL."""
    @property
    def dictionary(self) -> str: ...
    def has_quadrants(self) -> bool: ...
    height_m: float
    @property
    def image(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def image_path(self) -> str: ...
    def is_marker(self) -> bool: ...
    @property
    def kind(self) -> PadKind: ...
    @property
    def marker_id(self) -> int: ...
    name: str
    def points(self) -> numpy.typing.NDArray[Any]:
        """9 x 3 model points: TL TR BR BL centre midTop midRight midBottom midLeft."""
    quadrants: list[str]
    touchdown_m: Sequence[float]
    def validate(self) -> None: ...
    width_m: float


class PadObservation:
    def __init__(self) -> None: ...
    @property
    def bbox(self) -> Box: ...
    @property
    def colour_spread(self) -> float: ...
    @property
    def corners(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def edge_points(self) -> int: ...
    @property
    def edge_rms_px(self) -> float: ...
    @property
    def found(self) -> bool: ...
    @property
    def from_attitude(self) -> bool: ...
    @property
    def from_prior(self) -> bool: ...
    @property
    def label_margin(self) -> float: ...
    @property
    def labelled(self) -> bool: ...
    @property
    def method(self) -> CornerMethod: ...
    @property
    def point_cov_px(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def point_fit_sigma_px(self) -> list[float]: ...
    @property
    def point_ids(self) -> list[int]: ...
    @property
    def point_sigma_px(self) -> list[float]: ...
    @property
    def points(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def reason(self) -> str: ...
    @property
    def rebuilt_corner(self) -> int: ...
    @property
    def roi(self) -> Box: ...
    @property
    def sigma_calibrated(self) -> bool: ...


class PlaneRenderer:
    """Renders a textured plane through a camera (the simulator's fast path)."""
    def __init__(self, camera: Camera, supersample: int = ...) -> None: ...
    lod_bias: float
    def render(self, levels: list[PlaneTexture], R_pad_cam: numpy.typing.ArrayLike, position_m: Sequence[float], outside: Sequence[float] = ...) -> numpy.ndarray:
        """H x W x 3 float32 (linear light): the plane seen from position_m (pad frame) with R_pad_cam; levels: float32 textures of the plane, finest first (trilinear mipmapping over them)."""
    @property
    def supersample(self) -> int: ...


class PlaneTexture:
    """A texture on the pad plane: texel (i, j) centred at X = x0_m + j * metres_per_texel, Y = y0_m - i * metres_per_texel. The image (float32 linear BGR or uint8) is copied."""
    def __init__(self, image: numpy.ndarray, x0_m: float, y0_m: float, metres_per_texel: float) -> None: ...
    @property
    def height(self) -> int: ...
    @property
    def metres_per_texel(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def x0_m(self) -> float: ...
    @property
    def y0_m(self) -> float: ...


class PoseEstimate:
    def __init__(self) -> None: ...
    @property
    def R_cam_pad(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def R_cov(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def R_pad_cam(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def attitude_used(self) -> bool: ...
    @property
    def gravity_error_deg(self) -> float: ...
    @property
    def n_points(self) -> int: ...
    @property
    def noise_factor(self) -> float: ...
    @property
    def ok(self) -> bool: ...
    @property
    def pixel_sigma_px(self) -> float: ...
    @property
    def position_cov(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def position_m(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def reason(self) -> str: ...
    @property
    def reprojection_rms_px(self) -> float: ...
    @property
    def rpy_deg(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def solutions_tried(self) -> int: ...
    @property
    def t_cam_pad(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def t_cov(self) -> numpy.typing.NDArray[Any]: ...


class PoseMethod:
    ippe: ClassVar[PoseMethod]
    homography: ClassVar[PoseMethod]
    linear: ClassVar[PoseMethod]
    value: int
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...


class PoseOptions:
    def __init__(self) -> None: ...
    R_body_cam: numpy.typing.NDArray[Any]
    attitude_sigma_deg: float
    max_iterations: int
    max_reprojection_frac: float
    max_reprojection_px: float
    max_reprojection_small_px: float
    method: PoseMethod
    pixel_sigma_floor: float
    refine: bool
    residual_variance_factor: bool
    small_extent_px: float
    template_reprojection_frac: float


class RangeReading:
    """A rangefinder's distance (m) from the camera along the body's down axis to the ground, and its 1-sigma (m)."""
    def __init__(self, distance_m: float, sigma_m: float) -> None: ...
    def __repr__(self) -> str: ...
    distance_m: float
    sigma_m: float


class SensorModel:
    """Optics, sensor and ISP of one camera (defaults: Raspberry Pi camera v2 at 640x480)."""
    def __init__(self) -> None: ...
    bayer: str
    blur_sigma_px: float
    chroma: str
    demosaic: str
    exposure: float
    full_well_e: float
    jpeg_quality: int
    motion_angle_deg: float
    motion_blur_px: float
    raw_bits: int
    read_noise_e: float
    tone: str
    def validate(self) -> None: ...
    vignette: float
    white_balance: Sequence[float]


class SharpOptions:
    """Options of the Sharp method (CornerOptions.sharp, detect_corners_sharp; units on each member in corners.hpp)."""
    def __init__(self) -> None: ...
    dark_pct: float
    edge_radius_px: float
    hist_tail: float
    light_pct: float
    max_side_dev_px: float
    min_area_px: int
    min_box_iou: float
    min_contrast: float
    refine_iterations: int
    roi_scale: float
    subpixel: bool


class TemplateMatch:
    @property
    def H_norm_pad(self) -> numpy.typing.NDArray[Any]: ...
    @property
    def gain(self) -> float: ...
    @property
    def ncc(self) -> float: ...
    @property
    def obs(self) -> PadObservation: ...
    @property
    def offset(self) -> float: ...
    @property
    def residual_rms(self) -> float: ...
    @property
    def samples(self) -> int: ...
    @property
    def start(self) -> str: ...


class TemplateOptions:
    def __init__(self) -> None: ...
    blur_sigma_px: float
    features: bool
    headings: int
    iterations: int
    max_samples: int
    max_shift_px: float
    max_work_px: float
    min_ncc: float
    motion_blur_below_ncc: float
    motion_blur_px: list[float]
    roi_scale: float


class ToneCurve:
    """A camera's tone curve: linear light [0, 1] <-> encoded level [0, 1]."""
    def __init__(self, text: str = ...) -> None:
        """From 'srgb', 'gamma:G' or 'linear'."""
    def __repr__(self) -> str: ...
    def decode(self, encoded: float) -> float: ...
    def encode(self, linear: float) -> float: ...
    @property
    def name(self) -> str: ...
    @property
    def table(self) -> list[float]: ...


class VideoReader:
    """Frames from a V4L2 device ("/dev/video0", "0"), a GStreamer pipeline ending in appsink, or a video file. read() -> (image or None, capture time s, index), or None at the end."""
    def __init__(self, source: str, width: int = ..., height: int = ..., fps: float = ...) -> None: ...
    def backend(self) -> str: ...
    def fps(self) -> float: ...
    def frame_count(self) -> int: ...
    def height(self) -> int: ...
    def is_open(self) -> bool: ...
    @property
    def kind(self) -> str: ...
    def read(self) -> object: ...
    def release(self) -> None: ...
    @property
    def source(self) -> str: ...
    def width(self) -> int: ...


class VideoWriter:
    """Writes BGR frames to a video file (MJPG in .avi by default)."""
    def __init__(self, path: str, fps: float, width: int, height: int, fourcc: str = ...) -> None: ...
    @property
    def frames_written(self) -> int: ...
    def is_open(self) -> bool: ...
    def release(self) -> None: ...
    def write(self, image: numpy.typing.ArrayLike) -> None: ...


def board_points(board: BoardOptions) -> numpy.typing.NDArray[Any]: ...

def calibrate_camera(views: list[BoardView], board: BoardOptions = ..., options: CalibrationOptions = ...) -> CalibrationResult:
    """Calibrate from found views (cv::calibrateCamera); per-view RMS and views to retake."""

def camera_preset(name: str) -> Camera: ...

def camera_preset_names() -> list[str]: ...

def colour_bgr(name: str) -> numpy.typing.NDArray[Any]: ...

def detect_corners(image: numpy.typing.ArrayLike, box: Box, camera: Camera, pad: PadModel, options: CornerOptions = ..., prior_corners: numpy.typing.ArrayLike = ..., attitude: numpy.typing.ArrayLike = ..., pose_options: numpy.typing.ArrayLike = ...) -> PadObservation:
    """Pad corners inside the box scaled by options.roi_scale. prior_corners (4 x 2, a tracked frame: the last frame's corners) are refined first and skip the outline search when they give the pad. attitude (Attitude, with pose_options' mount and attitude_sigma_deg; None: not known): an outline is kept only when estimate_pose takes it under that tilt, and when no candidate gives the pad the outlines the tilt predicts in the box are tried (options.attitude_yaw_steps; 0, the default: not tried). Bad input raises ValueError; no pad is found=False."""

def detect_corners_sharp(image: numpy.typing.ArrayLike, box: Box, camera: Camera, pad: PadModel, options: SharpOptions = ...) -> PadObservation:
    """Sharp et al.: threshold, 4-connected components, convexity corners, angle-sign labels. Same PadObservation as detect_corners. Bad input raises ValueError; no pad is found=False."""

def detect_marker(image: numpy.typing.ArrayLike, box: Box, camera: Camera, pad: PadModel, options: MarkerOptions = ..., prior_corners: numpy.typing.ArrayLike = ...) -> PadObservation:
    """The marker pad's four corners (TL TR BR BL as printed) inside the box scaled by options.roi_scale: decoded by OpenCV's aruco or libapriltag, each side refined as a straight line. Bad input raises ValueError; no marker of the pad's id is found=False."""

def detect_template(image: numpy.typing.ArrayLike, box: Box, camera: Camera, pad: PadModel, options: TemplateOptions = ..., prior_corners: numpy.typing.ArrayLike = ...) -> PadObservation:
    """match_template(...).obs: the pad's points for the pose stage."""

def distortion_max_radius2(camera: Camera) -> float:
    """Squared normalised radius where the camera's radial distortion stops growing (inf: never)."""

@overload
def estimate_pose(observation: PadObservation, camera: Camera, pad: PadModel, attitude: Attitude | None = ..., options: PoseOptions = ...) -> PoseEstimate: ...
@overload
def estimate_pose(image_points: numpy.typing.ArrayLike, model_points: numpy.typing.ArrayLike, camera: Camera, attitude: Attitude | None = ..., options: PoseOptions = ..., point_sigma_px: Optional[list[float]] = ..., noise_sigma_px: Optional[list[float]] = ..., noise_cov_px: numpy.typing.ArrayLike = ...) -> PoseEstimate: ...

def estimate_pose_sharp(observation: PadObservation, camera: Camera, pad: PadModel, attitude: Attitude | None = ..., options: PoseOptions = ..., max_reprojection_px: float = ...) -> PoseEstimate:
    """The slides' linear SVD pose, then the nonlinear refinement (PoseMethod.linear in options skips it); ok=False when the reprojection RMS exceeds max_reprojection_px."""

def euler_zyx(R: numpy.typing.ArrayLike) -> numpy.typing.NDArray[Any]:
    """(roll, pitch, yaw) radians of a rotation matrix."""

def expose(radiance: numpy.typing.ArrayLike, model: SensorModel, seed: int = ...) -> numpy.typing.NDArray[Any]:
    """The camera's frame of a scene: radiance (float32 H x W x 3, linear BGR) -> uint8 BGR through the PSF, motion blur, CFA, noise, demosaic, white balance, tone curve, YUV 4:2:0 and JPEG, in that order."""

def find_board_corners(image: numpy.typing.ArrayLike, board: BoardOptions = ...) -> BoardView:
    """Checkerboard inner corners, refined to sub-pixel (OpenCV findChessboardCorners + cornerSubPix)."""

def find_quads_sharp(image: numpy.typing.ArrayLike, box: Box, camera: Camera, light: bool, options: SharpOptions = ...) -> list:
    """Every convex quadrilateral region of one polarity (steps 1-3): a list of 4 x 2 corner arrays, pixels."""

def gaussian_blur(image: numpy.typing.ArrayLike, a: float, b: float = ...) -> numpy.typing.NDArray[Any]:
    """gaussian_blur(image, sigma_px)"""

def get_num_threads() -> int:
    """OpenCV's current thread count."""

def have_apriltag() -> bool:
    """Whether this build decodes AprilTag pads (libapriltag)."""

def imdecode(data: bytes) -> numpy.typing.NDArray[Any]: ...

def imencode(image: numpy.typing.ArrayLike, ext: str = ..., quality: int = ...) -> bytes: ...

def imread(path: str) -> numpy.typing.NDArray[Any]:
    """Read an image file as uint8 BGR (ValueError if unreadable)."""

def imwrite(path: str, image: numpy.typing.ArrayLike, quality: int = ...) -> None: ...

def iou(a: Box, b: Box) -> float: ...

def label_components_4(mask: numpy.typing.ArrayLike) -> tuple:
    """Two-pass 4-connected component labelling (union-find): (n, labels int32, 0 = background)."""

def letterbox(image: numpy.typing.ArrayLike, width: int, height: int) -> tuple:
    """YOLO letterbox: (image, scale, pad_x, pad_y)."""

def load_camera(path: str) -> Camera:
    """Read an OpenCV calibration YAML/XML."""

def load_pad(path: str) -> PadModel: ...

def make_marker_pad(kind: PadKind, dictionary: str, id: int, size_m: float) -> PadModel:
    """A marker pad: kind aruco (dictionary DICT_4X4_50 ...) or apriltag (family tag36h11 ...), its id and the side of its black square, m."""

def make_template_pad(image: numpy.typing.ArrayLike, width_m: float, height_m: float, image_path: str = ...) -> PadModel:
    """A template pad: the pad's image straight on (uint8 grey or BGR) covering width_m x height_m."""

def marker_dictionaries(kind: PadKind) -> list[str]: ...

def match_template(image: numpy.typing.ArrayLike, box: Box, camera: Camera, pad: PadModel, options: TemplateOptions = ..., prior_corners: numpy.typing.ArrayLike = ...) -> TemplateMatch:
    """The template pad aligned inside the box scaled by options.roi_scale: homography, correlation, and the observation (corners TL TR BR BL and the 9 pad points with 1-sigmas). Bad input raises ValueError."""

def motion_blur(image: numpy.typing.ArrayLike, a: float, b: float = ...) -> numpy.typing.NDArray[Any]:
    """motion_blur(image, length_px, angle_deg)"""

def order_clockwise(points: numpy.typing.ArrayLike) -> numpy.typing.NDArray[Any]: ...

def pad_artwork(pad: PadModel, px_per_cell: int = ...) -> PadArtwork:
    """What is printed: the pad straight on (BGR) and the extent it covers (m, centred on the pad); markers with one white cell of quiet zone."""

def pad_cam_from_attitude(attitude: Attitude, psi: float, R_body_cam: numpy.typing.ArrayLike) -> numpy.typing.NDArray[Any]: ...

def pad_kind_name(kind: PadKind) -> str: ...

def pad_preset(name: str) -> PadModel: ...

def pad_preset_names() -> list[str]: ...

def rectify_quad(photo: numpy.typing.ArrayLike, corners: numpy.typing.ArrayLike, width_px: int, height_px: int, camera: numpy.typing.ArrayLike = ...) -> numpy.typing.NDArray[Any]:
    """The pad straight on: the photo's quadrilateral corners (TL TR BR BL) mapped onto width_px x height_px; with the photo's camera, its lens distortion undone first."""

def resample_affine(src: numpy.ndarray, A: numpy.typing.ArrayLike, width: int, height: int, border: Border = ...) -> numpy.ndarray:
    """dst(v, u) = src(A @ (u, v, 1)), bilinear: A (2x3) maps destination pixels to source pixels."""

def resize(image: numpy.typing.ArrayLike, width: int, height: int) -> numpy.typing.NDArray[Any]: ...

def roi_from_box(box: Box, scale: float, width: int, height: int) -> Box: ...

def rotation_angle_deg(Ra: numpy.typing.ArrayLike, Rb: numpy.typing.ArrayLike) -> float: ...

def rotation_zyx(yaw: float, pitch: float, roll: float) -> numpy.typing.NDArray[Any]:
    """Rz(yaw) Ry(pitch) Rx(roll), radians."""

def save_calibration(result: CalibrationResult, board: BoardOptions, options: CalibrationOptions, path: str) -> None:
    """Write OpenCV calibration YAML (load_camera reads it)."""

def save_camera(camera: Camera, path: str) -> None: ...

def set_num_threads(n: int) -> None:
    """Threads OpenCV may use inside the core (cv::setNumThreads): 1 = run on the calling thread only, 0 or less = OpenCV's default, at most 256."""

def solve_pose_linear(normalised_points: numpy.typing.ArrayLike, model_points: numpy.typing.ArrayLike) -> PoseEstimate:
    """The slides' linear SVD pose (normalised coordinates)."""

def to_gray(image: numpy.typing.ArrayLike) -> numpy.typing.NDArray[Any]: ...

def tone_table(encoded: list[float]) -> ToneCurve:
    """A table tone curve: encoded levels (0-1) at evenly spaced linear values 0 .. 1, strictly increasing."""

def track_edges(image: numpy.typing.ArrayLike, camera: Camera, pad: PadModel, R_cam_pad: numpy.typing.ArrayLike, t_cam_pad: numpy.typing.ArrayLike, attitude: Attitude | None = ..., range: RangeReading | None = ..., options: EdgeTrackOptions = ..., pose_options: PoseOptions = ...) -> EdgeTrack:
    """Refines a predicted pose (R_cam_pad, t_cam_pad) of a quadrant pad, also partly out of view, by aligning its edges to the image, with the autopilot's attitude and a RangeReading as priors. Bad input raises ValueError; a pad not where predicted, or edges that do not fix the pose, is found=False with a reason."""

def version() -> str:
    """Library version string."""

def video_source_kind(source: str) -> str:
    """"device", "gstreamer" or "file" for a source string."""
