// Bindings of the Sharp, Shakernia & Sastry detector (padpose/sharp.hpp): type conversion only.
#include <cstring>
#include <optional>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/sharp.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;

void bind_sharp(py::module_& m) {
    m.def("detect_corners_sharp", [](const py::handle& img, const Box& box, const Camera& cam, const PadModel& pad,
                                     const SharpOptions& opt) {
        const cv::Mat mm = mat_view(img);
        py::gil_scoped_release nogil;
        return detect_corners_sharp(mm, box, cam, pad, opt);
    }, py::arg("image"), py::arg("box"), py::arg("camera"), py::arg("pad"), py::arg("options") = SharpOptions{},
       "Sharp et al.: threshold, 4-connected components, convexity corners, angle-sign labels. Same PadObservation "
       "as detect_corners. Bad input raises ValueError; no pad is found=False.");
    m.def("find_quads_sharp", [](const py::handle& img, const Box& box, const Camera& cam, bool light,
                                 const SharpOptions& opt) {
        const cv::Mat mm = mat_view(img);
        std::vector<std::vector<cv::Point2d>> q;
        {
            py::gil_scoped_release nogil;
            q = find_quads_sharp(mm, box, cam, light, opt);
        }
        py::list out;
        for (const auto& c : q) out.append(padpose::py_detail::to_array(c));
        return out;
    }, py::arg("image"), py::arg("box"), py::arg("camera"), py::arg("light"), py::arg("options") = SharpOptions{},
       "Every convex quadrilateral region of one polarity (steps 1-3): a list of 4 x 2 corner arrays, pixels.");
    m.def("estimate_pose_sharp", [](const PadObservation& obs, const Camera& cam, const PadModel& pad,
                                    const std::optional<Attitude>& att, const PoseOptions& opt, double max_rms) {
        py::gil_scoped_release nogil;
        return estimate_pose_sharp(obs, cam, pad, att, opt, max_rms);
    }, py::arg("observation"), py::arg("camera"), py::arg("pad"), py::arg("attitude") = py::none(),
       py::arg("options") = PoseOptions{}, py::arg("max_reprojection_px") = 2.0,
       "The slides' linear SVD pose, then the nonlinear refinement (PoseMethod.linear in options skips it); "
       "ok=False when the reprojection RMS exceeds max_reprojection_px.");
    m.def("label_components_4", [](const py::handle& mask) {
        const cv::Mat mm = mat_view(mask, "mask");
        if (mm.channels() != 1) throw std::invalid_argument("mask must be H x W uint8");
        cv::Mat labels;
        int n = 0;
        {
            py::gil_scoped_release nogil;
            n = detail::label_components_4(mm, labels);
        }
        py::array_t<int> out({labels.rows, labels.cols});
        std::memcpy(out.mutable_data(), labels.data, sizeof(int) * labels.total());
        return py::make_tuple(n, out);
    }, py::arg("mask"), "Two-pass 4-connected component labelling (union-find): (n, labels int32, 0 = background).");
}
