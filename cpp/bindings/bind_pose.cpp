#include <optional>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/pose.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::to_array;

void bind_pose(py::module_& m) {
    py::class_<Attitude>(m, "Attitude", "Vehicle attitude, radians: ZYX Euler of body FRD against local NED.")
        .def(py::init([](double roll, double pitch, double yaw) { return Attitude{roll, pitch, yaw}; }), py::arg("roll"),
             py::arg("pitch"), py::arg("yaw") = 0.0)
        .def_readwrite("roll", &Attitude::roll)
        .def_readwrite("pitch", &Attitude::pitch)
        .def_readwrite("yaw", &Attitude::yaw);

    py::enum_<PoseMethod>(m, "PoseMethod")
        .value("ippe", PoseMethod::Ippe)
        .value("homography", PoseMethod::Homography)
        .value("linear", PoseMethod::Linear);

    py::class_<PoseOptions>(m, "PoseOptions")
        .def(py::init<>())
        .def_readwrite("method", &PoseOptions::method)
        .def_readwrite("refine", &PoseOptions::refine)
        .def_readwrite("attitude_sigma_deg", &PoseOptions::attitude_sigma_deg)
        .def_readwrite("pixel_sigma_floor", &PoseOptions::pixel_sigma_floor)
        .def_readwrite("residual_variance_factor", &PoseOptions::residual_variance_factor)
        .def_readwrite("max_iterations", &PoseOptions::max_iterations)
        .def_readwrite("max_reprojection_px", &PoseOptions::max_reprojection_px)
        .def_readwrite("max_reprojection_frac", &PoseOptions::max_reprojection_frac)
        .def_readwrite("max_reprojection_small_px", &PoseOptions::max_reprojection_small_px)
        .def_readwrite("small_extent_px", &PoseOptions::small_extent_px)
        .def_readwrite("template_reprojection_frac", &PoseOptions::template_reprojection_frac)
        .def_property("R_body_cam", [](const PoseOptions& o) { return to_array(o.R_body_cam); },
                      [](PoseOptions& o, const py::handle& v) { o.R_body_cam = padpose::py_detail::matx33_in(v, "R_body_cam"); });

    py::class_<PoseEstimate>(m, "PoseEstimate")
        .def(py::init<>())
        .def_readonly("ok", &PoseEstimate::ok)
        .def_readonly("reason", &PoseEstimate::reason)
        .def_property_readonly("R_cam_pad", [](const PoseEstimate& p) { return to_array(p.R_cam_pad); })
        .def_property_readonly("t_cam_pad", [](const PoseEstimate& p) { return to_array(p.t_cam_pad); })
        .def_property_readonly("R_pad_cam", [](const PoseEstimate& p) { return to_array(p.R_pad_cam); })
        .def_property_readonly("position_m", [](const PoseEstimate& p) { return to_array(p.position_m); })
        .def_property_readonly("rpy_deg", [](const PoseEstimate& p) { return to_array(p.rpy_deg); })
        .def_property_readonly("position_cov", [](const PoseEstimate& p) { return to_array(p.position_cov); })
        .def_property_readonly("t_cov", [](const PoseEstimate& p) { return to_array(p.t_cov); })
        .def_property_readonly("R_cov", [](const PoseEstimate& p) { return to_array(p.R_cov); })
        .def_readonly("reprojection_rms_px", &PoseEstimate::reprojection_rms_px)
        .def_readonly("pixel_sigma_px", &PoseEstimate::pixel_sigma_px)
        .def_readonly("noise_factor", &PoseEstimate::noise_factor)
        .def_readonly("attitude_used", &PoseEstimate::attitude_used)
        .def_readonly("gravity_error_deg", &PoseEstimate::gravity_error_deg)
        .def_readonly("n_points", &PoseEstimate::n_points)
        .def_readonly("solutions_tried", &PoseEstimate::solutions_tried)
        .def("__bool__", [](const PoseEstimate& p) { return p.ok; });

    // The observation's overload first: the points' overload takes any object as its first argument.
    m.def("estimate_pose", [](const PadObservation& obs, const Camera& cam, const PadModel& pad,
                              std::optional<Attitude> att, const PoseOptions& opt) {
        py::gil_scoped_release nogil;
        return estimate_pose(obs, cam, pad, att, opt);
    }, py::arg("observation"), py::arg("camera"), py::arg("pad"), py::arg("attitude") = py::none(),
       py::arg("options") = PoseOptions{},
       "Camera pose from the corner stage's PadObservation: its points of the pad's model points (by point_ids), "
       "weighed by its point_fit_sigma_px (else point_sigma_px), its covariance under the noise point_sigma_px when "
       "sigma_calibrated; a sharp observation gets that method's pose (estimate_pose_sharp).");
    m.def("estimate_pose", [](const py::handle& px, const py::handle& model, const Camera& cam,
                              std::optional<Attitude> att, const PoseOptions& opt, std::optional<std::vector<double>> sig,
                              std::optional<std::vector<double>> noise, const py::handle& cov) {
        const auto p = padpose::py_detail::points2_in(px, "image_points");
        const auto X = padpose::py_detail::points3_in(model, "model_points");
        const std::vector<double> s = sig ? *sig : std::vector<double>{};
        const std::vector<double> n = noise ? *noise : std::vector<double>{};
        std::vector<double> c;
        if (!cov.is_none()) {
            const auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(cov);
            if (!a || a.ndim() != 2 || a.shape(0) != a.shape(1) || a.shape(0) != static_cast<py::ssize_t>(2 * p.size()))
                throw std::invalid_argument("pose: noise_cov_px must be a 2N x 2N array of numbers for N points");
            c.assign(a.data(), a.data() + a.size());
        }
        py::gil_scoped_release nogil;
        return estimate_pose(p, X, cam, att, opt, s, n, c);
    }, py::arg("image_points"), py::arg("model_points"), py::arg("camera"), py::arg("attitude") = py::none(),
       py::arg("options") = PoseOptions{}, py::arg("point_sigma_px") = py::none(), py::arg("noise_sigma_px") = py::none(),
       py::arg("noise_cov_px") = py::none(),
       "Camera pose from N >= 4 pixel points of pad model points (z = 0); point_sigma_px (one per point, e.g. "
       "PadObservation.point_fit_sigma_px) weighs them by their relative noise; noise_sigma_px (one absolute 1-sigma "
       "per point and image axis, px) makes the covariance that estimate's under that noise (the sandwich); "
       "noise_cov_px (instead: the points' 2N x 2N joint covariance, px^2, e.g. PadObservation.point_cov_px) the same "
       "under correlated noise.");
    m.def("solve_pose_linear", [](const py::handle& xn, const py::handle& model) {
        const auto p = padpose::py_detail::points2_in(xn, "normalised_points");
        const auto X = padpose::py_detail::points3_in(model, "model_points");
        py::gil_scoped_release nogil;
        return solve_pose_linear(p, X);
    }, py::arg("normalised_points"), py::arg("model_points"), "The slides' linear SVD pose (normalised coordinates).");
    m.def("rotation_zyx", [](double y, double p, double r) { return to_array(rotation_zyx(y, p, r)); }, py::arg("yaw"),
          py::arg("pitch"), py::arg("roll"), "Rz(yaw) Ry(pitch) Rx(roll), radians.");
    m.def("euler_zyx", [](const py::handle& R) { return to_array(euler_zyx(padpose::py_detail::matx33_in(R, "R"))); }, py::arg("R"),
          "(roll, pitch, yaw) radians of a rotation matrix.");
    m.def("rotation_angle_deg", [](const py::handle& a, const py::handle& b) {
        return rotation_angle_deg(padpose::py_detail::matx33_in(a, "Ra"), padpose::py_detail::matx33_in(b, "Rb"));
    }, py::arg("Ra"), py::arg("Rb"));
    m.def("pad_cam_from_attitude", [](const Attitude& a, double psi, const py::handle& Rbc) {
        return to_array(pad_cam_from_attitude(a, psi, padpose::py_detail::matx33_in(Rbc, "R_body_cam")));
    }, py::arg("attitude"), py::arg("psi"), py::arg("R_body_cam"));
}
