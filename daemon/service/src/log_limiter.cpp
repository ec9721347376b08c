#include "handeye/service/log_limiter.hpp"

#include <spdlog/spdlog.h>

namespace handeye::service {

namespace {
const std::string kOther = "other sources";
const std::string kAll = "all sources";
}  // namespace

LogLimiter::LogLimiter(Limits limits, Sink sink, std::function<Clock::time_point()> now)
    : limits_(limits), sink_(std::move(sink)), now_(std::move(now)) {
  if (!sink_) {
    sink_ = [](Level level, const std::string& line) {
      if (level == Level::kWarn) {
        spdlog::warn("{}", line);
      } else {
        spdlog::info("{}", line);
      }
    };
  }
  all_.start = now_();
}

void LogLimiter::report(const std::string& source, Window& w) {
  if (w.suppressed > 0) {
    const auto secs = std::chrono::duration_cast<std::chrono::seconds>(limits_.window).count();
    sink_(w.level, "control: " + std::to_string(w.suppressed) + " similar line" + (w.suppressed == 1 ? "" : "s") + " from " + source +
                       " suppressed in the last " + std::to_string(secs) + " s (the last: " + w.last + ")");
  }
  w.written = 0;
  w.suppressed = 0;
}

std::pair<const std::string, LogLimiter::Window>& LogLimiter::window_of(const std::string& source, Clock::time_point now) {
  auto it = sources_.find(source);
  if (it == sources_.end() && sources_.size() >= limits_.max_sources) {
    // Make room: sources whose window has ended are reported and forgotten.
    for (auto s = sources_.begin(); s != sources_.end();) {
      if (now - s->second.start >= limits_.window && s->first != kOther) {
        report(s->first, s->second);
        s = sources_.erase(s);
      } else {
        ++s;
      }
    }
    if (sources_.size() >= limits_.max_sources) it = sources_.find(kOther);
  }
  if (it == sources_.end()) it = sources_.emplace(sources_.size() >= limits_.max_sources ? kOther : source, Window{now, 0, 0, Level::kInfo, {}}).first;
  return *it;
}

void LogLimiter::log(Level level, const std::string& source, const std::string& line) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto now = now_();
  if (now - all_.start >= limits_.window) {
    report(kAll, all_);
    all_.start = now;
  }
  auto& [name, w] = window_of(source, now);
  if (now - w.start >= limits_.window) {
    report(name, w);
    w.start = now;
  }
  if (w.written >= limits_.per_source) {
    ++w.suppressed;
    w.level = level;
    w.last = line;
    return;
  }
  if (all_.written >= limits_.total) {
    ++all_.suppressed;
    all_.level = level;
    all_.last = line;
    return;
  }
  ++w.written;
  ++all_.written;
  sink_(level, line);
}

void LogLimiter::flush() {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto now = now_();
  for (auto it = sources_.begin(); it != sources_.end();) {
    if (now - it->second.start < limits_.window) {
      ++it;
      continue;
    }
    report(it->first, it->second);
    it = sources_.erase(it);  // idle sources are forgotten: the map stays small
  }
  if (now - all_.start >= limits_.window) {
    report(kAll, all_);
    all_.start = now;
  }
}

}  // namespace handeye::service
