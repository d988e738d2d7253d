#include <cmath>

#include <opencv2/calib3d.hpp>

#include "padpose/edgetrack.hpp"
#include "selftest.hpp"
#include "test_util.hpp"

using namespace padpose;

namespace {

constexpr double kDeg = M_PI / 180.0;

/// render_pad averages encoded levels: its edges are symmetric on the levels, so the tests' tracker reads
/// them as linear (the tone curve the image has).
EdgeTrackOptions linear_opts() {
    EdgeTrackOptions o;
    o.tone = parse_tone("linear");
    return o;
}

/// The range a rangefinder along the body's down axis reads at R_cam_pad, t_cam_pad (default mount).
double true_range(const cv::Matx33d& R, const cv::Vec3d& t) {
    const cv::Vec3d n = R * cv::Vec3d(0, 0, 1);
    return n.dot(t) / n[2];
}

/// A prediction off the truth as one frame of a landing: the camera moved by dC (pad frame, m), rotated by
/// d_yaw about the vertical.
void perturb(const cv::Matx33d& R, const cv::Vec3d& t, const cv::Vec3d& dC, double d_yaw, cv::Matx33d& Rp, cv::Vec3d& tp) {
    const cv::Vec3d C = -(R.t() * t) + dC;
    Rp = R * rotation_zyx(d_yaw, 0, 0);  // R_cam_pad Rz: the pad turned under the camera
    tp = -(Rp * C);
}

double lateral_err(const EdgeTrack& e, const cv::Vec3d& t) { return std::hypot(e.pose.t_cam_pad[0] - t[0], e.pose.t_cam_pad[1] - t[1]); }

}  // namespace

TEST_CASE("edgetrack/jacobian_matches_finite_differences") {
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(1.2, 0.1, -0.05, 0.7, 0.1, -0.08, R, t);
    const cv::Vec3d X0(0.3, -0.2, 0), D(0.6, 0.8, 0);
    const cv::Point2d xm(0.11, -0.07);
    cv::Matx<double, 1, 6> J;
    detail::edge_line_residual(X0, D, xm, 500.0, R, t, &J);
    const double h = 1e-6;
    for (int k = 0; k < 6; ++k) {
        cv::Vec3d w(0, 0, 0), d(0, 0, 0);
        (k < 3 ? w[k] : d[k - 3]) = h;
        cv::Matx33d Wp, Wm;
        cv::Rodrigues(w, Wp);
        cv::Rodrigues(-w, Wm);
        const double rp = detail::edge_line_residual(X0, D, xm, 500.0, Wp * R, t + d);
        const double rm = detail::edge_line_residual(X0, D, xm, 500.0, Wm * R, t - d);
        REQUIRE_NEAR(J(0, k), (rp - rm) / (2 * h), 1e-4 * std::max(1.0, std::abs(J(0, k))));
    }
}

TEST_CASE("edgetrack/distortion_max_radius2") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const double s = distortion_max_radius2(cam);
    // 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 = 0 at s (k1 0.17, k2 -0.27, k3 -0.20).
    REQUIRE_NEAR(1 + 3 * 0.17 * s - 5 * 0.27 * s * s - 7 * 0.20 * s * s * s, 0.0, 1e-9);
    REQUIRE(s > 0.7 && s < 0.8);
    Camera pin = cam;
    pin.dist = {0, 0, 0, 0, 0};
    REQUIRE(std::isinf(distortion_max_radius2(pin)));
}

TEST_CASE("edgetrack/whole_pad_in_view_without_priors") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R, Rp;
    cv::Vec3d t, tp;
    testutil::pose_above(3.0, 0.15, -0.1, 35 * kDeg, 6 * kDeg, -4 * kDeg, R, t);
    const cv::Mat img = testutil::render_pad(cam, pad, R, t, 2);
    perturb(R, t, {0.03, -0.02, 0.04}, 1.5 * kDeg, Rp, tp);
    const EdgeTrack e = track_edges(img, cam, pad, Rp, tp, std::nullopt, std::nullopt, linear_opts());
    REQUIRE(e.pose.ok);
    REQUIRE(!e.pose.attitude_used && !e.range_used && e.labelled);
    REQUIRE(lateral_err(e, t) < 0.002 * 3.0);
    REQUIRE(std::abs(e.pose.t_cam_pad[2] - t[2]) < 0.005 * 3.0);
    REQUIRE(rotation_angle_deg(e.pose.R_cam_pad, R) < 0.5);
    for (int k = 0; k < kNumPadEdges; ++k) REQUIRE(e.edge_points[static_cast<size_t>(k)] >= 10);
    REQUIRE(e.pose.reprojection_rms_px < 0.3);
    // The corners through the pose are the truth's projections.
    const auto truth = pad.corners();
    for (size_t i = 0; i < 4; ++i) {
        const cv::Point2d p = cam.project(R * cv::Vec3d(truth[i].x, truth[i].y, 0) + t);
        REQUIRE(std::hypot(e.corners[i].x - p.x, e.corners[i].y - p.y) < 0.5);
    }
}

TEST_CASE("edgetrack/low_altitude_inner_lines_with_attitude_and_range") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R, Rp;
    cv::Vec3d t, tp;
    const double h = 0.6;
    testutil::pose_above(h, 0.03, 0.02, -120 * kDeg, 5 * kDeg, 8 * kDeg, R, t);
    const cv::Mat img = testutil::render_pad(cam, pad, R, t, 2);
    perturb(R, t, {-0.02, 0.025, 0.03}, -2 * kDeg, Rp, tp);
    const Attitude att{8.3 * kDeg, 4.6 * kDeg, 0.0};
    const double rng = true_range(R, t);
    const EdgeTrack e = track_edges(img, cam, pad, Rp, tp, att, RangeReading{rng * 1.01, 0.02 * rng}, linear_opts());
    REQUIRE(e.pose.ok);
    REQUIRE(e.pose.attitude_used && e.range_used);
    REQUIRE(e.edge_points[kEdgeVertical] >= 10 && e.edge_points[kEdgeHorizontal] >= 10);
    REQUIRE(lateral_err(e, t) < 0.01 * h);
    REQUIRE(std::abs(e.pose.t_cam_pad[2] - t[2]) < 0.02 * h);
    REQUIRE(e.pose.gravity_error_deg < 1.0);
    // The corners lie outside the image, outward from it (the lens model is continued, not folded back).
    for (const auto& c : e.corners) REQUIRE(std::isfinite(c.x) && (c.x < 0 || c.y < 0 || c.x > cam.width || c.y > cam.height));
    // The covariance is finite and its z sigma holds the range's 2 % (the inner lines say nothing of it).
    REQUIRE(std::sqrt(e.pose.t_cov(2, 2)) < 0.02 * rng);
    REQUIRE(std::sqrt(e.pose.t_cov(2, 2)) > 0.005 * rng);
}

TEST_CASE("edgetrack/refusals") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R, Rp;
    cv::Vec3d t, tp;
    testutil::pose_above(0.5, 0.0, 0.0, 20 * kDeg, 0, 0, R, t);
    const cv::Mat img = testutil::render_pad(cam, pad, R, t, 2);
    const Attitude att{0, 0, 0};
    const double rng = true_range(R, t);
    // Only the inner lines in view: with the range the pose is fixed, without it refused for that reason.
    const EdgeTrack with = track_edges(img, cam, pad, R, t, att, RangeReading{rng, 0.02 * rng}, linear_opts());
    REQUIRE(with.pose.ok);
    for (int k = 0; k < 4; ++k) REQUIRE(with.edge_points[static_cast<size_t>(k)] < 6);
    const EdgeTrack without = track_edges(img, cam, pad, R, t, att, std::nullopt, linear_opts());
    REQUIRE(!without.pose.ok);
    REQUIRE(without.pose.reason.find("no outer side") != std::string::npos);
    // A prediction turned by a quadrant: the colours are in the wrong order.
    perturb(R, t, {0, 0, 0}, 90 * kDeg, Rp, tp);
    const EdgeTrack turned = track_edges(img, cam, pad, Rp, tp, att, RangeReading{rng, 0.02 * rng}, linear_opts());
    REQUIRE(!turned.pose.ok);
    // A prediction 0.2 m off (40 % of the height): the edges are not where it puts them.
    perturb(R, t, {0.2, 0.0, 0}, 0, Rp, tp);
    const EdgeTrack off = track_edges(img, cam, pad, Rp, tp, att, RangeReading{rng, 0.02 * rng}, linear_opts());
    REQUIRE(!off.pose.ok);
    // Bare ground: no pad.
    cv::Mat ground(cam.height, cam.width, CV_8UC3, cv::Scalar(120, 130, 125));
    cv::randn(ground, cv::Scalar(120, 130, 125), cv::Scalar(12, 12, 12));
    const EdgeTrack none = track_edges(ground, cam, pad, R, t, att, RangeReading{rng, 0.02 * rng}, linear_opts());
    REQUIRE(!none.pose.ok);
    REQUIRE(!none.pose.reason.empty());
    for (const auto* r : {&without, &turned, &off, &none}) REQUIRE(!r->pose.reason.empty());
}

TEST_CASE("edgetrack/bad_input") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(1.0, 0, 0, 0, 0, 0, R, t);
    const cv::Mat img(cam.height, cam.width, CV_8UC3, cv::Scalar(100, 100, 100));
    REQUIRE_THROWS(track_edges(cv::Mat(), cam, pad, R, t));
    REQUIRE_THROWS(track_edges(cv::Mat(240, 320, CV_8UC3, cv::Scalar(0)), cam, pad, R, t));       // not the camera's size
    REQUIRE_THROWS(track_edges(cv::Mat(cam.height, cam.width, CV_32FC3), cam, pad, R, t));
    REQUIRE_THROWS(track_edges(img, cam, pad, 2.0 * R, t));                                          // not a rotation
    REQUIRE_THROWS(track_edges(img, cam, pad, R, cv::Vec3d(0, NAN, 1)));
    REQUIRE_THROWS(track_edges(img, cam, pad, R, t, Attitude{NAN, 0, 0}));
    REQUIRE_THROWS(track_edges(img, cam, pad, R, t, std::nullopt, RangeReading{1.0, 0.0}));
    REQUIRE_THROWS(track_edges(img, cam, pad, R, t, std::nullopt, RangeReading{-1.0, 0.02}));
    PadModel plain = pad;
    plain.quadrants.clear();
    REQUIRE_THROWS(track_edges(img, cam, plain, R, t));
    auto bad = [&](auto set) {
        EdgeTrackOptions o;
        set(o);
        return track_edges(img, cam, pad, R, t, std::nullopt, std::nullopt, o);
    };
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.rounds = 0; }));
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.rounds = 9; }));
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.solver_iterations = 51; }));
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.max_samples_per_edge = 401; }));
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.search_max_px = 1000; }));
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.sample_spacing_px = NAN; }));
    REQUIRE_THROWS(bad([](EdgeTrackOptions& o) { o.tone.kind = ToneCurve::Kind::Gamma; o.tone.gamma = 9; }));
    PoseOptions po;
    po.R_body_cam = cv::Matx33d(1, 0, 0, 0, 1, 0, 0, 0, 2);
    REQUIRE_THROWS(track_edges(img, cam, pad, R, t, std::nullopt, std::nullopt, {}, po));
    // A prediction with the pad behind the camera is a refusal, not an error.
    const EdgeTrack behind = track_edges(img, cam, pad, R, -t);
    REQUIRE(!behind.pose.ok);
}
