#include "padpose/marker.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>

#include <opencv2/aruco.hpp>
#include <opencv2/imgproc.hpp>

#include "geometry.hpp"
#include "inputs.hpp"

#ifdef PADPOSE_HAVE_APRILTAG
extern "C" {
#include <apriltag/apriltag.h>
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h11.h>
}
#endif

namespace padpose {

namespace {

const std::map<std::string, cv::aruco::PREDEFINED_DICTIONARY_NAME>& aruco_table() {
    using namespace cv::aruco;
    static const std::map<std::string, PREDEFINED_DICTIONARY_NAME> t{
        {"DICT_4X4_50", DICT_4X4_50},     {"DICT_4X4_100", DICT_4X4_100},       {"DICT_4X4_250", DICT_4X4_250},
        {"DICT_4X4_1000", DICT_4X4_1000}, {"DICT_5X5_50", DICT_5X5_50},         {"DICT_5X5_100", DICT_5X5_100},
        {"DICT_5X5_250", DICT_5X5_250},   {"DICT_5X5_1000", DICT_5X5_1000},     {"DICT_6X6_50", DICT_6X6_50},
        {"DICT_6X6_100", DICT_6X6_100},   {"DICT_6X6_250", DICT_6X6_250},       {"DICT_6X6_1000", DICT_6X6_1000},
        {"DICT_7X7_50", DICT_7X7_50},     {"DICT_7X7_100", DICT_7X7_100},       {"DICT_7X7_250", DICT_7X7_250},
        {"DICT_7X7_1000", DICT_7X7_1000}, {"DICT_ARUCO_ORIGINAL", DICT_ARUCO_ORIGINAL},
        {"DICT_APRILTAG_16h5", DICT_APRILTAG_16h5}, {"DICT_APRILTAG_25h9", DICT_APRILTAG_25h9},
        {"DICT_APRILTAG_36h10", DICT_APRILTAG_36h10}, {"DICT_APRILTAG_36h11", DICT_APRILTAG_36h11},
    };
    return t;
}

const char* const kAprilFamilies[] = {"tag36h11", "tag25h9", "tag16h5"};

cv::Ptr<cv::aruco::Dictionary> aruco_dictionary(const std::string& name) {
    const auto& t = aruco_table();
    const auto it = t.find(name);
    if (it == t.end()) throw std::invalid_argument("unknown ArUco dictionary '" + name + "' (known: DICT_4X4_50 ... DICT_7X7_1000, "
                                                   "DICT_ARUCO_ORIGINAL, DICT_APRILTAG_16h5/25h9/36h10/36h11)");
    // getPredefinedDictionary builds a new object each call; the tables are read-only after that.
    static std::mutex mu;
    static std::map<std::string, cv::Ptr<cv::aruco::Dictionary>> cache;
    std::lock_guard<std::mutex> lock(mu);
    auto& d = cache[name];
    if (!d) d = cv::aruco::getPredefinedDictionary(it->second);
    return d;
}

#ifdef PADPOSE_HAVE_APRILTAG
/// One libapriltag detector per family, created on first use (a family's decode table takes milliseconds
/// and megabytes); apriltag_detector_detect is not re-entrant, so each is used under its mutex.
struct AprilFamily {
    apriltag_family_t* fam = nullptr;
    apriltag_detector_t* td = nullptr;
    std::mutex mu;
    void (*destroy)(apriltag_family_t*) = nullptr;
    ~AprilFamily() {
        if (td) apriltag_detector_destroy(td);
        if (fam && destroy) destroy(fam);
    }
};

AprilFamily& april_family(const std::string& name) {
    static std::mutex mu;
    static std::map<std::string, std::unique_ptr<AprilFamily>> cache;
    std::lock_guard<std::mutex> lock(mu);
    auto& slot = cache[name];
    if (!slot) {
        auto f = std::make_unique<AprilFamily>();
        if (name == "tag36h11") {
            f->fam = tag36h11_create();
            f->destroy = tag36h11_destroy;
        } else if (name == "tag25h9") {
            f->fam = tag25h9_create();
            f->destroy = tag25h9_destroy;
        } else if (name == "tag16h5") {
            f->fam = tag16h5_create();
            f->destroy = tag16h5_destroy;
        } else {
            cache.erase(name);
            throw std::invalid_argument("unknown AprilTag family '" + name + "' (known: tag36h11, tag25h9, tag16h5)");
        }
        f->td = apriltag_detector_create();
        apriltag_detector_add_family_bits(f->td, f->fam, 1);
        f->td->nthreads = 1;
        f->td->quad_decimate = 1.0f;
        f->td->quad_sigma = 0.0f;
        f->td->refine_edges = true;
        f->td->decode_sharpening = 0.25;
        slot = std::move(f);
    }
    return *slot;
}
#endif

struct Found {
    int id = -1;
    std::vector<cv::Point2d> corners;  // pad order TL TR BR BL, ROI pixels
};

std::vector<Found> decode_aruco(const cv::Mat& grey, const std::string& dict) {
    auto d = aruco_dictionary(dict);
    auto params = cv::aruco::DetectorParameters::create();
    params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
    params->cornerRefinementWinSize = 3;
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    cv::aruco::detectMarkers(grey, d, corners, ids, params);
    std::vector<Found> out;
    for (size_t i = 0; i < ids.size(); ++i) {
        Found f;
        f.id = ids[i];
        for (const auto& p : corners[i]) f.corners.emplace_back(p.x, p.y);  // ArUco: TL TR BR BL as drawn
        out.push_back(std::move(f));
    }
    return out;
}

std::vector<Found> decode_apriltag(const cv::Mat& grey, const std::string& family) {
#ifdef PADPOSE_HAVE_APRILTAG
    AprilFamily& f = april_family(family);
    cv::Mat g = grey.isContinuous() ? grey : grey.clone();
    image_u8_t im{g.cols, g.rows, static_cast<int32_t>(g.step[0]), g.data};
    std::vector<Found> out;
    std::lock_guard<std::mutex> lock(f.mu);
    zarray_t* dets = apriltag_detector_detect(f.td, &im);
    for (int i = 0; i < zarray_size(dets); ++i) {
        apriltag_detection_t* det = nullptr;
        zarray_get(dets, i, &det);
        Found fd;
        fd.id = det->id;
        // libapriltag: p[0..3] wind counter-clockwise in the image from the tag's bottom-left; the pad order
        // (TL TR BR BL of the tag as printed) is p[3] p[2] p[1] p[0].
        for (int k = 3; k >= 0; --k) fd.corners.emplace_back(det->p[k][0], det->p[k][1]);
        out.push_back(std::move(fd));
    }
    apriltag_detections_destroy(dets);
    return out;
#else
    (void)grey;
    (void)family;
    throw std::invalid_argument("this padpose was built without libapriltag (apt-get install libapriltag-dev and rebuild)");
#endif
}

double bilinear(const cv::Mat& f, double x, double y) {
    x = std::clamp(x, 0.0, f.cols - 1.001);
    y = std::clamp(y, 0.0, f.rows - 1.001);
    const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
    const double ax = x - x0, ay = y - y0;
    const float* r0 = f.ptr<float>(y0);
    const float* r1 = f.ptr<float>(y0 + 1);
    return (1 - ay) * ((1 - ax) * r0[x0] + ax * r0[x0 + 1]) + ay * ((1 - ax) * r1[x0] + ax * r1[x0 + 1]);
}

/// A line n . x = c in normalised coordinates (|n| = 1), with the spread of its points.
struct SideLine {
    cv::Point2d n;
    double c = 0.0;
    double rms = 0.0;       // normalised units
    double var_c = 0.0;     // variance of c at the points' centroid
    double var_a = 0.0;     // variance of the angle
    cv::Point2d centroid;
};

bool fit_side_line(const std::vector<cv::Point2d>& pts, SideLine& out) {
    if (pts.size() < 4) return false;
    std::vector<cv::Point2d> use = pts;
    for (int round = 0; round < 2; ++round) {
        cv::Point2d m;
        const double th = detail::principal_direction(use, m);  // the direction of most spread
        const cv::Point2d dir(std::cos(th), std::sin(th));
        out.n = {-dir.y, dir.x};
        out.c = out.n.dot(m);
        out.centroid = m;
        double ss = 0, tt = 0;
        std::vector<double> r;
        for (const auto& p : use) {
            const double e = out.n.dot(p) - out.c;
            r.push_back(std::abs(e));
            ss += e * e;
            const double t = dir.dot(p - m);
            tt += t * t;
        }
        out.rms = std::sqrt(ss / use.size());
        const double s2 = ss / std::max<size_t>(1, use.size() - 2);
        out.var_c = s2 / use.size();
        out.var_a = tt > 0 ? s2 / tt : 1e9;
        if (round == 1) break;
        std::vector<double> sorted = r;
        std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
        const double lim = std::max(3.0 * 1.4826 * sorted[sorted.size() / 2], 1e-9);
        std::vector<cv::Point2d> keep;
        for (size_t i = 0; i < use.size(); ++i)
            if (r[i] <= lim) keep.push_back(use[i]);
        if (keep.size() < 4 || keep.size() == use.size()) break;
        use = std::move(keep);
    }
    return true;
}

/// Variance of a line's offset at point q (normalised units^2).
double line_var_at(const SideLine& l, const cv::Point2d& q) {
    const cv::Point2d dir(l.n.y, -l.n.x);
    const double t = dir.dot(q - l.centroid);
    return l.var_c + t * t * l.var_a;
}

}  // namespace

bool have_apriltag() {
#ifdef PADPOSE_HAVE_APRILTAG
    return true;
#else
    return false;
#endif
}

std::vector<std::string> marker_dictionaries(PadKind kind) {
    std::vector<std::string> out;
    if (kind == PadKind::Aruco)
        for (const auto& kv : aruco_table()) out.push_back(kv.first);
    if (kind == PadKind::AprilTag)
        for (const char* f : kAprilFamilies) out.emplace_back(f);
    return out;
}

void detail::check_marker(PadKind kind, const std::string& dictionary, int id) {
    if (kind == PadKind::Aruco) {
        const auto d = aruco_dictionary(dictionary);
        if (id < 0 || id >= d->bytesList.rows)
            throw std::invalid_argument("pad: ArUco " + dictionary + " has ids 0 to " + std::to_string(d->bytesList.rows - 1) +
                                        ", got " + std::to_string(id));
        return;
    }
    if (kind == PadKind::AprilTag) {
#ifdef PADPOSE_HAVE_APRILTAG
        AprilFamily& f = april_family(dictionary);
        if (id < 0 || id >= static_cast<int>(f.fam->ncodes))
            throw std::invalid_argument("pad: AprilTag " + dictionary + " has ids 0 to " + std::to_string(f.fam->ncodes - 1) +
                                        ", got " + std::to_string(id));
        return;
#else
        throw std::invalid_argument("this padpose was built without libapriltag (apt-get install libapriltag-dev and rebuild)");
#endif
    }
    throw std::invalid_argument("pad: not a marker kind");
}

int detail::marker_cells(const PadModel& pad) {
    if (pad.kind == PadKind::Aruco) return aruco_dictionary(pad.dictionary)->markerSize + 2;
#ifdef PADPOSE_HAVE_APRILTAG
    if (pad.kind == PadKind::AprilTag) return april_family(pad.dictionary).fam->width_at_border;
#endif
    throw std::invalid_argument("pad: not a marker this build decodes");
}

PadArtwork pad_artwork(const PadModel& pad, int px_per_cell) {
    pad.validate();
    if (px_per_cell < 1 || px_per_cell > 256) throw std::invalid_argument("pad_artwork: px_per_cell must be within 1 and 256");
    PadArtwork art;
    if (pad.kind == PadKind::Template) {
        art.image = pad.image.clone();
        art.width_m = pad.width_m;
        art.height_m = pad.height_m;
        return art;
    }
    if (pad.kind == PadKind::Aruco) {
        const auto d = aruco_dictionary(pad.dictionary);
        const int cells = d->markerSize + 2;
        cv::Mat m;
        d->drawMarker(pad.marker_id, cells * px_per_cell, m, 1);
        cv::Mat q;
        cv::copyMakeBorder(m, q, px_per_cell, px_per_cell, px_per_cell, px_per_cell, cv::BORDER_CONSTANT, cv::Scalar(255));
        cv::cvtColor(q, art.image, cv::COLOR_GRAY2BGR);
        art.width_m = art.height_m = pad.width_m * (cells + 2.0) / cells;
        return art;
    }
    if (pad.kind == PadKind::AprilTag) {
#ifdef PADPOSE_HAVE_APRILTAG
        AprilFamily& f = april_family(pad.dictionary);
        const apriltag_family_t* fam = f.fam;
        const int total = fam->total_width, wb = fam->width_at_border, border = (total - wb) / 2;
        cv::Mat grid(total, total, CV_8U, cv::Scalar(255));
        grid(cv::Rect(border, border, wb, wb)).setTo(0);
        const uint64_t code = fam->codes[pad.marker_id];
        for (uint32_t i = 0; i < fam->nbits; ++i) {
            const bool bit = (code >> (fam->nbits - 1 - i)) & 1u;  // the decoder reads the first bit as the most significant
            grid.at<uint8_t>(border + static_cast<int>(fam->bit_y[i]), border + static_cast<int>(fam->bit_x[i])) = bit ? 255 : 0;
        }
        cv::Mat big;
        cv::resize(grid, big, cv::Size(total * px_per_cell, total * px_per_cell), 0, 0, cv::INTER_NEAREST);
        cv::cvtColor(big, art.image, cv::COLOR_GRAY2BGR);
        art.width_m = art.height_m = pad.width_m * total / wb;
        return art;
#else
        throw std::invalid_argument("this padpose was built without libapriltag");
#endif
    }
    // Quadrant pad: the four colours (or white), px_per_cell a centimetre.
    const int w = std::max(2, static_cast<int>(std::lround(pad.width_m * 100 * px_per_cell)));
    const int h = std::max(2, static_cast<int>(std::lround(pad.height_m * 100 * px_per_cell)));
    if (static_cast<double>(w) * h > 64e6) throw std::invalid_argument("pad_artwork: the image would be over 64 Mpx");
    art.image = cv::Mat(h, w, CV_8UC3, cv::Scalar(235, 235, 235));
    if (pad.has_quadrants()) {
        const cv::Rect q[4] = {{0, 0, w / 2, h / 2}, {w / 2, 0, w - w / 2, h / 2}, {0, h / 2, w / 2, h - h / 2},
                               {w / 2, h / 2, w - w / 2, h - h / 2}};  // TL TR BL BR
        for (int k = 0; k < 4; ++k) {
            const cv::Vec3d c = colour_bgr(pad.quadrants[k]);
            art.image(q[k]).setTo(cv::Scalar(c[0], c[1], c[2]));
        }
    }
    art.width_m = pad.width_m;
    art.height_m = pad.height_m;
    return art;
}

bool detail::refine_quad_edges(const cv::Mat& grey32, const cv::Point2d& origin, const Camera& cam,
                               std::vector<cv::Point2d>& corners, double reach_px, std::vector<double>& sigma_px,
                               double& edge_rms_px, int& edge_points) {
    if (corners.size() != 4 || grey32.type() != CV_32F) throw std::invalid_argument("refine_quad_edges: 4 corners, CV_32F image");
    std::vector<SideLine> lines(4);
    const double step = 0.25;
    const int ns = std::max(2, static_cast<int>(std::ceil(reach_px / step)));
    edge_points = 0;
    double rms_px2 = 0;
    for (int k = 0; k < 4; ++k) {
        const cv::Point2d a = corners[k], b = corners[(k + 1) % 4];
        const cv::Point2d d = b - a;
        const double len = std::hypot(d.x, d.y);
        if (!(len >= 6.0)) return false;
        const cv::Point2d u = d * (1.0 / len), nrm(-u.y, u.x);
        const int n = std::clamp(static_cast<int>(len / 1.0), 8, 160);
        std::vector<cv::Point2d> pts;
        std::vector<double> prof(2 * ns + 1);
        for (int i = 0; i < n; ++i) {
            // Away from the corners, where the other side and the corner's blur bend the profile.
            const double t = 0.12 + 0.76 * (i + 0.5) / n;
            const cv::Point2d p = a + d * t;
            for (int j = -ns; j <= ns; ++j)
                prof[j + ns] = bilinear(grey32, p.x - origin.x + nrm.x * j * step, p.y - origin.y + nrm.y * j * step);
            int best = -1;
            double bv = 0;
            for (int j = 1; j < 2 * ns; ++j) {
                const double g = std::abs(prof[j + 1] - prof[j - 1]);
                if (g > bv) {
                    bv = g;
                    best = j;
                }
            }
            if (best <= 1 || best >= 2 * ns - 1 || bv < 4.0 * step) continue;  // no edge, or the peak at the reach's end
            const double gm = std::abs(prof[best] - prof[best - 2]), g0 = bv, gp = std::abs(prof[best + 2] - prof[best]);
            const double den = gm - 2 * g0 + gp;
            const double off = den < 0 ? std::clamp(0.5 * (gm - gp) / den, -0.5, 0.5) : 0.0;
            const double s = (best - ns + off) * step;
            const cv::Point2d e = p + nrm * s;
            pts.push_back(cam.undistort(e));
        }
        if (pts.size() < 6) return false;
        if (!fit_side_line(pts, lines[k])) return false;
        edge_points += static_cast<int>(pts.size());
        rms_px2 += lines[k].rms * lines[k].rms * cam.fx * cam.fy;
    }
    edge_rms_px = std::sqrt(rms_px2 / 4);
    std::vector<cv::Point2d> out(4);
    sigma_px.assign(4, 0.0);
    for (int k = 0; k < 4; ++k) {
        // Corner k is where side k-1 (from corner k-1 to k) meets side k (from k to k+1).
        const SideLine& l1 = lines[(k + 3) % 4];
        const SideLine& l2 = lines[k];
        const double det = l1.n.x * l2.n.y - l1.n.y * l2.n.x;
        if (std::abs(det) < 0.2) return false;  // sides within 12 degrees of parallel: not a quadrilateral's corner
        const cv::Point2d x((l1.c * l2.n.y - l2.c * l1.n.y) / det, (l1.n.x * l2.c - l2.n.x * l1.c) / det);
        out[k] = cam.distort(x);
        const double var = (line_var_at(l1, x) + line_var_at(l2, x)) / (det * det);
        sigma_px[k] = std::sqrt(0.5 * var * cam.fx * cam.fy);
    }
    corners = out;
    return true;
}

PadObservation detect_marker(const cv::Mat& img, const Box& box, const Camera& cam, const PadModel& pad,
                             const MarkerOptions& opt, const std::vector<cv::Point2d>& prior_corners) {
    if (!pad.is_marker()) throw std::invalid_argument("marker: the pad is a " + pad_kind_name(pad.kind) + " pad, not a marker");
    detail::check_stage_inputs("marker", img, cam, pad, opt.roi_scale);
    if (!(opt.min_decode_px >= 0 && opt.min_decode_px <= 1024)) throw std::invalid_argument("marker: min_decode_px must be within 0 and 1024");
    if (!(opt.max_edge_rms_px >= 0 && std::isfinite(opt.max_edge_rms_px) && opt.max_refine_shift_cells >= 0 &&
          std::isfinite(opt.max_refine_shift_cells)))
        throw std::invalid_argument("marker: max_edge_rms_px and max_refine_shift_cells must be finite and >= 0");
    detail::check_prior_corners("marker", prior_corners);
    PadObservation obs;
    const cv::Rect rect = detail::open_region(obs, box, opt.roi_scale, img, 8, "marker");
    if (rect.empty()) return obs;
    // Step 1: the grey ROI, upscaled when small, decoded by the marker's own library.
    const cv::Mat grey = to_gray(img(rect));
    const double up = std::max(1.0, opt.min_decode_px / std::min(rect.width, rect.height));
    const double s = std::min(up, 8.0);
    cv::Mat work;
    if (s > 1.0)
        cv::resize(grey, work, cv::Size(), s, s, cv::INTER_LINEAR);
    else
        work = grey.clone();
    const std::vector<Found> found =
        pad.kind == PadKind::Aruco ? decode_aruco(work, pad.dictionary) : decode_apriltag(work, pad.dictionary);
    // Step 2: the pad's id nearest the box's centre.
    const Found* best = nullptr;
    double best_d = 1e300;
    std::string seen;
    const cv::Point2d centre((box.cx() - rect.x) * s, (box.cy() - rect.y) * s);
    for (const auto& f : found) {
        seen += (seen.empty() ? "" : ", ") + std::to_string(f.id);
        if (f.id != pad.marker_id) continue;
        cv::Point2d m(0, 0);
        for (const auto& p : f.corners) m += p * 0.25;
        const double dd = std::hypot(m.x - centre.x, m.y - centre.y);
        if (dd < best_d) {
            best_d = dd;
            best = &f;
        }
    }
    if (best == nullptr) {
        obs.reason = found.empty() ? "no " + pad_kind_name(pad.kind) + " marker decoded in the box"
                                   : "no marker with id " + std::to_string(pad.marker_id) + " (decoded ids " + seen + ")";
        return obs;
    }
    // Back to full-image pixels: the centre of ROI pixel i is at rect.x + (i_work + 0.5) / s - 0.5.
    std::vector<cv::Point2d> corners;
    for (const auto& p : best->corners) corners.emplace_back(rect.x + (p.x + 0.5) / s - 0.5, rect.y + (p.y + 0.5) / s - 0.5);
    const int cells = detail::marker_cells(pad);
    double side = 0;
    for (int k = 0; k < 4; ++k) side += 0.25 * cv::norm(corners[k] - corners[(k + 1) % 4]);
    const double cell_px = side / cells;
    std::vector<double> sig(4, std::max(0.3, 0.1 * cell_px));
    obs.edge_rms_px = 0;
    // Step 3: each side of the black square as a straight line through sub-pixel edge points.
    if (opt.refine_edges) {
        cv::Mat lut(1, 256, CV_32F);
        for (int i = 0; i < 256; ++i) lut.at<float>(i) = static_cast<float>(255.0 * cam.response.decode(i / 255.0));
        cv::Mat g32;
        cv::LUT(grey, lut, g32);
        const cv::Point2d origin(rect.x, rect.y);
        const double reach = std::clamp(0.45 * cell_px, 1.0, 6.0);
        std::vector<cv::Point2d> refined = corners;
        std::vector<double> rs;
        double rms = 0;
        int npts = 0;
        bool ok = true;
        for (int round = 0; round < 2 && ok; ++round)
            ok = detail::refine_quad_edges(g32, origin, cam, refined, round == 0 ? reach : std::min(reach, 2.0), rs, rms, npts);
        if (ok && rms <= opt.max_edge_rms_px) {
            double shift = 0;
            for (int k = 0; k < 4; ++k) shift = std::max(shift, cv::norm(refined[k] - corners[k]));
            if (shift <= opt.max_refine_shift_cells * cell_px + 0.5) {
                corners = refined;
                sig = rs;
                obs.edge_rms_px = rms;
                obs.edge_points = npts;
            }
        }
    }
    obs.found = true;
    obs.corners = corners;
    obs.points = corners;
    obs.point_ids = {kTL, kTR, kBR, kBL};
    obs.point_sigma_px = sig;
    obs.labelled = true;  // the marker's code fixes which corner is which
    obs.label_margin = 1.0;
    return obs;
}

}  // namespace padpose
