#include "padpose/pose.hpp"

#include <algorithm>
#include <cstdio>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>

#include "padpose/sharp.hpp"
#include "inputs.hpp"
#include "rotation.hpp"

namespace padpose {

namespace {

using namespace detail;  // the Eigen types and rotations of rotation.hpp

Mat3 nearest_rotation(const Mat3& M) {
    Eigen::JacobiSVD<Mat3> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Mat3 D = Mat3::Identity();
    D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() > 0 ? 1.0 : -1.0;
    return svd.matrixU() * D * svd.matrixV().transpose();
}

/// R_padned_pad: N = pad +y, E = pad +x, D = pad -z (its own inverse).
const Mat3& padned_from_pad() {
    static const Mat3 M = (Mat3() << 0, 1, 0, 1, 0, 0, 0, 0, -1).finished();
    return M;
}

struct Problem {
    const std::vector<cv::Point2d>* px;
    const std::vector<cv::Point3d>* model;
    const Camera* cam;
    const std::vector<double>* rel = nullptr;  // per-point noise relative to sigma_px (mean square 1), or none
    bool use_prior = false;
    Vec3 g_meas_cam = Vec3::UnitZ();   // gravity (down) seen in the camera frame
    double sigma_px = 0.2;
    double sigma_att = 1.0 * kDeg;

    int n_res() const { return 2 * static_cast<int>(px->size()) + (use_prior ? 3 : 0); }

    // Whitened residuals at (R, t).
    Eigen::VectorXd residuals(const Mat3& R, const Vec3& t, bool* behind = nullptr) const {
        Eigen::VectorXd r(n_res());
        for (size_t i = 0; i < px->size(); ++i) {
            const cv::Point3d& X = (*model)[i];
            const Vec3 Xc = R * Vec3(X.x, X.y, X.z) + t;
            cv::Point2d u;
            if (Xc.z() <= 1e-9) {
                if (behind) *behind = true;
                u = {1e6, 1e6};
            } else {
                u = cam->distort({Xc.x() / Xc.z(), Xc.y() / Xc.z()});
            }
            const double si = rel ? sigma_px * (*rel)[i] : sigma_px;
            r(2 * i) = (u.x - (*px)[i].x) / si;
            r(2 * i + 1) = (u.y - (*px)[i].y) / si;
        }
        if (use_prior) {
            const Vec3 g_pred = R * Vec3(0, 0, -1);
            const Vec3 c = g_pred.cross(g_meas_cam) / sigma_att;
            r.tail<3>() = c;
        }
        return r;
    }

    Eigen::MatrixXd jacobian(const Mat3& R, const Vec3& t) const {
        Eigen::MatrixXd J(n_res(), 6);
        const double hr = 1e-6, ht = 1e-6 * std::max(1.0, t.norm());
        for (int k = 0; k < 6; ++k) {
            Vec6 d = Vec6::Zero();
            const double h = k < 3 ? hr : ht;
            d(k) = h;
            Mat3 Rp = exp_so3(d.head<3>()) * R, Rm = exp_so3(-d.head<3>()) * R;
            J.col(k) = (residuals(Rp, t + d.tail<3>()) - residuals(Rm, t - d.tail<3>())) / (2 * h);
        }
        return J;
    }

    // Levenberg-Marquardt on the whitened cost; returns the final cost.
    double refine(Mat3& R, Vec3& t, int max_it) const {
        double lambda = 1e-3;
        Eigen::VectorXd r = residuals(R, t);
        double cost = r.squaredNorm();
        for (int it = 0; it < max_it; ++it) {
            const Eigen::MatrixXd J = jacobian(R, t);
            const Mat6 A = J.transpose() * J;
            const Vec6 g = J.transpose() * r;
            bool improved = false;
            for (int tries = 0; tries < 10; ++tries) {
                const Vec6 dx = lm_step(A, g, lambda);
                if (!dx.allFinite()) break;
                const Mat3 Rn = exp_so3(dx.head<3>()) * R;
                const Vec3 tn = t + dx.tail<3>();
                bool behind = false;
                const Eigen::VectorXd rn = residuals(Rn, tn, &behind);
                const double cn = rn.squaredNorm();
                if (!behind && cn < cost) {
                    const double rel = (cost - cn) / std::max(cost, 1e-30);
                    R = Rn;
                    t = tn;
                    r = rn;
                    cost = cn;
                    lambda = std::max(lambda / 10, 1e-10);
                    improved = true;
                    if (rel < 1e-12 || dx.norm() < 1e-12) return cost;
                    break;
                }
                lambda *= 10;
            }
            if (!improved) break;
        }
        return cost;
    }
};

void check_inputs(const std::vector<cv::Point2d>& px, const std::vector<cv::Point3d>& model) {
    if (px.size() != model.size())
        throw std::invalid_argument("pose: need as many image points as model points");
    if (px.size() < 4) throw std::invalid_argument("pose: need at least 4 points");
    if (px.size() > kMaxPosePoints)
        throw std::invalid_argument("pose: at most " + std::to_string(kMaxPosePoints) + " points, got " + std::to_string(px.size()));
    for (const auto& p : px)
        if (!std::isfinite(p.x) || !std::isfinite(p.y)) throw std::invalid_argument("pose: image points must be finite");
    for (const auto& p : model)
        if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
            throw std::invalid_argument("pose: model points must be finite");
}

}  // namespace

cv::Matx33d rotation_zyx(double yaw, double pitch, double roll) {
    const Mat3 R = (Eigen::AngleAxisd(yaw, Vec3::UnitZ()) * Eigen::AngleAxisd(pitch, Vec3::UnitY()) *
                    Eigen::AngleAxisd(roll, Vec3::UnitX()))
                       .toRotationMatrix();
    return to_cv(R);
}

cv::Vec3d euler_zyx(const cv::Matx33d& R) {
    const double pitch = std::asin(std::clamp(-R(2, 0), -1.0, 1.0));
    const double roll = std::atan2(R(2, 1), R(2, 2));
    const double yaw = std::atan2(R(1, 0), R(0, 0));
    return {roll, pitch, yaw};
}

double rotation_angle_deg(const cv::Matx33d& Ra, const cv::Matx33d& Rb) {
    const Mat3 D = to_eigen(Ra).transpose() * to_eigen(Rb);
    return std::acos(std::clamp((D.trace() - 1.0) / 2.0, -1.0, 1.0)) / kDeg;
}

cv::Matx33d pad_cam_from_attitude(const Attitude& att, double psi, const cv::Matx33d& R_body_cam) {
    const Mat3 R_pn_body = to_eigen(rotation_zyx(psi, att.pitch, att.roll));
    return to_cv(padned_from_pad().transpose() * R_pn_body * to_eigen(R_body_cam));
}

PoseEstimate solve_pose_linear(const std::vector<cv::Point2d>& xn, const std::vector<cv::Point3d>& model) {
    check_inputs(xn, model);
    for (const auto& p : model)
        if (std::abs(p.z) > 1e-12) throw std::invalid_argument("solve_pose_linear: model points must lie on z = 0");
    const int n = static_cast<int>(xn.size());
    // Hartley normalisation of both point sets for conditioning.
    auto norm_of = [n](auto get) {
        Eigen::Vector2d c(0, 0);
        for (int i = 0; i < n; ++i) c += get(i);
        c /= n;
        double d = 0;
        for (int i = 0; i < n; ++i) d += (get(i) - c).norm();
        d /= n;
        if (d < 1e-15) throw std::invalid_argument("solve_pose_linear: degenerate (coincident) points");
        const double s = std::sqrt(2.0) / d;
        Mat3 T;
        T << s, 0, -s * c.x(), 0, s, -s * c.y(), 0, 0, 1;
        return T;
    };
    const Mat3 Ti = norm_of([&](int i) { return Eigen::Vector2d(xn[static_cast<size_t>(i)].x, xn[static_cast<size_t>(i)].y); });
    const Mat3 Tm = norm_of([&](int i) { return Eigen::Vector2d(model[static_cast<size_t>(i)].x, model[static_cast<size_t>(i)].y); });
    // Step 1: stack x_i x (H X_i) = 0, two rows per point, linear in the 9 entries of H = [r1 r2 t].
    Eigen::MatrixXd F(2 * n, 9);
    for (int i = 0; i < n; ++i) {
        const Vec3 x = Ti * Vec3(xn[static_cast<size_t>(i)].x, xn[static_cast<size_t>(i)].y, 1);
        const Vec3 X = Tm * Vec3(model[static_cast<size_t>(i)].x, model[static_cast<size_t>(i)].y, 1);
        F.row(2 * i) << 0, 0, 0, -x.z() * X.transpose(), x.y() * X.transpose();
        F.row(2 * i + 1) << x.z() * X.transpose(), 0, 0, 0, -x.x() * X.transpose();
    }
    // Step 2: the least-squares null vector of F.
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(F, Eigen::ComputeFullV);
    const Eigen::VectorXd h = svd.matrixV().col(8);
    Mat3 Hn;
    Hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
    Mat3 H = Ti.inverse() * Hn * Tm;
    // Step 3: restore the scale (rotation columns of unit norm) and the sign (pad in front: t_z > 0).
    const double lambda = 2.0 / (H.col(0).norm() + H.col(1).norm());
    if (!std::isfinite(lambda)) throw std::invalid_argument("solve_pose_linear: degenerate geometry");
    H *= lambda;
    if (H(2, 2) < 0) H = -H;
    // Step 4: the nearest rotation to [r1 r2 r1 x r2].
    Mat3 M;
    M.col(0) = H.col(0);
    M.col(1) = H.col(1);
    M.col(2) = H.col(0).cross(H.col(1));
    const Mat3 R = nearest_rotation(M);
    PoseEstimate pe;
    pe.ok = true;
    pe.R_cam_pad = to_cv(R);
    pe.t_cam_pad = {H(0, 2), H(1, 2), H(2, 2)};
    pe.R_pad_cam = pe.R_cam_pad.t();
    const Vec3 C = -R.transpose() * H.col(2);
    pe.position_m = {C.x(), C.y(), C.z()};
    pe.n_points = n;
    return pe;
}

double reprojection_bound_px(const std::vector<cv::Point2d>& px, const PoseOptions& opt) {
    double ext = 0;
    for (size_t i = 0; i < px.size(); ++i)
        for (size_t j = i + 1; j < px.size(); ++j) ext = std::max(ext, std::hypot(px[i].x - px[j].x, px[i].y - px[j].y));
    const double bound = std::max(opt.max_reprojection_px, opt.max_reprojection_frac * ext);
    return px.size() >= 6 && ext < opt.small_extent_px ? std::max(bound, opt.max_reprojection_small_px) : bound;
}

PoseEstimate estimate_pose(const std::vector<cv::Point2d>& px, const std::vector<cv::Point3d>& model, const Camera& cam,
                           const std::optional<Attitude>& attitude, const PoseOptions& opt,
                           const std::vector<double>& point_sigma_px, const std::vector<double>& noise_sigma_px_in,
                           const std::vector<double>& noise_cov_px) {
    check_inputs(px, model);
    if (!point_sigma_px.empty() && point_sigma_px.size() != px.size())
        throw std::invalid_argument("pose: point_sigma_px needs one value per point");
    for (double v : point_sigma_px)
        if (!(std::isfinite(v) && v > 0)) throw std::invalid_argument("pose: point_sigma_px must be positive and finite");
    if (!noise_sigma_px_in.empty() && noise_sigma_px_in.size() != px.size())
        throw std::invalid_argument("pose: noise_sigma_px needs one value per point");
    for (double v : noise_sigma_px_in)
        if (!(std::isfinite(v) && v > 0 && v <= 1e3))
            throw std::invalid_argument("pose: noise_sigma_px must be positive, finite and at most 1000 px");
    // A joint noise covariance: its points' mean variances per axis stand for noise_sigma_px wherever one value a
    // point is wanted (the other minima's chi^2); the sandwich takes the whole matrix.
    std::vector<double> noise_sigma_px = noise_sigma_px_in;
    Eigen::MatrixXd noise_cov;
    if (!noise_cov_px.empty()) {
        if (!noise_sigma_px_in.empty()) throw std::invalid_argument("pose: give noise_sigma_px or noise_cov_px, not both");
        if (px.size() > kMaxCovPoints)
            throw std::invalid_argument("pose: noise_cov_px takes at most " + std::to_string(kMaxCovPoints) + " points");
        const size_t n2 = 2 * px.size();
        if (noise_cov_px.size() != n2 * n2) throw std::invalid_argument("pose: noise_cov_px must be 2N x 2N for N points");
        noise_cov = Eigen::Map<const Eigen::MatrixXd>(noise_cov_px.data(), static_cast<long>(n2), static_cast<long>(n2));
        if (!noise_cov.allFinite()) throw std::invalid_argument("pose: noise_cov_px must be finite");
        const double scale = std::max(noise_cov.cwiseAbs().maxCoeff(), 1e-300);
        if ((noise_cov - noise_cov.transpose()).cwiseAbs().maxCoeff() > 1e-9 * scale)
            throw std::invalid_argument("pose: noise_cov_px must be symmetric");
        const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(noise_cov, Eigen::EigenvaluesOnly);
        if (eig.eigenvalues().minCoeff() < -1e-9 * scale)
            throw std::invalid_argument("pose: noise_cov_px must be positive semi-definite");
        for (size_t i = 0; i < px.size(); ++i) {
            const long k = 2 * static_cast<long>(i);
            const double v = std::sqrt(0.5 * (noise_cov(k, k) + noise_cov(k + 1, k + 1)));
            if (!(v > 0 && v <= 1e3))
                throw std::invalid_argument("pose: noise_cov_px's variances must be positive and at most (1000 px)^2");
            noise_sigma_px.push_back(v);
        }
    }
    // Relative weights: each point's sigma, held within 3x of the median (a line fit's spread is itself
    // noisy), scaled to a mean square of 1 so that sigma_px keeps its meaning.
    std::vector<double> rel;
    if (!point_sigma_px.empty()) {
        std::vector<double> srt = point_sigma_px;
        std::nth_element(srt.begin(), srt.begin() + static_cast<long>(srt.size() / 2), srt.end());
        const double med = srt[srt.size() / 2];
        double ms = 0;
        for (double v : point_sigma_px) {
            rel.push_back(std::clamp(v, med / 3, med * 3));
            ms += rel.back() * rel.back();
        }
        ms = std::sqrt(ms / static_cast<double>(rel.size()));
        for (double& v : rel) v /= ms;
    }
    cam.validate();
    detail::check_attitude_and_pose_options("pose", attitude, opt);
    const Mat3 Rbc = to_eigen(opt.R_body_cam);

    // Step 1: candidates from the linear/homography method and IPPE, on undistorted points.
    std::vector<cv::Point2d> xn(px.size());
    for (size_t i = 0; i < px.size(); ++i) xn[i] = cam.undistort(px[i]);
    std::vector<std::pair<Mat3, Vec3>> cands;
    try {
        const PoseEstimate lin = solve_pose_linear(xn, model);
        cands.emplace_back(to_eigen(lin.R_cam_pad), Vec3(lin.t_cam_pad[0], lin.t_cam_pad[1], lin.t_cam_pad[2]));
    } catch (const std::invalid_argument&) {
    }
    if (opt.method == PoseMethod::Ippe) {
        std::vector<cv::Point3f> obj;
        std::vector<cv::Point2f> img;
        for (size_t i = 0; i < px.size(); ++i) {
            obj.emplace_back(static_cast<float>(model[i].x), static_cast<float>(model[i].y), static_cast<float>(model[i].z));
            img.emplace_back(static_cast<float>(xn[i].x), static_cast<float>(xn[i].y));
        }
        std::vector<cv::Mat> rvecs, tvecs;
        try {
            cv::solvePnPGeneric(obj, img, cv::Matx33d::eye(), cv::noArray(), rvecs, tvecs, false, cv::SOLVEPNP_IPPE);
        } catch (const cv::Exception&) {
            rvecs.clear();
        }
        for (size_t k = 0; k < rvecs.size(); ++k) {
            cv::Matx33d Rk;
            cv::Rodrigues(rvecs[k], Rk);
            cv::Vec3d tk(tvecs[k].at<double>(0), tvecs[k].at<double>(1), tvecs[k].at<double>(2));
            cands.emplace_back(to_eigen(Rk), Vec3(tk[0], tk[1], tk[2]));
        }
    }
    PoseEstimate pe;
    pe.n_points = static_cast<int>(px.size());
    if (cands.empty()) {
        pe.reason = "no pose solution (degenerate points)";
        return pe;
    }

    Problem prob{&px, &model, &cam};
    if (!rel.empty()) prob.rel = &rel;
    prob.sigma_px = opt.pixel_sigma_floor;
    prob.sigma_att = opt.attitude_sigma_deg * kDeg;
    const bool refine = opt.refine && opt.method != PoseMethod::Linear;
    const int dof_res = 2 * pe.n_points - 6;

    // Step 2: refine every candidate on reprojection error alone; keep the best.
    std::vector<std::pair<Mat3, Vec3>> minima;  // every candidate as the last best_of left it (refined)
    auto best_of = [&](const Problem& p) {
        double best = std::numeric_limits<double>::infinity();
        std::pair<Mat3, Vec3> bestc = cands.front();
        minima.clear();
        for (auto c : cands) {
            if (c.second.z() <= 0) continue;
            const double cost = refine ? p.refine(c.first, c.second, opt.max_iterations) : p.residuals(c.first, c.second).squaredNorm();
            if (std::isfinite(cost)) minima.push_back(c);
            if (cost < best) {
                best = cost;
                bestc = c;
            }
        }
        return std::make_pair(bestc, best);
    };
    auto [sol, cost] = best_of(prob);
    if (!std::isfinite(cost)) {
        pe.reason = "no pose with the pad in front of the camera";
        return pe;
    }
    pe.solutions_tried = static_cast<int>(cands.size());
    const double rms_free = std::sqrt(cost / (2.0 * pe.n_points)) * prob.sigma_px;
    const double sigma_est = dof_res > 0 ? rms_free * std::sqrt(2.0 * pe.n_points / dof_res) : 0.0;
    prob.sigma_px = std::max(opt.pixel_sigma_floor, sigma_est);

    // Step 3: with an attitude, gravity from the autopilot fixes roll and pitch (MAP with a prior of
    // attitude_sigma_deg); every candidate is refined again and the best posterior wins.
    if (attitude) {
        const Mat3 R_ned_body_rp = to_eigen(rotation_zyx(0.0, attitude->pitch, attitude->roll));
        prob.g_meas_cam = Rbc.transpose() * (R_ned_body_rp.transpose() * Vec3::UnitZ());
        prob.use_prior = true;
        // Add the attitude-implied rotation with the yaw taken from the free solution as a candidate.
        const Mat3 R_pad_cam_free = sol.first.transpose();
        const Mat3 R_pn_body = padned_from_pad() * R_pad_cam_free * Rbc.transpose();
        const double psi = std::atan2(R_pn_body(1, 0), R_pn_body(0, 0));
        const Mat3 R_att = to_eigen(pad_cam_from_attitude(*attitude, psi, opt.R_body_cam)).transpose();
        cands.emplace_back(R_att, sol.second);
        std::tie(sol, cost) = best_of(prob);
        pe.attitude_used = true;
        pe.solutions_tried = static_cast<int>(cands.size());
    }

    const Mat3 R = sol.first;
    const Vec3 t = sol.second;
    // Step 4: report, with the covariance from the whitened Gauss-Newton Hessian.
    double ss = 0, ssw = 0;  // plain and weighted (by the relative sigmas) squared residuals
    for (size_t i = 0; i < px.size(); ++i) {
        const cv::Point3d& X = model[i];
        const Vec3 Xc = R * Vec3(X.x, X.y, X.z) + t;
        const cv::Point2d u = cam.distort({Xc.x() / Xc.z(), Xc.y() / Xc.z()});
        const double e2 = (u.x - px[i].x) * (u.x - px[i].x) + (u.y - px[i].y) * (u.y - px[i].y);
        ss += e2;
        ssw += rel.empty() ? e2 : e2 / (rel[i] * rel[i]);
    }
    pe.ok = true;
    pe.reprojection_rms_px = std::sqrt(ss / static_cast<double>(px.size()));
    const double fit_rms = std::sqrt(ssw / static_cast<double>(px.size()));
    pe.pixel_sigma_px = prob.sigma_px;
    pe.R_cam_pad = to_cv(R);
    pe.t_cam_pad = {t.x(), t.y(), t.z()};
    pe.R_pad_cam = pe.R_cam_pad.t();
    const Vec3 C = -R.transpose() * t;
    pe.position_m = {C.x(), C.y(), C.z()};
    const Mat3 R_pn_body = padned_from_pad() * R.transpose() * Rbc.transpose();
    const cv::Vec3d e = euler_zyx(to_cv(R_pn_body));
    pe.rpy_deg = {e[0] / kDeg, e[1] / kDeg, e[2] / kDeg};
    if (attitude) {
        const Vec3 g_pred = R * Vec3(0, 0, -1);
        pe.gravity_error_deg = std::acos(std::clamp(g_pred.dot(prob.g_meas_cam), -1.0, 1.0)) / kDeg;
    }
    // The estimate minimises |r|^2 with r the whitened residuals (pixels over sigma_px x each point's relative
    // weight; the attitude prior's rows over attitude_sigma_deg), so to first order its error is
    // -(J^T J)^-1 J^T r and its covariance (J^T J)^-1 J^T Cov(r) J (J^T J)^-1. Without noise_sigma_px the
    // weights are taken as the noise (Cov(r) = I): the Gauss-Newton inverse Hessian. With it, the points' rows
    // carry their own variance, (noise_i / (sigma_px rel_i))^2 per image axis, and the prior's rows 1 (the
    // autopilot's tilt has attitude_sigma_deg per axis; the prior's residual lies across gravity, as its rows
    // do): the sandwich of the weights used and the noise reported. With noise_cov_px the points' rows carry the
    // whole matrix, L noise_cov L (L the whitening), so that points sharing a line's error are not counted as
    // independent measurements of the pose.
    const Eigen::MatrixXd J = prob.jacobian(R, t);
    const Mat6 A = J.transpose() * J;
    Eigen::FullPivLU<Mat6> lu(A);
    if (lu.isInvertible()) {
        Mat6 S = lu.inverse();
        if (noise_cov.size() > 0 || !noise_sigma_px.empty()) {
            // The points' rows: Cov(r_p) = L noise L, L = diag(1 / (sigma_px rel_i)) (the whitening used); the
            // prior's rows: 1. B_p = J_p^T Cov(r_p) J_p, tr_c = tr Cov(r_p).
            const long n2 = 2 * static_cast<long>(px.size());
            Eigen::VectorXd l(n2);
            for (size_t i = 0; i < px.size(); ++i)
                l(2 * static_cast<long>(i)) = l(2 * static_cast<long>(i) + 1) = 1.0 / (rel.empty() ? prob.sigma_px : prob.sigma_px * rel[i]);
            const Eigen::MatrixXd Jp = J.topRows(n2);
            Mat6 Bp;
            double tr_c = 0;
            if (noise_cov.size() > 0) {
                const Eigen::MatrixXd Jw = l.asDiagonal() * Jp;  // J_p^T (L C L) J_p = (L J_p)^T C (L J_p)
                Bp = Jw.transpose() * noise_cov * Jw;
                tr_c = (l.cwiseProduct(l).cwiseProduct(noise_cov.diagonal())).sum();
            } else {
                Eigen::VectorXd v(n2);
                for (size_t i = 0; i < px.size(); ++i) {
                    const double q = noise_sigma_px[i] * l(2 * static_cast<long>(i));
                    v(2 * static_cast<long>(i)) = v(2 * static_cast<long>(i) + 1) = q * q;
                }
                Bp = Jp.transpose() * v.asDiagonal() * Jp;
                tr_c = v.sum();
            }
            const Mat6 Bprior = J.rows() > n2 ? Mat6(J.bottomRows(J.rows() - n2).transpose() * J.bottomRows(J.rows() - n2))
                                              : Mat6::Zero();
            // The residuals' variance factor: the points' whitened residuals against what that noise predicts for
            // them, E|r_p|^2 = tr((I - H) Cov(r) (I - H)^T)_pp with H = J S J^T (the fit's hat matrix), =
            // tr Cov(r_p) - 2 tr(S B_p) + tr(S B S A_p). Points that fit worse than their noise says (a corner pulled
            // by texture, an error the model has no term for) scale the noise up by the ratio, never down.
            double k = 1.0;
            if (opt.residual_variance_factor) {
                const Mat6 Ap = Jp.transpose() * Jp;
                const double expect = tr_c - 2.0 * (S * Bp).trace() + (S * (Bp + Bprior) * S * Ap).trace();
                const double got = prob.residuals(R, t).head(n2).squaredNorm();
                if (expect > 0 && std::isfinite(got)) k = std::max(1.0, got / expect);
            }
            pe.noise_factor = k;
            const Mat6 B = k * Bp + Bprior;
            S = S * B * S;
            S = 0.5 * (S + S.transpose());
        }
        // A plane seen from afar fits two tilts nearly alike (the two IPPE solutions, or two minima of the
        // prior's posterior): the other local minima the candidates reached are poses the data also allow, with
        // probabilities pi_k proportional to exp(-chi2_k / 2) (chi2 under the noise: noise_sigma_px, else the
        // weights' sigmas; the prior's rows as they are), the chosen one included. The expected squared error
        // about the chosen pose is then S + sum_k pi_k d_k d_k^T, d_k the other minimum's offset from it (each
        // minimum's own covariance taken as the chosen one's).
        {
            Problem pn = prob;
            std::vector<double> nrel;
            if (!noise_sigma_px.empty()) {
                for (double v : noise_sigma_px) nrel.push_back(v / prob.sigma_px);
                pn.rel = &nrel;
            }
            const double chi0 = pn.residuals(R, t).squaredNorm();
            std::vector<Vec6> offs;
            std::vector<double> chis;
            for (const auto& m : minima) {
                Vec6 d;
                const Eigen::AngleAxisd aa(m.first * R.transpose());
                d.head<3>() = aa.angle() * aa.axis();
                d.tail<3>() = m.second - t;
                if (d.head<3>().norm() < 1e-4 && d.tail<3>().norm() < 1e-4 * t.norm()) continue;  // the chosen minimum
                bool dup = false;
                for (const auto& o : offs) dup = dup || ((o - d).head<3>().norm() < 1e-4 && (o - d).tail<3>().norm() < 1e-4 * t.norm());
                if (dup) continue;
                offs.push_back(d);
                chis.push_back(pn.residuals(m.first, m.second).squaredNorm());
            }
            double wsum = 1.0;
            std::vector<double> wk;
            for (double c : chis) {
                wk.push_back(std::exp(-0.5 * std::clamp(c - chi0, -700.0, 700.0)));
                wsum += wk.back();
            }
            for (size_t k = 0; k < offs.size(); ++k) S += (wk[k] / wsum) * offs[k] * offs[k].transpose();
        }
        Eigen::Matrix<double, 3, 6> JC;
        const double h = 1e-6;
        for (int k = 0; k < 6; ++k) {
            Vec6 d = Vec6::Zero();
            d(k) = h;
            const Mat3 Rp = exp_so3(d.head<3>()) * R, Rm = exp_so3(-d.head<3>()) * R;
            const Vec3 Cp = -Rp.transpose() * (t + d.tail<3>()), Cm = -Rm.transpose() * (t - d.tail<3>());
            JC.col(k) = (Cp - Cm) / (2 * h);
        }
        const Mat3 PC = JC * S * JC.transpose();
        const Mat3 PT = S.block<3, 3>(3, 3);
        pe.position_cov = to_cv(PC);
        pe.t_cov = to_cv(PT);
        pe.R_cov = to_cv(Mat3(S.block<3, 3>(0, 0)));
    } else {
        const double inf = std::numeric_limits<double>::infinity();
        pe.position_cov = cv::Matx33d(inf, 0, 0, 0, inf, 0, 0, 0, inf);
        pe.t_cov = pe.position_cov;
        pe.R_cov = pe.position_cov;
    }
    // A pose that does not explain its own points is not a measurement (wrong correspondences, an
    // outline that is not the pad). The bound grows with the points' extent, for lens-model error.
    // With point sigmas the test is on the weighted RMS: the weighted fit leaves the noisier points off by
    // more, as it should.
    const double bound = reprojection_bound_px(px, opt);
    if (!(fit_rms <= bound)) {
        pe.ok = false;
        char buf[128];
        std::snprintf(buf, sizeof buf, "the pose does not fit the points (%sreprojection RMS %.2f px > %.2f px)",
                      rel.empty() ? "" : "weighted ", fit_rms, bound);
        pe.reason = buf;
    }
    return pe;
}

PoseEstimate estimate_pose(const PadObservation& obs, const Camera& cam, const PadModel& pad,
                           const std::optional<Attitude>& attitude, const PoseOptions& opt) {
    if (!obs.found) throw std::invalid_argument("pose: the observation was not found");
    if (obs.points.size() != obs.point_ids.size()) throw std::invalid_argument("pose: points and point_ids differ in length");
    if (obs.method == CornerMethod::Sharp) return estimate_pose_sharp(obs, cam, pad, attitude, opt);
    if (pad.kind == PadKind::Template) {
        if (!(std::isfinite(opt.template_reprojection_frac) && opt.template_reprojection_frac >= 0))
            throw std::invalid_argument("pose: template_reprojection_frac must be finite and >= 0");
        PoseOptions o = opt;
        o.max_reprojection_frac = std::max(opt.max_reprojection_frac, opt.template_reprojection_frac);
        return estimate_pose(obs.points, pad.points(obs.point_ids), cam, attitude, o, obs.point_sigma_px);
    }
    // The Lines method's points are weighed by their line fits' spread (point_fit_sigma_px): on the dev renders
    // it gave a better height than its calibrated point_sigma_px, whose bias floors, shared by points on the
    // same lines, make the weights nearly equal. The covariance is that weighting's under the calibrated
    // sigmas (sigma_calibrated: point_sigma_px as noise_sigma_px).
    const bool fit_w = obs.point_fit_sigma_px.size() == obs.points.size();
    const std::vector<double>& w = fit_w ? obs.point_fit_sigma_px : obs.point_sigma_px;
    // Points that share a fitted line share its error: with the joint covariance the sandwich counts that.
    const bool noise = obs.sigma_calibrated && obs.point_sigma_px.size() == obs.points.size();
    const size_t n2 = 2 * obs.points.size();
    const bool joint = noise && obs.point_cov_px.size() == n2 * n2 && obs.points.size() <= kMaxCovPoints;
    return estimate_pose(obs.points, pad.points(obs.point_ids), cam, attitude, opt, w,
                         noise && !joint ? obs.point_sigma_px : std::vector<double>{},
                         joint ? obs.point_cov_px : std::vector<double>{});
}

}  // namespace padpose
