#include "padpose/sensor.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "padpose/image.hpp"

namespace padpose {

namespace {

/// Channel (B 0, G 1, R 2) of each position of the 2x2 CFA block, row-major; false for an unknown name.
bool cfa_layout(const std::string& name, std::array<int, 4>& ch) {
    if (name == "BGGR") ch = {0, 1, 1, 2};
    else if (name == "RGGB") ch = {2, 1, 1, 0};
    else if (name == "GRBG") ch = {1, 2, 0, 1};
    else if (name == "GBRG") ch = {1, 0, 2, 1};
    else return false;
    return true;
}

/// OpenCV's demosaicing code for a pattern (its names follow the pattern's top-left 2x2 block as the
/// aliases COLOR_Bayer<pattern>2BGR document) and a method.
int demosaic_code(const std::string& bayer, const std::string& method) {
    if (method == "bilinear") {
        if (bayer == "BGGR") return cv::COLOR_BayerBGGR2BGR;
        if (bayer == "RGGB") return cv::COLOR_BayerRGGB2BGR;
        if (bayer == "GRBG") return cv::COLOR_BayerGRBG2BGR;
        return cv::COLOR_BayerGBRG2BGR;
    }
    if (method == "edge_aware") {
        if (bayer == "BGGR") return cv::COLOR_BayerBGGR2BGR_EA;
        if (bayer == "RGGB") return cv::COLOR_BayerRGGB2BGR_EA;
        if (bayer == "GRBG") return cv::COLOR_BayerGRBG2BGR_EA;
        return cv::COLOR_BayerGBRG2BGR_EA;
    }
    if (bayer == "BGGR") return cv::COLOR_BayerBGGR2BGR_VNG;
    if (bayer == "RGGB") return cv::COLOR_BayerRGGB2BGR_VNG;
    if (bayer == "GRBG") return cv::COLOR_BayerGRBG2BGR_VNG;
    return cv::COLOR_BayerGBRG2BGR_VNG;
}

bool finite_in(double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; }

}  // namespace

void SensorModel::validate() const {
    if (!finite_in(blur_sigma_px, 0.0, 50.0)) throw std::invalid_argument("sensor: blur_sigma_px must be in [0, 50]");
    if (!finite_in(motion_blur_px, 0.0, 200.0)) throw std::invalid_argument("sensor: motion_blur_px must be in [0, 200]");
    if (!std::isfinite(motion_angle_deg)) throw std::invalid_argument("sensor: motion_angle_deg must be finite");
    if (!finite_in(exposure, 0.0, 1000.0) || exposure <= 0.0)
        throw std::invalid_argument("sensor: exposure must be positive and finite");
    for (double g : white_balance)
        if (!finite_in(g, 0.0, 100.0) || g <= 0.0) throw std::invalid_argument("sensor: white_balance gains must be positive and finite");
    if (!finite_in(vignette, 0.0, 1.0)) throw std::invalid_argument("sensor: vignette must be in [0, 1]");
    std::array<int, 4> ch{};
    if (bayer != "none" && !cfa_layout(bayer, ch))
        throw std::invalid_argument("sensor: unknown bayer pattern '" + bayer + "' (BGGR, RGGB, GRBG, GBRG, none)");
    if (!(full_well_e > 0.0) || std::isnan(full_well_e))
        throw std::invalid_argument("sensor: full_well_e must be positive (infinity: no shot noise)");
    if (!finite_in(read_noise_e, 0.0, 1e9)) throw std::invalid_argument("sensor: read_noise_e must be finite and >= 0");
    if (std::isinf(full_well_e) && read_noise_e > 0.0)
        throw std::invalid_argument("sensor: read_noise_e needs a finite full_well_e (electrons per raw unit)");
    if (raw_bits < 8 || raw_bits > 16) throw std::invalid_argument("sensor: raw_bits must be in [8, 16]");
    if (demosaic != "bilinear" && demosaic != "edge_aware" && demosaic != "vng")
        throw std::invalid_argument("sensor: unknown demosaic '" + demosaic + "' (bilinear, edge_aware, vng)");
    parse_tone(tone);  // throws with the text
    if (chroma != "420" && chroma != "444") throw std::invalid_argument("sensor: chroma must be '420' or '444'");
    if (jpeg_quality < 0 || jpeg_quality > 100) throw std::invalid_argument("sensor: jpeg_quality must be 1-100 (0: none)");
    if (jpeg_quality > 0 && chroma != "420")
        throw std::invalid_argument("sensor: JPEG here is always 4:2:0 (libjpeg's default); chroma '444' needs jpeg_quality 0");
}

cv::Mat expose(const cv::Mat& radiance, const SensorModel& m, std::uint64_t seed) {
    if (radiance.empty()) throw std::invalid_argument("expose: radiance is empty");
    if (radiance.type() != CV_32FC3) throw std::invalid_argument("expose: radiance must be H x W x 3 float32 (linear BGR)");
    if (radiance.rows < 2 || radiance.cols < 2) throw std::invalid_argument("expose: radiance must be at least 2 x 2");
    if (!cv::checkRange(radiance)) throw std::invalid_argument("expose: radiance must be finite");
    m.validate();
    const int W = radiance.cols, H = radiance.rows;

    // Step 1: the light reaching the sensor: exposure and the lens's fall-off, clipped to be non-negative.
    cv::Mat light;
    radiance.convertTo(light, CV_32F, m.exposure);
    cv::max(light, 0.0, light);
    if (m.vignette > 0) {
        const double cx = 0.5 * (W - 1), cy = 0.5 * (H - 1), r0 = 0.5 * W;
        for (int y = 0; y < H; ++y) {
            auto* p = light.ptr<cv::Vec3f>(y);
            const double dy = (y - cy) / r0;
            for (int x = 0; x < W; ++x) {
                const double dx = (x - cx) / r0;
                const float f = static_cast<float>(std::max(0.0, 1.0 - m.vignette * (dx * dx + dy * dy)));
                p[x] *= f;
            }
        }
    }
    // Step 2: optics PSF, then the motion streak, both on linear light.
    if (m.blur_sigma_px > 0) cv::GaussianBlur(light, light, {0, 0}, m.blur_sigma_px, m.blur_sigma_px, cv::BORDER_REFLECT);
    if (m.motion_blur_px > 0) {
        const cv::Mat k = motion_kernel(m.motion_blur_px, m.motion_angle_deg);
        cv::filter2D(light, light, -1, k, {-1, -1}, 0, cv::BORDER_REFLECT);
    }

    // Step 3: the colour filter array: each raw value sees one colour.
    const bool mosaic = m.bayer != "none";
    cv::Mat raw;
    if (mosaic) {
        std::array<int, 4> ch{};
        cfa_layout(m.bayer, ch);
        raw.create(H, W, CV_32F);
        for (int y = 0; y < H; ++y) {
            const auto* p = light.ptr<cv::Vec3f>(y);
            float* r = raw.ptr<float>(y);
            const int row = (y & 1) * 2;
            for (int x = 0; x < W; ++x) r[x] = p[x][ch[static_cast<size_t>(row + (x & 1))]];
        }
    } else {
        raw = light;
    }

    // Step 4: shot noise (Poisson, as a Gaussian of variance = electrons) and read noise on the raw values,
    // then the ADC: clipped to the raw range and quantised to raw_bits.
    const double levels = std::ldexp(1.0, m.raw_bits) - 1.0;
    const bool shot = std::isfinite(m.full_well_e);
    if (shot || m.read_noise_e > 0) {
        cv::Mat n(raw.size(), raw.type());
        cv::RNG rng(seed ^ 0x9E3779B97F4A7C15ULL);
        rng.fill(n, cv::RNG::NORMAL, 0.0, 1.0);
        const double fw = m.full_well_e, rn2 = m.read_noise_e * m.read_noise_e;
        const int cols = raw.cols * raw.channels();
        for (int y = 0; y < raw.rows; ++y) {
            float* r = raw.ptr<float>(y);
            const float* z = n.ptr<float>(y);
            for (int x = 0; x < cols; ++x) {
                const double e = std::max(0.0, static_cast<double>(r[x])) * fw;
                r[x] = static_cast<float>((e + std::sqrt(e + rn2) * z[x]) / fw);
            }
        }
    }
    // Raw codes scaled to 16 bits (what OpenCV's demosaicing reads); a code c is c / levels of the clip level.
    cv::Mat raw16;
    {
        cv::Mat q;
        cv::min(cv::max(raw, 0.0), 1.0, q);
        q.convertTo(q, CV_32F, levels);
        // Round to the ADC's codes, then place them on the 16-bit scale.
        cv::Mat codes;
        q.convertTo(codes, CV_32S);
        codes.convertTo(raw16, CV_16U, 65535.0 / levels);
    }

    // Step 5: demosaic.
    cv::Mat rgb16;
    if (!mosaic) {
        rgb16 = raw16;
    } else if (m.demosaic == "vng") {
        cv::Mat raw8, rgb8;
        raw16.convertTo(raw8, CV_8U, 1.0 / 257.0);
        cv::cvtColor(raw8, rgb8, demosaic_code(m.bayer, m.demosaic));
        rgb8.convertTo(rgb16, CV_16U, 257.0);
    } else {
        cv::cvtColor(raw16, rgb16, demosaic_code(m.bayer, m.demosaic));
    }

    // Steps 6-7: white balance gains (linear), then the tone curve, through one 16-bit table.
    const ToneCurve tone = parse_tone(m.tone);
    std::vector<float> lut(65536);
    for (size_t i = 0; i < lut.size(); ++i) lut[i] = static_cast<float>(tone.encode(static_cast<double>(i) / 65535.0));
    cv::Mat toned(H, W, CV_32FC3);
    const float g0 = static_cast<float>(m.white_balance[0]), g1 = static_cast<float>(m.white_balance[1]),
                g2 = static_cast<float>(m.white_balance[2]);
    for (int y = 0; y < H; ++y) {
        const auto* p = rgb16.ptr<cv::Vec3w>(y);
        auto* o = toned.ptr<cv::Vec3f>(y);
        for (int x = 0; x < W; ++x) {
            const float v[3] = {p[x][0] * g0, p[x][1] * g1, p[x][2] * g2};
            for (int c = 0; c < 3; ++c) o[x][c] = lut[static_cast<size_t>(std::min(65535.0f, v[c] + 0.5f))];
        }
    }

    // Step 8: the ISP's output: YUV 4:2:0 (and JPEG of it), or full-resolution colour.
    cv::Mat out;
    if (m.jpeg_quality > 0) {
        toned.convertTo(out, CV_8UC3, 255.0);
        return imdecode(imencode(out, ".jpg", m.jpeg_quality));
    }
    if (m.chroma == "444") {
        toned.convertTo(out, CV_8UC3, 255.0);
        return out;
    }
    cv::Mat ycc_f, ycc;
    cv::cvtColor(toned, ycc_f, cv::COLOR_BGR2YCrCb);  // JFIF full-range BT.601, float 0-1, chroma centred at 0.5
    ycc_f.convertTo(ycc, CV_8UC3, 255.0);
    std::vector<cv::Mat> planes;
    cv::split(ycc, planes);
    const cv::Size half((W + 1) / 2, (H + 1) / 2);
    for (int c = 1; c <= 2; ++c) {
        cv::Mat lo;
        cv::resize(planes[static_cast<size_t>(c)], lo, half, 0, 0, cv::INTER_AREA);
        cv::resize(lo, planes[static_cast<size_t>(c)], {W, H}, 0, 0, cv::INTER_LINEAR);
    }
    cv::merge(planes, ycc);
    cv::cvtColor(ycc, out, cv::COLOR_YCrCb2BGR);
    return out;
}

}  // namespace padpose
