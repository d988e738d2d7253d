#include "padpose/tone.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace padpose {

namespace {
double clip01(double v) { return std::isfinite(v) ? std::clamp(v, 0.0, 1.0) : 0.0; }
}  // namespace

void ToneCurve::validate() const {
    if (kind == Kind::Gamma && !(gamma >= 1.0 && gamma <= 4.0))
        throw std::invalid_argument("tone curve: gamma must be in [1, 4]");
    if (kind == Kind::Table) {
        if (table.size() < 2) throw std::invalid_argument("tone curve: a table needs at least 2 values");
        for (size_t i = 0; i < table.size(); ++i) {
            if (!std::isfinite(table[i]) || table[i] < 0.0 || table[i] > 1.0)
                throw std::invalid_argument("tone curve: table values must be finite and within [0, 1]");
            if (i > 0 && !(table[i] > table[i - 1]))
                throw std::invalid_argument("tone curve: table values must be strictly increasing");
        }
    }
}

double ToneCurve::encode(double linear) const {
    const double v = clip01(linear);
    switch (kind) {
        case Kind::Srgb:
            return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1.0 / 2.4) - 0.055;
        case Kind::Gamma:
            return std::pow(v, 1.0 / gamma);
        case Kind::Linear:
            return v;
        case Kind::Table: {
            const double x = v * static_cast<double>(table.size() - 1);
            const size_t i = std::min(static_cast<size_t>(x), table.size() - 2);
            const double a = x - static_cast<double>(i);
            return table[i] + a * (table[i + 1] - table[i]);
        }
    }
    return v;
}

double ToneCurve::decode(double encoded) const {
    const double e = clip01(encoded);
    switch (kind) {
        case Kind::Srgb:
            return e <= 0.04045 ? e / 12.92 : std::pow((e + 0.055) / 1.055, 2.4);
        case Kind::Gamma:
            return std::pow(e, gamma);
        case Kind::Linear:
            return e;
        case Kind::Table: {
            if (e <= table.front()) return 0.0;
            if (e >= table.back()) return 1.0;
            const auto it = std::upper_bound(table.begin(), table.end(), e);
            const size_t i = static_cast<size_t>(it - table.begin()) - 1;
            const double a = (e - table[i]) / (table[i + 1] - table[i]);
            return (static_cast<double>(i) + a) / static_cast<double>(table.size() - 1);
        }
    }
    return e;
}

std::string ToneCurve::name() const {
    switch (kind) {
        case Kind::Srgb: return "srgb";
        case Kind::Linear: return "linear";
        case Kind::Table: return "table";
        case Kind::Gamma: {
            char buf[32];
            std::snprintf(buf, sizeof buf, "gamma:%g", gamma);
            return buf;
        }
    }
    return "srgb";
}

ToneLut::ToneLut(const ToneCurve& t) {
    for (int i = 0; i < 256; ++i) decode[static_cast<size_t>(i)] = static_cast<float>(255.0 * t.decode(i / 255.0));
    for (int i = 0; i <= 1024; ++i) encode[static_cast<size_t>(i)] = static_cast<float>(255.0 * t.encode(i / 1024.0));
}

ToneCurve parse_tone(const std::string& text) {
    ToneCurve t;
    if (text == "srgb") return t;
    if (text == "linear") {
        t.kind = ToneCurve::Kind::Linear;
        return t;
    }
    if (text.rfind("gamma:", 0) == 0) {
        const std::string num = text.substr(6);
        char* end = nullptr;
        const double g = std::strtod(num.c_str(), &end);
        if (num.empty() || end == nullptr || *end != '\0' || !(g >= 1.0 && g <= 4.0))
            throw std::invalid_argument("tone curve '" + text + "': gamma must be a number in [1, 4] (e.g. gamma:2.2)");
        t.kind = ToneCurve::Kind::Gamma;
        t.gamma = g;
        return t;
    }
    throw std::invalid_argument("unknown tone curve '" + text + "' (srgb, gamma:G, linear)");
}

ToneCurve tone_table(const std::vector<double>& encoded) {
    ToneCurve t;
    t.kind = ToneCurve::Kind::Table;
    t.table = encoded;
    t.validate();
    return t;
}

}  // namespace padpose
