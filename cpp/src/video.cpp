#include "padpose/video.hpp"

#include <cctype>
#include <chrono>
#include <filesystem>
#include <stdexcept>

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

namespace padpose {
namespace detail {

static bool all_digits(const std::string& s) {
    if (s.empty()) return false;
    for (char c : s)
        if (!std::isdigit(static_cast<unsigned char>(c))) return false;
    return true;
}

static double unix_now_s() {
    using namespace std::chrono;
    return duration_cast<duration<double>>(system_clock::now().time_since_epoch()).count();
}

}  // namespace detail

std::string video_source_kind(const std::string& source) {
    if (source.empty()) throw std::invalid_argument("video source: empty string");
    if (detail::all_digits(source) || source.rfind("/dev/video", 0) == 0) return "device";
    if (source.find(" ! ") != std::string::npos || source.find("!") != std::string::npos) return "gstreamer";
    return "file";
}

VideoReader::VideoReader(const std::string& source, int width, int height, double fps)
    : source_(source), kind_(video_source_kind(source)), cap_(std::make_unique<cv::VideoCapture>()) {
    bool ok = false;
    if (kind_ == "device") {
        if (detail::all_digits(source))
            ok = cap_->open(std::stoi(source), cv::CAP_V4L2);
        else
            ok = cap_->open(source, cv::CAP_V4L2);
        if (ok) {
            if (width > 0) cap_->set(cv::CAP_PROP_FRAME_WIDTH, width);
            if (height > 0) cap_->set(cv::CAP_PROP_FRAME_HEIGHT, height);
            if (fps > 0) cap_->set(cv::CAP_PROP_FPS, fps);
        }
    } else if (kind_ == "gstreamer") {
        ok = cap_->open(source, cv::CAP_GSTREAMER);
    } else {
        if (!std::filesystem::exists(source))
            throw std::invalid_argument("VideoReader: no such video file '" + source + "'");
        ok = cap_->open(source, cv::CAP_FFMPEG) || cap_->open(source, cv::CAP_ANY);
    }
    if (!ok || !cap_->isOpened())
        throw std::invalid_argument("VideoReader: cannot open " + kind_ + " source '" + source + "'");
}

VideoReader::~VideoReader() = default;

std::optional<VideoFrame> VideoReader::read() {
    if (!cap_ || !cap_->isOpened()) return std::nullopt;
    // Step 1: grab (the frame is taken here; stamp a live source now).
    if (!cap_->grab()) return std::nullopt;
    VideoFrame f;
    f.index = next_index_++;
    if (kind_ == "file")
        f.t_capture_s = cap_->get(cv::CAP_PROP_POS_MSEC) / 1000.0;
    else
        f.t_capture_s = detail::unix_now_s();
    // Step 2: decode. A failed decode leaves the image empty for the caller to count and skip.
    if (!cap_->retrieve(f.image)) f.image.release();
    return f;
}

bool VideoReader::is_open() const { return cap_ && cap_->isOpened(); }
void VideoReader::release() {
    if (cap_) cap_->release();
}
double VideoReader::fps() const { return is_open() ? cap_->get(cv::CAP_PROP_FPS) : 0.0; }
int VideoReader::width() const { return is_open() ? static_cast<int>(cap_->get(cv::CAP_PROP_FRAME_WIDTH)) : 0; }
int VideoReader::height() const { return is_open() ? static_cast<int>(cap_->get(cv::CAP_PROP_FRAME_HEIGHT)) : 0; }
int64_t VideoReader::frame_count() const {
    if (!is_open() || kind_ != "file") return -1;
    const double n = cap_->get(cv::CAP_PROP_FRAME_COUNT);
    return n > 0 ? static_cast<int64_t>(n) : -1;
}
std::string VideoReader::backend() const { return is_open() ? cap_->getBackendName() : std::string(); }

VideoWriter::VideoWriter(const std::string& path, double fps, int width, int height, const std::string& fourcc)
    : w_(std::make_unique<cv::VideoWriter>()), width_(width), height_(height) {
    if (fourcc.size() != 4) throw std::invalid_argument("VideoWriter: fourcc must be 4 characters, got '" + fourcc + "'");
    if (!(fps > 0) || width <= 0 || height <= 0)
        throw std::invalid_argument("VideoWriter: need fps > 0 and a positive frame size");
    const int cc = cv::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3]);
    if (!w_->open(path, cv::CAP_ANY, cc, fps, cv::Size(width, height), true) || !w_->isOpened())
        throw std::invalid_argument("VideoWriter: cannot open '" + path + "' for " + fourcc + " at " +
                                    std::to_string(width) + "x" + std::to_string(height));
}

VideoWriter::~VideoWriter() = default;

void VideoWriter::write(const cv::Mat& img) {
    if (!is_open()) throw std::invalid_argument("VideoWriter: not open");
    if (img.empty() || img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3))
        throw std::invalid_argument("VideoWriter: need a non-empty 8-bit grey or BGR image");
    if (img.cols != width_ || img.rows != height_)
        throw std::invalid_argument("VideoWriter: frame is " + std::to_string(img.cols) + "x" +
                                    std::to_string(img.rows) + ", the video " + std::to_string(width_) + "x" +
                                    std::to_string(height_));
    if (img.channels() == 1) {
        cv::Mat bgr;
        cv::cvtColor(img, bgr, cv::COLOR_GRAY2BGR);
        w_->write(bgr);
    } else {
        w_->write(img);
    }
    ++written_;
}

void VideoWriter::release() {
    if (w_) w_->release();
}
bool VideoWriter::is_open() const { return w_ && w_->isOpened(); }

}  // namespace padpose
