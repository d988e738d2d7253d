// Bindings for checkerboard calibration: type conversion only.
#include <cstring>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/calibrate.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;

void bind_calibrate(py::module_& m) {
    py::class_<BoardOptions>(m, "BoardOptions", "Checkerboard: inner corners per row/column, square size (m).")
        .def(py::init([](int cols, int rows, double square_m, int subpix_window, bool fast_check) {
                 BoardOptions b;
                 b.cols = cols; b.rows = rows; b.square_m = square_m; b.subpix_window = subpix_window;
                 b.fast_check = fast_check;
                 return b;
             }),
             py::arg("cols") = 9, py::arg("rows") = 6, py::arg("square_m") = 0.025, py::arg("subpix_window") = 11,
             py::arg("fast_check") = true)
        .def_readwrite("cols", &BoardOptions::cols)
        .def_readwrite("rows", &BoardOptions::rows)
        .def_readwrite("square_m", &BoardOptions::square_m)
        .def_readwrite("subpix_window", &BoardOptions::subpix_window)
        .def_readwrite("fast_check", &BoardOptions::fast_check);

    py::class_<BoardView>(m, "BoardView", "Inner corners of one checkerboard view (found, reason, corners Nx2 px).")
        .def(py::init<>())
        .def_readonly("found", &BoardView::found)
        .def_readonly("reason", &BoardView::reason)
        .def_readonly("width", &BoardView::width)
        .def_readonly("height", &BoardView::height)
        .def_property_readonly("corners", [](const BoardView& v) {
            py::array_t<double> out({static_cast<py::ssize_t>(v.corners.size()), static_cast<py::ssize_t>(2)});
            auto r = out.mutable_unchecked<2>();
            for (size_t i = 0; i < v.corners.size(); ++i) {
                r(static_cast<py::ssize_t>(i), 0) = v.corners[i].x;
                r(static_cast<py::ssize_t>(i), 1) = v.corners[i].y;
            }
            return out;
        });

    m.def("find_board_corners", [](const py::handle& img, const BoardOptions& board) {
        const cv::Mat im = mat_view(img);
        py::gil_scoped_release nogil;
        return find_board_corners(im, board);
    }, py::arg("image"), py::arg("board") = BoardOptions{},
       "Checkerboard inner corners, refined to sub-pixel (OpenCV findChessboardCorners + cornerSubPix).");
    m.def("board_points", [](const BoardOptions& b) {
        const auto p = board_points(b);
        py::array_t<double> out({static_cast<py::ssize_t>(p.size()), static_cast<py::ssize_t>(3)});
        auto r = out.mutable_unchecked<2>();
        for (size_t i = 0; i < p.size(); ++i) {
            r(static_cast<py::ssize_t>(i), 0) = p[i].x;
            r(static_cast<py::ssize_t>(i), 1) = p[i].y;
            r(static_cast<py::ssize_t>(i), 2) = p[i].z;
        }
        return out;
    }, py::arg("board"));

    py::class_<CalibrationOptions>(m, "CalibrationOptions", "What calibrate_camera holds fixed, and when a view is flagged to retake.")
        .def(py::init<>())
        .def_readwrite("fix_aspect_ratio", &CalibrationOptions::fix_aspect_ratio)
        .def_readwrite("aspect_ratio", &CalibrationOptions::aspect_ratio)
        .def_readwrite("zero_tangent", &CalibrationOptions::zero_tangent)
        .def_readwrite("fix_principal_point", &CalibrationOptions::fix_principal_point)
        .def_readwrite("fix_k3", &CalibrationOptions::fix_k3)
        .def_readwrite("retake_factor", &CalibrationOptions::retake_factor)
        .def_readwrite("retake_px", &CalibrationOptions::retake_px);

    py::class_<CalibrationResult>(m, "CalibrationResult")
        .def_readonly("camera", &CalibrationResult::camera)
        .def_readonly("rms_px", &CalibrationResult::rms_px)
        .def_readonly("per_view_rms_px", &CalibrationResult::per_view_rms_px)
        .def_readonly("retake", &CalibrationResult::retake)
        .def_readonly("n_views", &CalibrationResult::n_views)
        .def_readonly("n_points", &CalibrationResult::n_points)
        .def_property_readonly("rvecs", [](const CalibrationResult& r) {
            std::vector<std::array<double, 3>> v;
            for (const auto& x : r.rvecs) v.push_back({x[0], x[1], x[2]});
            return v;
        })
        .def_property_readonly("tvecs", [](const CalibrationResult& r) {
            std::vector<std::array<double, 3>> v;
            for (const auto& x : r.tvecs) v.push_back({x[0], x[1], x[2]});
            return v;
        });

    m.def("calibrate_camera", [](const std::vector<BoardView>& views, const BoardOptions& board,
                                 const CalibrationOptions& opt) {
        py::gil_scoped_release nogil;
        return calibrate_camera(views, board, opt);
    }, py::arg("views"), py::arg("board") = BoardOptions{}, py::arg("options") = CalibrationOptions{},
       "Calibrate from found views (cv::calibrateCamera); per-view RMS and views to retake.");
    m.def("save_calibration", &save_calibration, py::arg("result"), py::arg("board"), py::arg("options"), py::arg("path"),
          "Write OpenCV calibration YAML (load_camera reads it).");
}
