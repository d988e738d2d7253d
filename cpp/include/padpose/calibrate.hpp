#pragma once
// Camera calibration from checkerboard views (the paper's section 3.3 step: OpenCV's chessboard
// corners refined to sub-pixel, then Zhang's method through cv::calibrateCamera).
// Board frame: origin at the first inner corner, x along the rows of inner corners, z = 0 on the
// board; units metres. Pixels as in camera.hpp (origin at the centre of the top-left pixel).
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "padpose/camera.hpp"

namespace padpose {

struct BoardOptions {
    int cols = 9;                 ///< inner corners per row (OpenCV's board_width), 3 to 100
    int rows = 6;                 ///< inner corners per column (board_height), 3 to 100
    double square_m = 0.025;      ///< side of one square, metres (at most 10)
    int subpix_window = 11;       ///< half-side of cornerSubPix's search window, px (OpenCV sample: 11), 1 to 100
    bool fast_check = true;       ///< reject views without a board quickly (CALIB_CB_FAST_CHECK)
};

/// Corners of one view. found = false with a reason when the whole board is not seen.
struct BoardView {
    bool found = false;
    std::string reason;
    std::vector<cv::Point2f> corners;   ///< cols*rows inner corners, row by row, sub-pixel, px
    int width = 0;                      ///< image size the corners belong to, px
    int height = 0;
};

/// Finds the board's inner corners in an 8-bit grey or BGR image and refines them to sub-pixel.
/// Throws std::invalid_argument for an empty image or a board outside BoardOptions' ranges.
BoardView find_board_corners(const cv::Mat& img, const BoardOptions& board = {});

/// The model points of the board (z = 0), row by row, metres.
std::vector<cv::Point3f> board_points(const BoardOptions& board);

struct CalibrationOptions {
    bool fix_aspect_ratio = false;   ///< keep fx / fy = aspect_ratio (CALIB_FIX_ASPECT_RATIO; OpenCV sample -a)
    double aspect_ratio = 1.0;       ///< fx / fy when fixed
    bool zero_tangent = false;       ///< p1 = p2 = 0 (CALIB_ZERO_TANGENT_DIST)
    bool fix_principal_point = false;///< cx, cy at the image centre (CALIB_FIX_PRINCIPAL_POINT)
    bool fix_k3 = false;             ///< k3 = 0 (CALIB_FIX_K3); wise for narrow lenses and few views
    double retake_factor = 2.0;      ///< flag a view whose RMS exceeds this times the median view RMS
    double retake_px = 1.0;          ///< ... and exceeds this absolute RMS, px
};

struct CalibrationResult {
    Camera camera;                           ///< intrinsics and distortion (k1 k2 p1 p2 k3)
    double rms_px = 0.0;                     ///< RMS reprojection error over all corners, px
    std::vector<double> per_view_rms_px;     ///< RMS per view, px (OpenCV's per_view_reprojection_errors)
    std::vector<bool> retake;                ///< views to retake (see retake_factor / retake_px)
    std::vector<cv::Vec3d> rvecs;            ///< board-to-camera rotation per view (Rodrigues)
    std::vector<cv::Vec3d> tvecs;            ///< board origin in the camera frame per view, metres
    int n_views = 0;
    int n_points = 0;
};

/// Calibrates from the corners of several views of one board (all views the same image size).
/// Needs at least 3 found views; throws std::invalid_argument otherwise or when the views differ
/// in size or corner count.
CalibrationResult calibrate_camera(const std::vector<BoardView>& views, const BoardOptions& board = {},
                                   const CalibrationOptions& opt = {});

/// Writes the result as OpenCV FileStorage YAML in the layout OpenCV's calibration sample writes
/// (image_width, image_height, camera_matrix, distortion_coefficients, avg_reprojection_error,
/// per_view_reprojection_errors, board and flags), which load_camera() reads back.
void save_calibration(const CalibrationResult& result, const BoardOptions& board,
                      const CalibrationOptions& opt, const std::string& path);

}  // namespace padpose
