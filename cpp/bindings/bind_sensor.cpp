// Bindings for the sensor model: type conversion only (ToneCurve is bound with the camera, bind_core.cpp).
#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/sensor.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view_f32c3;
using padpose::py_detail::to_array;

void bind_sensor(py::module_& m) {
    py::class_<SensorModel>(m, "SensorModel",
                            "Optics, sensor and ISP of one camera (defaults: Raspberry Pi camera v2 at 640x480).")
        .def(py::init<>())
        .def_readwrite("blur_sigma_px", &SensorModel::blur_sigma_px)
        .def_readwrite("motion_blur_px", &SensorModel::motion_blur_px)
        .def_readwrite("motion_angle_deg", &SensorModel::motion_angle_deg)
        .def_readwrite("exposure", &SensorModel::exposure)
        .def_readwrite("white_balance", &SensorModel::white_balance)
        .def_readwrite("vignette", &SensorModel::vignette)
        .def_readwrite("bayer", &SensorModel::bayer)
        .def_readwrite("full_well_e", &SensorModel::full_well_e)
        .def_readwrite("read_noise_e", &SensorModel::read_noise_e)
        .def_readwrite("raw_bits", &SensorModel::raw_bits)
        .def_readwrite("demosaic", &SensorModel::demosaic)
        .def_readwrite("tone", &SensorModel::tone)
        .def_readwrite("chroma", &SensorModel::chroma)
        .def_readwrite("jpeg_quality", &SensorModel::jpeg_quality)
        .def("validate", &SensorModel::validate);

    m.def("expose", [](const py::handle& radiance, const SensorModel& model, std::uint64_t seed) {
        const cv::Mat r = mat_view_f32c3(radiance, "radiance");
        cv::Mat out;
        {
            py::gil_scoped_release nogil;
            out = padpose::expose(r, model, seed);
        }
        return to_array(out);
    }, py::arg("radiance"), py::arg("model"), py::arg("seed") = 0,
          "The camera's frame of a scene: radiance (float32 H x W x 3, linear BGR) -> uint8 BGR through the PSF, motion "
          "blur, CFA, noise, demosaic, white balance, tone curve, YUV 4:2:0 and JPEG, in that order.");
}
