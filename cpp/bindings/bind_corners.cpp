#include <optional>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/corners.hpp"
#include "padpose/pose_options.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;
using padpose::py_detail::to_array;

void bind_corners(py::module_& m) {
    py::enum_<CornerMethod>(m, "CornerMethod")
        .value("lines", CornerMethod::Lines)
        .value("paper", CornerMethod::Paper)
        .value("sharp", CornerMethod::Sharp);

    py::class_<SharpOptions>(m, "SharpOptions", "Options of the Sharp method (CornerOptions.sharp, detect_corners_sharp; units on each member in corners.hpp).")
        .def(py::init<>())
        .def_readwrite("roi_scale", &SharpOptions::roi_scale)
        .def_readwrite("light_pct", &SharpOptions::light_pct)
        .def_readwrite("dark_pct", &SharpOptions::dark_pct)
        .def_readwrite("hist_tail", &SharpOptions::hist_tail)
        .def_readwrite("min_area_px", &SharpOptions::min_area_px)
        .def_readwrite("max_side_dev_px", &SharpOptions::max_side_dev_px)
        .def_readwrite("subpixel", &SharpOptions::subpixel)
        .def_readwrite("edge_radius_px", &SharpOptions::edge_radius_px)
        .def_readwrite("min_contrast", &SharpOptions::min_contrast)
        .def_readwrite("refine_iterations", &SharpOptions::refine_iterations)
        .def_readwrite("min_box_iou", &SharpOptions::min_box_iou);


    py::class_<CornerOptions>(m, "CornerOptions")
        .def(py::init<>())
        .def_readwrite("method", &CornerOptions::method)
        .def_readwrite("roi_scale", &CornerOptions::roi_scale)
        .def_readwrite("hough_keep", &CornerOptions::hough_keep)
        .def_readwrite("subpixel", &CornerOptions::subpixel)
        .def_readwrite("label", &CornerOptions::label)
        .def_readwrite("inner_points", &CornerOptions::inner_points)
        .def_readwrite("work_max_px", &CornerOptions::work_max_px)
        .def_readwrite("max_edge_rms_px", &CornerOptions::max_edge_rms_px)
        .def_readwrite("max_colour_spread", &CornerOptions::max_colour_spread)
        .def_readwrite("edge_chroma_weight", &CornerOptions::edge_chroma_weight)
        .def_readwrite("edge_chroma_reach_px", &CornerOptions::edge_chroma_reach_px)
        .def_readwrite("max_side_kink_px", &CornerOptions::max_side_kink_px)
        .def_readwrite("rebuild_corner_px", &CornerOptions::rebuild_corner_px)
        .def_readwrite("rebuild_corner_ratio", &CornerOptions::rebuild_corner_ratio)
        .def_readwrite("rebuild_rms_floor_px", &CornerOptions::rebuild_rms_floor_px)
        .def_readwrite("attitude_yaw_steps", &CornerOptions::attitude_yaw_steps)
        .def_readwrite("edge_noise_gain", &CornerOptions::edge_noise_gain)
        .def_readwrite("edge_noise_corr_px", &CornerOptions::edge_noise_corr_px)
        .def_readwrite("edge_bias_px", &CornerOptions::edge_bias_px)
        .def_readwrite("inner_bias_frac", &CornerOptions::inner_bias_frac)
        .def_readwrite("edge_bias_per_rms", &CornerOptions::edge_bias_per_rms)
        .def_readwrite("line_error_shared", &CornerOptions::line_error_shared)
        .def_readwrite("edge_bias_len_px", &CornerOptions::edge_bias_len_px)
        .def_readwrite("refine_iterations", &CornerOptions::refine_iterations)
        .def_readwrite("min_label_margin", &CornerOptions::min_label_margin)
        .def_readwrite("sharp", &CornerOptions::sharp);

    py::class_<PadObservation>(m, "PadObservation")
        .def(py::init<>())
        .def_readonly("found", &PadObservation::found)
        .def_readonly("method", &PadObservation::method)
        .def_readonly("reason", &PadObservation::reason)
        .def_readonly("bbox", &PadObservation::bbox)
        .def_readonly("roi", &PadObservation::roi)
        .def_property_readonly("corners", [](const PadObservation& o) { return to_array(o.corners); }, "4 x 2 pixels, TL TR BR BL")
        .def_property_readonly("points", [](const PadObservation& o) { return to_array(o.points); }, "N x 2 pixels")
        .def_readonly("point_ids", &PadObservation::point_ids)
        .def_readonly("point_sigma_px", &PadObservation::point_sigma_px)
        .def_readonly("point_fit_sigma_px", &PadObservation::point_fit_sigma_px)
        .def_property_readonly("point_cov_px", [](const PadObservation& o) {
            const size_t n2 = 2 * o.points.size();
            const bool has = n2 > 0 && o.point_cov_px.size() == n2 * n2;
            const py::ssize_t k = has ? static_cast<py::ssize_t>(n2) : 0;
            py::array_t<double> out({k, k});
            if (has) std::copy(o.point_cov_px.begin(), o.point_cov_px.end(), out.mutable_data());
            return out;
        }, "2N x 2N joint covariance of the points over (x0, y0, x1, y1, ...), px^2 (the Lines method); 0 x 0 when none")
        .def_readonly("labelled", &PadObservation::labelled)
        .def_readonly("label_margin", &PadObservation::label_margin)
        .def_readonly("edge_rms_px", &PadObservation::edge_rms_px)
        .def_readonly("colour_spread", &PadObservation::colour_spread)
        .def_readonly("edge_points", &PadObservation::edge_points)
        .def_readonly("from_prior", &PadObservation::from_prior)
        .def_readonly("from_attitude", &PadObservation::from_attitude)
        .def_readonly("rebuilt_corner", &PadObservation::rebuilt_corner)
        .def_readonly("sigma_calibrated", &PadObservation::sigma_calibrated)
        .def("__bool__", [](const PadObservation& o) { return o.found; });

    m.def("detect_corners", [](const py::handle& img, const Box& box, const Camera& cam, const PadModel& pad,
                               const CornerOptions& opt, const py::handle& prior, const py::handle& attitude,
                               const py::handle& pose_options) {
        const cv::Mat mm = mat_view(img);
        const std::vector<cv::Point2d> pc =
            prior.is_none() ? std::vector<cv::Point2d>{} : padpose::py_detail::points2_in(prior, "prior_corners");
        // (Attitude and PoseOptions are bound after this module part: taken as objects and cast here.)
        std::optional<Attitude> att;
        PoseOptions po;
        try {
            if (!attitude.is_none()) att = attitude.cast<Attitude>();
        } catch (const py::cast_error&) {
            throw py::type_error("detect_corners: attitude must be an Attitude or None");
        }
        try {
            if (!pose_options.is_none()) po = pose_options.cast<PoseOptions>();
        } catch (const py::cast_error&) {
            throw py::type_error("detect_corners: pose_options must be a PoseOptions or None");
        }
        py::gil_scoped_release nogil;
        return detect_corners(mm, box, cam, pad, opt, pc, att, po);
    }, py::arg("image"), py::arg("box"), py::arg("camera"), py::arg("pad"), py::arg("options") = CornerOptions{},
       py::arg("prior_corners") = py::none(), py::arg("attitude") = py::none(), py::arg("pose_options") = py::none(),
       "Pad corners inside the box scaled by options.roi_scale. prior_corners (4 x 2, a tracked frame: the last "
       "frame's corners) are refined first and skip the outline search when they give the pad. attitude (Attitude, "
       "with pose_options' mount and attitude_sigma_deg; None: not known): an outline is kept only when "
       "estimate_pose takes it under that tilt, and when no candidate gives the pad the outlines the tilt predicts "
       "in the box are tried (options.attitude_yaw_steps; 0, the default: not tried). Bad input raises ValueError; "
       "no pad is found=False.");
    m.def("order_clockwise", [](const py::handle& pts) {
        return to_array(order_clockwise(padpose::py_detail::points2_in(pts, "points")));
    }, py::arg("points"));
}
