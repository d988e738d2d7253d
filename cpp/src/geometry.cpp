#include "geometry.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace padpose {
namespace detail {

double intersection_var(const Line& a, const Line& b, const cv::Point2d& p, bool fit_spread) {
    const double sn = std::abs(a.dir.x * b.dir.y - a.dir.y * b.dir.x);
    const double v = fit_spread ? a.fit_offset_var(p) + b.fit_offset_var(p) : a.offset_var(p) + b.offset_var(p);
    return v / (2.0 * std::max(sn * sn, 1e-6));
}

cv::Point2d intersect(const Line& a, const Line& b) {
    const Vec3 p = a.l.cross(b.l);
    if (std::abs(p.z()) < 1e-15) return {NAN, NAN};
    return {p.x() / p.z(), p.y() / p.z()};
}

double principal_direction(const std::vector<cv::Point2d>& pts, cv::Point2d& mean, const std::vector<double>* weights,
                           double* weight_sum) {
    double sxx = 0, sxy = 0, syy = 0;
    if (weights) {
        const std::vector<double>& w = *weights;
        double sw = 0, mx = 0, my = 0;
        for (size_t i = 0; i < pts.size(); ++i) {
            sw += w[i];
            mx += w[i] * pts[i].x;
            my += w[i] * pts[i].y;
        }
        mx /= sw;
        my /= sw;
        for (size_t i = 0; i < pts.size(); ++i) {
            const double dx = pts[i].x - mx, dy = pts[i].y - my;
            sxx += w[i] * dx * dx;
            sxy += w[i] * dx * dy;
            syy += w[i] * dy * dy;
        }
        mean = {mx, my};
        if (weight_sum) *weight_sum = sw;
    } else {
        cv::Point2d c(0, 0);
        for (const auto& p : pts) c += p;
        c *= 1.0 / static_cast<double>(pts.size());
        for (const auto& p : pts) {
            const cv::Point2d q = p - c;
            sxx += q.x * q.x, sxy += q.x * q.y, syy += q.y * q.y;
        }
        mean = c;
        if (weight_sum) *weight_sum = static_cast<double>(pts.size());
    }
    // The normal is the eigenvector of the scatter matrix's smaller eigenvalue.
    return 0.5 * std::atan2(2 * sxy, sxx - syy);
}

Line fit_line(const std::vector<cv::Point2d>& pts, double* rms) {
    Line L;
    const size_t n = pts.size();
    if (n < 3) return L;
    std::vector<double> w(n, 1.0);
    for (int round = 0; round < 4; ++round) {
        double sw = 0;
        cv::Point2d m;
        const double th = principal_direction(pts, m, &w, &sw);  // direction of the line
        const double mx = m.x, my = m.y;
        const double a = -std::sin(th), b = std::cos(th);
        L.l = Vec3(a, b, -(a * mx + b * my));
        L.ok = true;
        std::vector<double> r(n);
        for (size_t i = 0; i < n; ++i) r[i] = std::abs(a * pts[i].x + b * pts[i].y + L.l.z());
        // Spread of this round's weighted fit: residual variance, weight and moment along the line.
        double wr2 = 0, ws2 = 0;
        for (size_t i = 0; i < n; ++i) {
            const double sl = (pts[i].x - mx) * b - (pts[i].y - my) * a;
            wr2 += w[i] * r[i] * r[i];
            ws2 += w[i] * sl * sl;
        }
        const double var = wr2 / std::max(sw - 2.0, 1.0);
        L.centre = {mx, my};
        L.dir = {b, -a};
        L.var_off = var / sw;
        L.var_ang = var / std::max(ws2, 1e-18);
        L.var_res = var;
        L.fit_var_off = L.var_off;
        L.fit_var_ang = L.var_ang;
        std::vector<double> rs = r;
        std::nth_element(rs.begin(), rs.begin() + static_cast<long>(n / 2), rs.end());
        const double mad = std::max(rs[n / 2] * 1.4826, 1e-12);
        const double k = 1.5 * mad;
        double ss = 0;
        for (size_t i = 0; i < n; ++i) {
            w[i] = r[i] <= k ? 1.0 : k / r[i];
            ss += r[i] * r[i];
        }
        if (rms) *rms = std::sqrt(ss / static_cast<double>(n));
    }
    return L;
}

SplitLine fit_split_line(const std::vector<cv::Point2d>& pa, const std::vector<cv::Point2d>& pb, double max_kink,
                         double* rms) {
    SplitLine S;
    const size_t na = pa.size(), nb = pb.size();
    bool use_a = na >= 3, use_b = nb >= 3;
    if (!use_a && !use_b) return S;
    std::vector<double> wa(na, 1.0), wb(nb, 1.0);
    double a = 0, b = 1, da = 0, db = 0;
    cv::Point2d ma, mb;
    for (int round = 0; round < 5; ++round) {
        auto mean = [](const std::vector<cv::Point2d>& p, const std::vector<double>& w, double* sw) {
            cv::Point2d m(0, 0);
            double t = 0;
            for (size_t i = 0; i < p.size(); ++i) {
                m += w[i] * p[i];
                t += w[i];
            }
            *sw = t;
            return t > 0 ? m * (1.0 / t) : m;
        };
        double swa = 0, swb = 0;
        ma = mean(pa, wa, &swa);
        mb = mean(pb, wb, &swb);
        double sxx = 0, sxy = 0, syy = 0;
        auto scatter = [&](const std::vector<cv::Point2d>& p, const std::vector<double>& w, const cv::Point2d& m) {
            for (size_t i = 0; i < p.size(); ++i) {
                const double dx = p[i].x - m.x, dy = p[i].y - m.y;
                sxx += w[i] * dx * dx;
                sxy += w[i] * dx * dy;
                syy += w[i] * dy * dy;
            }
        };
        if (use_a) scatter(pa, wa, ma);
        if (use_b) scatter(pb, wb, mb);
        const double th = 0.5 * std::atan2(2 * sxy, sxx - syy);
        a = -std::sin(th);
        b = std::cos(th);
        da = a * ma.x + b * ma.y;
        db = a * mb.x + b * mb.y;
        // Both halves: their offsets must agree to within a kink; the weaker half goes otherwise (re-fitted
        // from the next round on the other alone).
        if (use_a && use_b && std::abs(da - db) > max_kink) {
            if (swa < swb) use_a = false;
            else use_b = false;
            round = -1;
            std::fill(wa.begin(), wa.end(), 1.0);
            std::fill(wb.begin(), wb.end(), 1.0);
            continue;
        }
        if (!use_a) da = db;
        if (!use_b) db = da;
        std::vector<double> r;
        r.reserve(na + nb);
        if (use_a)
            for (const auto& p : pa) r.push_back(std::abs(a * p.x + b * p.y - da));
        if (use_b)
            for (const auto& p : pb) r.push_back(std::abs(a * p.x + b * p.y - db));
        std::vector<double> rs = r;
        std::nth_element(rs.begin(), rs.begin() + static_cast<long>(rs.size() / 2), rs.end());
        const double k = 1.5 * std::max(rs[rs.size() / 2] * 1.4826, 1e-12);
        double ss = 0, wr2 = 0, ws2 = 0, sw = 0;
        size_t j = 0;
        auto reweight = [&](const std::vector<cv::Point2d>& p, std::vector<double>& w, const cv::Point2d& m) {
            for (size_t i = 0; i < p.size(); ++i, ++j) {
                const double sl = (p[i].x - m.x) * b - (p[i].y - m.y) * a;
                wr2 += w[i] * r[j] * r[j];
                ws2 += w[i] * sl * sl;
                sw += w[i];
                ss += r[j] * r[j];
                w[i] = r[j] <= k ? 1.0 : k / r[j];
            }
        };
        if (use_a) reweight(pa, wa, ma);
        if (use_b) reweight(pb, wb, mb);
        const double var = wr2 / std::max(sw - 3.0, 1.0);
        auto make = [&](double d, const cv::Point2d& centre, double swh) {
            Line L;
            L.l = Vec3(a, b, -d);
            L.ok = true;
            L.centre = centre;
            L.dir = {b, -a};
            L.var_off = var / std::max(swh, 1e-9);
            L.var_ang = var / std::max(ws2, 1e-18);
            L.var_res = var;
            L.fit_var_off = L.var_off;
            L.fit_var_ang = L.var_ang;
            return L;
        };
        S.a = use_a ? make(da, ma, swa) : make(da, mb, swb);
        S.b = use_b ? make(db, mb, swb) : make(db, ma, swa);
        const double tw = (use_a ? swa : 0) + (use_b ? swb : 0);
        const cv::Point2d mc = ((use_a ? swa : 0) * ma + (use_b ? swb : 0) * mb) * (1.0 / std::max(tw, 1e-12));
        S.full = make(a * mc.x + b * mc.y, mc, tw);
        if (rms) *rms = std::sqrt(ss / static_cast<double>(std::max<size_t>(r.size(), 1)));
    }
    S.a_lost = !use_a;
    S.b_lost = !use_b;
    S.ok = true;
    return S;
}

bool fit_homography(const std::vector<cv::Point2d>& src, const std::vector<cv::Point2d>& dst, Eigen::Matrix3d& H) {
    const size_t n = src.size();
    if (n < 4 || dst.size() != n) return false;
    auto normaliser = [n](const std::vector<cv::Point2d>& p) {
        double mx = 0, my = 0, d = 0;
        for (const auto& q : p) {
            mx += q.x;
            my += q.y;
        }
        mx /= static_cast<double>(n);
        my /= static_cast<double>(n);
        for (const auto& q : p) d += std::hypot(q.x - mx, q.y - my);
        const double sc = d > 0 ? std::sqrt(2.0) * static_cast<double>(n) / d : 1.0;
        Eigen::Matrix3d T;
        T << sc, 0, -sc * mx, 0, sc, -sc * my, 0, 0, 1;
        return T;
    };
    const Eigen::Matrix3d Ts = normaliser(src), Td = normaliser(dst);
    Eigen::Matrix<double, 9, 9> AtA = Eigen::Matrix<double, 9, 9>::Zero();
    for (size_t i = 0; i < n; ++i) {
        const Vec3 a = Ts * Vec3(src[i].x, src[i].y, 1.0), b = Td * Vec3(dst[i].x, dst[i].y, 1.0);
        Eigen::Matrix<double, 9, 1> r1, r2;
        r1 << a.x(), a.y(), 1, 0, 0, 0, -b.x() * a.x(), -b.x() * a.y(), -b.x();
        r2 << 0, 0, 0, a.x(), a.y(), 1, -b.y() * a.x(), -b.y() * a.y(), -b.y();
        AtA.noalias() += r1 * r1.transpose() + r2 * r2.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 9, 9>> es(AtA);
    if (es.info() != Eigen::Success) return false;
    const Eigen::Matrix<double, 9, 1> h = es.eigenvectors().col(0);
    Eigen::Matrix3d Hn;
    Hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
    H = Td.inverse() * Hn * Ts;
    if (!H.allFinite() || std::abs(H(2, 2)) < 1e-300) return false;
    H /= H(2, 2);
    return H.allFinite();
}

double polygon_area(const std::vector<cv::Point2d>& q) {
    double a = 0;
    for (size_t i = 0; i < q.size(); ++i) {
        const auto& p = q[i];
        const auto& r = q[(i + 1) % q.size()];
        a += p.x * r.y - r.x * p.y;
    }
    return 0.5 * a;
}

bool is_convex(const std::vector<cv::Point2d>& q) {
    int sign = 0;
    for (size_t i = 0; i < 4; ++i) {
        const auto& a = q[i];
        const auto& b = q[(i + 1) % 4];
        const auto& c = q[(i + 2) % 4];
        const double cr = (b.x - a.x) * (c.y - b.y) - (b.y - a.y) * (c.x - b.x);
        const int s = cr > 0 ? 1 : (cr < 0 ? -1 : 0);
        if (s == 0) return false;
        if (sign == 0) sign = s;
        if (s != sign) return false;
    }
    return true;
}

}  // namespace detail
}  // namespace padpose
