// padpose_fuzz: a fuzz target for the C++ core over images, boxes, cameras, pads and options.
//
// Each input drives one call of the public API: the corner stage (lines, paper, sharp), the Sharp quads,
// the pose, the image operations, camera and pad files, ROI arithmetic and the board. Values come from the
// input in several forms (the benign base value, raw IEEE doubles: NaN, inf, 1e308, denormals, the base
// scaled or nudged, special integers), so both hostile and nearly right inputs reach deep into the stages.
// The rule it checks: every call returns (found or not, with finite points) or throws std::invalid_argument;
// any other exception, a crash, a sanitizer report, a hang (-timeout) or a runaway allocation
// (-malloc_limit_mb) is a failure.
//
// Built with clang's libFuzzer (PADPOSE_FUZZ=ON, -fsanitize=fuzzer), or, where that is not there, as a
// seeded random driver with its own main() (PADPOSE_FUZZ_DRIVER): `padpose_fuzz [-runs=N] [-seed=S]
// [-max_len=L] [FILE|DIR ...]` runs the corpus files, then N random inputs. tools/sanitize.sh runs it.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <typeinfo>
#include <vector>

#include <unistd.h>

#include <opencv2/core.hpp>
#include <opencv2/core/utils/logger.hpp>

#include "padpose/calibrate.hpp"
#include "padpose/camera.hpp"
#include "padpose/corners.hpp"
#include "padpose/image.hpp"
#include "padpose/pad.hpp"
#include "padpose/pose.hpp"
#include "padpose/roi.hpp"
#include "padpose/sharp.hpp"
#include "../tests/test_util.hpp"

using namespace padpose;

namespace {

/// Reads values off the input; an exhausted input gives the base values (so short inputs are benign).
class In {
public:
    In(const uint8_t* d, size_t n) : d_(d), n_(n) {}
    bool left() const { return i_ < n_; }
    uint8_t u8() { return i_ < n_ ? d_[i_++] : 0; }
    uint32_t u32() {
        uint32_t v = 0;
        for (int k = 0; k < 4; ++k) v = (v << 8) | u8();
        return v;
    }
    double raw() {
        uint64_t v = 0;
        for (int k = 0; k < 8; ++k) v = (v << 8) | u8();
        double x;
        std::memcpy(&x, &v, sizeof x);
        return x;
    }
    /// A double near `base`, or a hostile one.
    double f64(double base) {
        static const double scale[] = {0.0, -1.0, 1e-300, 1e300, 0.5, 2.0, 10.0, 100.0, 1e6, -1e6, 1.0 + 1e-12, 1e-6};
        static const double special[] = {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                                         -std::numeric_limits<double>::infinity(), std::numeric_limits<double>::max(),
                                         -std::numeric_limits<double>::max(), std::numeric_limits<double>::denorm_min(),
                                         std::numeric_limits<double>::min(), 0.0, -0.0, 1e20, -1e20, 2147483648.0,
                                         -2147483649.0, 1e-300};
        switch (u8() % 10) {
            case 1: return raw();
            case 2: return base * scale[u8() % (sizeof scale / sizeof *scale)];
            case 3: return base + static_cast<int8_t>(u8()) / 16.0;
            case 4: return special[u8() % (sizeof special / sizeof *special)];
            case 5: return base * (1.0 + static_cast<int16_t>(u8() << 8 | u8()) / 32768.0);
            default: return base;
        }
    }
    int i32(int base) {
        static const int special[] = {0, -1, 1, 2, 3, 7, 100, 1000, 100000, 1 << 30, std::numeric_limits<int>::max(),
                                      std::numeric_limits<int>::min()};
        switch (u8() % 8) {
            case 1: return static_cast<int>(u32());
            case 2: return special[u8() % (sizeof special / sizeof *special)];
            case 3: return base + static_cast<int8_t>(u8());
            default: return base;
        }
    }
    std::vector<uint8_t> rest(size_t max) {
        const size_t k = std::min(max, n_ - std::min(i_, n_));
        std::vector<uint8_t> v(d_ + i_, d_ + i_ + k);
        i_ += k;
        return v;
    }

private:
    const uint8_t* d_;
    size_t n_, i_ = 0;
};

/// Three pads seen by the preset camera at quarter resolution (160 x 120), with their boxes: found by the
/// corner stage, so perturbed inputs start from a real detection.
struct Scene {
    Camera cam;
    PadModel pad;
    cv::Mat img;
    Box box;
    std::vector<cv::Point2d> corners;
};

const std::vector<Scene>& scenes() {
    static const std::vector<Scene> s = [] {
        std::vector<Scene> v;
        const Camera cam = camera_preset("rpi_v2_640x480").scaled(0.25);
        const double poses[3][6] = {{4.0, 0.2, -0.1, 0.6, 0.04, -0.03}, {3.0, -0.1, 0.1, 2.0, -0.06, 0.05}, {6.0, 0.5, 0.4, 4.0, 0.0, 0.0}};
        for (int k = 0; k < 3; ++k) {
            Scene sc;
            sc.cam = cam;
            sc.pad = pad_preset(k == 2 ? "sharp_squares" : "paper");
            if (k == 2) sc.pad.width_m = sc.pad.height_m = 1.2;
            cv::Matx33d R;
            cv::Vec3d t;
            const double* p = poses[k];
            testutil::pose_above(p[0], p[1], p[2], p[3], p[4], p[5], R, t);
            sc.img = testutil::render_pad(cam, sc.pad, R, t, 2);
            double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
            for (const auto& c : sc.pad.corners()) {
                const cv::Point2d u = cam.project(R * cv::Vec3d(c.x, c.y, c.z) + t);
                sc.corners.push_back(u);
                x0 = std::min(x0, u.x), y0 = std::min(y0, u.y), x1 = std::max(x1, u.x), y1 = std::max(y1, u.y);
            }
            sc.box = {x0 - 0.5, y0 - 0.5, x1 - x0 + 1, y1 - y0 + 1};
            v.push_back(sc);
        }
        return v;
    }();
    return s;
}

void require(bool ok, const char* what) {
    if (!ok) {
        std::fprintf(stderr, "padpose_fuzz: broken promise: %s\n", what);
        std::abort();
    }
}

/// PADPOSE_FUZZ_VERBOSE=1: one line per input, what it gave (to see what a seed reaches).
const bool verbose = std::getenv("PADPOSE_FUZZ_VERBOSE") != nullptr;

void check(const PadObservation& o) {
    if (verbose) std::fprintf(stderr, "  found %d (%s), %zu points\n", o.found, o.reason.c_str(), o.points.size());
    for (const auto& p : o.points) require(std::isfinite(p.x) && std::isfinite(p.y), "observation points finite");
    for (const auto& p : o.corners) require(std::isfinite(p.x) && std::isfinite(p.y), "observation corners finite");
    if (o.found) require(o.corners.size() == 4 && o.points.size() == o.point_ids.size(), "a found pad has 4 corners");
}

Camera camera_from(In& in, Camera c) {
    c.fx = in.f64(c.fx), c.fy = in.f64(c.fy), c.cx = in.f64(c.cx), c.cy = in.f64(c.cy);
    for (double& d : c.dist) d = in.f64(d);
    c.width = in.i32(c.width), c.height = in.i32(c.height);
    return c;
}

Box box_from(In& in, const Box& b) { return {in.f64(b.x), in.f64(b.y), in.f64(b.w), in.f64(b.h)}; }

PadModel pad_from(In& in, PadModel p) {
    p.width_m = in.f64(p.width_m), p.height_m = in.f64(p.height_m);
    static const char* colours[] = {"red", "green", "blue", "white", "black", "yellow", "pink", ""};
    const uint8_t q = in.u8();
    if (q % 4 == 1) p.quadrants.clear();
    if (q % 4 == 2) p.quadrants[in.u8() % 4] = colours[in.u8() % 8];
    if (q % 4 == 3) p.quadrants.resize(in.u8() % 6, "red");
    return p;
}

/// The scene's image, or that image with bytes of the input written over it, or a small image made of them.
cv::Mat image_from(In& in, const Scene& sc) {
    const uint8_t mode = in.u8() % 4;
    if (mode == 1) {
        cv::Mat m = sc.img.clone();
        const int n = in.u8();
        for (int k = 0; k < n && in.left(); ++k) m.data[in.u32() % m.total() * 3] = in.u8();
        return m;
    }
    if (mode == 2) {
        const int w = 1 + in.u8() % 200, h = 1 + in.u8() % 160, ch = in.u8() % 2 ? 3 : 1;
        cv::Mat m(h, w, CV_8UC(ch), cv::Scalar::all(in.u8()));
        const auto bytes = in.rest(m.total() * m.elemSize());
        if (!bytes.empty()) std::memcpy(m.data, bytes.data(), bytes.size());
        return m;
    }
    if (mode == 3) {
        cv::Mat g;
        cv::extractChannel(sc.img, g, 0);
        return g;
    }
    return sc.img;
}

void fuzz_corners(In& in, int method) {
    const Scene& sc = scenes()[in.u8() % scenes().size()];
    const cv::Mat img = image_from(in, sc);
    const Box box = box_from(in, sc.box);
    const Camera cam = camera_from(in, sc.cam);
    const PadModel pad = pad_from(in, sc.pad);
    if (method == 2) {
        SharpOptions o;
        o.roi_scale = in.f64(o.roi_scale), o.light_pct = in.f64(o.light_pct), o.dark_pct = in.f64(o.dark_pct);
        o.hist_tail = in.f64(o.hist_tail), o.min_area_px = in.i32(o.min_area_px), o.max_side_dev_px = in.f64(o.max_side_dev_px);
        o.subpixel = in.u8() % 4 != 1, o.edge_radius_px = in.f64(o.edge_radius_px), o.min_contrast = in.f64(o.min_contrast);
        o.refine_iterations = in.i32(o.refine_iterations), o.min_box_iou = in.f64(o.min_box_iou);
        if (in.u8() % 4 == 1) {
            for (const auto& q : find_quads_sharp(img, box, cam, in.u8() % 2, o))
                for (const auto& p : q) require(std::isfinite(p.x) && std::isfinite(p.y), "quad corners finite");
            return;
        }
        const PadObservation obs = detect_corners_sharp(img, box, cam, pad, o);
        check(obs);
        if (obs.found) {
            const PoseEstimate pe = estimate_pose_sharp(obs, cam, pad, std::nullopt, {}, in.f64(2.0));
            (void)pe;
        }
        return;
    }
    CornerOptions o;
    o.method = method == 1 ? CornerMethod::Paper : CornerMethod::Lines;
    o.roi_scale = in.f64(o.roi_scale), o.hough_keep = in.i32(o.hough_keep), o.subpixel = in.u8() % 4 != 1;
    o.label = in.u8() % 4 != 1, o.inner_points = in.u8() % 4 != 1, o.work_max_px = in.f64(o.work_max_px);
    o.refine_iterations = in.i32(o.refine_iterations), o.min_label_margin = in.f64(o.min_label_margin);
    o.max_edge_rms_px = in.f64(o.max_edge_rms_px), o.max_colour_spread = in.f64(o.max_colour_spread);
    o.edge_chroma_weight = in.f64(o.edge_chroma_weight), o.edge_chroma_reach_px = in.f64(o.edge_chroma_reach_px);
    std::vector<cv::Point2d> prior;
    if (in.u8() % 3 == 1)
        for (const auto& c : sc.corners) prior.emplace_back(in.f64(c.x), in.f64(c.y));
    const PadObservation obs = detect_corners(img, box, cam, pad, o, prior);
    check(obs);
    if (obs.found) {
        std::vector<cv::Point3d> model;
        const auto P = pad.points();
        for (int id : obs.point_ids) model.push_back(P[static_cast<size_t>(id)]);
        const PoseEstimate pe = estimate_pose(obs.points, model, cam, std::nullopt, {}, obs.point_sigma_px);
        if (pe.ok) require(std::isfinite(pe.position_m[0] + pe.position_m[1] + pe.position_m[2]), "an ok pose is finite");
    }
}

void fuzz_pose(In& in) {
    const Scene& sc = scenes()[in.u8() % scenes().size()];
    const Camera cam = camera_from(in, sc.cam);
    const PadModel pad = pad_from(in, sc.pad);
    const auto P = pad.points();
    const size_t n = in.u8() % 14;
    std::vector<cv::Point2d> px;
    std::vector<cv::Point3d> model;
    std::vector<double> sigma;
    for (size_t i = 0; i < n; ++i) {
        const cv::Point3d X = P[i % P.size()];
        const cv::Point2d u = i < 4 ? sc.corners[i] : cv::Point2d(80 + 20 * X.x, 60 - 20 * X.y);
        px.emplace_back(in.f64(u.x), in.f64(u.y));
        model.emplace_back(in.f64(X.x), in.f64(X.y), in.u8() % 8 == 1 ? in.f64(0.1) : 0.0);
        if (in.u8() % 2) sigma.push_back(in.f64(0.2));
    }
    if (sigma.size() != px.size() && in.u8() % 2) sigma.clear();
    std::optional<Attitude> att;
    if (in.u8() % 2) att = Attitude{in.f64(0.05), in.f64(-0.03), in.f64(0.6)};
    PoseOptions o;
    o.method = static_cast<PoseMethod>(in.u8() % 4);
    o.refine = in.u8() % 4 != 1, o.attitude_sigma_deg = in.f64(o.attitude_sigma_deg);
    o.pixel_sigma_floor = in.f64(o.pixel_sigma_floor), o.max_iterations = in.i32(o.max_iterations);
    o.max_reprojection_px = in.f64(o.max_reprojection_px), o.max_reprojection_frac = in.f64(o.max_reprojection_frac);
    if (in.u8() % 8 == 1) o.R_body_cam(0, 0) = in.f64(o.R_body_cam(0, 0));
    switch (in.u8() % 3) {
        case 0: {
            const PoseEstimate pe = estimate_pose(px, model, cam, att, o, sigma);
            if (pe.ok) require(std::isfinite(pe.position_m[0] + pe.position_m[1] + pe.position_m[2]), "an ok pose is finite");
            break;
        }
        case 1: (void)solve_pose_linear(px, model); break;
        default: (void)reprojection_bound_px(px, o); break;
    }
}

void fuzz_image(In& in) {
    const Scene& sc = scenes()[in.u8() % scenes().size()];
    const uint8_t op = in.u8() % 8;
    if (op == 0) {
        const auto bytes = in.rest(1 << 16);
        const cv::Mat m = imdecode(bytes);
        require(m.cols <= kMaxImageSide && m.rows <= kMaxImageSide, "decoded image within bounds");
        return;
    }
    const cv::Mat img = image_from(in, sc);
    switch (op) {
        case 1: (void)letterbox(img, in.i32(64), in.i32(48)); break;
        case 2: (void)resize(img, in.i32(80), in.i32(60)); break;
        case 3: (void)gaussian_blur(img, in.f64(1.0)); break;
        case 4: (void)motion_blur(img, in.f64(3.0), in.f64(30.0)); break;
        case 5: (void)to_gray(img); break;
        case 6: (void)imencode(img, in.u8() % 2 ? ".png" : ".jpg", in.i32(90)); break;
        default: {
            BoardOptions b;
            b.cols = in.i32(b.cols), b.rows = in.i32(b.rows), b.square_m = in.f64(b.square_m);
            b.subpix_window = in.i32(b.subpix_window), b.fast_check = in.u8() % 4 != 1;
            if (in.u8() % 2) {
                (void)board_points(b);
            } else {
                (void)find_board_corners(img, b);
            }
        }
    }
}

void fuzz_files(In& in) {
    // Camera and pad files: the input's bytes after a chosen opening, through the loaders.
    struct TempFile {
        std::string path;
        TempFile() {
            char name[] = "/tmp/padpose_fuzz_XXXXXX";
            const int fd = mkstemp(name);
            if (fd >= 0) close(fd);
            path = name;
        }
        ~TempFile() { std::remove(path.c_str()); }
    };
    static const TempFile tmp;
    const std::string& path = tmp.path;
    static const char* openings[] = {"", "%YAML:1.0\n---\n", "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n",
                                     "<?xml version=\"1.0\"?>\n<opencv_storage>\n", "width_m: 1.42\nheight_m: 1.12\n"};
    const uint8_t which = in.u8();
    const auto bytes = in.rest(4096);
    FILE* f = std::fopen(path.c_str(), "wb");
    if (!f) return;
    std::fputs(openings[which % 5], f);
    std::fwrite(bytes.data(), 1, bytes.size(), f);
    std::fclose(f);
    // Removed after each load (libFuzzer ends some runs without static destructors): no file is left behind.
    struct Remove {
        const std::string& p;
        ~Remove() { std::remove(p.c_str()); }
    } remove_after{path};
    if (which & 0x80) {
        const PadModel p = load_pad(path);
        require(std::isfinite(p.width_m) && p.width_m > 0, "a loaded pad is valid");
    } else {
        const Camera c = load_camera(path);
        c.validate();
    }
}

void fuzz_roi(In& in) {
    const Box b = box_from(in, {10, 20, 30, 40});
    const int w = in.i32(640), h = in.i32(480);
    switch (in.u8() % 4) {
        case 0: {
            const Box r = roi_from_box(b, in.f64(1.5), w, h);
            require(std::isfinite(r.x + r.y + r.w + r.h), "roi finite");
            break;
        }
        case 1: {
            const cv::Rect r = to_rect(b, std::max(w, 0), std::max(h, 0));
            require(r.width >= 0 && r.height >= 0, "rect not negative");
            break;
        }
        case 2: (void)iou(b, box_from(in, b)); break;
        default: {
            std::vector<cv::Point2d> q;
            for (int k = 0, n = in.u8() % 6; k < n; ++k) q.emplace_back(in.f64(k * 10.0), in.f64(k % 2 * 10.0));
            (void)order_clockwise(q);
        }
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    static const bool quiet = [] {
        cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
        cv::setNumThreads(1);
        return true;
    }();
    (void)quiet;
    In in(data, size);
    try {
        switch (in.u8() % 8) {
            case 0: case 1: fuzz_corners(in, 0); break;
            case 2: fuzz_corners(in, 1); break;
            case 3: fuzz_corners(in, 2); break;
            case 4: fuzz_pose(in); break;
            case 5: fuzz_image(in); break;
            case 6: fuzz_files(in); break;
            default: fuzz_roi(in); break;
        }
    } catch (const std::invalid_argument& e) {
        if (verbose) std::fprintf(stderr, "  refused: %s\n", e.what());  // bad input, refused as the API promises
    } catch (const std::exception& e) {
        std::fprintf(stderr, "padpose_fuzz: %s escaped the API (only std::invalid_argument may): %s\n", typeid(e).name(), e.what());
        std::abort();
    }
    return 0;
}

#ifdef PADPOSE_FUZZ_DRIVER
// The seeded random driver for builds without libFuzzer: the corpus files, then random inputs.
#include <dirent.h>
#include <sys/stat.h>

#include <chrono>
#include <fstream>
#include <iterator>
#include <random>

namespace {
void run_file(const std::string& path, long& n) {
    std::ifstream f(path, std::ios::binary);
    const std::vector<uint8_t> v((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    LLVMFuzzerTestOneInput(v.data(), v.size());
    ++n;
}
}  // namespace

int main(int argc, char** argv) {
    long runs = 10000, seed = 1, max_len = 512;
    double max_time = 0;
    std::vector<std::string> inputs;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a.rfind("-runs=", 0) == 0) runs = std::atol(a.c_str() + 6);
        else if (a.rfind("-seed=", 0) == 0) seed = std::atol(a.c_str() + 6);
        else if (a.rfind("-max_len=", 0) == 0) max_len = std::atol(a.c_str() + 9);
        else if (a.rfind("-max_total_time=", 0) == 0) max_time = std::atof(a.c_str() + 16);
        else if (a[0] != '-') inputs.push_back(a);
    }
    const auto t0 = std::chrono::steady_clock::now();
    long n_corpus = 0, n_random = 0;
    for (const auto& in : inputs) {
        struct stat st {};
        if (stat(in.c_str(), &st) != 0) continue;
        if (S_ISDIR(st.st_mode)) {
            if (DIR* d = opendir(in.c_str())) {
                while (const dirent* e = readdir(d))
                    if (e->d_name[0] != '.') run_file(in + "/" + e->d_name, n_corpus);
                closedir(d);
            }
        } else {
            run_file(in, n_corpus);
        }
    }
    std::mt19937_64 rng(static_cast<uint64_t>(seed));
    std::vector<uint8_t> buf;
    for (; n_random < runs; ++n_random) {
        if (max_time > 0 && std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > max_time) break;
        buf.resize(rng() % static_cast<uint64_t>(max_len + 1));
        for (auto& b : buf) b = static_cast<uint8_t>(rng());
        LLVMFuzzerTestOneInput(buf.data(), buf.size());
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("padpose_fuzz (seeded driver): %ld corpus inputs + %ld random inputs (seed %ld) in %.1f s, 0 failures\n",
                n_corpus, n_random, seed, secs);
    return 0;
}
#endif
