"""ChArUco calibration board: its definition, its image (to print, or as a simulator texture), and its detection and
pose in a camera's colour image (OpenCV ``cv2.aruco``).

Board frame (metres): origin at the centre of the chessboard on the printed surface, x to the right and y down as
printed (the columns and rows of :meth:`CharucoBoardSpec.image`), z into the board (OpenCV's convention: for a
camera looking at the printed face, z points away from the camera).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cache, cached_property

import cv2
import numpy as np

from .calibration import pose_matrix
from .errors import CalibrationError


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board: ``squares_x`` x ``squares_y`` chessboard squares of ``square_length_m``, an ArUco marker of
    ``marker_length_m`` in every white square, markers from the OpenCV predefined ``dictionary``.

    The default (6 x 4 squares of 45 mm, 270 x 180 mm) fits an A4 sheet. Lengths are the *printed* ones: measure a
    square with a calliper after printing and give that length (and the marker length scaled alike).
    """

    squares_x: int = 6
    squares_y: int = 4
    square_length_m: float = 0.045
    marker_length_m: float = 0.034
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self):
        if self.squares_x < 3 or self.squares_y < 3:
            raise CalibrationError(f"a ChArUco board needs >= 3 x 3 squares, got {self.squares_x} x {self.squares_y}")
        if not 0 < self.marker_length_m < self.square_length_m:
            raise CalibrationError(f"marker length {self.marker_length_m} m must be positive and smaller than the "
                                   f"square length {self.square_length_m} m")
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise CalibrationError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50, DICT_5X5_100)")
        markers = self.squares_x * self.squares_y // 2
        available = len(self.cv2_dictionary.bytesList)
        if markers > available:
            raise CalibrationError(f"{self.squares_x} x {self.squares_y} squares need {markers} markers, "
                                   f"{self.dictionary} has {available}: use a larger dictionary")

    @property
    def size_m(self) -> tuple[float, float]:
        """``(width, height)`` of the chessboard in metres (without the white margin of a print)."""
        return self.squares_x * self.square_length_m, self.squares_y * self.square_length_m

    @cached_property
    def cv2_dictionary(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    @cached_property
    def cv2_board(self) -> cv2.aruco.CharucoBoard:
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length_m, self.marker_length_m,
                                      self.cv2_dictionary)

    @cached_property
    def corners_in_board(self) -> np.ndarray:
        """((squares_x - 1) * (squares_y - 1), 3) inner chessboard corners in the board frame, indexed by ChArUco
        corner id."""
        width, height = self.size_m
        return self.cv2_board.getChessboardCorners().astype(np.float64) - [width / 2, height / 2, 0.0]

    def image(self, pixels_per_square: int, margin_px: int = 0) -> np.ndarray:
        """(H, W) uint8 board image, ``H = squares_y * pixels_per_square + 2 margin_px`` (W alike); the chessboard
        fills it up to a white margin of ``margin_px`` pixels on every side."""
        width = self.squares_x * pixels_per_square + 2 * margin_px
        height = self.squares_y * pixels_per_square + 2 * margin_px
        return self.cv2_board.generateImage((width, height), marginSize=margin_px)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class BoardDetection:
    """The board seen in one image: ``cam_T_board`` (4, 4) board frame -> OpenCV camera axes (metres), how many
    ChArUco corners it was fitted to and their rms reprojection error in pixels."""

    cam_T_board: np.ndarray  # noqa: N815  (a_T_b: frame b in frame a)
    num_corners: int
    reprojection_error_px: float


@cache
def charuco_corner_shift_px() -> float:
    """The systematic shift (px, the same in x and y) of ``CharucoDetector``'s corners in the installed OpenCV: +0.5
    in 4.13 (OpenCV issue 25539: its sub-pixel refinement adds half a pixel), 0 where that is fixed. Measured once
    on an ideal board image, whose corners are known exactly, and rounded to a multiple of 0.5 px."""
    board = CharucoBoardSpec()
    pixels_per_square, margin_px = 40, 20
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.cv2_board).detectBoard(board.image(pixels_per_square,
                                                                                             margin_px))
    exact = board.cv2_board.getChessboardCorners()[ids.ravel(), :2] / board.square_length_m * pixels_per_square
    shift = float((corners.reshape(-1, 2) - (exact + margin_px - 0.5)).mean())
    return round(2 * shift) / 2


def detect_board(rgb: np.ndarray, intrinsics: np.ndarray, board: CharucoBoardSpec,
                 min_corners: int = 6) -> BoardDetection | None:
    """Find ``board`` in ``rgb`` (H, W, 3) uint8 and estimate its pose from the pinhole ``intrinsics`` (3, 3) of
    that image. Lens distortion is not modelled (the camera boundary gives ``K`` only; the simulator has none).

    ChArUco corners are interpolated from the detected markers and refined to sub-pixel (less OpenCV's systematic
    shift, :func:`charuco_corner_shift_px`); the pose is IPPE's planar solution refined by Levenberg-Marquardt.
    Returns None when fewer than ``min_corners`` corners are found or they lie on one line (no unique pose).
    """
    k = np.asarray(intrinsics, dtype=np.float64)
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    params = cv2.aruco.CharucoParameters()
    params.cameraMatrix = k
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board.cv2_board, params).detectBoard(gray)
    if ids is None or len(ids) < max(min_corners, 4):
        return None
    image_points = corners.reshape(-1, 2).astype(np.float64) - charuco_corner_shift_px()
    object_points = board.corners_in_board[ids.ravel()]
    centred = object_points[:, :2] - object_points[:, :2].mean(0)
    minor_axis_std = np.linalg.svd(centred, compute_uv=False)[1] / np.sqrt(len(centred))
    if minor_axis_std < 0.25 * board.square_length_m:  # all corners on (nearly) one line
        return None
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, k, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(object_points, image_points, k, None, rvec, tvec)
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, k, None)
    error = float(np.sqrt(((projected.reshape(-1, 2) - image_points) ** 2).sum(1).mean()))
    return BoardDetection(pose_matrix(tvec.ravel(), cv2.Rodrigues(rvec)[0]), len(ids), error)


def write_board_png(board: CharucoBoardSpec, path, dpi: int = 300, margin_m: float = 0.01) -> tuple[float, float]:
    """Write ``board`` with a white margin of ``margin_m`` as a PNG to print at ``dpi`` (stored in the file, so
    printing at 100 % gives the board's size); returns the printed ``(width, height)`` in metres."""
    from PIL import Image

    pixels_per_square = round(board.square_length_m / 0.0254 * dpi)
    margin_px = round(margin_m / 0.0254 * dpi)
    image = board.image(pixels_per_square, margin_px)
    Image.fromarray(image).save(path, dpi=(dpi, dpi))
    return image.shape[1] / dpi * 0.0254, image.shape[0] / dpi * 0.0254
