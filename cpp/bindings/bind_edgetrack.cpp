#include <optional>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/edgetrack.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;
using padpose::py_detail::to_array;

namespace {
cv::Vec3d vec3_in(const py::handle& obj, const char* what) {
    py::array_t<double, py::array::c_style | py::array::forcecast> a;
    try {
        a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(obj);
    } catch (const py::error_already_set&) {
        a = py::array_t<double, py::array::c_style | py::array::forcecast>();
    }
    if (!a || a.size() != 3) throw std::invalid_argument(std::string(what) + " must be 3 numbers");
    return {a.data()[0], a.data()[1], a.data()[2]};
}
}  // namespace

void bind_edgetrack(py::module_& m) {
    py::class_<RangeReading>(m, "RangeReading",
                             "A rangefinder's distance (m) from the camera along the body's down axis to the ground, and its 1-sigma (m).")
        .def(py::init([](double d, double s) { return RangeReading{d, s}; }), py::arg("distance_m"), py::arg("sigma_m"))
        .def_readwrite("distance_m", &RangeReading::distance_m)
        .def_readwrite("sigma_m", &RangeReading::sigma_m)
        .def("__repr__", [](const RangeReading& r) {
            return "RangeReading(distance_m=" + std::to_string(r.distance_m) + ", sigma_m=" + std::to_string(r.sigma_m) + ")";
        });

    py::enum_<PadEdge>(m, "PadEdge", "The pad's model edges: the index of EdgeTrack.edge_points.")
        .value("top", kEdgeTop)
        .value("right", kEdgeRight)
        .value("bottom", kEdgeBottom)
        .value("left", kEdgeLeft)
        .value("vertical", kEdgeVertical)
        .value("horizontal", kEdgeHorizontal);

    py::class_<EdgeTrackOptions>(m, "EdgeTrackOptions", "Options of track_edges (units and ranges: padpose/edgetrack.hpp).")
        .def(py::init<>())
        .def_readwrite("rounds", &EdgeTrackOptions::rounds)
        .def_readwrite("solver_iterations", &EdgeTrackOptions::solver_iterations)
        .def_readwrite("search_m", &EdgeTrackOptions::search_m)
        .def_readwrite("search_min_px", &EdgeTrackOptions::search_min_px)
        .def_readwrite("search_max_px", &EdgeTrackOptions::search_max_px)
        .def_readwrite("refine_search_px", &EdgeTrackOptions::refine_search_px)
        .def_readwrite("sample_spacing_px", &EdgeTrackOptions::sample_spacing_px)
        .def_readwrite("max_samples_per_edge", &EdgeTrackOptions::max_samples_per_edge)
        .def_readwrite("end_margin_px", &EdgeTrackOptions::end_margin_px)
        .def_readwrite("plateau_px", &EdgeTrackOptions::plateau_px)
        .def_readwrite("tone", &EdgeTrackOptions::tone)
        .def_readwrite("chroma_weight", &EdgeTrackOptions::chroma_weight)
        .def_readwrite("colour_tolerance", &EdgeTrackOptions::colour_tolerance)
        .def_readwrite("min_contrast", &EdgeTrackOptions::min_contrast)
        .def_readwrite("huber_k", &EdgeTrackOptions::huber_k)
        .def_readwrite("outlier_sigmas", &EdgeTrackOptions::outlier_sigmas)
        .def_readwrite("edge_bias_px", &EdgeTrackOptions::edge_bias_px)
        .def_readwrite("min_edge_points", &EdgeTrackOptions::min_edge_points)
        .def_readwrite("min_match_fraction", &EdgeTrackOptions::min_match_fraction)
        .def_readwrite("max_position_sigma_frac", &EdgeTrackOptions::max_position_sigma_frac)
        .def_readwrite("max_distance_sigma_frac", &EdgeTrackOptions::max_distance_sigma_frac)
        .def_readwrite("max_rotation_sigma_deg", &EdgeTrackOptions::max_rotation_sigma_deg)
        .def_readwrite("max_range_residual", &EdgeTrackOptions::max_range_residual)
        .def_readwrite("min_quadrants", &EdgeTrackOptions::min_quadrants)
        .def_readwrite("max_colour_spread", &EdgeTrackOptions::max_colour_spread)
        .def_readwrite("min_label_margin", &EdgeTrackOptions::min_label_margin);

    py::class_<EdgeTrack>(m, "EdgeTrack", "What track_edges gives: pose (a PoseEstimate) and the pad's projected corners.")
        .def(py::init<>())
        .def_readonly("pose", &EdgeTrack::pose)
        .def_property_readonly("found", [](const EdgeTrack& e) { return e.pose.ok; }, "pose.ok")
        .def_property_readonly("reason", [](const EdgeTrack& e) { return e.pose.reason; }, "pose.reason")
        .def_property_readonly("corners", [](const EdgeTrack& e) { return to_array(e.corners); },
                               "4 x 2 distorted pixels, TL TR BR BL, through the pose (also outside the image; NaN behind the camera)")
        .def_property_readonly("edge_points", [](const EdgeTrack& e) { return std::vector<int>(e.edge_points.begin(), e.edge_points.end()); },
                               "inlier edge points per PadEdge (top, right, bottom, left, vertical, horizontal)")
        .def_property_readonly("points", [](const EdgeTrack& e) { return to_array(e.points); }, "N x 2 inlier edge points, px")
        .def_readonly("point_edges", &EdgeTrack::point_edges)
        .def_readonly("samples", &EdgeTrack::samples)
        .def_readonly("matched", &EdgeTrack::matched)
        .def_readonly("quadrants_seen", &EdgeTrack::quadrants_seen)
        .def_readonly("labelled", &EdgeTrack::labelled)
        .def_readonly("label_margin", &EdgeTrack::label_margin)
        .def_readonly("colour_spread", &EdgeTrack::colour_spread)
        .def_readonly("range_used", &EdgeTrack::range_used)
        .def_readonly("range_residual", &EdgeTrack::range_residual)
        .def_readonly("rounds", &EdgeTrack::rounds)
        .def("__bool__", [](const EdgeTrack& e) { return e.pose.ok; });

    m.def("track_edges", [](const py::handle& img, const Camera& cam, const PadModel& pad, const py::handle& R, const py::handle& t,
                            std::optional<Attitude> att, std::optional<RangeReading> range, const EdgeTrackOptions& opt,
                            const PoseOptions& popt) {
        const cv::Mat mm = mat_view(img);
        const cv::Matx33d Rm = padpose::py_detail::matx33_in(R, "R_cam_pad");
        const cv::Vec3d tv = vec3_in(t, "t_cam_pad");
        py::gil_scoped_release nogil;
        return track_edges(mm, cam, pad, Rm, tv, att, range, opt, popt);
    }, py::arg("image"), py::arg("camera"), py::arg("pad"), py::arg("R_cam_pad"), py::arg("t_cam_pad"),
       py::arg("attitude") = py::none(), py::arg("range") = py::none(), py::arg("options") = EdgeTrackOptions{},
       py::arg("pose_options") = PoseOptions{},
       "Refines a predicted pose (R_cam_pad, t_cam_pad) of a quadrant pad, also partly out of view, by aligning its edges "
       "to the image, with the autopilot's attitude and a RangeReading as priors. Bad input raises ValueError; a pad not "
       "where predicted, or edges that do not fix the pose, is found=False with a reason.");
    m.def("distortion_max_radius2", &distortion_max_radius2, py::arg("camera"),
          "Squared normalised radius where the camera's radial distortion stops growing (inf: never).");
}
