#pragma once
// What the pose solvers (pose.cpp, edgetrack.cpp) share: their Eigen types, rotations between OpenCV's and
// Eigen's matrices, the exponential map and the Levenberg-Marquardt step. Internal to the core: not installed.
#include <cmath>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

namespace padpose {
namespace detail {

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

constexpr double kDeg = M_PI / 180.0;

inline Eigen::Matrix3d to_eigen(const cv::Matx33d& m) {
    Eigen::Matrix3d r;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r(i, j) = m(i, j);
    return r;
}

inline cv::Matx33d to_cv(const Eigen::Matrix3d& m) {
    cv::Matx33d r;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r(i, j) = m(i, j);
    return r;
}

/// The rotation of the axis-angle vector w (radians): exp([w]x).
inline Eigen::Matrix3d exp_so3(const Eigen::Vector3d& w) {
    const double th = w.norm();
    if (th < 1e-12) return Eigen::Matrix3d::Identity();
    return Eigen::AngleAxisd(th, w / th).toRotationMatrix();
}

/// One Levenberg-Marquardt step of a 6-parameter pose: the solution dx of (A + lambda diag(A)) dx = -g, with
/// diag(A) held at 1e-9 or more.
inline Vec6 lm_step(const Mat6& A, const Vec6& g, double lambda) {
    Mat6 Ad = A;
    Ad.diagonal() += lambda * A.diagonal().cwiseMax(1e-9);
    return -Ad.ldlt().solve(g);
}

}  // namespace detail
}  // namespace padpose
