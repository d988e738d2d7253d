#include "padpose/edgetrack.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include <Eigen/Dense>

#include "padpose/image.hpp"
#include "padpose/tone.hpp"
#include "rotation.hpp"

namespace padpose {

namespace {

using namespace detail;  // the Eigen types and rotations of rotation.hpp
using Row6 = Eigen::Matrix<double, 1, 6>;

/// Samples and measured points stay within this fraction of the squared radius where the lens model
/// folds back: near the fold the model's inverse is ill-conditioned.
constexpr double kRadiusUse = 0.9;

Mat3 skew(const Vec3& v) {
    Mat3 s;
    s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    return s;
}
/// R_padned_pad: N = pad +y, E = pad +x, D = pad -z (its own inverse).
const Mat3& padned_from_pad() {
    static const Mat3 M = (Mat3() << 0, 1, 0, 1, 0, 0, 0, 0, -1).finished();
    return M;
}

/// The profile's colour space: luma and the weighted colour differences (w (B - Y), w (R - Y)), read
/// bilinearly from the 8-bit image (no full-image conversion: only the samples are converted), both on the
/// encoded levels (the colour tests) and in linear light through the inverse tone curve (the edge's
/// location: a symmetric blur leaves an edge's profile symmetric only in linear light).
struct Sampler {
    const cv::Mat* img = nullptr;
    float w = 1.0f;
    bool grey = false;
    std::array<float, 256> lin{};  // 8-bit level -> linear light, 0-255

    void set_tone(const ToneCurve& tone) {
        for (int i = 0; i < 256; ++i) lin[static_cast<size_t>(i)] = static_cast<float>(255.0 * tone.decode(i / 255.0));
    }
    static bool inside(const cv::Mat& m, double x, double y) {
        return x >= 0 && y >= 0 && x <= m.cols - 1.001 && y <= m.rows - 1.001;
    }
    bool bgr(double x, double y, float out[3]) const {
        if (!inside(*img, x, y)) return false;
        const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
        const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
        const float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
        if (grey) {
            const uchar* r0 = img->ptr<uchar>(y0) + x0;
            const uchar* r1 = img->ptr<uchar>(y0 + 1) + x0;
            out[0] = out[1] = out[2] = w00 * r0[0] + w01 * r0[1] + w10 * r1[0] + w11 * r1[1];
            return true;
        }
        const uchar* r0 = img->ptr<uchar>(y0) + 3 * x0;
        const uchar* r1 = img->ptr<uchar>(y0 + 1) + 3 * x0;
        out[0] = w00 * r0[0] + w01 * r0[3] + w10 * r1[0] + w11 * r1[3];
        out[1] = w00 * r0[1] + w01 * r0[4] + w10 * r1[1] + w11 * r1[4];
        out[2] = w00 * r0[2] + w01 * r0[5] + w10 * r1[2] + w11 * r1[5];
        return true;
    }
    /// Encoded levels only (the wide first round, which needs no sub-pixel accuracy).
    bool enc(double x, double y, float out[3]) const {
        float c[3];
        if (!bgr(x, y, c)) return false;
        to_fe(c, out);
        return true;
    }
    /// Encoded and linear-light samples at once (the same four pixels).
    bool both(double x, double y, float enc[3], float linear[3]) const {
        if (!inside(*img, x, y)) return false;
        const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
        const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
        const float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
        const int c = grey ? 1 : 3;
        const uchar* r0 = img->ptr<uchar>(y0) + c * x0;
        const uchar* r1 = img->ptr<uchar>(y0 + 1) + c * x0;
        float e[3], l[3];
        for (int k = 0; k < c; ++k) {
            e[k] = w00 * r0[k] + w01 * r0[k + c] + w10 * r1[k] + w11 * r1[k + c];
            l[k] = w00 * lin[r0[k]] + w01 * lin[r0[k + c]] + w10 * lin[r1[k]] + w11 * lin[r1[k + c]];
        }
        if (grey) {
            e[1] = e[2] = e[0];
            l[1] = l[2] = l[0];
        }
        to_fe(e, enc);
        to_fe(l, linear);
        return true;
    }
    void to_fe(const float bgr_in[3], float out[3]) const {
        const float Y = 0.114f * bgr_in[0] + 0.587f * bgr_in[1] + 0.299f * bgr_in[2];
        out[0] = Y;
        out[1] = w * (bgr_in[0] - Y);
        out[2] = w * (bgr_in[2] - Y);
    }
};

/// One half of a model edge: a straight segment a-b on the pad with the quadrant on its + side (toward
/// nplus) and the quadrant on its - side (-1: the ground beyond an outer side).
struct Segment {
    int edge;
    Vec3 a, b, nplus;
    int qplus, qminus;  // quadrant index into PadModel::quadrants (TL TR BL BR)
};

std::vector<Segment> pad_segments(const PadModel& pad) {
    const double W = pad.width_m / 2, H = pad.height_m / 2;
    enum { TL = 0, TR = 1, BL = 2, BR = 3 };
    const Vec3 px(1, 0, 0), py(0, 1, 0);
    return {
        {kEdgeTop, {-W, H, 0}, {0, H, 0}, -py, TL, -1},
        {kEdgeTop, {0, H, 0}, {W, H, 0}, -py, TR, -1},
        {kEdgeRight, {W, H, 0}, {W, 0, 0}, -px, TR, -1},
        {kEdgeRight, {W, 0, 0}, {W, -H, 0}, -px, BR, -1},
        {kEdgeBottom, {W, -H, 0}, {0, -H, 0}, py, BR, -1},
        {kEdgeBottom, {0, -H, 0}, {-W, -H, 0}, py, BL, -1},
        {kEdgeLeft, {-W, -H, 0}, {-W, 0, 0}, px, BL, -1},
        {kEdgeLeft, {-W, 0, 0}, {-W, H, 0}, px, TL, -1},
        {kEdgeVertical, {0, H, 0}, {0, 0, 0}, px, TR, TL},
        {kEdgeVertical, {0, 0, 0}, {0, -H, 0}, px, BR, BL},
        {kEdgeHorizontal, {-W, 0, 0}, {0, 0, 0}, py, TL, BL},
        {kEdgeHorizontal, {0, 0, 0}, {W, 0, 0}, py, TR, BR},
    };
}

/// An edge point found in the image, against its model line (a point X0 and a unit direction D, pad frame).
struct Match {
    int edge;
    int seg;       // index into pad_segments
    int seg_n;     // matched points on that segment (they share its bias: EdgeTrackOptions::edge_bias_px)
    Vec3 X0, D;
    Vec3 xm;       // measured point, normalised undistorted (x, y, 1)
    double scale;  // px per normalised unit across the line at xm
    cv::Point2d px;
};

struct Pose {
    Mat3 R;
    Vec3 t;
};

/// Point-to-line residual (px) of a match at a pose, and optionally its Jacobian against
/// (w, d) with R <- exp(w) R, t <- t + d. The model line projects to the image line n . x = 0 with
/// n = (R X0 + t) x (R D), the normal of the plane through the camera centre and the line.
double line_residual(const Match& m, const Pose& p, Row6* J = nullptr) {
    const Vec3 RX = p.R * m.X0;
    const Vec3 P = RX + p.t;
    const Vec3 Dc = p.R * m.D;
    const Vec3 n = P.cross(Dc);
    const double rho2 = n.x() * n.x() + n.y() * n.y();
    const double rho = std::sqrt(std::max(rho2, 1e-300));
    const double e = n.dot(m.xm);
    const double r = m.scale * e / rho;
    if (J) {
        // dn/dw = [Dc]x [RX]x - [P]x [Dc]x ; dn/dd = -[Dc]x; and g^T [b]x = (g x b)^T for the row g = dr/dn.
        const Vec3 g = m.scale * (m.xm / rho - e * Vec3(n.x(), n.y(), 0) / (rho * rho2));
        const Vec3 gD = g.cross(Dc);
        J->leftCols<3>() = (gD.cross(RX) - g.cross(P).cross(Dc)).transpose();
        J->rightCols<3>() = -gD.transpose();
    }
    return r;
}

double huber_weight(double u, double k) { return std::abs(u) <= k ? 1.0 : k / std::abs(u); }
double huber_cost(double u, double k) { return std::abs(u) <= k ? 0.5 * u * u : k * std::abs(u) - 0.5 * k * k; }

double median_of(std::vector<double> v) {
    if (v.empty()) return 0.0;
    const size_t h = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + static_cast<long>(h), v.end());
    return v[h];
}

void check_options(const EdgeTrackOptions& o) {
    auto in = [](double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; };
    auto fail = [](const char* what) { throw std::invalid_argument(std::string("track_edges: ") + what); };
    if (o.rounds < 1 || o.rounds > 8) fail("rounds must be 1-8");
    if (o.solver_iterations < 1 || o.solver_iterations > 50) fail("solver_iterations must be 1-50");
    if (!in(o.search_m, 0, 1)) fail("search_m must be 0-1");
    if (!in(o.search_min_px, 1, 100)) fail("search_min_px must be 1-100");
    if (!in(o.search_max_px, 2, 100)) fail("search_max_px must be 2-100");
    if (!in(o.refine_search_px, 1, 20)) fail("refine_search_px must be 1-20");
    if (!in(o.sample_spacing_px, 2, 200)) fail("sample_spacing_px must be 2-200");
    if (o.max_samples_per_edge < 4 || o.max_samples_per_edge > 400) fail("max_samples_per_edge must be 4-400");
    if (!in(o.end_margin_px, 0, 100)) fail("end_margin_px must be 0-100");
    if (!in(o.plateau_px, 1.5, 8)) fail("plateau_px must be 1.5-8");
    if (!in(o.chroma_weight, 0, 4)) fail("chroma_weight must be 0-4");
    if (!in(o.colour_tolerance, 0.05, 1)) fail("colour_tolerance must be 0.05-1");
    if (!in(o.min_contrast, 0, 255)) fail("min_contrast must be 0-255");
    if (!in(o.huber_k, 0.1, 100)) fail("huber_k must be 0.1-100");
    if (!in(o.outlier_sigmas, 1, 100)) fail("outlier_sigmas must be 1-100");
    if (!in(o.edge_bias_px, 0, 10)) fail("edge_bias_px must be 0-10");
    if (o.min_edge_points < 2 || o.min_edge_points > 400) fail("min_edge_points must be 2-400");
    if (!in(o.min_match_fraction, 0, 1)) fail("min_match_fraction must be 0-1");
    if (!in(o.max_position_sigma_frac, 1e-6, 10)) fail("max_position_sigma_frac must be positive");
    if (!in(o.max_distance_sigma_frac, 1e-6, 10)) fail("max_distance_sigma_frac must be positive");
    if (!in(o.max_rotation_sigma_deg, 1e-6, 180)) fail("max_rotation_sigma_deg must be positive");
    if (!in(o.max_range_residual, 0.1, 1e6)) fail("max_range_residual must be positive");
    if (o.min_quadrants < 1 || o.min_quadrants > 4) fail("min_quadrants must be 1-4");
    if (!in(o.max_colour_spread, 0, 10)) fail("max_colour_spread must be 0-10");
    if (!in(o.min_label_margin, 0, 1)) fail("min_label_margin must be 0-1");
    o.tone.validate();
}

/// The priors of the solve: gravity from the autopilot (3 whitened residuals) and the range (1).
struct Priors {
    bool gravity = false;
    Vec3 g_cam = Vec3::UnitZ();  // measured down, camera frame
    double sigma_att = 1.0 * kDeg;
    bool range = false;
    Vec3 d_cam = Vec3::UnitZ();  // body down, camera frame
    double range_m = 0, sigma_range = 1;

    /// Distance along d_cam from the camera to the pad's plane; false when the ray misses it.
    bool range_of(const Pose& p, double* lam, Row6* J = nullptr) const {
        const Vec3 n = p.R * Vec3::UnitZ();  // pad up, camera frame
        const double nd = n.dot(d_cam);
        if (!(nd < -0.2)) return false;      // the ray runs away from the plane or nearly along it
        const double nt = n.dot(p.t);
        *lam = nt / nd;
        if (J) {
            // dn/dw = -[n]x ; dlam = dn.t / nd - nt dn.d / nd^2 ; dlam/dd = n / nd.
            const Eigen::Matrix<double, 1, 3> dn_t = -(p.t.transpose() * skew(n)), dn_d = -(d_cam.transpose() * skew(n));
            J->leftCols<3>() = dn_t / nd - nt * dn_d / (nd * nd);
            J->rightCols<3>() = n.transpose() / nd;
        }
        return true;
    }

    /// Adds the priors' whitened residuals and Jacobians to A, g and cost; false when the range ray
    /// misses the plane.
    bool add(const Pose& p, Mat6* A, Vec6* g, double* cost) const {
        if (gravity) {
            const Vec3 gp = p.R * Vec3(0, 0, -1);
            const Vec3 c = gp.cross(g_cam) / sigma_att;
            *cost += 0.5 * c.squaredNorm();
            if (A) {
                // dgp/dw = -[gp]x ; dc = -[g_cam]x dgp / sigma.
                Eigen::Matrix<double, 3, 6> Jc = Eigen::Matrix<double, 3, 6>::Zero();
                Jc.leftCols<3>() = skew(g_cam) * skew(gp) / sigma_att;
                *A += Jc.transpose() * Jc;
                *g += Jc.transpose() * c;
            }
        }
        if (range) {
            double lam = 0;
            Row6 J;
            if (!range_of(p, &lam, A ? &J : nullptr)) return false;
            const double r = (lam - range_m) / sigma_range;
            *cost += 0.5 * r * r;
            if (A) {
                J /= sigma_range;
                *A += J.transpose() * J;
                *g += J.transpose() * r;
            }
        }
        return true;
    }
};

/// A point's 1-sigma: its own noise and its segment's shared bias, which its segment's n points do not
/// average away (their fitted line's offset keeps a variance of sigma^2 / n + bias^2).
double point_sigma(const Match& m, double sigma, double bias) {
    return std::sqrt(sigma * sigma + static_cast<double>(m.seg_n) * bias * bias);
}

/// Robust cost of the matches at a pose (scale sigma), plus the priors; +inf when the pose is not valid.
double total_cost(const std::vector<Match>& ms, const Pose& p, const Priors& pri, double sigma, const EdgeTrackOptions& opt) {
    double c = 0;
    for (const auto& m : ms) c += huber_cost(line_residual(m, p) / point_sigma(m, sigma, opt.edge_bias_px), opt.huber_k);
    if (!pri.add(p, nullptr, nullptr, &c)) return std::numeric_limits<double>::infinity();
    const Vec3 C = -p.R.transpose() * p.t;
    if (!(C.z() > 0) || !(p.t.z() > 0)) return std::numeric_limits<double>::infinity();
    return c;
}

/// Robust Gauss-Newton with Levenberg-Marquardt damping and Huber weights (scale re-estimated each
/// iteration from the residuals' median, floored).
void solve(const std::vector<Match>& ms, Pose& p, const Priors& pri, double sigma_floor, double f_px, const EdgeTrackOptions& opt) {
    double lambda = 1e-4;
    std::vector<double> ar(ms.size()), rs(ms.size());
    std::vector<Row6> Js(ms.size());
    for (int it = 0; it < opt.solver_iterations; ++it) {
        for (size_t i = 0; i < ms.size(); ++i) {
            rs[i] = line_residual(ms[i], p, &Js[i]);
            ar[i] = std::abs(rs[i]);
        }
        const double sigma = std::max(sigma_floor, 1.4826 * median_of(ar));
        Mat6 A = Mat6::Zero();
        Vec6 g = Vec6::Zero();
        double cost = 0;
        for (size_t i = 0; i < ms.size(); ++i) {
            const Match& m = ms[i];
            const Row6& J = Js[i];
            const double r = rs[i];
            const double si = point_sigma(m, sigma, opt.edge_bias_px);
            const double u = r / si;
            const double w = huber_weight(u, opt.huber_k);
            cost += huber_cost(u, opt.huber_k);
            A += (w / (si * si)) * J.transpose() * J;
            g += (w * r / (si * si)) * J.transpose();
        }
        if (!pri.add(p, &A, &g, &cost)) return;
        bool improved = false;
        for (int tries = 0; tries < 8; ++tries) {
            const Vec6 dx = lm_step(A, g, lambda);
            if (!dx.allFinite()) break;
            Pose q{exp_so3(dx.head<3>()) * p.R, p.t + dx.tail<3>()};
            const double cn = total_cost(ms, q, pri, sigma, opt);
            if (cn < cost) {
                p = q;
                lambda = std::max(lambda / 10, 1e-9);
                improved = true;
                // Converged: the step moves the pad by under a hundredth of a pixel.
                if (f_px * std::max(dx.head<3>().norm(), dx.tail<3>().norm() / std::max(p.t.z(), 1e-6)) < 0.01) return;
                break;
            }
            lambda *= 10;
        }
        if (!improved) return;
    }
}

/// Distorted pixel of a camera-frame point; beyond the usable radius the distortion is continued
/// radially with its slope there (no fold-back). NaN behind the camera.
cv::Point2d project_ext(const Camera& cam, const Vec3& Xc, double rlim2) {
    if (!(Xc.z() > 1e-12)) return {NAN, NAN};
    const cv::Point2d x(Xc.x() / Xc.z(), Xc.y() / Xc.z());
    const double r2 = x.dot(x);
    if (r2 <= rlim2) return cam.distort(x);
    const double s = std::sqrt(rlim2 / r2);
    const cv::Point2d xb = x * s;
    const cv::Point2d pb = cam.distort(xb);
    const double k1 = cam.dist[0], k2 = cam.dist[1], k3 = cam.dist[4];
    const double slope = 1 + 3 * k1 * rlim2 + 5 * k2 * rlim2 * rlim2 + 7 * k3 * rlim2 * rlim2 * rlim2;
    const cv::Point2d d = (x - xb) * slope;
    return {pb.x + cam.fx * d.x, pb.y + cam.fy * d.y};
}

}  // namespace

double detail::edge_line_residual(const cv::Vec3d& X0, const cv::Vec3d& D, const cv::Point2d& xm, double scale, const cv::Matx33d& R,
                                  const cv::Vec3d& t, cv::Matx<double, 1, 6>* J) {
    Match m{0, 0, 0, Vec3(X0[0], X0[1], X0[2]), Vec3(D[0], D[1], D[2]), Vec3(xm.x, xm.y, 1.0), scale, {}};
    Row6 Jr;
    const double r = line_residual(m, Pose{to_eigen(R), Vec3(t[0], t[1], t[2])}, J ? &Jr : nullptr);
    if (J)
        for (int k = 0; k < 6; ++k) (*J)(0, k) = Jr(k);
    return r;
}

double distortion_max_radius2(const Camera& cam) {
    // d(r (1 + k1 r^2 + k2 r^4 + k3 r^6))/dr = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 with s = r^2: its first
    // positive root, found by a scan and bisection (s beyond 16, r = 4, is no lens this project models).
    const double k1 = cam.dist[0], k2 = cam.dist[1], k3 = cam.dist[4];
    auto f = [&](double s) { return 1 + s * (3 * k1 + s * (5 * k2 + s * 7 * k3)); };
    double lo = 0;
    for (double s = 0.01; s <= 16.0; s += 0.01) {
        if (f(s) <= 0) {
            double hi = s;
            for (int i = 0; i < 50; ++i) {
                const double mid = 0.5 * (lo + hi);
                (f(mid) > 0 ? lo : hi) = mid;
            }
            return lo;
        }
        lo = s;
    }
    return std::numeric_limits<double>::infinity();
}

EdgeTrack track_edges(const cv::Mat& img, const Camera& cam, const PadModel& pad, const cv::Matx33d& R_cam_pad_in,
                      const cv::Vec3d& t_cam_pad_in, const std::optional<Attitude>& attitude,
                      const std::optional<RangeReading>& range, const EdgeTrackOptions& opt, const PoseOptions& popt) {
    // Step 0: inputs.
    check_image(img, "track_edges: image");
    cam.validate();
    pad.validate();
    check_options(opt);
    if (!pad.has_quadrants()) throw std::invalid_argument("track_edges: the pad needs its four quadrant colours");
    if (img.cols != cam.width || img.rows != cam.height)
        throw std::invalid_argument("track_edges: the image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                                    ", the camera " + std::to_string(cam.width) + "x" + std::to_string(cam.height));
    const Mat3 R0 = to_eigen(R_cam_pad_in);
    const Vec3 t0(t_cam_pad_in[0], t_cam_pad_in[1], t_cam_pad_in[2]);
    if (!R0.allFinite() || std::abs(R0.determinant() - 1.0) > 1e-6 || (R0.transpose() * R0 - Mat3::Identity()).norm() > 1e-6)
        throw std::invalid_argument("track_edges: R_cam_pad must be a rotation matrix");
    if (!t0.allFinite()) throw std::invalid_argument("track_edges: t_cam_pad must be finite");
    if (attitude && !(std::isfinite(attitude->roll) && std::isfinite(attitude->pitch) && std::isfinite(attitude->yaw)))
        throw std::invalid_argument("track_edges: attitude must be finite");
    if (range && !(std::isfinite(range->distance_m) && range->distance_m > 0 && std::isfinite(range->sigma_m) && range->sigma_m > 0))
        throw std::invalid_argument("track_edges: range distance_m and sigma_m must be positive and finite");
    if (!(popt.attitude_sigma_deg > 0) || !(popt.pixel_sigma_floor > 0) || !(popt.max_reprojection_px > 0))
        throw std::invalid_argument("track_edges: attitude_sigma_deg, pixel_sigma_floor and max_reprojection_px must be positive");
    const Mat3 Rbc = to_eigen(popt.R_body_cam);
    if (!Rbc.allFinite() || std::abs(Rbc.determinant() - 1.0) > 1e-6 || (Rbc.transpose() * Rbc - Mat3::Identity()).norm() > 1e-6)
        throw std::invalid_argument("track_edges: R_body_cam must be a rotation matrix");

    const double rlim2 = kRadiusUse * distortion_max_radius2(cam);
    EdgeTrack out;
    Pose pose{R0, t0};
    auto finish = [&](const std::string& reason) {
        out.pose.ok = reason.empty();
        out.pose.reason = reason;
        out.corners.clear();
        for (const auto& c : pad.corners()) out.corners.push_back(project_ext(cam, pose.R * Vec3(c.x, c.y, c.z) + pose.t, rlim2));
        return out;
    };
    out.pose.R_cam_pad = to_cv(pose.R);
    out.pose.t_cam_pad = {t0.x(), t0.y(), t0.z()};
    if (!(t0.z() > 0) || !((-R0.transpose() * t0).z() > 0)) return finish("the prediction puts the pad behind the camera");

    // Step 1: the priors. With an attitude the prediction's roll and pitch become the autopilot's (its heading
    // and camera position kept): between two frames the vehicle's tilt changes most of what the image moves.
    Priors pri;
    if (attitude) {
        const Mat3 R_ned_body_rp = to_eigen(rotation_zyx(0.0, attitude->pitch, attitude->roll));
        pri.gravity = true;
        pri.g_cam = Rbc.transpose() * (R_ned_body_rp.transpose() * Vec3::UnitZ());
        pri.sigma_att = popt.attitude_sigma_deg * kDeg;
        const Mat3 R_pn_body = padned_from_pad() * pose.R.transpose() * Rbc.transpose();
        const double psi = std::atan2(R_pn_body(1, 0), R_pn_body(0, 0));
        const Vec3 C = -pose.R.transpose() * pose.t;
        pose.R = to_eigen(pad_cam_from_attitude(*attitude, psi, popt.R_body_cam)).transpose();
        pose.t = -pose.R * C;
        out.pose.attitude_used = true;
    }
    if (range) {
        pri.range = true;
        pri.d_cam = Rbc.transpose() * Vec3::UnitZ();
        pri.range_m = range->distance_m;
        pri.sigma_range = range->sigma_m;
        out.range_used = true;
    }
    if (!(pose.t.z() > 0)) return finish("the prediction puts the pad behind the camera");

    Sampler smp{&img, static_cast<float>(opt.chroma_weight), img.channels() == 1, {}};
    smp.set_tone(opt.tone);
    auto visible = [&](const Vec3& Xc, cv::Point2d* px, double border) {
        if (!(Xc.z() > 1e-9)) return false;
        const cv::Point2d x(Xc.x() / Xc.z(), Xc.y() / Xc.z());
        if (!(x.dot(x) <= rlim2)) return false;
        *px = cam.distort(x);
        return px->x >= border && px->y >= border && px->x <= img.cols - 1 - border && px->y <= img.rows - 1 - border;
    };

    // Step 2: the quadrants' colours where the prediction puts them: a grid of image pixels (every
    // sixth of a quadrant's image, 4-32 px) is cast onto the pad, and each quadrant's colour is the median of
    // the pixels that land inside it at least half the first round's search reach from its sides. They must be uniform and match the
    // pad's colours in this order, not rotated: ground texture, or a prediction off by a quadrant, does not
    // pass. They are also what each edge's sides must show.
    const double W = pad.width_m / 2, H = pad.height_m / 2;
    const double fmean = 0.5 * (cam.fx + cam.fy);
    // A quadrant's smaller side in the image, px, and the first round's search reach (a third of it at most:
    // the wide search must not reach from an outer side to an inner line).
    auto quad_px = [&](const Pose& p) { return fmean * std::min(W, H) / std::max(p.t.norm(), 1e-6); };
    auto first_radius = [&](const Pose& p) {
        const double r = opt.search_min_px + fmean * opt.search_m / std::max(p.t.z(), 1e-6);
        return std::max(opt.refine_search_px, std::min({r, opt.search_max_px, quad_px(p) / 3}));
    };
    std::array<cv::Vec3d, 4> qbgr;
    std::array<std::array<float, 3>, 4> qfe{};
    std::array<bool, 4> seen{};
    double within = 0;
    {
        std::array<std::vector<cv::Vec3d>, 4> cols;
        const Mat3 Rt = pose.R.transpose();
        const Vec3 Ct = -Rt * pose.t;  // camera centre, pad frame
        int grid = std::clamp(static_cast<int>(quad_px(pose) / 6), 4, 32);
        const double reach = first_radius(pose);
        // Only the pixels inside the predicted pad's box (its corners through the lens, clipped to the image).
        double bx0 = img.cols, by0 = img.rows, bx1 = 0, by1 = 0;
        for (const auto& c : pad.corners()) {
            const cv::Point2d q = project_ext(cam, pose.R * Vec3(c.x, c.y, c.z) + pose.t, rlim2);
            if (!(std::isfinite(q.x) && std::isfinite(q.y))) {
                bx0 = by0 = 0;
                bx1 = img.cols;
                by1 = img.rows;
                break;
            }
            bx0 = std::min(bx0, q.x);
            by0 = std::min(by0, q.y);
            bx1 = std::max(bx1, q.x);
            by1 = std::max(by1, q.y);
        }
        bx0 = std::clamp(bx0, 0.0, static_cast<double>(img.cols));
        bx1 = std::clamp(bx1, 0.0, static_cast<double>(img.cols));
        by0 = std::clamp(by0, 0.0, static_cast<double>(img.rows));
        by1 = std::clamp(by1, 0.0, static_cast<double>(img.rows));
        // At most about 4096 pixels are cast, whatever the image's size.
        {
            const double area = std::max(0.0, std::min<double>(img.cols, bx1) - std::max(0.0, bx0)) *
                                std::max(0.0, std::min<double>(img.rows, by1) - std::max(0.0, by0));
            grid = std::max(grid, static_cast<int>(std::ceil(std::sqrt(area / 4096.0))));
        }
        const int u0 = grid / 2 + grid * std::max(0, static_cast<int>(std::floor((bx0 - grid / 2) / grid)));
        const int v0 = grid / 2 + grid * std::max(0, static_cast<int>(std::floor((by0 - grid / 2) / grid)));
        const int u1 = static_cast<int>(std::min<double>(img.cols - 1, bx1)), v1 = static_cast<int>(std::min<double>(img.rows - 1, by1));
        for (int v = v0; v <= v1; v += grid)
            for (int u = u0; u <= u1; u += grid) {
                const cv::Point2d xn = cam.undistort({static_cast<double>(u), static_cast<double>(v)});
                if (!(xn.dot(xn) <= rlim2)) continue;
                const Vec3 d = Rt * Vec3(xn.x, xn.y, 1.0);
                if (!(d.z() < -1e-9)) continue;  // the ray does not reach the pad's plane
                const double lam = -Ct.z() / d.z();
                const Vec3 X = Ct + lam * d;
                const double margin = std::clamp(0.5 * reach * lam / fmean, 0.05 * std::min(W, H), 0.3 * std::min(W, H));
                const double ax = std::abs(X.x()), ay = std::abs(X.y());
                if (ax < margin || ay < margin || ax > W - margin || ay > H - margin) continue;
                float c[3];
                if (!smp.bgr(u, v, c)) continue;
                cols[static_cast<size_t>((X.y() > 0 ? 0 : 2) + (X.x() > 0 ? 1 : 0))].emplace_back(c[0], c[1], c[2]);
            }
        for (size_t q = 0; q < 4; ++q) {
            if (cols[q].size() < 4) continue;
            seen[q] = true;
            ++out.quadrants_seen;
            cv::Vec3d med;
            for (int k = 0; k < 3; ++k) {
                std::vector<double> ch;
                for (const auto& c : cols[q]) ch.push_back(c[k]);
                med[k] = median_of(ch);
            }
            std::vector<double> d2;
            for (const auto& c : cols[q]) d2.push_back((c - med).dot(c - med));
            within += median_of(d2);
            qbgr[q] = med;
            const float m3[3] = {static_cast<float>(med[0]), static_cast<float>(med[1]), static_cast<float>(med[2])};
            smp.to_fe(m3, qfe[q].data());
        }
    }
    if (out.quadrants_seen < opt.min_quadrants)
        return finish("too little of the pad in view where predicted (" + std::to_string(out.quadrants_seen) + " quadrants)");
    {
        // Around the pad: TL, TR, BR, BL are quadrants 0, 1, 3, 2.
        const int cyc[4] = {0, 1, 3, 2};
        std::vector<int> vis;  // cyclic positions of the seen quadrants
        for (int j = 0; j < 4; ++j)
            if (seen[static_cast<size_t>(cyc[j])]) vis.push_back(j);
        std::vector<cv::Vec3d> refs(4);
        for (int j = 0; j < 4; ++j) {
            refs[static_cast<size_t>(j)] = colour_bgr(pad.quadrants[static_cast<size_t>(cyc[j])]);
            if (smp.grey) {
                const double gl = 0.114 * refs[static_cast<size_t>(j)][0] + 0.587 * refs[static_cast<size_t>(j)][1] +
                                  0.299 * refs[static_cast<size_t>(j)][2];
                refs[static_cast<size_t>(j)] = {gl, gl, gl};
            }
        }
        auto centred = [](std::vector<cv::Vec3d> v, double* norm2) {
            cv::Vec3d m(0, 0, 0);
            for (const auto& x : v) m += x;
            m *= 1.0 / static_cast<double>(v.size());
            double n = 0;
            for (auto& x : v) {
                x -= m;
                n += x.dot(x);
            }
            if (norm2) *norm2 = n;
            n = std::sqrt(std::max(n, 1e-12));
            for (auto& x : v) x *= 1.0 / n;
            return v;
        };
        std::vector<cv::Vec3d> cols;
        for (int j : vis) cols.push_back(qbgr[static_cast<size_t>(cyc[j])]);
        double between = 0;
        const auto cc = centred(cols, &between);
        out.colour_spread = std::sqrt(within / std::max(between, 1e-9));
        if (out.colour_spread > opt.max_colour_spread)
            return finish("the pad's quadrants are not uniform colours where predicted");
        std::array<double, 4> score{};
        for (int k = 0; k < 4; ++k) {
            std::vector<cv::Vec3d> rk;
            for (int j : vis) rk.push_back(refs[static_cast<size_t>((j + k) % 4)]);
            const auto rr = centred(rk, nullptr);
            for (size_t i = 0; i < cc.size(); ++i) score[static_cast<size_t>(k)] += cc[i].dot(rr[i]);
        }
        double other = -1e9;
        for (int k = 1; k < 4; ++k) other = std::max(other, score[static_cast<size_t>(k)]);
        out.label_margin = 0.5 * (score[0] - other);
        if (score[0] < 0.7 || out.label_margin < opt.min_label_margin)
            return finish("the quadrant colours do not match the pad where predicted");
        out.labelled = true;
    }

    // Step 3: rounds of edge search and solve.
    const std::vector<Segment> segs = pad_segments(pad);
    const int per_seg = std::max(2, opt.max_samples_per_edge / 2);
    std::vector<Match> matches;
    std::vector<float> prof;
    std::vector<double> G;
    for (int round = 0; round < opt.rounds; ++round) {
        out.rounds = round + 1;
        matches.clear();
        out.samples = 0;
        out.matched = 0;
        const double radius = round == 0 ? first_radius(pose) : opt.refine_search_px;
        const double step = round == 0 ? std::max(1.0, radius / 40.0) : 0.5;
        const int gs = std::max(1, static_cast<int>(std::lround(opt.plateau_px / step)));
        const int m = std::max(1, static_cast<int>(std::ceil(radius / step)));
        for (size_t si = 0; si < segs.size(); ++si) {
            const Segment& sg = segs[si];
            const size_t qp = static_cast<size_t>(sg.qplus);
            if (!seen[qp] || (sg.qminus >= 0 && !seen[static_cast<size_t>(sg.qminus)])) continue;
            const Vec3 cA(qfe[qp][0], qfe[qp][1], qfe[qp][2]);
            Vec3 cB = Vec3::Zero();
            Vec3 u = Vec3::Zero();
            double contrast = 0;
            if (sg.qminus >= 0) {
                const auto& b = qfe[static_cast<size_t>(sg.qminus)];
                cB = Vec3(b[0], b[1], b[2]);
                contrast = (cA - cB).norm();
                if (contrast < std::max(opt.min_contrast, 1e-6)) continue;  // two quadrants that look alike here
                u = (cA - cB) / contrast;
            }
            // The part of the segment inside the image: 33 points along it, then bisection at both ends.
            auto at = [&](double s) { return Vec3(sg.a + s * (sg.b - sg.a)); };
            auto ok_at = [&](double s, cv::Point2d* p) { return visible(pose.R * at(s) + pose.t, p, 0.0); };
            constexpr int NP = 33;
            int k0 = -1, k1 = -1;
            double len = 0;
            cv::Point2d prev;
            bool prev_ok = false;
            for (int k = 0; k < NP; ++k) {
                cv::Point2d p;
                const bool okk = ok_at(static_cast<double>(k) / (NP - 1), &p);
                if (okk) {
                    if (k0 < 0) k0 = k;
                    k1 = k;
                    if (prev_ok) len += std::hypot(p.x - prev.x, p.y - prev.y);
                }
                prev = p;
                prev_ok = okk;
            }
            if (k0 < 0) continue;
            auto boundary = [&](double s_in, double s_out) {
                cv::Point2d p;
                for (int i = 0; i < 12; ++i) {
                    const double mid = 0.5 * (s_in + s_out);
                    (ok_at(mid, &p) ? s_in : s_out) = mid;
                }
                return s_in;
            };
            double s0 = static_cast<double>(k0) / (NP - 1), s1 = static_cast<double>(k1) / (NP - 1);
            if (k0 > 0) s0 = boundary(s0, static_cast<double>(k0 - 1) / (NP - 1));
            if (k1 < NP - 1) s1 = boundary(s1, static_cast<double>(k1 + 1) / (NP - 1));
            // No samples near the segment's ends (corners, the centre, where an inner line meets a side).
            auto px_per_s = [&](double s) {
                const double h = 1e-3;
                cv::Point2d p, q;
                const bool a = ok_at(s, &p), b = ok_at(s < 0.5 ? s + h : s - h, &q);
                return a && b ? std::hypot(q.x - p.x, q.y - p.y) / h : 0.0;
            };
            if (k0 == 0) {
                const double d = px_per_s(0.0);
                s0 = d > 0 ? std::max(s0, opt.end_margin_px / d) : s0;
            }
            if (k1 == NP - 1) {
                const double d = px_per_s(1.0);
                s1 = d > 0 ? std::min(s1, 1.0 - opt.end_margin_px / d) : s1;
            }
            if (!(s1 > s0)) continue;
            const double seg_len = len * (s1 - s0) / std::max(static_cast<double>(k1 - k0) / (NP - 1), 1e-9);
            // The coarse first round takes every other sample: it only has to bring the pose within refine_search_px.
            const int cap = round == 0 ? std::max(4, per_seg / 2) : per_seg;
            const double spacing = round == 0 ? 2 * opt.sample_spacing_px : opt.sample_spacing_px;
            const int ns = std::min(cap, static_cast<int>(std::floor((k1 > k0 ? seg_len : 0.0) / spacing)));
            if (ns < 1) continue;
            const Vec3 D = (sg.b - sg.a).normalized();
            for (int k = 0; k < ns; ++k) {
                const double s = s0 + (s1 - s0) * (k + 0.5) / ns;
                const Vec3 X = at(s);
                cv::Point2d p, p2, p3;
                if (!visible(pose.R * X + pose.t, &p, 0.0)) continue;
                const double eps = 1e-3 * std::max(W, H);
                if (!visible(pose.R * (X + eps * D) + pose.t, &p2, -1e9) || !visible(pose.R * (X + eps * sg.nplus) + pose.t, &p3, -1e9))
                    continue;
                cv::Point2d tan = p2 - p;
                const double tl = std::hypot(tan.x, tan.y);
                if (!(tl > 1e-12)) continue;
                tan *= 1.0 / tl;
                cv::Point2d nrm(-tan.y, tan.x);
                if (nrm.dot(p3 - p) < 0) nrm = -nrm;
                // The search shrinks to what lies inside the image (plateaus included).
                int mm = m;
                float tmp[3];
                while (mm >= 1) {
                    const double reach = (mm + gs + 1) * step;
                    if (smp.bgr(p.x - reach * nrm.x, p.y - reach * nrm.y, tmp) && smp.bgr(p.x + reach * nrm.x, p.y + reach * nrm.y, tmp)) break;
                    --mm;
                }
                if (mm < 1) continue;
                ++out.samples;
                const int half = mm + gs + 1;
                const int n = 2 * half + 1;
                // The first round reads encoded levels only; the later ones also linear light, for the location.
                const int stride = round == 0 ? 3 : 6;
                prof.resize(static_cast<size_t>(stride * n));
                for (int i = 0; i < n; ++i) {
                    const double o = (i - half) * step;
                    float* v = &prof[static_cast<size_t>(stride * i)];
                    if (round == 0)
                        smp.enc(p.x + o * nrm.x, p.y + o * nrm.y, v);
                    else
                        smp.both(p.x + o * nrm.x, p.y + o * nrm.y, v, v + 3);
                }
                auto P = [&](int i) -> Vec3 {  // encoded
                    const float* v = &prof[static_cast<size_t>(stride * i)];
                    return Vec3(v[0], v[1], v[2]);
                };
                auto L = [&](int i) -> Vec3 {  // linear light (encoded in the first round)
                    const float* v = &prof[static_cast<size_t>(stride * i + (round == 0 ? 0 : 3))];
                    return Vec3(v[0], v[1], v[2]);
                };
                auto plateau = [&](int i, int sgn) -> Vec3 { return 0.5 * (P(i + sgn * gs) + P(i + sgn * (gs + 1))); };
                auto plateau_l = [&](int i, int sgn) -> Vec3 { return 0.5 * (L(i + sgn * gs) + L(i + sgn * (gs + 1))); };
                // The transition strength at each search position: the profile's derivative along the expected
                // colour change (inner lines), or along the change there (outer sides: the ground is unknown).
                const int i_lo = half - mm, i_hi = half + mm;
                G.assign(static_cast<size_t>(n), -1e300);
                for (int i = i_lo; i <= i_hi; ++i) {
                    const Vec3 d = P(i + 1) - P(i - 1);
                    if (sg.qminus >= 0) {
                        G[static_cast<size_t>(i)] = d.dot(u);
                    } else {
                        const Vec3 e = plateau(i, 1) - plateau(i, -1);
                        const double en = e.norm();
                        G[static_cast<size_t>(i)] = en > 1e-9 ? d.dot(e) / en : 0.0;
                    }
                }
                int best = -1;
                for (int i = i_lo; i <= i_hi; ++i) {
                    const double gi = G[static_cast<size_t>(i)];
                    if (!(gi > 0)) continue;
                    if ((i > i_lo && G[static_cast<size_t>(i - 1)] > gi) || (i < i_hi && G[static_cast<size_t>(i + 1)] > gi)) continue;
                    if (best >= 0 && gi <= G[static_cast<size_t>(best)]) continue;
                    // The expected colours on the two sides.
                    const Vec3 lo = plateau(i, -1), hi = plateau(i, 1);
                    if (sg.qminus >= 0) {
                        if ((hi - cA).norm() > opt.colour_tolerance * contrast || (lo - cB).norm() > opt.colour_tolerance * contrast) continue;
                    } else {
                        const double dg = (lo - cA).norm();
                        if (dg < opt.min_contrast || (hi - cA).norm() > opt.colour_tolerance * dg) continue;
                    }
                    best = i;
                }
                if (best < 0) continue;
                // Sub-pixel: the step of the same area under the linear-light profile projected on the contrast
                // (unbiased for any symmetric blur in linear light).
                const Vec3 lo = plateau_l(best, -1), hi = plateau_l(best, 1);
                const Vec3 e = hi - lo;
                const double dd = e.squaredNorm();
                if (dd < 1e-6) continue;
                double area = 0;
                for (int i = best - gs; i <= best + gs; ++i)
                    area += (i == best - gs || i == best + gs ? 0.5 : 1.0) * (L(i) - lo).dot(e) / dd;
                const double off = gs - area;
                if (std::abs(off * step) > 1.0) continue;
                const cv::Point2d mp = p + ((best - half) + off) * step * nrm;
                const cv::Point2d xm = cam.undistort(mp);
                if (!(xm.dot(xm) <= rlim2)) continue;
                // Px per normalised unit across the predicted line at the measured point.
                const Vec3 nl = (pose.R * X + pose.t).cross(pose.R * D);
                const double nr = std::hypot(nl.x(), nl.y());
                if (!(nr > 1e-15)) continue;
                const cv::Point2d nhat(nl.x() / nr, nl.y() / nr);
                const double h = 1e-5;
                const cv::Point2d dp = (cam.distort(xm + h * nhat) - cam.distort(xm)) * (1.0 / h);
                Match mt{sg.edge, static_cast<int>(si), 0, sg.a, D, Vec3(xm.x, xm.y, 1.0), std::hypot(dp.x, dp.y), mp};
                matches.push_back(mt);
                ++out.matched;
            }
        }
        if (static_cast<int>(matches.size()) < 2 * opt.min_edge_points)
            return finish("too few of the pad's edges found where predicted (" + std::to_string(matches.size()) + " points of " +
                          std::to_string(out.samples) + " samples)");
        // Without a range an outer side must be seen, else the distance is not fixed and the solve would drift.
        if (!range) {
            std::array<int, kNumPadEdges> per_edge{};
            for (const auto& mt : matches) ++per_edge[static_cast<size_t>(mt.edge)];
            bool outer = false;
            const int need = round == 0 ? std::max(2, opt.min_edge_points / 2) : opt.min_edge_points;  // half the samples
            for (int e = 0; e < kEdgeVertical; ++e) outer = outer || per_edge[static_cast<size_t>(e)] >= need;
            if (!outer) return finish("no outer side of the pad in view and no range: the distance is not fixed");
        }
        std::vector<int> seg_n(segs.size(), 0);
        for (const auto& mt : matches) ++seg_n[static_cast<size_t>(mt.seg)];
        for (auto& mt : matches) mt.seg_n = seg_n[static_cast<size_t>(mt.seg)];
        const Pose before = pose;
        solve(matches, pose, pri, popt.pixel_sigma_floor, fmean, opt);
        // Settled: a refining solve moved the edges by under half a pixel, so a new search within
        // refine_search_px of them would find the same points.
        if (round > 0) {
            const double dth = Eigen::AngleAxisd(pose.R * before.R.transpose()).angle();
            const double dt = (pose.t - before.t).norm() / std::max(pose.t.z(), 1e-6);
            if (fmean * std::max(dth, dt) < 0.5) break;
        }
    }

    // Step 4: the result, judged on the last round's matches at the solved pose.
    std::vector<double> res(matches.size());
    for (size_t i = 0; i < matches.size(); ++i) res[i] = line_residual(matches[i], pose);
    std::vector<double> ar(res.size());
    for (size_t i = 0; i < res.size(); ++i) ar[i] = std::abs(res[i]);
    const double sigma_rob = std::max(popt.pixel_sigma_floor, 1.4826 * median_of(ar));
    const double cut = std::max(opt.outlier_sigmas * sigma_rob, 1.0);
    double ss = 0;
    int n_in = 0;
    Mat6 A = Mat6::Zero();
    {
        std::vector<int> seg_n(segs.size(), 0);
        for (size_t i = 0; i < matches.size(); ++i)
            if (ar[i] <= cut) ++seg_n[static_cast<size_t>(matches[i].seg)];
        for (auto& mt : matches) mt.seg_n = seg_n[static_cast<size_t>(mt.seg)];
    }
    for (size_t i = 0; i < matches.size(); ++i) {
        if (ar[i] > cut) continue;
        ++n_in;
        ss += res[i] * res[i];
        ++out.edge_points[static_cast<size_t>(matches[i].edge)];
        out.points.push_back(matches[i].px);
        out.point_edges.push_back(matches[i].edge);
    }
    out.pose.n_points = n_in;
    out.pose.solutions_tried = 1;
    out.pose.R_cam_pad = to_cv(pose.R);
    out.pose.t_cam_pad = {pose.t.x(), pose.t.y(), pose.t.z()};
    out.pose.R_pad_cam = out.pose.R_cam_pad.t();
    const Vec3 C = -pose.R.transpose() * pose.t;
    out.pose.position_m = {C.x(), C.y(), C.z()};
    const Mat3 R_pn_body = padned_from_pad() * pose.R.transpose() * Rbc.transpose();
    const cv::Vec3d eul = euler_zyx(to_cv(R_pn_body));
    out.pose.rpy_deg = {eul[0] / kDeg, eul[1] / kDeg, eul[2] / kDeg};
    if (attitude) {
        const Vec3 gp = pose.R * Vec3(0, 0, -1);
        out.pose.gravity_error_deg = std::acos(std::clamp(gp.dot(pri.g_cam), -1.0, 1.0)) / kDeg;
    }
    out.pose.reprojection_rms_px = n_in ? std::sqrt(ss / n_in) : 0.0;
    // The noise level of the covariance: the residuals' own (per degree of freedom), never below the floor.
    const double sigma = std::max(popt.pixel_sigma_floor, n_in > 6 ? std::sqrt(ss / (n_in - 6)) : 0.0);
    out.pose.pixel_sigma_px = sigma;
    for (size_t i = 0; i < matches.size(); ++i) {
        if (ar[i] > cut) continue;
        Row6 J;
        line_residual(matches[i], pose, &J);
        const double si = point_sigma(matches[i], sigma, opt.edge_bias_px);
        A += J.transpose() * J / (si * si);
    }
    Vec6 gdummy = Vec6::Zero();
    double cdummy = 0;
    const bool ray_ok = pri.add(pose, &A, &gdummy, &cdummy);
    if (range && ray_ok) {
        double lam = 0;
        pri.range_of(pose, &lam);
        out.range_residual = (lam - range->distance_m) / range->sigma_m;
    }
    const double inf = std::numeric_limits<double>::infinity();
    Mat6 S = Mat6::Constant(inf);
    bool invertible = false;
    {
        const Eigen::SelfAdjointEigenSolver<Mat6> es(A);
        const auto& ev = es.eigenvalues();
        if (es.info() == Eigen::Success && ev(0) > 1e-12 * std::max(ev(5), 1e-300)) {
            S = es.eigenvectors() * ev.cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
            invertible = true;
        }
    }
    if (invertible) {
        // C = -R^T t: dC/dw = -R^T [t]x ... with R <- exp(w) R: C' = -R^T exp(-w) (t + d).
        Eigen::Matrix<double, 3, 6> JC;
        JC.leftCols<3>() = -pose.R.transpose() * skew(pose.t);
        JC.rightCols<3>() = -pose.R.transpose();
        out.pose.position_cov = to_cv(JC * S * JC.transpose());
        out.pose.t_cov = to_cv(S.block<3, 3>(3, 3));
        out.pose.R_cov = to_cv(Mat3(S.block<3, 3>(0, 0)));
    } else {
        out.pose.position_cov = cv::Matx33d(inf, 0, 0, 0, inf, 0, 0, 0, inf);
        out.pose.t_cov = out.pose.position_cov;
        out.pose.R_cov = out.pose.position_cov;
    }

    // Step 5: what the measurements do not support is refused.
    char buf[200];
    if (!ray_ok) return finish("the solved pose is not one the range can see (tilted past the pad's plane)");
    if (!(C.z() > 0) || !(pose.t.z() > 0)) return finish("the solved pose puts the pad behind the camera");
    if (n_in < 2 * opt.min_edge_points || n_in < opt.min_match_fraction * out.samples) {
        std::snprintf(buf, sizeof buf, "only %d of %d edge samples found the pad's edges: the pad is not where predicted", n_in,
                      out.samples);
        return finish(buf);
    }
    if (!(out.pose.reprojection_rms_px <= popt.max_reprojection_px)) {
        std::snprintf(buf, sizeof buf, "the pose does not fit the edges (RMS %.2f px > %.2f px)", out.pose.reprojection_rms_px,
                      popt.max_reprojection_px);
        return finish(buf);
    }
    int outer = 0, inner = 0;
    for (int e = 0; e < kNumPadEdges; ++e)
        if (out.edge_points[static_cast<size_t>(e)] >= opt.min_edge_points) (e < kEdgeVertical ? outer : inner) += 1;
    if (outer + inner < 2) return finish("fewer than two of the pad's edges seen: the pose is not fixed");
    if (outer == 0 && !range) return finish("no outer side of the pad in view and no range: the distance is not fixed");
    if (!invertible) return finish("the edges seen do not fix the pose");
    {
        // The pad centre's uncertainty across the line of sight (what a landing steers on) and along it (the
        // distance: with only the inner lines in view, the range's own sigma, which moves the target across
        // the ground by just sigma x its offset / distance).
        const double d = pose.t.norm();
        const Vec3 u = pose.t / d;
        const Mat3 P = Mat3::Identity() - u * u.transpose();
        const Mat3 St = S.block<3, 3>(3, 3);
        const Eigen::SelfAdjointEigenSolver<Mat3> et(P * St * P), er(S.block<3, 3>(0, 0));
        const double sp = std::sqrt(std::max(et.eigenvalues()(2), 0.0)), sr = std::sqrt(std::max(er.eigenvalues()(2), 0.0)) / kDeg;
        const double sd = std::sqrt(std::max(u.dot(St * u), 0.0));
        if (!(sp <= opt.max_position_sigma_frac * d) || !(sd <= opt.max_distance_sigma_frac * d) ||
            !(sr <= opt.max_rotation_sigma_deg)) {
            std::snprintf(buf, sizeof buf,
                          "the edges seen do not fix the pose (1-sigma %.3f m across the line of sight, %.3f m along it, "
                          "%.1f deg)", sp, sd, sr);
            return finish(buf);
        }
    }
    if (range && std::abs(out.range_residual) > opt.max_range_residual) {
        std::snprintf(buf, sizeof buf, "the edges and the range disagree on the distance (%.1f sigma)", out.range_residual);
        return finish(buf);
    }
    return finish("");
}

}  // namespace padpose
