"""The ChArUco board: its frame, detection and pose in a synthetic pinhole image, the printable PNG."""

import cv2
import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from lerobot_hep.real.board import CharucoBoardSpec, detect_board, write_board_png
from lerobot_hep.real.errors import CalibrationError

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
SIZE = (480, 640)  # (H, W)


def photograph(board: CharucoBoardSpec, cam_t_board: np.ndarray, pixels_per_square: int = 80) -> np.ndarray:
    """(H, W, 3) uint8 pinhole image (``K``) of ``board`` (printed with a white margin of half a square) at
    ``cam_t_board`` (4, 4) in front of a grey background."""
    margin_px = pixels_per_square // 2
    texture = board.image(pixels_per_square, margin_px)
    width, height = board.size_m
    # board frame (x, y, 1) -> texture pixel (pixel centres at integer coordinates)
    scale = pixels_per_square / board.square_length_m
    board_to_texture = np.array([[scale, 0.0, scale * width / 2 + margin_px - 0.5],
                                 [0.0, scale, scale * height / 2 + margin_px - 0.5], [0.0, 0.0, 1.0]])
    board_to_image = K @ cam_t_board[:3][:, [0, 1, 3]]
    homography = board_to_image @ np.linalg.inv(board_to_texture)
    gray = cv2.warpPerspective(texture, homography, SIZE[::-1], flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=110)
    return np.repeat(gray[..., None], 3, axis=2)


def pose(rotvec, t) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = t
    return out


@pytest.mark.parametrize("rotvec", [[0.0, 0.0, 0.0], [0.5, -0.3, 0.2], [-0.2, 0.6, 2.5]])
def test_detect_board_recovers_the_pose_in_a_pinhole_image(rotvec):
    board = CharucoBoardSpec()
    truth = pose(rotvec, [0.03, -0.02, 0.6])
    found = detect_board(photograph(board, truth), K, board)
    assert found is not None and found.num_corners == (board.squares_x - 1) * (board.squares_y - 1)
    assert found.reprojection_error_px < 0.2
    error = np.linalg.inv(truth) @ found.cam_T_board
    assert np.linalg.norm(error[:3, 3]) < 0.0005  # board centre within 0.5 mm at 0.6 m (1 mm with a 0.5 px shift)
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(error[:3, :3]).as_rotvec())) < 0.2


def test_board_frame_is_the_centre_with_x_right_y_down_z_into_the_board():
    board = CharucoBoardSpec()
    corners = board.corners_in_board
    np.testing.assert_allclose(corners.mean(0), 0.0, atol=1e-8)  # OpenCV stores float32
    np.testing.assert_allclose(corners[1] - corners[0], [board.square_length_m, 0, 0], atol=1e-8)  # ids along x
    np.testing.assert_allclose(corners[board.squares_x - 1] - corners[0], [0, board.square_length_m, 0], atol=1e-8)
    # facing the camera upright (board x = camera x, y = camera y): z points away from the camera
    found = detect_board(photograph(board, pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.5])), K, board)
    np.testing.assert_allclose(found.cam_T_board[:3, :3], np.eye(3), atol=3e-3)


def test_no_board_too_few_corners_or_one_row_of_corners_give_none():
    board = CharucoBoardSpec()
    assert detect_board(np.full((*SIZE, 3), 128, np.uint8), K, board) is None
    image = photograph(board, pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.6]))
    assert detect_board(image, K, board, min_corners=16) is None  # the board has 15 inner corners
    assert detect_board(image, K, CharucoBoardSpec(dictionary="DICT_5X5_50")) is None  # another dictionary
    # only the two middle rows of squares visible: their 5 corners lie on one line, no unique pose
    half_rows = K[1, 1] * board.square_length_m / 0.6
    image[: int(K[1, 2] - half_rows) + 1] = 110
    image[int(K[1, 2] + half_rows):] = 110
    assert detect_board(image, K, board, min_corners=4) is None


def test_board_spec_validation():
    with pytest.raises(CalibrationError, match="smaller than the square"):
        CharucoBoardSpec(marker_length_m=0.05)
    with pytest.raises(CalibrationError, match="unknown ArUco dictionary"):
        CharucoBoardSpec(dictionary="DICT_4X4")
    with pytest.raises(CalibrationError, match="larger dictionary"):
        CharucoBoardSpec(squares_x=12, squares_y=10, dictionary="DICT_4X4_50")


def test_printable_png_has_the_board_size_at_its_dpi(tmp_path):
    board = CharucoBoardSpec()
    width, height = write_board_png(board, tmp_path / "board.png", dpi=200, margin_m=0.01)
    image = Image.open(tmp_path / "board.png")
    assert image.info["dpi"] == pytest.approx((200, 200), abs=0.01)
    assert (image.width / 200 * 0.0254, image.height / 200 * 0.0254) == pytest.approx((width, height))
    assert width == pytest.approx(0.27 + 0.02, abs=0.0005) and height == pytest.approx(0.18 + 0.02, abs=0.0005)
    found = detect_board(np.repeat(np.asarray(image)[..., None], 3, 2), K, board)
    assert found is not None and found.num_corners == 15  # the print itself is a detectable board
