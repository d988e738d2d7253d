#include "padpose/pad.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "padpose/marker.hpp"

namespace padpose {

namespace {
const std::map<std::string, cv::Vec3d>& colour_table() {
    // BGR of printed pad colours under daylight, 0-255.
    static const std::map<std::string, cv::Vec3d> t{
        {"red", {40, 40, 200}},   {"green", {60, 160, 50}},  {"blue", {190, 70, 30}},
        {"white", {235, 235, 235}}, {"black", {25, 25, 25}}, {"yellow", {40, 210, 230}},
    };
    return t;
}

std::string trim(const std::string& s) {
    size_t a = 0, b = s.size();
    while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
    while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
    std::string r = s.substr(a, b - a);
    if (r.size() >= 2 && (r.front() == '"' || r.front() == '\'') && r.back() == r.front()) r = r.substr(1, r.size() - 2);
    return r;
}

double parse_number(const std::string& path, const std::string& key, const std::string& v) {
    try {
        size_t used = 0;
        const double d = std::stod(v, &used);
        if (used != v.size()) throw std::invalid_argument("trailing");
        return d;
    } catch (const std::exception&) {
        throw std::invalid_argument("pad file '" + path + "': " + key + " must be a number, got '" + v + "'");
    }
}
}  // namespace

cv::Vec3d colour_bgr(const std::string& name) {
    const auto& t = colour_table();
    auto it = t.find(name);
    if (it == t.end()) throw std::invalid_argument("unknown pad colour '" + name + "' (known: red green blue white black yellow)");
    return it->second;
}

std::string pad_kind_name(PadKind kind) {
    switch (kind) {
        case PadKind::Quadrant: return "quadrant";
        case PadKind::Aruco: return "aruco";
        case PadKind::AprilTag: return "apriltag";
        case PadKind::Template: return "template";
    }
    return "unknown";
}

void PadModel::validate() const {
    if (!std::isfinite(width_m) || !std::isfinite(height_m) || width_m <= 0 || height_m <= 0)
        throw std::invalid_argument("pad: width_m and height_m must be positive and finite");
    if (width_m > 1000 || height_m > 1000) throw std::invalid_argument("pad: width_m and height_m must be at most 1000 m");
    if (kind != PadKind::Quadrant && !quadrants.empty())
        throw std::invalid_argument("pad: quadrants are for a quadrant pad, not a " + pad_kind_name(kind) + " pad");
    if (is_marker()) {
        if (std::abs(width_m - height_m) > 1e-9 * width_m)
            throw std::invalid_argument("pad: a marker is square (size_m, or width_m equal to height_m)");
        detail::check_marker(kind, dictionary, marker_id);
    }
    if (kind == PadKind::Template) {
        if (image.empty() || image.type() != CV_8UC3)
            throw std::invalid_argument("pad: a template pad needs its image (8-bit colour or grey)");
        if (image.cols < 16 || image.rows < 16 || image.cols > 8192 || image.rows > 8192)
            throw std::invalid_argument("pad: the template image must be 16 to 8192 px a side, got " +
                                        std::to_string(image.cols) + " x " + std::to_string(image.rows));
        const double a_img = double(image.cols) / image.rows, a_pad = width_m / height_m;
        if (std::abs(std::log(a_img / a_pad)) > std::log(1.03))
            throw std::invalid_argument("pad: the template image is " + std::to_string(image.cols) + " x " +
                                        std::to_string(image.rows) + " px (aspect " + std::to_string(a_img) +
                                        ") but width_m / height_m is " + std::to_string(a_pad) +
                                        " (they must agree within 3 %: the image covers the pad exactly)");
    }
    if (!quadrants.empty() && quadrants.size() != 4)
        throw std::invalid_argument("pad: quadrants needs exactly four colours (TL, TR, BL, BR)");
    for (const auto& q : quadrants) colour_bgr(q);
    const double reach = 5.0 * std::max(width_m, height_m);
    if (!std::isfinite(touchdown_m.x) || !std::isfinite(touchdown_m.y) || std::abs(touchdown_m.x) > reach ||
        std::abs(touchdown_m.y) > reach)
        throw std::invalid_argument("pad: touchdown_m must be finite and within 5 pad widths of the centre");
}

std::vector<cv::Point3d> PadModel::corners() const {
    const double w = 0.5 * width_m, h = 0.5 * height_m;
    return {{-w, h, 0}, {w, h, 0}, {w, -h, 0}, {-w, -h, 0}};
}

std::vector<cv::Point3d> PadModel::points() const {
    auto p = corners();
    const double w = 0.5 * width_m, h = 0.5 * height_m;
    p.insert(p.end(), {{0, 0, 0}, {0, h, 0}, {w, 0, 0}, {0, -h, 0}, {-w, 0, 0}});
    return p;
}

std::vector<cv::Point3d> PadModel::points(const std::vector<int>& ids) const {
    const auto all = points();
    std::vector<cv::Point3d> out;
    out.reserve(ids.size());
    for (int id : ids) {
        if (id < 0 || id >= static_cast<int>(all.size()))
            throw std::invalid_argument("pad: point id " + std::to_string(id) + " is not one of the pad's " +
                                        std::to_string(all.size()) + " points");
        out.push_back(all[static_cast<size_t>(id)]);
    }
    return out;
}

PadModel load_pad(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw std::invalid_argument("pad file '" + path + "': cannot be opened");
    PadModel p;
    p.name = path;
    p.quadrants.clear();
    bool have_w = false, have_h = false, have_size = false, have_id = false, have_dict = false;
    std::string kind = "quadrant";
    std::string line;
    int lineno = 0;
    while (std::getline(in, line)) {
        ++lineno;
        const auto hash = line.find('#');
        if (hash != std::string::npos) line = line.substr(0, hash);
        if (trim(line).empty() || trim(line) == "---" || trim(line).rfind("%YAML", 0) == 0) continue;
        const auto colon = line.find(':');
        if (colon == std::string::npos)
            throw std::invalid_argument("pad file '" + path + "' line " + std::to_string(lineno) + ": expected 'key: value'");
        const std::string key = trim(line.substr(0, colon)), val = trim(line.substr(colon + 1));
        if (key == "width_m") {
            p.width_m = parse_number(path, key, val);
            have_w = true;
        } else if (key == "height_m") {
            p.height_m = parse_number(path, key, val);
            have_h = true;
        } else if (key == "name") {
            p.name = val;
        } else if (key == "kind") {
            kind = val;
        } else if (key == "dictionary" || key == "family") {
            p.dictionary = val;
            have_dict = true;
        } else if (key == "id") {
            const double d = parse_number(path, key, val);
            if (d != std::floor(d) || d < 0 || d > 1e6)
                throw std::invalid_argument("pad file '" + path + "': id must be a whole number >= 0, got '" + val + "'");
            p.marker_id = static_cast<int>(d);
            have_id = true;
        } else if (key == "size_m") {
            p.width_m = p.height_m = parse_number(path, key, val);
            have_size = true;
        } else if (key == "image") {
            p.image_path = val;
        } else if (key == "quadrants") {
            if (val.size() < 2 || val.front() != '[' || val.back() != ']')
                throw std::invalid_argument("pad file '" + path + "': quadrants must be a list like [red, blue, white, black]");
            std::stringstream ss(val.substr(1, val.size() - 2));
            std::string item;
            while (std::getline(ss, item, ',')) {
                std::string c = trim(item);
                std::transform(c.begin(), c.end(), c.begin(), [](unsigned char ch) { return std::tolower(ch); });
                if (!c.empty()) p.quadrants.push_back(c);
            }
        } else if (key == "touchdown_m") {
            if (val.size() < 2 || val.front() != '[' || val.back() != ']')
                throw std::invalid_argument("pad file '" + path + "': touchdown_m must be a list like [0.3, -0.2]");
            std::stringstream ss(val.substr(1, val.size() - 2));
            std::string item;
            std::vector<double> xy;
            while (std::getline(ss, item, ',')) xy.push_back(parse_number(path, key, trim(item)));
            if (xy.size() != 2) throw std::invalid_argument("pad file '" + path + "': touchdown_m needs two numbers [x, y]");
            p.touchdown_m = {xy[0], xy[1]};
        } else {
            throw std::invalid_argument("pad file '" + path + "': unknown key '" + key +
                                        "' (known: kind, width_m, height_m, size_m, quadrants, dictionary, family, "
                                        "id, image, name, touchdown_m)");
        }
    }
    const auto bad = [&](const std::string& why) { throw std::invalid_argument("pad file '" + path + "': " + why); };
    if (kind == "quadrant") {
        p.kind = PadKind::Quadrant;
    } else if (kind == "aruco" || kind == "apriltag") {
        p.kind = kind == "aruco" ? PadKind::Aruco : PadKind::AprilTag;
        if (!have_dict) bad(kind == "aruco" ? "an aruco pad needs dictionary: (e.g. DICT_4X4_50)" : "an apriltag pad needs family: (e.g. tag36h11)");
        if (!have_id) bad("a marker pad needs id: (the marker's id)");
        if (have_size && (have_w || have_h)) bad("give size_m or width_m and height_m, not both");
        if (!have_size && !(have_w && have_h)) bad("a marker pad needs size_m: the side of its black square, m");
        have_w = have_h = true;
    } else if (kind == "template") {
        p.kind = PadKind::Template;
        if (p.image_path.empty()) bad("a template pad needs image: (a file of the pad straight on)");
        std::string file = p.image_path;
        const auto slash = path.find_last_of('/');
        if (file.front() != '/' && slash != std::string::npos) file = path.substr(0, slash + 1) + file;
        cv::Mat img;
        try {
            img = cv::imread(file, cv::IMREAD_COLOR);
        } catch (const cv::Exception&) {
            img.release();
        }
        if (img.empty()) bad("template image '" + file + "' cannot be read as an image");
        p.image = img;
    } else {
        bad("unknown kind '" + kind + "' (known: quadrant, aruco, apriltag, template)");
    }
    if (p.kind != PadKind::Quadrant && !p.quadrants.empty()) bad("quadrants are only for kind quadrant");
    if (p.kind != PadKind::Template && !p.image_path.empty()) bad("image is only for kind template");
    if (!p.is_marker() && (have_dict || have_id)) bad("dictionary, family and id are only for kind aruco or apriltag");
    if (!p.is_marker() && have_size) bad("size_m is only for marker pads (kind aruco or apriltag)");
    if (!have_w || !have_h) throw std::invalid_argument("pad file '" + path + "': width_m and height_m are required");
    try {
        p.validate();
    } catch (const std::invalid_argument& e) {
        throw std::invalid_argument("pad file '" + path + "': " + e.what());
    }
    return p;
}

PadModel make_marker_pad(PadKind kind, const std::string& dictionary, int id, double size_m) {
    if (kind != PadKind::Aruco && kind != PadKind::AprilTag)
        throw std::invalid_argument("make_marker_pad: kind must be aruco or apriltag");
    PadModel p;
    p.kind = kind;
    p.quadrants.clear();
    p.dictionary = dictionary;
    p.marker_id = id;
    p.width_m = p.height_m = size_m;
    p.name = pad_kind_name(kind) + " " + dictionary + " id " + std::to_string(id);
    p.validate();
    return p;
}

PadModel make_template_pad(const cv::Mat& image, double width_m, double height_m, const std::string& image_path) {
    PadModel p;
    p.kind = PadKind::Template;
    p.quadrants.clear();
    p.width_m = width_m;
    p.height_m = height_m;
    p.image_path = image_path;
    p.name = image_path.empty() ? std::string("template") : image_path;
    if (!image.empty() && image.depth() == CV_8U && image.channels() == 1) {
        cv::cvtColor(image, p.image, cv::COLOR_GRAY2BGR);
    } else if (!image.empty() && image.depth() == CV_8U && image.channels() == 4) {
        cv::cvtColor(image, p.image, cv::COLOR_BGRA2BGR);
    } else {
        p.image = image.clone();
    }
    p.validate();
    return p;
}

PadModel pad_preset(const std::string& name) {
    PadModel p;
    if (name == "paper") {
        p.width_m = 1.42;
        p.height_m = 1.12;
    } else if (name == "paper_quarter") {
        p.width_m = 0.355;
        p.height_m = 0.28;
    } else if (name == "sharp_squares") {
        // Squares like the Sharp et al. target: a 2 x 2 checker whose diagonal squares touch only at
        // the centre (4-connected segments); one light square yellow so the labels are unique.
        p.width_m = 0.30;
        p.height_m = 0.30;
        p.quadrants = {"black", "white", "yellow", "black"};
    } else {
        throw std::invalid_argument("unknown pad preset '" + name + "' (known: paper, paper_quarter, sharp_squares)");
    }
    p.name = name;
    return p;
}

std::vector<std::string> pad_preset_names() { return {"paper", "paper_quarter", "sharp_squares"}; }

}  // namespace padpose
