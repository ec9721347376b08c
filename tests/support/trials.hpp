#pragma once
// How many seeded trials a statistical or coverage test runs: all of them, or a documented fraction.
//
// The release suite (scripts/test.sh) runs every statistical test at its full size: those runs are
// the checks of the statistics. The sanitizer stages (scripts/sanitize.sh) run the same tests to
// find memory, undefined-behaviour and thread errors, which a few trials reach as well as many,
// while their numerical code runs 8-20 times slower there. HANDEYE_TRIAL_FRACTION (a number in
// (0, 1]; unset means 1) scales the counts that tests take from here. Contract for such a test:
// its tolerances are derived from the count it got (a sampling stddev grows as 1/sqrt(count)), so
// a reduced run checks the same property with the bounds its size supports, and at the full count
// the bounds are exactly the full test's. A value that is not a number in (0, 1] fails the test
// that reads it, naming the variable (std::invalid_argument), instead of running a size nobody chose.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

namespace handeye::test {

// HANDEYE_TRIAL_FRACTION, or 1 when it is unset or empty.
inline double trial_fraction() {
  const char* text = std::getenv("HANDEYE_TRIAL_FRACTION");
  if (text == nullptr || *text == '\0') return 1.0;
  char* end = nullptr;
  const double f = std::strtod(text, &end);
  if (end == text || *end != '\0' || !(f > 0.0 && f <= 1.0)) {
    throw std::invalid_argument(std::string("HANDEYE_TRIAL_FRACTION=") + text + ": must be a number in (0, 1]");
  }
  return f;
}

// The count to run of a test's `full` trials: the fraction of it, rounded, at least `at_least`
// (the fewest the test's property can be stated on), at most `full`.
inline int trials(int full, int at_least) {
  const int scaled = static_cast<int>(std::lround(full * trial_fraction()));
  return std::min(full, std::max(at_least, scaled));
}

// `count` of `all`, spread evenly over it (the first and the last always among them), in order;
// all of them when count >= all.size(). For tests whose trials are the entries of a list.
template <class T>
std::vector<T> spread(const std::vector<T>& all, int count) {
  if (count <= 0 || all.empty()) return {};
  const std::size_t n = all.size(), k = static_cast<std::size_t>(count);
  if (k >= n) return all;
  std::vector<T> some;
  for (std::size_t i = 0; i < k; ++i) some.push_back(all[k == 1 ? 0 : i * (n - 1) / (k - 1)]);
  return some;
}

// How much wider a sampling bound stated at `full` trials is at `count`: sqrt(full / count).
inline double widening(int full, int count) { return std::sqrt(static_cast<double>(full) / count); }

}  // namespace handeye::test
