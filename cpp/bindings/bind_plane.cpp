// Bindings for the simulator's plane render (padpose/plane.hpp): type conversion only.
#include <cstring>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/plane.hpp"

namespace py = pybind11;
using namespace padpose;

namespace {

/// A float32 or uint8 HxW or HxWx3 C-contiguous array as a cv::Mat view (no copy).
cv::Mat any_view(const py::handle& obj, const char* what) {
    if (!py::isinstance<py::array>(obj)) throw std::invalid_argument(std::string(what) + " must be a numpy array");
    auto a = py::reinterpret_borrow<py::array>(obj);
    const bool f32 = a.dtype().kind() == 'f' && a.dtype().char_() == 'f';
    const bool u8 = a.dtype().kind() == 'u' && a.dtype().char_() == 'B';
    if (!f32 && !u8) throw std::invalid_argument(std::string(what) + " must be float32 or uint8, got " + std::string(py::str(a.dtype())));
    if (a.ndim() != 2 && a.ndim() != 3) throw std::invalid_argument(std::string(what) + " must be HxW or HxWx3");
    const int ch = a.ndim() == 3 ? static_cast<int>(a.shape(2)) : 1;
    if (ch != 1 && ch != 3) throw std::invalid_argument(std::string(what) + " must have 1 or 3 channels");
    if (!(a.flags() & py::array::c_style)) throw std::invalid_argument(std::string(what) + " must be C-contiguous");
    if (a.shape(0) == 0 || a.shape(1) == 0) throw std::invalid_argument(std::string(what) + " is empty");
    return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), f32 ? CV_32FC(ch) : CV_8UC(ch),
                   const_cast<void*>(a.data()), static_cast<size_t>(a.strides(0)));
}

template <typename T>
py::array copy_out(const cv::Mat& m) {
    std::vector<py::ssize_t> shape{m.rows, m.cols};
    if (m.channels() > 1) shape.push_back(m.channels());
    py::array_t<T> out(shape);  // array_t, not array(dtype, ...): pybind11 2.10 misreads NumPy 2's itemsize
    const size_t row = static_cast<size_t>(m.cols) * m.elemSize();
    auto* dst = reinterpret_cast<std::uint8_t*>(out.mutable_data());
    for (int y = 0; y < m.rows; ++y) std::memcpy(dst + static_cast<size_t>(y) * row, m.ptr(y), row);
    return std::move(out);
}

py::array any_array(const cv::Mat& m) {
    if (m.depth() == CV_32F) return copy_out<float>(m);
    if (m.depth() == CV_8U) return padpose::py_detail::to_array(m);
    throw std::invalid_argument("internal: only float32 and uint8 images convert to numpy");
}

template <int R, int C>
cv::Matx<double, R, C> matx(const py::handle& obj, const char* what) {
    auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(obj);
    if (!a || a.ndim() != 2 || a.shape(0) != R || a.shape(1) != C)
        throw std::invalid_argument(std::string(what) + " must be a " + std::to_string(R) + "x" + std::to_string(C) + " array");
    cv::Matx<double, R, C> m;
    for (int i = 0; i < R; ++i)
        for (int j = 0; j < C; ++j) m(i, j) = a.at(i, j);
    return m;
}

}  // namespace

void bind_plane(py::module_& m) {
    py::class_<PlaneTexture>(m, "PlaneTexture",
                             "A texture on the pad plane: texel (i, j) centred at X = x0_m + j * metres_per_texel, "
                             "Y = y0_m - i * metres_per_texel. The image (float32 linear BGR or uint8) is copied.")
        .def(py::init([](const py::array& image, double x0_m, double y0_m, double metres_per_texel) {
                 PlaneTexture t;
                 t.image = any_view(image, "texture").clone();
                 t.x0_m = x0_m; t.y0_m = y0_m; t.metres_per_texel = metres_per_texel;
                 t.validate();
                 return t;
             }),
             py::arg("image"), py::arg("x0_m"), py::arg("y0_m"), py::arg("metres_per_texel"))
        .def_readonly("x0_m", &PlaneTexture::x0_m)
        .def_readonly("y0_m", &PlaneTexture::y0_m)
        .def_readonly("metres_per_texel", &PlaneTexture::metres_per_texel)
        .def_property_readonly("width", [](const PlaneTexture& t) { return t.image.cols; })
        .def_property_readonly("height", [](const PlaneTexture& t) { return t.image.rows; });

    py::class_<PlaneRenderer>(m, "PlaneRenderer", "Renders a textured plane through a camera (the simulator's fast path).")
        .def(py::init<const Camera&, int>(), py::arg("camera"), py::arg("supersample") = 2)
        .def_property_readonly("supersample", &PlaneRenderer::supersample)
        .def_readwrite("lod_bias", &PlaneRenderer::lod_bias, "level of detail bias in levels (> 0: coarser, more filtering)")
        .def("render", [](const PlaneRenderer& r, const std::vector<PlaneTexture>& levels, const py::handle& R,
                          const std::array<double, 3>& C, const std::array<double, 3>& outside) {
                 const auto Rm = matx<3, 3>(R, "R_pad_cam");
                 cv::Mat out;
                 {
                     py::gil_scoped_release release;
                     out = r.render(levels, Rm, cv::Vec3d(C[0], C[1], C[2]), cv::Scalar(outside[0], outside[1], outside[2]));
                 }
                 return any_array(out);
             },
             py::arg("levels"), py::arg("R_pad_cam"), py::arg("position_m"), py::arg("outside") = std::array<double, 3>{0, 0, 0},
             "H x W x 3 float32 (linear light): the plane seen from position_m (pad frame) with R_pad_cam; levels: "
             "float32 textures of the plane, finest first (trilinear mipmapping over them).");

    py::enum_<Border>(m, "Border")
        .value("wrap", Border::wrap)
        .value("reflect", Border::reflect)
        .value("constant", Border::constant);
    m.def("resample_affine", [](const py::array& src, const py::handle& A, int width, int height, Border border) {
              const cv::Mat s = any_view(src, "src");
              const auto Am = matx<2, 3>(A, "A");
              cv::Mat out;
              {
                  py::gil_scoped_release release;
                  out = resample_affine(s, Am, width, height, border);
              }
              return any_array(out);
          },
          py::arg("src"), py::arg("A"), py::arg("width"), py::arg("height"), py::arg("border") = Border::wrap,
          "dst(v, u) = src(A @ (u, v, 1)), bilinear: A (2x3) maps destination pixels to source pixels.");
}
