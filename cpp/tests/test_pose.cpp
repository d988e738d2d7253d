#include <array>
#include <cmath>
#include <cstdio>
#include <optional>

#include <opencv2/calib3d.hpp>

#include "padpose/pose.hpp"
#include "selftest.hpp"
#include "test_util.hpp"

using namespace padpose;

namespace {
std::vector<cv::Point2d> project_all(const Camera& cam, const std::vector<cv::Point3d>& X, const cv::Matx33d& R,
                                     const cv::Vec3d& t, double noise) {
    std::normal_distribution<double> N(0, 1);
    std::vector<cv::Point2d> px;
    for (const auto& p : X) {
        const cv::Vec3d c = R * cv::Vec3d(p.x, p.y, p.z) + t;
        cv::Point2d u = cam.project(c);
        u.x += noise * N(selftest::rng());
        u.y += noise * N(selftest::rng());
        px.push_back(u);
    }
    return px;
}

// The pad's nine points seen exactly from 10 m straight above (the bad-input cases' valid baseline).
std::vector<cv::Point2d> exact_points_10m_above(const Camera& cam, const PadModel& pad) {
    const auto [R, t] = testutil::pose_above(10.0, 0, 0, 0, 0, 0);
    return project_all(cam, pad.points(), R, t, 0.0);
}
}  // namespace

TEST_CASE("pose/convention_straight_above") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    const auto [R, t] = testutil::pose_above(10.0, 0, 0, 0, 0, 0);
    const auto px = project_all(cam, pad.points(), R, t, 0.0);
    const PoseEstimate pe = estimate_pose(px, pad.points(), cam);
    REQUIRE(pe.ok);
    REQUIRE_NEAR(pe.position_m[2], 10.0, 1e-6);
    REQUIRE_NEAR(pe.position_m[0], 0.0, 1e-6);
    const cv::Matx33d expect(1, 0, 0, 0, -1, 0, 0, 0, -1);
    REQUIRE(rotation_angle_deg(pe.R_pad_cam, expect) < 1e-5);
    REQUIRE_NEAR(pe.rpy_deg[0], 0.0, 1e-5);
    REQUIRE_NEAR(pe.rpy_deg[2], 0.0, 1e-5);
}

TEST_CASE("pose/exact_points_any_yaw") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    for (double yaw_deg : {0.0, 30.0, 90.0, 180.0, -135.0}) {
        cv::Matx33d R;
        cv::Vec3d t;
        testutil::pose_above(12.0, 1.0, -0.8, yaw_deg * M_PI / 180, 0.1, -0.12, R, t);
        const auto px = project_all(cam, pad.points(), R, t, 0.0);
        const PoseEstimate pe = estimate_pose(px, pad.points(), cam);
        REQUIRE(pe.ok);
        const cv::Vec3d C = -(R.t() * t);
        REQUIRE(cv::norm(pe.position_m - C) < 1e-6);
        REQUIRE(rotation_angle_deg(pe.R_cam_pad, R) < 1e-5);
        REQUIRE(pe.reprojection_rms_px < 1e-6);
        REQUIRE_NEAR(pe.rpy_deg[2], yaw_deg, 1e-4);
    }
}

TEST_CASE("pose/noisy_points_with_attitude_beat_without") {
    // A small pad far away: tilt is weakly observed; the autopilot's gravity fixes it.
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper_quarter");
    double lat_free = 0, lat_att = 0;
    const int n = 60;
    std::normal_distribution<double> N(0, 1);
    for (int i = 0; i < n; ++i) {
        cv::Matx33d R;
        cv::Vec3d t;
        const double roll = 0.15 * N(selftest::rng()), pitch = 0.15 * N(selftest::rng());
        testutil::pose_above(12.0, 0.5, 0.3, 0.4, pitch, roll, R, t);
        const auto px = project_all(cam, pad.points(), R, t, 0.15);
        const cv::Vec3d C = -(R.t() * t);
        const PoseEstimate a = estimate_pose(px, pad.points(), cam);
        PoseOptions o;
        o.attitude_sigma_deg = 0.5;
        const Attitude att{roll + 0.5 * M_PI / 180 * N(selftest::rng()), pitch + 0.5 * M_PI / 180 * N(selftest::rng()), 0};
        const PoseEstimate b = estimate_pose(px, pad.points(), cam, att, o);
        REQUIRE(a.ok && b.ok && b.attitude_used);
        lat_free += std::hypot(a.position_m[0] - C[0], a.position_m[1] - C[1]) / n;
        lat_att += std::hypot(b.position_m[0] - C[0], b.position_m[1] - C[1]) / n;
    }
    REQUIRE(lat_att < 0.02 * 12.0);   // mean lateral error under 2 % of the height
    REQUIRE(lat_att < 0.5 * lat_free);
}

TEST_CASE("pose/covariance_matches_scatter") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    const auto [R, t] = testutil::pose_above(15.0, 0.3, 0.2, 0.7, 0.05, 0.05);
    const cv::Vec3d C = -(R.t() * t);
    double sz2 = 0, pred = 0;
    const int n = 200;
    for (int i = 0; i < n; ++i) {
        const auto px = project_all(cam, pad.points(), R, t, 0.3);
        PoseOptions o;
        o.pixel_sigma_floor = 0.3;
        const PoseEstimate pe = estimate_pose(px, pad.points(), cam, std::nullopt, o);
        sz2 += (pe.t_cam_pad[2] - t[2]) * (pe.t_cam_pad[2] - t[2]) / n;
        pred += pe.t_cov(2, 2) / n;
        (void)C;
    }
    // Reported depth variance within a factor 2 of the observed scatter.
    REQUIRE(pred > 0.5 * sz2 && pred < 2.0 * sz2);
}

namespace {
// Monte Carlo of a pose whose points have their own noise (noise_i, px per image axis) but are weighed by
// other, smaller and differently shaped sigmas (weight_i), as the corner stage's fit-spread weights are:
// each axis's RMS of error / reported sigma (t_cam_pad x, y, z; the rotation's camera-frame x, y, z).
// shared_px > 0: every point also moves by one common shift (shared_px per image axis) and one common scale
// (shared_px at the pad's corner), as points built on the same lines do; given as noise, the joint covariance
// (noise_cov_px) when `joint`, else only each point's own variance (noise_sigma_px).
std::array<double, 6> covariance_z_rms(bool give_noise, bool attitude, double height, int n, double shared_px = 0.0,
                                       bool joint = true) {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    const std::vector<double> noise{0.1, 0.16, 0.32, 0.12, 0.2, 0.12, 0.24, 0.14, 0.36};
    const std::vector<double> weight{0.02, 0.09, 0.05, 0.03, 0.04, 0.08, 0.02, 0.06, 0.1};
    std::normal_distribution<double> N(0, 1);
    std::array<double, 6> z2{};
    for (int k = 0; k < n; ++k) {
        cv::Matx33d R;
        cv::Vec3d t;
        const double roll = 0.1 * N(selftest::rng()), pitch = 0.1 * N(selftest::rng());
        testutil::pose_above(height, 0.8, -0.5, 0.6, pitch, roll, R, t);
        std::vector<cv::Point2d> px, u0;
        const auto X = pad.points();
        for (size_t i = 0; i < X.size(); ++i) u0.push_back(cam.project(R * cv::Vec3d(X[i].x, X[i].y, X[i].z) + t));
        cv::Point2d c0(0, 0);
        double rmax = 0;
        for (const auto& u : u0) c0 += u * (1.0 / static_cast<double>(u0.size()));
        for (const auto& u : u0) rmax = std::max(rmax, cv::norm(u - c0));
        const double gx = N(selftest::rng()), gy = N(selftest::rng()), gs = N(selftest::rng());
        const size_t n2 = 2 * X.size();
        std::vector<double> cov(n2 * n2, 0.0), G(n2 * 3, 0.0);
        for (size_t i = 0; i < X.size(); ++i) {
            const cv::Point2d d = (u0[i] - c0) * (shared_px / rmax);
            G[2 * i * 3 + 0] = shared_px;
            G[(2 * i + 1) * 3 + 1] = shared_px;
            G[2 * i * 3 + 2] = d.x;
            G[(2 * i + 1) * 3 + 2] = d.y;
            px.push_back({u0[i].x + noise[i] * N(selftest::rng()) + shared_px * gx + d.x * gs,
                          u0[i].y + noise[i] * N(selftest::rng()) + shared_px * gy + d.y * gs});
        }
        std::vector<double> own = noise;
        for (size_t a = 0; a < n2; ++a) {
            for (size_t b = 0; b < n2; ++b)
                for (size_t f = 0; f < 3; ++f) cov[a * n2 + b] += G[a * 3 + f] * G[b * 3 + f];
            cov[a * n2 + a] += noise[a / 2] * noise[a / 2];
        }
        for (size_t i = 0; i < X.size(); ++i) own[i] = std::sqrt(0.5 * (cov[2 * i * n2 + 2 * i] + cov[(2 * i + 1) * n2 + 2 * i + 1]));
        PoseOptions o;
        o.attitude_sigma_deg = 0.5;
        std::optional<Attitude> att;
        if (attitude) att = Attitude{roll + 0.5 * M_PI / 180 * N(selftest::rng()), pitch + 0.5 * M_PI / 180 * N(selftest::rng()), 0};
        const bool use_cov = give_noise && shared_px > 0 && joint;
        const PoseEstimate pe = estimate_pose(px, X, cam, att, o, weight, give_noise && !use_cov ? own : std::vector<double>{},
                                              use_cov ? cov : std::vector<double>{});
        REQUIRE(pe.ok);
        cv::Vec3d w;
        cv::Rodrigues(cv::Mat(R * pe.R_cam_pad.t()), w);  // R_true = exp([w]x) R_est
        for (int a = 0; a < 3; ++a) {
            z2[a] += std::pow(pe.t_cam_pad[a] - t[a], 2) / pe.t_cov(a, a) / n;
            z2[3 + a] += w[a] * w[a] / pe.R_cov(a, a) / n;
        }
    }
    for (double& v : z2) v = std::sqrt(v);
    return z2;
}
}  // namespace

TEST_CASE("pose/sandwich_covariance_is_calibrated_under_other_weights") {
    // With the points' noise given, the covariance is the weighted estimate's own: error / sigma has an RMS of
    // 1 on every axis (600 draws: the RMS's own spread is about 0.03), without the attitude prior at 6 m and
    // with it at 14 m. (At 14 m without it the tilt's sigma is about 2.6 deg and the tilt is no longer linear
    // in the points: the rotation's z RMS is 1.5-2.4 there.) Without the noise, the weights' inverse Hessian
    // (scaled by the residuals) is not that estimate's covariance.
    for (bool att : {false, true}) {
        const double h = att ? 14.0 : 6.0;
        const auto z = covariance_z_rms(true, att, h, 600);
        const auto z0 = covariance_z_rms(false, att, h, 600);
        std::printf("pose z RMS (t x y z, rot x y z), attitude %d: sandwich %.2f %.2f %.2f %.2f %.2f %.2f; "
                    "weights alone %.2f %.2f %.2f %.2f %.2f %.2f\n", att, z[0], z[1], z[2], z[3], z[4], z[5],
                    z0[0], z0[1], z0[2], z0[3], z0[4], z0[5]);
        for (int a = 0; a < 6; ++a) {
            REQUIRE(z[a] > 0.88);
            REQUIRE(z[a] < 1.12);
        }
    }
}

TEST_CASE("pose/joint_noise_covariance_is_calibrated") {
    // Points that share an error (one common shift and one common scale of 0.3 px besides each point's own noise,
    // as points built on the same fitted lines do): with their joint covariance (noise_cov_px) error / sigma has
    // an RMS of 1 on every axis; told only each point's own variance the translation is overconfident.
    for (bool att : {false, true}) {
        const double h = att ? 14.0 : 6.0;
        const auto z = covariance_z_rms(true, att, h, 600, 0.3, true);
        const auto zd = covariance_z_rms(true, att, h, 600, 0.3, false);
        std::printf("pose z RMS (t x y z, rot x y z) under shared errors, attitude %d: joint covariance %.2f %.2f %.2f "
                    "%.2f %.2f %.2f; its diagonal alone %.2f %.2f %.2f %.2f %.2f %.2f\n", att, z[0], z[1], z[2], z[3], z[4],
                    z[5], zd[0], zd[1], zd[2], zd[3], zd[4], zd[5]);
        for (int a = 0; a < 6; ++a) {
            REQUIRE(z[a] > 0.85);
            REQUIRE(z[a] < 1.12);
        }
        for (int a = 0; a < 2; ++a) REQUIRE(zd[a] > 1.3);
    }
}

TEST_CASE("pose/noise_cov_px_bad_input_throws") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    const auto px = exact_points_10m_above(cam, pad);
    const std::vector<double> w(9, 0.1);
    std::vector<double> c(18 * 18, 0.0);
    for (size_t a = 0; a < 18; ++a) c[a * 18 + a] = 0.09;
    REQUIRE(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, {}, c).ok);
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, {}, std::vector<double>(17 * 17, 0.0)));
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, std::vector<double>(9, 0.3), c));
    auto bad = c;
    bad[1] = 0.05;  // not symmetric
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, {}, bad));
    bad = c;
    bad[1] = bad[18] = 0.5;  // not positive semi-definite
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, {}, bad));
    bad = c;
    bad[0] = NAN;
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, {}, bad));
    bad = c;
    bad[0] = bad[19] = 0.0;  // a point without noise
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, {}, bad));
}

TEST_CASE("pose/noise_sigma_px_bad_input_throws") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    const auto px = exact_points_10m_above(cam, pad);
    const std::vector<double> w(9, 0.1);
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, std::vector<double>(8, 0.3)));
    for (double bad : {0.0, -1.0, double(NAN), double(INFINITY), 1e4}) {
        std::vector<double> s(9, 0.3);
        s[4] = bad;
        REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, s));
    }
    REQUIRE(estimate_pose(px, pad.points(), cam, std::nullopt, {}, w, std::vector<double>(9, 0.3)).ok);
}

TEST_CASE("pose/bad_input_throws") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    std::vector<cv::Point2d> three{{1, 1}, {2, 2}, {3, 1}};
    const auto all = pad.points();
    std::vector<cv::Point3d> m3(all.begin(), all.begin() + 3);
    REQUIRE_THROWS(estimate_pose(three, m3, cam));
    std::vector<cv::Point2d> nanp(9, {NAN, 1});
    REQUIRE_THROWS(estimate_pose(nanp, pad.points(), cam));
    Camera bad = cam;
    bad.fx = 0;
    std::vector<cv::Point2d> ok(9, {1, 1});
    REQUIRE_THROWS(estimate_pose(ok, pad.points(), bad));
}

TEST_CASE("pose/reprojection_bound_scales_with_size") {
    // Nine points on a square of side a (extent a sqrt 2) and its four corners alone.
    auto square = [](double a, bool nine) {
        std::vector<cv::Point2d> p{{0, 0}, {a, 0}, {a, a}, {0, a}};
        if (nine) p.insert(p.end(), {{a / 2, a / 2}, {a / 2, 0}, {a, a / 2}, {a / 2, a}, {0, a / 2}});
        return p;
    };
    const PoseOptions opt;
    REQUIRE_NEAR(reprojection_bound_px(square(20, true), opt), opt.max_reprojection_small_px, 1e-12);  // extent 28 px
    REQUIRE_NEAR(reprojection_bound_px(square(20, false), opt), opt.max_reprojection_px, 1e-12);       // four points
    REQUIRE_NEAR(reprojection_bound_px(square(40, true), opt), opt.max_reprojection_px, 1e-12);        // extent 57 px
    REQUIRE_NEAR(reprojection_bound_px(square(400, true), opt), opt.max_reprojection_frac * 400 * std::sqrt(2.0), 1e-9);
    // A pose 1.1 px RMS off its nine points: refused on a large pad's bound, taken on a small one's.
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper_quarter");
    for (double h : {12.0, 3.0}) {
        const auto [R, t] = testutil::pose_above(h, 0, 0, 0, 0, 0);
        auto px = project_all(cam, pad.points(), R, t, 0.0);
        // Each point but the centre moved 1.65 px across its direction from the centre, turned about it
        // alternately one way and the other (what no pose explains): a residual of about 1.1 px RMS.
        const cv::Point2d c = px[4];
        for (size_t i = 0; i < px.size(); ++i) {
            if (i == 4) continue;
            const cv::Point2d d = px[i] - c;
            const cv::Point2d n(-d.y / cv::norm(d), d.x / cv::norm(d));
            px[i] += (i % 2 ? 1.0 : -1.0) * 1.65 * n;
        }
        const PoseEstimate pe = estimate_pose(px, pad.points(), cam, std::nullopt, opt);
        const double ext = cv::norm(px[0] - px[2]);
        const double bound = reprojection_bound_px(px, opt);
        std::printf("  h %.0f m: extent %.1f px, RMS %.2f px, bound %.2f px, ok %d\n", h, ext, pe.reprojection_rms_px, bound, pe.ok);
        REQUIRE(pe.reprojection_rms_px > opt.max_reprojection_px && pe.reprojection_rms_px < opt.max_reprojection_small_px);
        REQUIRE(pe.ok == (ext < opt.small_extent_px));
    }
    PoseOptions bad = opt;
    bad.max_reprojection_small_px = NAN;
    REQUIRE_THROWS(estimate_pose(square(20, true), pad.points(), cam, std::nullopt, bad));
    PoseOptions bad_extent = opt;
    bad_extent.small_extent_px = INFINITY;
    REQUIRE_THROWS(estimate_pose(square(20, true), pad.points(), cam, std::nullopt, bad_extent));
}

TEST_CASE("pose/linear_exact_and_noisy") {
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(6.0, 0.4, -0.2, 1.1, 0.2, -0.1, R, t);
    std::vector<cv::Point2d> xn;
    for (const auto& p : pad.points()) {
        const cv::Vec3d c = R * cv::Vec3d(p.x, p.y, p.z) + t;
        xn.emplace_back(c[0] / c[2], c[1] / c[2]);
    }
    const PoseEstimate e = solve_pose_linear(xn, pad.points());
    REQUIRE(rotation_angle_deg(e.R_cam_pad, R) < 1e-4);
    REQUIRE(cv::norm(e.t_cam_pad - t) < 1e-8);
    std::normal_distribution<double> N(0, 0.2 / cam.fx);
    for (auto& p : xn) {
        p.x += N(selftest::rng());
        p.y += N(selftest::rng());
    }
    const PoseEstimate n = solve_pose_linear(xn, pad.points());
    REQUIRE(rotation_angle_deg(n.R_cam_pad, R) < 3.0);  // 0.2 px noise on a 120 px pad: about 1 deg typical
    REQUIRE(cv::norm(n.t_cam_pad - t) < 0.01 * cv::norm(t));
}

TEST_CASE("pose/point_weights") {
    // One corner 0.7 px off (a noisy colour edge) among eight good points at 20 m: told that corner's
    // sigma (3x the others'), the pose leans on the good points and the rotation and height errors shrink.
    const Camera cam = camera_preset("rpi_v2_640x480");
    const PadModel pad = pad_preset("paper");
    double rot_u = 0, rot_w = 0, h_u = 0, h_w = 0;
    for (int k = 0; k < 8; ++k) {
        cv::Matx33d R;
        cv::Vec3d t;
        testutil::pose_above(20.0, 0.5 * k - 2, 1.0, 0.7 * k, 0.05, -0.04, R, t);
        auto px = project_all(cam, pad.points(), R, t, 0.02);
        const double a = 0.9 * k;
        px[0] += cv::Point2d(0.7 * std::cos(a), 0.7 * std::sin(a));
        std::vector<double> sig(px.size(), 0.05);
        sig[0] = 0.15;
        const PoseEstimate u = estimate_pose(px, pad.points(), cam);
        const PoseEstimate w = estimate_pose(px, pad.points(), cam, std::nullopt, {}, sig);
        REQUIRE(u.ok && w.ok);
        const cv::Matx33d Rpc = R.t();
        const cv::Vec3d C = -(Rpc * t);
        rot_u += rotation_angle_deg(u.R_pad_cam, Rpc) / 8;
        rot_w += rotation_angle_deg(w.R_pad_cam, Rpc) / 8;
        h_u += std::abs(u.position_m[2] - C[2]) / C[2] / 8;
        h_w += std::abs(w.position_m[2] - C[2]) / C[2] / 8;
    }
    std::printf("one corner 0.7 px off at 20 m: rotation error %.2f deg unweighted, %.2f weighted; height %.3f %% / %.3f %%\n",
                rot_u, rot_w, 100 * h_u, 100 * h_w);
    REQUIRE(rot_w < 0.5 * rot_u);
    REQUIRE(h_w < 0.7 * h_u);
    // Equal sigmas are the unweighted pose.
    cv::Matx33d R;
    cv::Vec3d t;
    testutil::pose_above(12.0, 1, 1, 0.3, 0.02, 0.03, R, t);
    const auto px = project_all(cam, pad.points(), R, t, 0.1);
    const PoseEstimate a = estimate_pose(px, pad.points(), cam);
    const PoseEstimate b = estimate_pose(px, pad.points(), cam, std::nullopt, {}, std::vector<double>(px.size(), 0.3));
    REQUIRE(rotation_angle_deg(a.R_pad_cam, b.R_pad_cam) < 1e-9);
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, std::vector<double>(3, 0.1)));
    std::vector<double> neg(px.size(), 0.1);
    neg[2] = -1;
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, neg));
    neg[2] = NAN;
    REQUIRE_THROWS(estimate_pose(px, pad.points(), cam, std::nullopt, {}, neg));
}
