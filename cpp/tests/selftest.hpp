#pragma once
// A tiny test framework for padpose_selftest: TEST_CASE("concept/name") { REQUIRE(...); }.
#include <cmath>
#include <functional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace selftest {

struct Case {
    std::string name;
    std::function<void()> fn;
};
std::vector<Case>& registry();
/// The run's seed (--seed N); tests draw their noise from rng().
std::mt19937& rng();

struct Failure : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct Registrar {
    Registrar(const char* name, std::function<void()> fn) { registry().push_back({name, std::move(fn)}); }
};

}  // namespace selftest

#define SELFTEST_CAT2(a, b) a##b
#define SELFTEST_CAT(a, b) SELFTEST_CAT2(a, b)
#define TEST_CASE(name)                                                                              \
    static void SELFTEST_CAT(selftest_fn_, __LINE__)();                                              \
    static const selftest::Registrar SELFTEST_CAT(selftest_reg_, __LINE__)(name, &SELFTEST_CAT(selftest_fn_, __LINE__)); \
    static void SELFTEST_CAT(selftest_fn_, __LINE__)()

#define REQUIRE(cond)                                                                                   \
    do {                                                                                                \
        if (!(cond)) {                                                                                  \
            std::ostringstream os_;                                                                     \
            os_ << __FILE__ << ":" << __LINE__ << ": REQUIRE(" #cond ") failed";                        \
            throw selftest::Failure(os_.str());                                                         \
        }                                                                                               \
    } while (0)

#define REQUIRE_NEAR(a, b, tol)                                                                         \
    do {                                                                                                \
        const double a_ = (a), b_ = (b);                                                                \
        if (!(std::abs(a_ - b_) <= (tol))) {                                                            \
            std::ostringstream os_;                                                                     \
            os_ << __FILE__ << ":" << __LINE__ << ": REQUIRE_NEAR(" #a ", " #b ") failed: " << a_ << " vs " \
                << b_ << " (tol " << (tol) << ")";                                                      \
            throw selftest::Failure(os_.str());                                                         \
        }                                                                                               \
    } while (0)

#define REQUIRE_THROWS(expr)                                                                            \
    do {                                                                                                \
        bool thrown_ = false;                                                                           \
        try {                                                                                           \
            (void)(expr);                                                                               \
        } catch (const std::invalid_argument&) {                                                        \
            thrown_ = true;                                                                             \
        }                                                                                               \
        if (!thrown_) throw selftest::Failure(std::string(__FILE__) + ": " #expr " did not throw invalid_argument"); \
    } while (0)
