// The Python module padpose._core: only the list of binding functions.
#include <opencv2/core/utils/logger.hpp>
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_core(py::module_& m);
void bind_corners(py::module_& m);
void bind_pose(py::module_& m);
void bind_calibrate(py::module_& m);
void bind_video(py::module_& m);
void bind_sharp(py::module_& m);
void bind_sensor(py::module_& m);
void bind_threads(py::module_& m);
void bind_plane(py::module_& m);
void bind_edgetrack(py::module_& m);
void bind_marker(py::module_& m);
void bind_template(py::module_& m);

PYBIND11_MODULE(_core, m) {
    m.doc() = "padpose C++ core: image I/O, ROI, pad corners, camera pose";
    // Errors reach Python as exceptions with their reason; OpenCV's own log lines would only repeat them.
    cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
    bind_core(m);
    bind_corners(m);
    bind_pose(m);
    bind_calibrate(m);
    bind_video(m);
    bind_sharp(m);
    bind_sensor(m);
    bind_threads(m);
    bind_plane(m);
    bind_edgetrack(m);
    bind_marker(m);
    bind_template(m);
}
