#include "padpose/pad.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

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

void PadModel::validate() const {
    if (!std::isfinite(width_m) || !std::isfinite(height_m) || width_m <= 0 || height_m <= 0)
        throw std::invalid_argument("pad: width_m and height_m must be positive and finite");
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

PadModel load_pad(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw std::invalid_argument("pad file '" + path + "': cannot be opened");
    PadModel p;
    p.name = path;
    p.quadrants.clear();
    bool have_w = false, have_h = false;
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
                                        "' (known: width_m, height_m, quadrants, name, touchdown_m)");
        }
    }
    if (!have_w || !have_h) throw std::invalid_argument("pad file '" + path + "': width_m and height_m are required");
    try {
        p.validate();
    } catch (const std::invalid_argument& e) {
        throw std::invalid_argument("pad file '" + path + "': " + e.what());
    }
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
