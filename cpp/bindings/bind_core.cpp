// Bindings for camera (and its tone curve), pad, roi, image and version: type conversion only.
#include <cstring>

#include <pybind11/stl.h>

#include "numpy_cv.hpp"
#include "padpose/camera.hpp"
#include "padpose/image.hpp"
#include "padpose/pad.hpp"
#include "padpose/roi.hpp"
#include "padpose/tone.hpp"
#include "padpose/version.hpp"

namespace py = pybind11;
using namespace padpose;
using padpose::py_detail::mat_view;
using padpose::py_detail::to_array;

void bind_core(py::module_& m) {
    m.def("version", &padpose::version, "Library version string.");

    py::class_<ToneCurve>(m, "ToneCurve", "A camera's tone curve: linear light [0, 1] <-> encoded level [0, 1].")
        .def(py::init([](const std::string& text) { return parse_tone(text); }), py::arg("text") = "srgb",
             "From 'srgb', 'gamma:G' or 'linear'.")
        .def("encode", &ToneCurve::encode, py::arg("linear"))
        .def("decode", &ToneCurve::decode, py::arg("encoded"))
        .def_property_readonly("name", &ToneCurve::name)
        .def_property_readonly("table", [](const ToneCurve& t) { return t.table; })
        .def("__repr__", [](const ToneCurve& t) { return "ToneCurve('" + t.name() + "')"; });
    m.def("tone_table", &tone_table, py::arg("encoded"),
          "A table tone curve: encoded levels (0-1) at evenly spaced linear values 0 .. 1, strictly increasing.");

    py::class_<Camera>(m, "Camera", "Pinhole camera with OpenCV k1 k2 p1 p2 k3 distortion; pixels, origin at the top-left pixel's centre.")
        .def(py::init<>())
        .def(py::init([](double fx, double fy, double cx, double cy, std::array<double, 5> dist, int width, int height) {
                 Camera c;
                 c.fx = fx; c.fy = fy; c.cx = cx; c.cy = cy; c.dist = dist; c.width = width; c.height = height;
                 c.validate();
                 return c;
             }),
             py::arg("fx"), py::arg("fy"), py::arg("cx"), py::arg("cy"), py::arg("dist") = std::array<double, 5>{},
             py::arg("width"), py::arg("height"))
        .def_readwrite("fx", &Camera::fx)
        .def_readwrite("fy", &Camera::fy)
        .def_readwrite("cx", &Camera::cx)
        .def_readwrite("cy", &Camera::cy)
        .def_readwrite("dist", &Camera::dist)
        .def_readwrite("width", &Camera::width)
        .def_readwrite("height", &Camera::height)
        .def_readwrite("name", &Camera::name)
        .def_property("response", [](const Camera& c) { return c.response; },
                      [](Camera& c, const py::object& v) {
                          if (py::isinstance<py::str>(v)) c.response = parse_tone(v.cast<std::string>());
                          else c.response = v.cast<ToneCurve>();
                      },
                      "The camera's tone curve (a ToneCurve, or set from 'srgb', 'gamma:G', 'linear'); the corner stage undoes it.")
        .def("validate", &Camera::validate)
        .def("project", [](const Camera& c, const std::array<double, 3>& p) {
            const auto u = c.project({p[0], p[1], p[2]});
            return std::array<double, 2>{u.x, u.y};
        }, "Camera-frame point (m) to distorted pixel (u, v).")
        .def("distort", [](const Camera& c, const std::array<double, 2>& x) {
            const auto u = c.distort({x[0], x[1]});
            return std::array<double, 2>{u.x, u.y};
        }, "Normalised undistorted (x, y) to distorted pixel (u, v).")
        .def("undistort", [](const Camera& c, const std::array<double, 2>& u) {
            const auto x = c.undistort({u[0], u[1]});
            return std::array<double, 2>{x.x, x.y};
        }, "Distorted pixel (u, v) to normalised undistorted (x, y).")
        .def("scaled", &Camera::scaled, py::arg("s"))
        .def_property_readonly("K", [](const Camera& c) { return to_array(c.K()); })
        .def("__repr__", [](const Camera& c) {
            return "Camera(fx=" + std::to_string(c.fx) + ", fy=" + std::to_string(c.fy) + ", cx=" + std::to_string(c.cx) +
                   ", cy=" + std::to_string(c.cy) + ", " + std::to_string(c.width) + "x" + std::to_string(c.height) + ")";
        });
    m.def("load_camera", &load_camera, py::arg("path"), "Read an OpenCV calibration YAML/XML.");
    m.def("save_camera", &save_camera, py::arg("camera"), py::arg("path"));
    m.def("camera_preset", &camera_preset, py::arg("name"));
    m.def("camera_preset_names", &camera_preset_names);

    py::enum_<PadKind>(m, "PadKind")
        .value("quadrant", PadKind::Quadrant)
        .value("aruco", PadKind::Aruco)
        .value("apriltag", PadKind::AprilTag)
        .value("template", PadKind::Template);
    m.def("pad_kind_name", &pad_kind_name, py::arg("kind"));

    py::class_<PadModel>(m, "PadModel", "Landing pad: size (m) and quadrant colours TL, TR, BL, BR; or a marker or "
                                        "template pad (make_marker_pad, make_template_pad, load_pad).")
        .def(py::init([](double w, double h, std::vector<std::string> quadrants, std::string name) {
                 PadModel p;
                 p.width_m = w; p.height_m = h; p.quadrants = std::move(quadrants); p.name = std::move(name);
                 p.validate();
                 return p;
             }),
             py::arg("width_m"), py::arg("height_m"),
             py::arg("quadrants") = std::vector<std::string>{"red", "blue", "white", "black"}, py::arg("name") = "custom")
        .def_readwrite("width_m", &PadModel::width_m)
        .def_readwrite("height_m", &PadModel::height_m)
        .def_readwrite("quadrants", &PadModel::quadrants)
        .def_readwrite("name", &PadModel::name)
        .def_property("touchdown_m", [](const PadModel& p) { return std::array<double, 2>{p.touchdown_m.x, p.touchdown_m.y}; },
                      [](PadModel& p, const std::array<double, 2>& v) { p.touchdown_m = {v[0], v[1]}; },
                      "where to land in the pad frame (x, y), m (default the centre)")
        .def_readonly("kind", &PadModel::kind)
        .def_readonly("dictionary", &PadModel::dictionary)
        .def_readonly("marker_id", &PadModel::marker_id)
        .def_readonly("image_path", &PadModel::image_path)
        .def_property_readonly("image", [](const PadModel& p) { return to_array(p.image); },
                               "templates: the pad straight on (H x W x 3 uint8 BGR); empty for other kinds")
        .def("validate", &PadModel::validate)
        .def("has_quadrants", &PadModel::has_quadrants)
        .def("is_marker", &PadModel::is_marker)
        .def("points", [](const PadModel& p) { return to_array(p.points()); }, "9 x 3 model points: TL TR BR BL centre midTop midRight midBottom midLeft.")
        .def("corners", [](const PadModel& p) { return to_array(p.corners()); }, "4 x 3 corners TL TR BR BL.")
        .def("__repr__", [](const PadModel& p) {
            return "PadModel('" + p.name + "', " + std::to_string(p.width_m) + " x " + std::to_string(p.height_m) + " m)";
        });
    m.def("load_pad", &load_pad, py::arg("path"));
    m.def("make_marker_pad", &make_marker_pad, py::arg("kind"), py::arg("dictionary"), py::arg("id"), py::arg("size_m"),
          "A marker pad: kind aruco (dictionary DICT_4X4_50 ...) or apriltag (family tag36h11 ...), its id and the side "
          "of its black square, m.");
    m.def("make_template_pad", [](const py::handle& img, double w, double h, const std::string& path) {
        return make_template_pad(mat_view(img).clone(), w, h, path);
    }, py::arg("image"), py::arg("width_m"), py::arg("height_m"), py::arg("image_path") = "",
       "A template pad: the pad's image straight on (uint8 grey or BGR) covering width_m x height_m.");
    py::class_<PadArtwork>(m, "PadArtwork")
        .def_property_readonly("image", [](const PadArtwork& a) { return to_array(a.image); })
        .def_readonly("width_m", &PadArtwork::width_m)
        .def_readonly("height_m", &PadArtwork::height_m);
    m.def("pad_artwork", &pad_artwork, py::arg("pad"), py::arg("px_per_cell") = 16,
          "What is printed: the pad straight on (BGR) and the extent it covers (m, centred on the pad); markers with "
          "one white cell of quiet zone.");
    m.def("pad_preset", &pad_preset, py::arg("name"));
    m.def("pad_preset_names", &pad_preset_names);
    m.def("colour_bgr", [](const std::string& n) { return to_array(colour_bgr(n)); }, py::arg("name"));

    py::class_<Box>(m, "Box", "Axis-aligned box: x, y top-left, w, h, pixels.")
        .def(py::init<>())
        .def(py::init([](double x, double y, double w, double h) { return Box{x, y, w, h}; }), py::arg("x"), py::arg("y"),
             py::arg("w"), py::arg("h"))
        .def_readwrite("x", &Box::x)
        .def_readwrite("y", &Box::y)
        .def_readwrite("w", &Box::w)
        .def_readwrite("h", &Box::h)
        .def("as_list", [](const Box& b) { return std::array<double, 4>{b.x, b.y, b.w, b.h}; })
        .def("__repr__", [](const Box& b) {
            return "Box(" + std::to_string(b.x) + ", " + std::to_string(b.y) + ", " + std::to_string(b.w) + ", " + std::to_string(b.h) + ")";
        });
    m.def("roi_from_box", &roi_from_box, py::arg("box"), py::arg("scale"), py::arg("width"), py::arg("height"));
    m.def("iou", &iou, py::arg("a"), py::arg("b"));

    m.def("imread", [](const std::string& path) {
        cv::Mat img;
        {
            py::gil_scoped_release nogil;
            img = padpose::imread(path);
        }
        return to_array(img);
    }, py::arg("path"), "Read an image file as uint8 BGR (ValueError if unreadable).");
    m.def("imdecode", [](const py::bytes& data) {
        std::string s = data;
        std::vector<unsigned char> v(s.begin(), s.end());
        cv::Mat img;
        {
            py::gil_scoped_release nogil;
            img = padpose::imdecode(v);
        }
        return to_array(img);
    }, py::arg("data"));
    m.def("imencode", [](const py::handle& img, const std::string& ext, int quality) {
        const cv::Mat mm = mat_view(img);
        std::vector<unsigned char> out;
        {
            py::gil_scoped_release nogil;
            out = padpose::imencode(mm, ext, quality);
        }
        return py::bytes(reinterpret_cast<const char*>(out.data()), out.size());
    }, py::arg("image"), py::arg("ext") = ".jpg", py::arg("quality") = 95);
    m.def("imwrite", [](const std::string& path, const py::handle& img, int quality) {
        const cv::Mat mm = mat_view(img);
        py::gil_scoped_release nogil;
        padpose::imwrite(path, mm, quality);
    }, py::arg("path"), py::arg("image"), py::arg("quality") = 95);
    m.def("letterbox", [](const py::handle& img, int w, int h) {
        const cv::Mat mm = mat_view(img);
        Letterbox lb;
        {
            py::gil_scoped_release nogil;
            lb = padpose::letterbox(mm, w, h);
        }
        return py::make_tuple(to_array(lb.image), lb.scale, lb.pad_x, lb.pad_y);
    }, py::arg("image"), py::arg("width"), py::arg("height"), "YOLO letterbox: (image, scale, pad_x, pad_y).");
    auto unary = [&m](const char* name, auto fn, const char* doc) {
        m.def(name, [fn](const py::handle& img, double a, double b) {
            const cv::Mat mm = mat_view(img);
            cv::Mat out;
            {
                py::gil_scoped_release nogil;
                out = fn(mm, a, b);
            }
            return to_array(out);
        }, py::arg("image"), py::arg("a"), py::arg("b") = 0.0, doc);
    };
    m.def("resize", [](const py::handle& img, int w, int h) {
        const cv::Mat mm = mat_view(img);
        cv::Mat out;
        {
            py::gil_scoped_release nogil;
            out = padpose::resize(mm, w, h);
        }
        return to_array(out);
    }, py::arg("image"), py::arg("width"), py::arg("height"));
    unary("gaussian_blur", [](const cv::Mat& i, double s, double) { return padpose::gaussian_blur(i, s); },
          "gaussian_blur(image, sigma_px)");
    unary("motion_blur", [](const cv::Mat& i, double l, double a) { return padpose::motion_blur(i, l, a); },
          "motion_blur(image, length_px, angle_deg)");
    m.def("to_gray", [](const py::handle& img) { return to_array(padpose::to_gray(mat_view(img))); }, py::arg("image"));
}
