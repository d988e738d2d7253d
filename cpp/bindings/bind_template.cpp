#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/template.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;
using padpose::py_detail::to_array;

void bind_template(py::module_& m) {
    py::class_<TemplateOptions>(m, "TemplateOptions")
        .def(py::init<>())
        .def_readwrite("roi_scale", &TemplateOptions::roi_scale)
        .def_readwrite("max_work_px", &TemplateOptions::max_work_px)
        .def_readwrite("max_samples", &TemplateOptions::max_samples)
        .def_readwrite("iterations", &TemplateOptions::iterations)
        .def_readwrite("headings", &TemplateOptions::headings)
        .def_readwrite("features", &TemplateOptions::features)
        .def_readwrite("blur_sigma_px", &TemplateOptions::blur_sigma_px)
        .def_readwrite("min_ncc", &TemplateOptions::min_ncc)
        .def_readwrite("max_shift_px", &TemplateOptions::max_shift_px)
        .def_readwrite("motion_blur_px", &TemplateOptions::motion_blur_px)
        .def_readwrite("motion_blur_below_ncc", &TemplateOptions::motion_blur_below_ncc);
    py::class_<TemplateMatch>(m, "TemplateMatch")
        .def_readonly("obs", &TemplateMatch::obs)
        .def_property_readonly("H_norm_pad", [](const TemplateMatch& t) { return to_array(t.H_norm_pad); },
                               "pad (X, Y, 1), m -> normalised undistorted image coordinates")
        .def_readonly("ncc", &TemplateMatch::ncc)
        .def_readonly("gain", &TemplateMatch::gain)
        .def_readonly("offset", &TemplateMatch::offset)
        .def_readonly("residual_rms", &TemplateMatch::residual_rms)
        .def_readonly("samples", &TemplateMatch::samples)
        .def_readonly("start", &TemplateMatch::start);
    const auto prior_of = [](const py::handle& prior) {
        return prior.is_none() ? std::vector<cv::Point2d>{} : padpose::py_detail::points2_in(prior, "prior_corners");
    };
    m.def("match_template", [prior_of](const py::handle& img, const Box& box, const Camera& cam, const PadModel& pad,
                                       const TemplateOptions& opt, const py::handle& prior) {
        const cv::Mat mm = mat_view(img);
        const auto pc = prior_of(prior);
        py::gil_scoped_release nogil;
        return match_template(mm, box, cam, pad, opt, pc);
    }, py::arg("image"), py::arg("box"), py::arg("camera"), py::arg("pad"), py::arg("options") = TemplateOptions{},
       py::arg("prior_corners") = py::none(),
       "The template pad aligned inside the box scaled by options.roi_scale: homography, correlation, and the "
       "observation (corners TL TR BR BL and the 9 pad points with 1-sigmas). Bad input raises ValueError.");
    m.def("detect_template", [prior_of](const py::handle& img, const Box& box, const Camera& cam, const PadModel& pad,
                                        const TemplateOptions& opt, const py::handle& prior) {
        const cv::Mat mm = mat_view(img);
        const auto pc = prior_of(prior);
        py::gil_scoped_release nogil;
        return detect_template(mm, box, cam, pad, opt, pc);
    }, py::arg("image"), py::arg("box"), py::arg("camera"), py::arg("pad"), py::arg("options") = TemplateOptions{},
       py::arg("prior_corners") = py::none(), "match_template(...).obs: the pad's points for the pose stage.");
    m.def("rectify_quad", [](const py::handle& photo, const py::handle& corners, int w, int h, const py::handle& cam) {
        const cv::Mat mm = mat_view(photo, "photo");
        const auto c = padpose::py_detail::points2_in(corners, "corners");
        const bool with_cam = !cam.is_none();
        const Camera camera = with_cam ? cam.cast<Camera>() : Camera{};
        cv::Mat out;
        {
            py::gil_scoped_release nogil;
            out = with_cam ? rectify_quad(mm, c, w, h, camera) : rectify_quad(mm, c, w, h);
        }
        return to_array(out);
    }, py::arg("photo"), py::arg("corners"), py::arg("width_px"), py::arg("height_px"), py::arg("camera") = py::none(),
       "The pad straight on: the photo's quadrilateral corners (TL TR BR BL) mapped onto width_px x height_px; with "
       "the photo's camera, its lens distortion undone first.");
}
