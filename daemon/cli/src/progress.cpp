#include "handeye/cli/progress.hpp"

#include <sys/ioctl.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ostream>
#include <streambuf>
#include <utility>

#include "handeye/cli/client.hpp"

namespace handeye::cli {

using json = nlohmann::json;

namespace {

// The largest of a JSON array of three numbers; nothing if it is not one.
std::optional<double> largest_of(const json& j, const char* key) {
  if (!j.is_object() || !j.contains(key) || !j[key].is_array() || j[key].size() != 3) return std::nullopt;
  double m = 0.0;
  for (const auto& v : j[key]) {
    if (!v.is_number()) return std::nullopt;
    m = std::max(m, v.get<double>());
  }
  return m;
}

std::string fixed(const std::optional<double>& v, double scale, int decimals) {
  if (!v) return "--";
  char b[32];
  std::snprintf(b, sizeof b, "%.*f", decimals, *v * scale);
  return b;
}

}  // namespace

ProgressLine CalibrationProgress::add(const std::string& line, double now_s) {
  const json j = json::parse(line, nullptr, false);
  if (!j.is_object()) return ProgressLine::kFinal;
  const std::string ev = j.value("event", std::string());
  if (ev == "accepted") return ProgressLine::kNotice;
  if (ev != "progress") {
    bar_active_ = false;
    return ProgressLine::kFinal;
  }
  const std::string stage = j.value("stage", std::string());
  const int view = j.value("view", 0);
  if (j.value("views_planned", 0) > 0) views_planned_ = j.value("views_planned", 0);
  if (stage == "planned") {
    bar_active_ = views_planned_ > 0;
    return ProgressLine::kNotice;
  }
  if (stage == "view" || stage == "estimate") {
    if (j.contains("stddev")) {
      if (const auto t = largest_of(j["stddev"], "translation_m")) stddev_translation_m_ = t;
      if (const auto r = largest_of(j["stddev"], "rotation_deg")) stddev_rotation_deg_ = r;
    }
    if (view <= 0 || !taken_.insert(view).second) return ProgressLine::kNotice;  // e.g. "target met"
    taken_at_s_.push_back(now_s);
    bar_active_ = true;
    return ProgressLine::kBar;
  }
  if (stage == "skipped" && view > 0 && taken_.insert(view).second) taken_at_s_.push_back(now_s);
  if (stage == "solved" || stage == "returned" || stage == "done") bar_active_ = false;
  return ProgressLine::kNotice;
}

std::optional<double> CalibrationProgress::seconds_left() const {
  if (taken_at_s_.size() < 2) return std::nullopt;
  const double per_view_s = (taken_at_s_.back() - taken_at_s_.front()) / static_cast<double>(taken_at_s_.size() - 1);
  const int left = std::max(0, views_planned_ - views_taken());
  return std::max(0.0, per_view_s) * left;
}

std::string format_duration(double seconds) {
  const long s = std::lround(std::max(0.0, seconds));
  char b[32];
  if (s >= 3600) {
    std::snprintf(b, sizeof b, "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  } else {
    std::snprintf(b, sizeof b, "%ld:%02ld", s / 60, s % 60);
  }
  return b;
}

std::string render_progress_bar(const CalibrationProgress& p, int width_columns) {
  const int room = std::max(0, width_columns - 1);
  const int planned = p.views_planned();
  const int taken = p.views_taken();
  const std::string planned_s = planned > 0 ? std::to_string(planned) : "--";
  std::string count = std::to_string(taken);
  count.insert(0, planned_s.size() > count.size() ? planned_s.size() - count.size() : 0, ' ');
  const std::string head = "view " + count + "/" + planned_s;
  const std::string trans = "t +-" + fixed(p.stddev_translation_m(), 1e3, 3) + " mm";
  const std::string rot = "r +-" + fixed(p.stddev_rotation_deg(), 1.0, 4) + " deg";
  const auto left = p.seconds_left();
  const std::string time = (left ? format_duration(*left) : std::string("--")) + " left";

  // Fields in the order they are given up when the line is too narrow: time, then rotation.
  std::vector<std::string> tail{trans, rot, time};
  auto joined = [&] {
    std::string s;
    for (const auto& f : tail) s += "  " + f;
    return s;
  };
  constexpr int kMinBar = 5, kMaxBar = 40;
  std::string text;
  const std::string rest = joined();
  const int bar = std::min(kMaxBar, room - static_cast<int>(head.size() + rest.size()) - 3);  // " [" and "]"
  if (bar >= kMinBar) {
    const int filled = planned > 0 ? std::min(bar, bar * taken / planned) : 0;
    text = head + " [" + std::string(static_cast<std::size_t>(filled), '#') +
           std::string(static_cast<std::size_t>(bar - filled), '.') + "]" + rest;
  } else {
    while (tail.size() > 1 && static_cast<int>(head.size() + joined().size()) > room) tail.pop_back();
    text = head + joined();
  }
  if (static_cast<int>(text.size()) > room) text.resize(static_cast<std::size_t>(room));
  return text;
}

// Breaks the bar's line before the first character of each write, then forwards to the target.
class TerminalProgress::BreakingBuf : public std::streambuf {
 public:
  BreakingBuf(TerminalProgress& owner, std::streambuf* target) : owner_(owner), target_(target) {}

 protected:
  int_type overflow(int_type c) override {
    if (traits_type::eq_int_type(c, traits_type::eof())) return traits_type::not_eof(c);
    owner_.break_line();
    return target_->sputc(traits_type::to_char_type(c));
  }
  std::streamsize xsputn(const char* s, std::streamsize n) override {
    owner_.break_line();
    return target_->sputn(s, n);
  }
  int sync() override { return target_->pubsync(); }

 private:
  TerminalProgress& owner_;
  std::streambuf* target_;
};

TerminalProgress::TerminalProgress(std::ostream& out, std::function<int()> width, std::function<double()> now_s)
    : out_(out), width_(std::move(width)), now_s_(std::move(now_s)) {}

TerminalProgress::~TerminalProgress() { break_line(); }

std::ostream& TerminalProgress::messages(std::ostream& err) {
  messages_buf_ = std::make_unique<BreakingBuf>(*this, err.rdbuf());
  messages_ = std::make_unique<std::ostream>(messages_buf_.get());
  return *messages_;
}

void TerminalProgress::draw() {
  const int width = width_();
  const std::string text = render_progress_bar(progress_, width);
  // Spaces over what is left of a longer line drawn before (no terminal control sequences), never
  // into the last column of a terminal that has narrowed since.
  const int pad = std::max(0, std::min(drawn_columns_, width - 1) - static_cast<int>(text.size()));
  out_ << '\r' << text << std::string(static_cast<std::size_t>(pad), ' ') << std::flush;
  drawn_columns_ = std::max(1, static_cast<int>(text.size()));
}

void TerminalProgress::erase() {
  if (drawn_columns_ == 0) return;
  out_ << '\r' << std::string(static_cast<std::size_t>(drawn_columns_), ' ') << '\r';
  drawn_columns_ = 0;
}

void TerminalProgress::break_line() {
  if (drawn_columns_ == 0) return;
  out_ << '\n' << std::flush;
  drawn_columns_ = 0;
}

void TerminalProgress::on_line(const std::string& line) {
  const ProgressLine kind = progress_.add(line, now_s_());
  if (kind != ProgressLine::kBar) {
    erase();
    out_ << describe_line(line) << '\n';
  }
  if (progress_.bar_active()) draw();
  out_ << std::flush;
}

int terminal_columns(int fd) {
  winsize ws{};
  if (::ioctl(fd, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 0) return ws.ws_col;
  if (const char* c = std::getenv("COLUMNS")) {
    const int n = std::atoi(c);
    if (n > 0) return n;
  }
  return 80;
}

}  // namespace handeye::cli
