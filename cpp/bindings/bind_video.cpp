// Bindings for frame reading and writing through cv::VideoCapture / cv::VideoWriter.
#include <cstring>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/video.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;
using padpose::py_detail::to_array;

void bind_video(py::module_& m) {
    m.def("video_source_kind", &video_source_kind, py::arg("source"),
          "\"device\", \"gstreamer\" or \"file\" for a source string.");

    py::class_<VideoReader>(m, "VideoReader",
                            "Frames from a V4L2 device (\"/dev/video0\", \"0\"), a GStreamer pipeline ending in appsink, "
                            "or a video file. read() -> (image or None, capture time s, index), or None at the end.")
        .def(py::init<const std::string&, int, int, double>(), py::arg("source"), py::arg("width") = 0,
             py::arg("height") = 0, py::arg("fps") = 0.0)
        .def("read", [](VideoReader& r) -> py::object {
            std::optional<VideoFrame> f;
            {
                py::gil_scoped_release nogil;
                f = r.read();
            }
            if (!f) return py::none();
            py::object img = f->image.empty() ? py::object(py::none()) : py::object(to_array(f->image));
            return py::make_tuple(img, f->t_capture_s, f->index);
        })
        .def("is_open", &VideoReader::is_open)
        .def("release", &VideoReader::release)
        .def_property_readonly("source", &VideoReader::source)
        .def_property_readonly("kind", &VideoReader::kind)
        .def("fps", &VideoReader::fps)
        .def("width", &VideoReader::width)
        .def("height", &VideoReader::height)
        .def("frame_count", &VideoReader::frame_count)
        .def("backend", &VideoReader::backend);

    py::class_<VideoWriter>(m, "VideoWriter", "Writes BGR frames to a video file (MJPG in .avi by default).")
        .def(py::init<const std::string&, double, int, int, const std::string&>(), py::arg("path"), py::arg("fps"),
             py::arg("width"), py::arg("height"), py::arg("fourcc") = "MJPG")
        .def("write", [](VideoWriter& w, const py::handle& img) {
            const cv::Mat im = mat_view(img);
            py::gil_scoped_release nogil;
            w.write(im);
        }, py::arg("image"))
        .def("release", &VideoWriter::release)
        .def("is_open", &VideoWriter::is_open)
        .def_property_readonly("frames_written", &VideoWriter::frames_written);
}
