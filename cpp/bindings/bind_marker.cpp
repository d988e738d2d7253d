#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/marker.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;

void bind_marker(py::module_& m) {
    py::class_<MarkerOptions>(m, "MarkerOptions")
        .def(py::init<>())
        .def_readwrite("roi_scale", &MarkerOptions::roi_scale)
        .def_readwrite("refine_edges", &MarkerOptions::refine_edges)
        .def_readwrite("min_decode_px", &MarkerOptions::min_decode_px)
        .def_readwrite("max_edge_rms_px", &MarkerOptions::max_edge_rms_px)
        .def_readwrite("max_refine_shift_cells", &MarkerOptions::max_refine_shift_cells);
    m.def("detect_marker", [](const py::handle& img, const Box& box, const Camera& cam, const PadModel& pad,
                              const MarkerOptions& opt, const py::handle& prior) {
        const cv::Mat mm = mat_view(img);
        const std::vector<cv::Point2d> pc =
            prior.is_none() ? std::vector<cv::Point2d>{} : padpose::py_detail::points2_in(prior, "prior_corners");
        py::gil_scoped_release nogil;
        return detect_marker(mm, box, cam, pad, opt, pc);
    }, py::arg("image"), py::arg("box"), py::arg("camera"), py::arg("pad"), py::arg("options") = MarkerOptions{},
       py::arg("prior_corners") = py::none(),
       "The marker pad's four corners (TL TR BR BL as printed) inside the box scaled by options.roi_scale: decoded by "
       "OpenCV's aruco or libapriltag, each side refined as a straight line. Bad input raises ValueError; no marker of "
       "the pad's id is found=False.");
    m.def("have_apriltag", &have_apriltag, "Whether this build decodes AprilTag pads (libapriltag).");
    m.def("marker_dictionaries", &marker_dictionaries, py::arg("kind"));
}
