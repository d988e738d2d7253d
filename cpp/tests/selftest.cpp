// padpose_selftest: the standalone C++ test binary.
// Usage: padpose_selftest [--filter SUBSTRING] [--seed N] [--require-some] [--list]
// Ends with the plain line "N passed, M failed".
#include "selftest.hpp"

#include <cstdlib>
#include <cstring>
#include <iostream>

namespace selftest {
std::vector<Case>& registry() {
    static std::vector<Case> r;
    return r;
}
std::mt19937& rng() {
    static std::mt19937 g(12345);
    return g;
}
}  // namespace selftest

int main(int argc, char** argv) {
    std::string filter;
    bool require_some = false, list = false;
    unsigned seed = 12345;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--filter" && i + 1 < argc) {
            filter = argv[++i];
        } else if (a == "--seed" && i + 1 < argc) {
            seed = static_cast<unsigned>(std::strtoul(argv[++i], nullptr, 10));
        } else if (a == "--require-some") {
            require_some = true;
        } else if (a == "--list") {
            list = true;
        } else if (a == "--help" || a == "-h") {
            std::cout << "usage: padpose_selftest [--filter SUBSTRING] [--seed N] [--require-some] [--list]\n"
                         "example: padpose_selftest --filter pose --seed 7\n";
            return 0;
        } else {
            std::cerr << "padpose_selftest: unknown argument '" << a << "' (see --help)\n";
            return 2;
        }
    }
    int passed = 0, failed = 0, selected = 0;
    for (const auto& c : selftest::registry()) {
        if (!filter.empty() && c.name.find(filter) == std::string::npos) continue;
        ++selected;
        if (list) {
            std::cout << c.name << "\n";
            continue;
        }
        selftest::rng().seed(seed);
        try {
            c.fn();
            ++passed;
            std::cout << "ok   " << c.name << "\n";
        } catch (const std::exception& e) {
            ++failed;
            std::cout << "FAIL " << c.name << ": " << e.what() << "\n";
        }
    }
    if (list) return 0;
    std::cout << passed << " passed, " << failed << " failed\n";
    if (require_some && selected == 0) {
        std::cerr << "padpose_selftest: no test matches '" << filter << "'\n";
        return 1;
    }
    return failed ? 1 : 0;
}
