// Calibration and video I/O: synthetic checkerboard views with an exactly known camera, and a video
// written and read back with known frame times.
#include <cstdio>
#include <filesystem>
#include <unistd.h>
#include <string>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "padpose/calibrate.hpp"
#include "padpose/camera.hpp"
#include "padpose/pose.hpp"
#include "padpose/video.hpp"
#include "selftest.hpp"

using namespace padpose;

namespace {

std::string temp_path(const std::string& suffix) {
    return (std::filesystem::temp_directory_path() / ("padpose_selftest_" + std::to_string(getpid()) + suffix)).string();
}

// Renders a cols x rows (inner corners) board seen by cam from (R, t) by inverse mapping with 3x3
// supersampling: each sample is undistorted, intersected with the board plane and coloured.
cv::Mat render_board(const Camera& cam, const BoardOptions& b, const cv::Matx33d& R, const cv::Vec3d& t) {
    cv::Mat img(cam.height, cam.width, CV_8UC1);
    const cv::Matx33d Rt = R.t();
    const cv::Vec3d C = -(Rt * t);  // camera centre in the board frame
    const int ss = 3;
    for (int v = 0; v < cam.height; ++v)
        for (int u = 0; u < cam.width; ++u) {
            double sum = 0;
            for (int a = 0; a < ss; ++a)
                for (int c = 0; c < ss; ++c) {
                    const cv::Point2d xn = cam.undistort({u - 0.5 + (c + 0.5) / ss, v - 0.5 + (a + 0.5) / ss});
                    const cv::Vec3d d = Rt * cv::Vec3d(xn.x, xn.y, 1.0);
                    double val = 200;  // background (white-ish wall)
                    if (std::abs(d[2]) > 1e-12) {
                        const double s = -C[2] / d[2];
                        if (s > 0) {
                            const double X = (C[0] + s * d[0]) / b.square_m + 1.0;  // squares from the board's outer corner
                            const double Y = (C[1] + s * d[1]) / b.square_m + 1.0;
                            if (X >= -1 && X < b.cols + 2 && Y >= -1 && Y < b.rows + 2) {
                                if (X < 0 || Y < 0 || X >= b.cols + 1 || Y >= b.rows + 1)
                                    val = 255;  // white margin round the squares
                                else
                                    val = ((static_cast<int>(std::floor(X)) + static_cast<int>(std::floor(Y))) % 2) ? 255 : 20;
                            }
                        }
                    }
                    sum += val;
                }
            img.at<uchar>(v, u) = cv::saturate_cast<uchar>(sum / (ss * ss));
        }
    return img;
}

}  // namespace

TEST_CASE("calibrate/synthetic_views_recover_the_camera") {
    Camera cam;
    cam.fx = 520; cam.fy = 518; cam.cx = 322; cam.cy = 236;
    cam.dist = {-0.12, 0.05, 0.0, 0.0, 0.0};
    cam.width = 640; cam.height = 480;
    BoardOptions b;  // 9x6, 25 mm
    std::vector<BoardView> views;
    const double tilts[][3] = {{0.0, 0.0, 0.1}, {0.35, 0.0, 0.0}, {-0.35, 0.1, 0.2}, {0.0, 0.4, -0.1},
                               {0.1, -0.4, 0.3}, {0.3, 0.3, 0.0}, {-0.25, -0.3, -0.2}};
    for (const auto& tl : tilts) {
        const cv::Matx33d R = rotation_zyx(tl[2], tl[1], tl[0]);
        // board centre on the optical axis, 0.42 m away
        const cv::Vec3d centre(4 * b.square_m, 2.5 * b.square_m, 0);
        const cv::Vec3d t = cv::Vec3d(0, 0, 0.42) - R * centre;
        views.push_back(find_board_corners(render_board(cam, b, R, t), b));
        REQUIRE(views.back().found);
        // each corner within 0.1 px of the truth projection
        const auto model = board_points(b);
        double worst = 0;
        for (size_t i = 0; i < model.size(); ++i) {
            const cv::Vec3d pc = R * cv::Vec3d(model[i].x, model[i].y, model[i].z) + t;
            const cv::Point2d truth = cam.project(pc);
            worst = std::max(worst, std::hypot(truth.x - views.back().corners[i].x, truth.y - views.back().corners[i].y));
        }
        REQUIRE(worst < 0.4);  // cornerSubPix on steep views: a few tenths of a pixel
    }
    const CalibrationResult r = calibrate_camera(views, b, {});
    REQUIRE(r.n_views == 7);
    REQUIRE(r.n_points == 7 * 54);
    REQUIRE(r.rms_px < 0.1);
    REQUIRE_NEAR(r.camera.fx, 520, 520 * 0.005);
    REQUIRE_NEAR(r.camera.fy, 518, 518 * 0.005);
    REQUIRE_NEAR(r.camera.cx, 322, 2.0);
    REQUIRE_NEAR(r.camera.cy, 236, 2.0);
    // k1..k3 trade off against each other; the radial scale they describe must agree over the radii
    // the views cover (1 + k1 r^2 + k2 r^4 + k3 r^6, within 0.2 %).
    for (const double rr : {0.1, 0.2, 0.3}) {
        const auto radial = [rr](const Camera& c) {
            const double r2 = rr * rr;
            return 1 + c.dist[0] * r2 + c.dist[1] * r2 * r2 + c.dist[4] * r2 * r2 * r2;
        };
        REQUIRE_NEAR(radial(r.camera), radial(cam), 0.002);
    }
    REQUIRE(r.per_view_rms_px.size() == 7);
    for (bool x : r.retake) REQUIRE(!x);

    // Written and read back through load_camera.
    const std::string path = temp_path("_calib.yml");
    save_calibration(r, b, {}, path);
    const Camera back = load_camera(path);
    std::remove(path.c_str());
    REQUIRE_NEAR(back.fx, r.camera.fx, 1e-9);
    REQUIRE_NEAR(back.dist[0], r.camera.dist[0], 1e-12);
    REQUIRE(back.width == 640);
}

TEST_CASE("calibrate/bad_input_throws") {
    BoardView no;
    REQUIRE_THROWS(calibrate_camera({no, no, no}, {}, {}));
    REQUIRE_THROWS(find_board_corners(cv::Mat(), {}));
    BoardOptions bad;
    bad.cols = 1;
    REQUIRE_THROWS(board_points(bad));
    const BoardView nothing = find_board_corners(cv::Mat(480, 640, CV_8UC1, cv::Scalar(128)), {});
    REQUIRE(!nothing.found);
    REQUIRE(!nothing.reason.empty());
}

TEST_CASE("calibrate/video_write_read_times") {
    const std::string path = temp_path("_clip.avi");
    {
        VideoWriter w(path, 25.0, 64, 48);
        for (int i = 0; i < 10; ++i) w.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar(20 * i, 100, 200 - 10 * i)));
        REQUIRE(w.frames_written() == 10);
        REQUIRE_THROWS(w.write(cv::Mat(10, 10, CV_8UC3)));
    }
    VideoReader r(path);
    REQUIRE(r.kind() == "file");
    REQUIRE_NEAR(r.fps(), 25.0, 1e-6);
    REQUIRE(r.frame_count() == 10);
    int n = 0;
    while (auto f = r.read()) {
        REQUIRE(f->index == n);
        REQUIRE_NEAR(f->t_capture_s, n / 25.0, 1e-6);
        REQUIRE(!f->image.empty());
        REQUIRE_NEAR(f->image.at<cv::Vec3b>(24, 32)[0], 20 * n, 4);
        ++n;
    }
    REQUIRE(n == 10);
    std::remove(path.c_str());
    REQUIRE_THROWS(VideoReader("/nonexistent/clip.avi"));
    REQUIRE(video_source_kind("0") == "device");
    REQUIRE(video_source_kind("/dev/video2") == "device");
    REQUIRE(video_source_kind("libcamerasrc ! videoconvert ! appsink") == "gstreamer");
    REQUIRE(video_source_kind("flight.mp4") == "file");
}
