// Bindings for OpenCV's worker-thread count, so benchmarks can run the core on one thread.
#include <stdexcept>
#include <string>

#include <opencv2/core/utility.hpp>
#include <pybind11/pybind11.h>

namespace py = pybind11;

namespace {
constexpr int kMaxThreads = 256;  // more worker threads than any machine this runs on has cores
}  // namespace

void bind_threads(py::module_& m) {
    m.def("set_num_threads", [](int n) {
        if (n > kMaxThreads) throw std::invalid_argument("set_num_threads: at most " + std::to_string(kMaxThreads) + " threads");
        cv::setNumThreads(n);
    }, py::arg("n"),
          "Threads OpenCV may use inside the core (cv::setNumThreads): 1 = run on the calling thread only, "
          "0 or less = OpenCV's default, at most 256.");
    m.def("get_num_threads", []() { return cv::getNumThreads(); }, "OpenCV's current thread count.");
}
