// Checkerboard calibration (paper 3.3), following OpenCV's samples/cpp/calibration.cpp: chessboard
// corners with adaptive threshold and normalisation, cornerSubPix(11x11, 30 iterations / 0.1 px),
// cv::calibrateCamera, and the per-view RMS computed by reprojecting each view's corners.
#include "padpose/calibrate.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace padpose {
namespace detail {

static void check_board(const BoardOptions& b) {
    if (b.cols < 3 || b.rows < 3 || b.cols > 100 || b.rows > 100)  // (findChessboardCorners needs 3 or more)
        throw std::invalid_argument("board: need 3 to 100 inner corners a row and a column, got " + std::to_string(b.cols) +
                                    "x" + std::to_string(b.rows));
    if (!(b.square_m > 0 && b.square_m <= 10))
        throw std::invalid_argument("board: square size must be a positive number of metres, at most 10");
    if (b.subpix_window < 1 || b.subpix_window > 100) throw std::invalid_argument("board: subpix_window must be within 1 and 100");
}

}  // namespace detail

std::vector<cv::Point3f> board_points(const BoardOptions& board) {
    detail::check_board(board);
    std::vector<cv::Point3f> pts;
    pts.reserve(static_cast<size_t>(board.cols * board.rows));
    for (int r = 0; r < board.rows; ++r)
        for (int c = 0; c < board.cols; ++c)
            pts.emplace_back(static_cast<float>(c * board.square_m), static_cast<float>(r * board.square_m), 0.f);
    return pts;
}

BoardView find_board_corners(const cv::Mat& img, const BoardOptions& board) {
    detail::check_board(board);
    if (img.empty()) throw std::invalid_argument("find_board_corners: empty image");
    if (img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3))
        throw std::invalid_argument("find_board_corners: need an 8-bit grey or BGR image");
    cv::Mat grey;
    if (img.channels() == 3)
        cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
    else
        grey = img;

    BoardView v;
    v.width = img.cols;
    v.height = img.rows;
    // Step 1: the whole board's inner corners, to the pixel.
    int flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
    if (board.fast_check) flags |= cv::CALIB_CB_FAST_CHECK;
    const cv::Size pattern(board.cols, board.rows);
    // cornerSubPix needs its window to fit the image (2 w + 5 <= the side): a smaller image gets a smaller window.
    const int win = std::min(board.subpix_window, (std::min(grey.cols, grey.rows) - 5) / 2);
    try {
        if (win < 1 || !cv::findChessboardCorners(grey, pattern, v.corners, flags)) {
            v.corners.clear();
            v.reason = "board of " + std::to_string(board.cols) + "x" + std::to_string(board.rows) +
                       " inner corners not found";
            return v;
        }
        // Step 2: sub-pixel refinement.
        cv::cornerSubPix(grey, v.corners, cv::Size(win, win), cv::Size(-1, -1),
                         cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 30, 0.1));
    } catch (const cv::Exception& e) {
        throw std::invalid_argument("find_board_corners: " + e.err);
    }
    v.found = true;
    return v;
}

CalibrationResult calibrate_camera(const std::vector<BoardView>& views, const BoardOptions& board,
                                   const CalibrationOptions& opt) {
    detail::check_board(board);
    const size_t n_corners = static_cast<size_t>(board.cols * board.rows);
    std::vector<std::vector<cv::Point2f>> image_points;
    int width = 0, height = 0;
    for (const auto& v : views) {
        if (!v.found) continue;
        if (v.corners.size() != n_corners)
            throw std::invalid_argument("calibrate_camera: a view has " + std::to_string(v.corners.size()) +
                                        " corners, the board has " + std::to_string(n_corners));
        if (width == 0) {
            width = v.width;
            height = v.height;
        } else if (v.width != width || v.height != height) {
            throw std::invalid_argument("calibrate_camera: views differ in image size (" + std::to_string(width) +
                                        "x" + std::to_string(height) + " vs " + std::to_string(v.width) + "x" +
                                        std::to_string(v.height) + ")");
        }
        image_points.push_back(v.corners);
    }
    if (image_points.size() < 3)
        throw std::invalid_argument("calibrate_camera: need at least 3 views with the board found, got " +
                                    std::to_string(image_points.size()));
    if (width <= 0 || height <= 0) throw std::invalid_argument("calibrate_camera: views carry no image size");
    if (opt.fix_aspect_ratio && !(opt.aspect_ratio >= 0.5 && opt.aspect_ratio <= 2))
        throw std::invalid_argument("calibrate_camera: aspect_ratio must be within 0.5 and 2");

    const std::vector<std::vector<cv::Point3f>> object_points(image_points.size(), board_points(board));

    // Step 1: calibrate (Zhang's method with Levenberg-Marquardt refinement inside OpenCV).
    int flags = 0;
    cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
    if (opt.fix_aspect_ratio) {
        flags |= cv::CALIB_FIX_ASPECT_RATIO;
        K.at<double>(0, 0) = opt.aspect_ratio;
    }
    if (opt.zero_tangent) flags |= cv::CALIB_ZERO_TANGENT_DIST;
    if (opt.fix_principal_point) flags |= cv::CALIB_FIX_PRINCIPAL_POINT;
    if (opt.fix_k3) flags |= cv::CALIB_FIX_K3;
    cv::Mat dist = cv::Mat::zeros(5, 1, CV_64F);
    std::vector<cv::Mat> rvecs, tvecs;
    const double rms = cv::calibrateCamera(object_points, image_points, cv::Size(width, height), K, dist, rvecs,
                                           tvecs, flags);

    CalibrationResult res;
    res.rms_px = rms;
    res.n_views = static_cast<int>(image_points.size());
    res.camera.fx = K.at<double>(0, 0);
    res.camera.fy = K.at<double>(1, 1);
    res.camera.cx = K.at<double>(0, 2);
    res.camera.cy = K.at<double>(1, 2);
    for (int i = 0; i < 5; ++i) res.camera.dist[static_cast<size_t>(i)] = dist.at<double>(i);
    res.camera.width = width;
    res.camera.height = height;
    res.camera.name = "calibrated";

    // Step 2: per-view RMS by reprojection (as OpenCV's sample reports it).
    for (size_t i = 0; i < image_points.size(); ++i) {
        std::vector<cv::Point2f> proj;
        cv::projectPoints(object_points[i], rvecs[i], tvecs[i], K, dist, proj);
        double sq = 0.0;
        for (size_t j = 0; j < proj.size(); ++j) {
            const cv::Point2f d = proj[j] - image_points[i][j];
            sq += static_cast<double>(d.x) * d.x + static_cast<double>(d.y) * d.y;
        }
        res.n_points += static_cast<int>(proj.size());
        res.per_view_rms_px.push_back(std::sqrt(sq / static_cast<double>(proj.size())));
        res.rvecs.emplace_back(rvecs[i].at<double>(0), rvecs[i].at<double>(1), rvecs[i].at<double>(2));
        res.tvecs.emplace_back(tvecs[i].at<double>(0), tvecs[i].at<double>(1), tvecs[i].at<double>(2));
    }

    // Step 3: views to retake: far above the typical view and above an absolute floor.
    std::vector<double> sorted = res.per_view_rms_px;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2), sorted.end());
    const double median = sorted[sorted.size() / 2];
    for (double e : res.per_view_rms_px) res.retake.push_back(e > opt.retake_factor * median && e > opt.retake_px);
    return res;
}

void save_calibration(const CalibrationResult& r, const BoardOptions& board, const CalibrationOptions& opt,
                      const std::string& path) {
    cv::FileStorage fs;
    try {
        fs.open(path, cv::FileStorage::WRITE);
    } catch (const cv::Exception&) {
    }
    if (!fs.isOpened()) throw std::invalid_argument("save_calibration: cannot write " + path);
    const Camera& c = r.camera;
    fs << "nframes" << r.n_views;
    fs << "image_width" << c.width;
    fs << "image_height" << c.height;
    fs << "board_width" << board.cols;
    fs << "board_height" << board.rows;
    fs << "square_size" << board.square_m;
    if (opt.fix_aspect_ratio) fs << "aspectRatio" << opt.aspect_ratio;
    int flags = 0;
    if (opt.fix_aspect_ratio) flags |= cv::CALIB_FIX_ASPECT_RATIO;
    if (opt.zero_tangent) flags |= cv::CALIB_ZERO_TANGENT_DIST;
    if (opt.fix_principal_point) flags |= cv::CALIB_FIX_PRINCIPAL_POINT;
    if (opt.fix_k3) flags |= cv::CALIB_FIX_K3;
    fs << "flags" << flags;
    const cv::Mat K = (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
    fs << "camera_matrix" << K;
    cv::Mat dist(5, 1, CV_64F);
    for (int i = 0; i < 5; ++i) dist.at<double>(i) = c.dist[static_cast<size_t>(i)];
    fs << "distortion_coefficients" << dist;
    fs << "avg_reprojection_error" << r.rms_px;
    fs << "per_view_reprojection_errors" << cv::Mat(r.per_view_rms_px, true);
    cv::Mat ext(static_cast<int>(r.rvecs.size()), 6, CV_64F);
    for (int i = 0; i < ext.rows; ++i)
        for (int k = 0; k < 3; ++k) {
            ext.at<double>(i, k) = r.rvecs[static_cast<size_t>(i)][k];
            ext.at<double>(i, 3 + k) = r.tvecs[static_cast<size_t>(i)][k];
        }
    fs << "extrinsic_parameters" << ext;
}

}  // namespace padpose
