#pragma once
// Type conversion between numpy and OpenCV / std types. Nothing else lives in the bindings.
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

namespace padpose::py_detail {

namespace py = pybind11;

/// Wraps an 8-bit HxW or HxWx3 C-contiguous numpy array as a cv::Mat without copying.
/// The array must outlive the Mat. Throws std::invalid_argument (-> ValueError) on anything else.
inline cv::Mat mat_view(const py::handle& obj, const char* what = "image") {
    if (!py::isinstance<py::array>(obj))
        throw std::invalid_argument(std::string(what) + " must be a numpy array, got " +
                                    std::string(py::str(py::type::of(obj).attr("__name__"))));
    auto a = py::reinterpret_borrow<py::array>(obj);
    // By kind and type character, not by identity: an unpickled or np.load-ed uint8 array carries an
    // equal but distinct dtype object. (Not itemsize(): pybind11 2.10 reads it at NumPy 1's offset.)
    if (!a.dtype().is(py::dtype::of<std::uint8_t>()) && (a.dtype().kind() != 'u' || a.dtype().char_() != 'B'))
        throw std::invalid_argument(std::string(what) + " must be uint8, got " + std::string(py::str(a.dtype())));
    if (a.ndim() != 2 && a.ndim() != 3)
        throw std::invalid_argument(std::string(what) + " must be HxW or HxWx3, got " + std::to_string(a.ndim()) + " dimensions");
    const int ch = a.ndim() == 3 ? static_cast<int>(a.shape(2)) : 1;
    if (ch != 1 && ch != 3) throw std::invalid_argument(std::string(what) + " must have 1 or 3 channels, got " + std::to_string(ch));
    if (!(a.flags() & py::array::c_style))
        throw std::invalid_argument(std::string(what) + " must be C-contiguous (use numpy.ascontiguousarray)");
    if (a.shape(0) == 0 || a.shape(1) == 0) throw std::invalid_argument(std::string(what) + " is empty");
    return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), CV_8UC(ch), const_cast<void*>(a.data()),
                   static_cast<size_t>(a.strides(0)));
}

/// Wraps a float32 HxWx3 C-contiguous numpy array as a CV_32FC3 cv::Mat without copying (the array must
/// outlive the Mat). Throws std::invalid_argument (-> ValueError) on anything else.
inline cv::Mat mat_view_f32c3(const py::handle& obj, const char* what) {
    if (!py::isinstance<py::array>(obj))
        throw std::invalid_argument(std::string(what) + " must be a numpy array, got " +
                                    std::string(py::str(py::type::of(obj).attr("__name__"))));
    auto a = py::reinterpret_borrow<py::array>(obj);
    if (a.dtype().kind() != 'f' || a.dtype().char_() != 'f')
        throw std::invalid_argument(std::string(what) + " must be float32, got " + std::string(py::str(a.dtype())));
    if (a.ndim() != 3 || a.shape(2) != 3)
        throw std::invalid_argument(std::string(what) + " must be H x W x 3");
    if (!(a.flags() & py::array::c_style))
        throw std::invalid_argument(std::string(what) + " must be C-contiguous (use numpy.ascontiguousarray)");
    if (a.shape(0) == 0 || a.shape(1) == 0) throw std::invalid_argument(std::string(what) + " is empty");
    return cv::Mat(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), CV_32FC3, const_cast<void*>(a.data()),
                   static_cast<size_t>(a.strides(0)));
}

/// Copies an 8-bit cv::Mat into a new numpy array (HxW or HxWx3).
inline py::array_t<std::uint8_t> to_array(const cv::Mat& m) {
    if (m.depth() != CV_8U) throw std::invalid_argument("internal: only 8-bit images convert to numpy");
    std::vector<py::ssize_t> shape{m.rows, m.cols};
    if (m.channels() > 1) shape.push_back(m.channels());
    py::array_t<std::uint8_t> out(shape);
    const size_t row = static_cast<size_t>(m.cols) * static_cast<size_t>(m.elemSize());
    auto* dst = static_cast<std::uint8_t*>(out.mutable_data());
    for (int y = 0; y < m.rows; ++y) std::memcpy(dst + static_cast<size_t>(y) * row, m.ptr(y), row);
    return out;
}

inline py::array_t<double> to_array(const cv::Matx33d& m) {
    py::array_t<double> out({3, 3});
    auto r = out.mutable_unchecked<2>();
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r(i, j) = m(i, j);
    return out;
}

inline py::array_t<double> to_array(const cv::Vec3d& v) {
    py::array_t<double> out(std::vector<py::ssize_t>{3});  // not out(3): pybind11 2.10 gives stride 0
    auto r = out.mutable_unchecked<1>();
    for (int i = 0; i < 3; ++i) r(i) = v[i];
    return out;
}

inline py::array_t<double> to_array(const std::vector<cv::Point2d>& pts) {
    py::array_t<double> out({static_cast<py::ssize_t>(pts.size()), static_cast<py::ssize_t>(2)});
    auto r = out.mutable_unchecked<2>();
    for (size_t i = 0; i < pts.size(); ++i) {
        r(static_cast<py::ssize_t>(i), 0) = pts[i].x;
        r(static_cast<py::ssize_t>(i), 1) = pts[i].y;
    }
    return out;
}

inline py::array_t<double> to_array(const std::vector<cv::Point3d>& pts) {
    py::array_t<double> out({static_cast<py::ssize_t>(pts.size()), static_cast<py::ssize_t>(3)});
    auto r = out.mutable_unchecked<2>();
    for (size_t i = 0; i < pts.size(); ++i) {
        r(static_cast<py::ssize_t>(i), 0) = pts[i].x;
        r(static_cast<py::ssize_t>(i), 1) = pts[i].y;
        r(static_cast<py::ssize_t>(i), 2) = pts[i].z;
    }
    return out;
}

/// N x k float array (any float dtype, any layout) to a row-major vector of doubles.
inline std::vector<double> points_in(const py::handle& obj, int k, const char* what) {
    py::array_t<double, py::array::c_style | py::array::forcecast> a;
    try {
        a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(obj);
    } catch (const py::error_already_set&) {
        a = py::array_t<double, py::array::c_style | py::array::forcecast>();
    }
    if (!a || a.ndim() != 2 || a.shape(1) != k)
        throw std::invalid_argument(std::string(what) + " must be an N x " + std::to_string(k) + " array of numbers");
    return std::vector<double>(a.data(), a.data() + a.size());
}

inline std::vector<cv::Point2d> points2_in(const py::handle& obj, const char* what) {
    const auto v = points_in(obj, 2, what);
    std::vector<cv::Point2d> p;
    for (size_t i = 0; i + 1 < v.size(); i += 2) p.emplace_back(v[i], v[i + 1]);
    return p;
}

inline std::vector<cv::Point3d> points3_in(const py::handle& obj, const char* what) {
    const auto v = points_in(obj, 3, what);
    std::vector<cv::Point3d> p;
    for (size_t i = 0; i + 2 < v.size(); i += 3) p.emplace_back(v[i], v[i + 1], v[i + 2]);
    return p;
}

inline cv::Matx33d matx33_in(const py::handle& obj, const char* what) {
    const auto v = points_in(obj, 3, what);
    if (v.size() != 9) throw std::invalid_argument(std::string(what) + " must be 3 x 3");
    cv::Matx33d m;
    for (int i = 0; i < 9; ++i) m.val[i] = v[static_cast<size_t>(i)];
    return m;
}

}  // namespace padpose::py_detail
