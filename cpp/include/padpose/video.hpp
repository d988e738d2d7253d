#pragma once
// Frame reading and writing through OpenCV's videoio, so the Python side needs no opencv-python.
// A source string is one of:
//   * a V4L2 device: "/dev/videoN" or a bare index "N"          (kind "device")
//   * a GStreamer pipeline: any string containing " ! "; it must end in an appsink
//     (e.g. "libcamerasrc ! video/x-raw,width=640,height=480 ! videoconvert ! appsink")  (kind "gstreamer")
//   * anything else: a video file path                            (kind "file")
// Capture time (seconds): for a file, the frame's presentation time (CAP_PROP_POS_MSEC / 1000) from the
// start of the file; for a device or a pipeline, the Unix wall clock (CLOCK_REALTIME) taken when grab()
// returned, which is the closest the generic capture API gets to the sensor time.
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

namespace cv {
class VideoCapture;
class VideoWriter;
}  // namespace cv

namespace padpose {

struct VideoFrame {
    cv::Mat image;              ///< 8-bit BGR (or grey if the source delivers grey)
    double t_capture_s = 0.0;   ///< capture time, seconds (see the header comment)
    int64_t index = 0;          ///< 0-based count of frames grabbed from this reader
};

/// "device", "gstreamer" or "file" for a source string (see the header comment).
std::string video_source_kind(const std::string& source);

class VideoReader {
public:
    /// Opens the source. Throws std::invalid_argument naming it when it cannot be opened.
    /// width/height/fps > 0 request a capture mode from a device (ignored for files).
    explicit VideoReader(const std::string& source, int width = 0, int height = 0, double fps = 0.0);
    ~VideoReader();
    VideoReader(const VideoReader&) = delete;
    VideoReader& operator=(const VideoReader&) = delete;

    /// The next frame; empty optional at the end of the stream or when the device stops delivering.
    /// A frame that grabbed but could not be decoded comes back with an empty image (count it, skip it).
    std::optional<VideoFrame> read();
    bool is_open() const;
    void release();

    const std::string& source() const { return source_; }
    const std::string& kind() const { return kind_; }
    double fps() const;              ///< nominal frame rate (0 when the source does not say)
    int width() const;
    int height() const;
    int64_t frame_count() const;     ///< frames in a file (-1 when unknown)
    std::string backend() const;     ///< OpenCV backend name (e.g. "FFMPEG", "V4L2", "GSTREAMER")

private:
    std::string source_;
    std::string kind_;
    std::unique_ptr<cv::VideoCapture> cap_;
    int64_t next_index_ = 0;
};

class VideoWriter {
public:
    /// Opens path for writing width x height BGR frames at fps. fourcc "MJPG" in an .avi is what
    /// Debian's OpenCV writes everywhere. Throws std::invalid_argument when it cannot be opened.
    VideoWriter(const std::string& path, double fps, int width, int height, const std::string& fourcc = "MJPG");
    ~VideoWriter();
    VideoWriter(const VideoWriter&) = delete;
    VideoWriter& operator=(const VideoWriter&) = delete;

    /// Writes one frame; throws std::invalid_argument unless it has the opened size (grey becomes BGR).
    void write(const cv::Mat& img);
    void release();
    bool is_open() const;
    int64_t frames_written() const { return written_; }

private:
    std::unique_ptr<cv::VideoWriter> w_;
    int width_ = 0;
    int height_ = 0;
    int64_t written_ = 0;
};

}  // namespace padpose
