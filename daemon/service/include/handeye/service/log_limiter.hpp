// Log lines a peer can cause, bounded. Any peer (an unauthenticated TCP client sending junk, an
// unprivileged local user) makes the daemon log; unbounded, that fills the journal and the disk.
//
// Each source (a peer as source_of() names it: "uid 1000", "tcp 127.0.0.1", the port left out so
// that reconnecting is the same source) may log `per_source` lines in each `window`; all sources
// together `total`. Lines past that are counted, not written, and once the window has ended one
// line reports them: "control: N similar lines from SOURCE suppressed in the last 10 s (the last:
// ...)". At most `max_sources` sources are tracked at a time; a source beyond them counts under
// "other sources". Thread-safe.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <utility>

namespace handeye::service {

struct LogLimits {
  int per_source = 5;
  int total = 50;
  std::chrono::milliseconds window{10000};
  std::size_t max_sources = 1024;
};

class LogLimiter {
 public:
  enum class Level { kInfo, kWarn };
  using Clock = std::chrono::steady_clock;
  using Sink = std::function<void(Level, const std::string&)>;
  using Limits = LogLimits;

  /// The default sink writes to the daemon's log (spdlog); tests pass their own, and a clock.
  explicit LogLimiter(LogLimits limits = LogLimits(), Sink sink = {}, std::function<Clock::time_point()> now = Clock::now);

  /// Writes `line` unless `source` (or everyone) has had its share of the current window.
  void log(Level level, const std::string& source, const std::string& line);
  /// Reports every window that has ended with lines suppressed (the daemon calls it on its tick).
  void flush();

 private:
  struct Window {
    Clock::time_point start;
    int written = 0;
    std::uint64_t suppressed = 0;
    Level level = Level::kInfo;
    std::string last;
  };
  void report(const std::string& source, Window& w);
  std::pair<const std::string, Window>& window_of(const std::string& source, Clock::time_point now);

  Limits limits_;
  Sink sink_;
  std::function<Clock::time_point()> now_;
  std::mutex mutex_;
  std::map<std::string, Window> sources_;
  Window all_;  ///< every source together
};

}  // namespace handeye::service
