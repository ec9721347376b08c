// handeyectl calibrate's progress display: the folding of the daemon's events, the bar's text for
// every width, the terminal writer on a string stream, and the real handeyectl against a scripted
// daemon (a Unix socket in the test) on a pseudo-terminal and on a pipe.
#include <gtest/gtest.h>

#include <poll.h>
#include <pty.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "handeye/cli/client.hpp"
#include "handeye/cli/progress.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build
#include "scripted_daemon.hpp"

namespace {

using handeye::cli::CalibrationProgress;
using handeye::cli::ProgressLine;
using json = nlohmann::json;
namespace fs = std::filesystem;
using handeye::test::ScriptedDaemon;

std::string progress(const std::string& stage, int view, int planned, int used, const std::string& message) {
  return json{{"event", "progress"}, {"stage", stage}, {"view", view}, {"views_planned", planned}, {"views_used", used},
              {"message", message}}
      .dump();
}

// A progress event with a live estimate: stddevs (mm, deg) on three axes.
std::string estimate(int view, int planned, const std::vector<double>& sd_mm, const std::vector<double>& sd_deg,
                     const std::string& stage = "estimate", const std::string& message = "100 mask points detected") {
  json j = json::parse(progress(stage, view, planned, view, message));
  j["flange_T_camera"] = {{"translation_m", {0.01, -0.02, 0.1}}, {"quaternion_xyzw", {0, 0, 0, 1}}};
  j["stddev"] = {{"translation_m", {sd_mm[0] * 1e-3, sd_mm[1] * 1e-3, sd_mm[2] * 1e-3}}, {"rotation_deg", sd_deg}};
  return j.dump();
}

const std::string kDone = json{{"event", "done"},
                               {"ok", true},
                               {"result", {{"flange_T_camera", {{"translation_m", {0.01, -0.02, 0.1}}, {"quaternion_xyzw", {0, 0, 0, 1}}}},
                                           {"reprojection_rms_px", 0.21},
                                           {"views_used", 3}}}}
                              .dump();

// The script the fake daemon plays: a three-view calibration.
std::vector<std::string> three_view_script() {
  return {json{{"event", "accepted"}, {"detached", false}}.dump(),
          progress("start", 0, 0, 0, "start pose read"),
          progress("planned", 0, 3, 0, "3 views planned, 0 candidates refused"),
          progress("view", 1, 3, 1, "100 mask points detected"),
          progress("view", 2, 3, 2, "100 mask points detected"),
          estimate(3, 3, {0.05, 0.12, 0.03}, {0.004, 0.002, 0.0051}),
          estimate(0, 3, {0.05, 0.11, 0.03}, {0.004, 0.002, 0.005}, "solved", "solved"),
          progress("returned", 0, 0, 0, "back at the start pose"),
          kDone};
}

TEST(Progress, CountsEachViewOnceAndEstimatesTheTimeLeftFromTheMeanTimePerView) {
  CalibrationProgress p;
  EXPECT_EQ(p.add(progress("start", 0, 0, 0, "start pose read"), 0.0), ProgressLine::kNotice);
  EXPECT_FALSE(p.bar_active());
  EXPECT_EQ(p.add(progress("planned", 0, 10, 0, "10 views planned"), 1.0), ProgressLine::kNotice);
  EXPECT_TRUE(p.bar_active());
  EXPECT_EQ(p.views_planned(), 10);
  EXPECT_EQ(p.add(progress("view", 1, 10, 1, "x"), 5.0), ProgressLine::kBar);
  EXPECT_FALSE(p.seconds_left().has_value()) << "one view: no time per view yet";
  // View 2's detection fails: not taken, it comes back after view 10.
  EXPECT_EQ(p.add(progress("retry", 2, 10, 1, "mask not found (taken again at the end)"), 6.0), ProgressLine::kNotice);
  EXPECT_EQ(p.views_taken(), 1);
  EXPECT_EQ(p.add(progress("view", 3, 10, 2, "x"), 9.0), ProgressLine::kBar);
  ASSERT_TRUE(p.seconds_left().has_value());
  EXPECT_DOUBLE_EQ(*p.seconds_left(), 4.0 * 8);  // (9 - 5) s per view, 8 views to take
  EXPECT_FALSE(p.stddev_translation_m().has_value());
  EXPECT_EQ(p.add(estimate(4, 10, {0.05, 0.12, 0.03}, {0.004, 0.002, 0.0051}), 15.0), ProgressLine::kBar);
  ASSERT_TRUE(p.stddev_translation_m().has_value());
  EXPECT_DOUBLE_EQ(*p.stddev_translation_m(), 0.12e-3);
  EXPECT_DOUBLE_EQ(*p.stddev_rotation_deg(), 0.0051);
  EXPECT_DOUBLE_EQ(*p.seconds_left(), 5.0 * 7);  // (15 - 5) / 2 s per view
  // A skipped view will not come back: it counts. The same view again (target met) does not.
  EXPECT_EQ(p.add(progress("skipped", 2, 10, 3, "mask not found"), 16.0), ProgressLine::kNotice);
  EXPECT_EQ(p.views_taken(), 4);
  EXPECT_EQ(p.add(estimate(4, 10, {0.05, 0.1, 0.03}, {0.004, 0.002, 0.005}, "estimate", "uncertainty target met: stopping early"),
                  16.5),
            ProgressLine::kNotice);
  EXPECT_EQ(p.views_taken(), 4);
  EXPECT_DOUBLE_EQ(*p.stddev_translation_m(), 0.1e-3) << "the newest stddevs are shown";
  EXPECT_EQ(p.add(estimate(0, 10, {0.05, 0.1, 0.03}, {0.004, 0.002, 0.005}, "solved", "solved"), 20.0), ProgressLine::kNotice);
  EXPECT_FALSE(p.bar_active());
  EXPECT_EQ(p.add(kDone, 21.0), ProgressLine::kFinal);
  EXPECT_EQ(p.add("not json", 22.0), ProgressLine::kFinal);
}

TEST(Progress, FormatsDurations) {
  EXPECT_EQ(handeye::cli::format_duration(0), "0:00");
  EXPECT_EQ(handeye::cli::format_duration(42.4), "0:42");
  EXPECT_EQ(handeye::cli::format_duration(59.6), "1:00");
  EXPECT_EQ(handeye::cli::format_duration(605), "10:05");
  EXPECT_EQ(handeye::cli::format_duration(3600 + 62), "1:01:02");
  EXPECT_EQ(handeye::cli::format_duration(-3), "0:00");
}

// The state of the bar after 7 of 18 views, 6 s per view, a live estimate.
CalibrationProgress seven_of_eighteen() {
  CalibrationProgress p;
  p.add(progress("planned", 0, 18, 0, "18 views planned"), 0.0);
  for (int v = 1; v <= 6; ++v) p.add(progress("view", v, 18, v, "x"), 6.0 * v);
  p.add(estimate(7, 18, {0.042, 0.03, 0.01}, {0.0051, 0.001, 0.002}), 42.0);
  return p;
}

TEST(Progress, RendersTheCountTheBarTheStddevsAndTheTimeLeft) {
  const CalibrationProgress p = seven_of_eighteen();
  // 11 views left at 6 s each: 1:06. At width 80 the bar has the 25 columns the fields leave
  // (79 - 10 - 41 - 3), 7/18 of them filled (9).
  const std::string text = handeye::cli::render_progress_bar(p, 80);
  EXPECT_EQ(text, "view  7/18 [" + std::string(9, '#') + std::string(16, '.') + "]  t +-0.042 mm  r +-0.0051 deg  1:06 left")
      << text;
  EXPECT_EQ(text.size(), 79u);
  // Before the plan and before two views: "--".
  CalibrationProgress fresh;
  EXPECT_EQ(handeye::cli::render_progress_bar(fresh, 60), "view  0/-- [" + std::string(14, '.') + "]  t +--- mm  r +--- deg  -- left");
}

TEST(Progress, FitsEveryWidthAndGivesUpTheBarThenTheTimeThenTheRotation) {
  const CalibrationProgress p = seven_of_eighteen();
  for (int w = 0; w <= 300; ++w) {
    const std::string text = handeye::cli::render_progress_bar(p, w);
    EXPECT_LE(static_cast<int>(text.size()), std::max(0, w - 1)) << "width " << w << ": " << text;
    EXPECT_EQ(text.find('\n'), std::string::npos);
    if (w > 11) {
      EXPECT_EQ(text.rfind("view  7/18", 0), 0u) << "width " << w << ": " << text;
    }
    if (w >= 200) {  // the widest bar: 40 columns, 7/18 filled
      EXPECT_NE(text.find("[" + std::string(15, '#') + std::string(25, '.') + "]"), std::string::npos) << text;
    }
  }
  EXPECT_NE(handeye::cli::render_progress_bar(p, 60).find("[#....]"), std::string::npos) << "the narrowest bar, 5 columns";
  EXPECT_EQ(handeye::cli::render_progress_bar(p, 59).find('['), std::string::npos) << "no room for a 5-column bar";
  EXPECT_EQ(handeye::cli::render_progress_bar(p, 59), "view  7/18  t +-0.042 mm  r +-0.0051 deg  1:06 left");
  EXPECT_EQ(handeye::cli::render_progress_bar(p, 50), "view  7/18  t +-0.042 mm  r +-0.0051 deg");
  EXPECT_EQ(handeye::cli::render_progress_bar(p, 30), "view  7/18  t +-0.042 mm");
  EXPECT_EQ(handeye::cli::render_progress_bar(p, 10), "view  7/1");
}

// The text a terminal would show: carriage returns go back to the line's start, new lines end it.
std::vector<std::string> screen_lines(const std::string& out) {
  std::vector<std::string> lines{""};
  std::size_t col = 0;
  for (const char c : out) {
    if (c == '\n') {
      lines.emplace_back();
      col = 0;
    } else if (c == '\r') {
      col = 0;
    } else {
      std::string& l = lines.back();
      if (col < l.size()) {
        l[col] = c;
      } else {
        l.push_back(c);
      }
      ++col;
    }
  }
  for (auto& l : lines) l.erase(l.find_last_not_of(' ') + 1);
  return lines;
}

TEST(Progress, TerminalWriterScrollsNoticesAndRedrawsTheBarInPlace) {
  std::ostringstream out;
  double now = 0.0;
  std::vector<std::string> bars;
  {
    handeye::cli::TerminalProgress display(out, [] { return 80; }, [&] { return now; });
    for (const auto& line : three_view_script()) {
      now += 5.0;
      const std::string before = out.str();
      const auto newlines = std::count(before.begin(), before.end(), '\n');
      display.on_line(line);
      const std::string s = out.str();
      const bool is_view = json::parse(line).value("stage", "") == "view" || json::parse(line).value("stage", "") == "estimate";
      if (is_view) {
        EXPECT_EQ(std::count(s.begin(), s.end(), '\n'), newlines) << "a view scrolled: " << line;
        bars.push_back(screen_lines(s).back());
      }
    }
  }
  ASSERT_EQ(bars.size(), 3u);
  // 36 columns of bar at width 80 (79 - 8 - 32 - 3), a third filled.
  EXPECT_EQ(bars[0], "view 1/3 [" + std::string(12, '#') + std::string(24, '.') + "]  t +--- mm  r +--- deg  -- left");
  EXPECT_EQ(bars[1].substr(0, 9), "view 2/3 ");
  EXPECT_NE(bars[1].find("0:05 left"), std::string::npos) << bars[1];
  EXPECT_NE(bars[2].find("t +-0.120 mm  r +-0.0051 deg  0:00 left"), std::string::npos) << bars[2];
  // What stays on screen: the notices and the final line exactly as without a terminal; the bar
  // went with the solve.
  const auto script = three_view_script();
  std::vector<std::string> expected;
  for (const auto& line : script) {
    const std::string stage = json::parse(line).value("stage", "");
    if (stage != "view" && stage != "estimate") expected.push_back(handeye::cli::describe_line(line));
  }
  expected.emplace_back();
  EXPECT_EQ(screen_lines(out.str()), expected) << out.str();
}

TEST(Progress, TerminalWriterStaysInsideATerminalThatNarrows) {
  std::ostringstream out;
  int width = 100;
  handeye::cli::TerminalProgress display(out, [&] { return width; }, [] { return 0.0; });
  display.on_line(progress("planned", 0, 3, 0, "3 views planned"));
  display.on_line(progress("view", 1, 3, 1, "x"));
  width = 40;
  const std::size_t from = out.str().size();
  display.on_line(progress("view", 2, 3, 2, "x"));
  const std::string drawn = out.str().substr(from);
  ASSERT_EQ(drawn.front(), '\r');
  EXPECT_EQ(drawn.find_first_of("\r\n", 1), std::string::npos) << "one drawing, no new line";
  EXPECT_LE(drawn.size() - 1, 39u) << drawn;
  EXPECT_EQ(drawn.rfind("\rview 2/3  t +--- mm  r +--- deg", 0), 0u) << drawn;
}

TEST(Progress, MessagesBreakTheBarsLine) {
  std::ostringstream out, err;
  handeye::cli::TerminalProgress display(out, [] { return 80; }, [] { return 0.0; });
  std::ostream& messages = display.messages(err);
  display.on_line(progress("planned", 0, 3, 0, "3 views planned"));
  display.on_line(progress("view", 1, 3, 1, "x"));
  EXPECT_NE(out.str().back(), '\n');
  messages << "handeyectl: interrupted" << std::flush;
  EXPECT_EQ(out.str().back(), '\n') << "the bar's line ended before the message";
  EXPECT_EQ(err.str(), "handeyectl: interrupted");
}

// The live estimate is the camera's mount under its name: eye_in_hand (and a daemon that sends no
// `setup`) as before, eye_to_hand naming base_T_camera; an eye-to-hand event's pose is not read
// from a flange_T_camera key.
TEST(Progress, AnEyeToHandEstimateNamesBaseTCamera) {
  const std::string in_hand = handeye::cli::describe_line(estimate(3, 3, {0.05, 0.12, 0.03}, {0.004, 0.002, 0.0051}));
  EXPECT_NE(in_hand.find("| t = (10.00, -20.00, 100.00) mm +- (0.05, 0.12, 0.03) mm"), std::string::npos) << in_hand;
  json j = json::parse(estimate(3, 3, {0.05, 0.12, 0.03}, {0.004, 0.002, 0.0051}));
  j["setup"] = "eye_to_hand";
  const std::string stale = handeye::cli::describe_line(j.dump());
  EXPECT_EQ(stale.find("t = ("), std::string::npos) << stale;
  j["base_T_camera"] = {{"translation_m", {0.5, 0.1, 1.3}}, {"quaternion_xyzw", {1, 0, 0, 0}}};
  j.erase("flange_T_camera");
  const std::string to_hand = handeye::cli::describe_line(j.dump());
  EXPECT_NE(to_hand.find("| base_T_camera t = (500.00, 100.00, 1300.00) mm +- (0.05, 0.12, 0.03) mm"), std::string::npos) << to_hand;
}

TEST(Progress, LinesSayTheViewOnce) {
  const std::string line = handeye::cli::describe_line(progress("view", 7, 18, 7, "100 mask points detected"));
  EXPECT_EQ(line, "[view] view 7 of 18: 100 mask points detected");
}

// ---- the real handeyectl against a scripted daemon ------------------------------------------

fs::path temp_socket(const std::string& name) {
  return fs::temp_directory_path() / ("handeye_progress_" + name + "_" + std::to_string(::getpid()) + ".sock");
}

// Reads fd until end of file (or EIO, the pseudo-terminal's end); bounded to 30 s.
std::string read_all(int fd) {
  std::string out;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while (std::chrono::steady_clock::now() < until) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 1000) <= 0) continue;
    char b[4096];
    const ssize_t n = ::read(fd, b, sizeof b);
    if (n <= 0) break;
    out.append(b, static_cast<std::size_t>(n));
  }
  return out;
}

int wait_child(pid_t pid) {
  int status = 0;
  for (int i = 0; i < 300; ++i) {
    if (::waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ::kill(pid, SIGKILL);
  ::waitpid(pid, &status, 0);
  return -1;
}

TEST(ProgressTerminal, HandeyectlCalibrateOnAPseudoTerminalDrawsTheBarInPlace) {
  const fs::path sock = temp_socket("pty");
  ScriptedDaemon daemon(sock, three_view_script(), 30);
  ASSERT_TRUE(daemon.ok()) << sock;
  int master = -1;
  winsize ws{};
  ws.ws_col = 100;
  ws.ws_row = 30;
  const pid_t pid = ::forkpty(&master, nullptr, nullptr, &ws);
  ASSERT_GE(pid, 0) << std::strerror(errno);
  if (pid == 0) {
    ::execl(HANDEYECTL_PATH, "handeyectl", "--socket", sock.c_str(), "calibrate", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  std::string out = read_all(master);
  ::close(master);
  EXPECT_EQ(wait_child(pid), 0) << out;
  EXPECT_EQ(json::parse(daemon.request()).value("cmd", ""), "calibrate");
  // The terminal turns each new line into "\r\n".
  for (std::size_t p; (p = out.find("\r\n")) != std::string::npos;) out.replace(p, 2, "\n");
  EXPECT_NE(out.find("\rview 1/3 ["), std::string::npos) << out;
  EXPECT_NE(out.find("\rview 3/3 [####"), std::string::npos) << out;
  EXPECT_NE(out.find("-- left"), std::string::npos) << out;
  EXPECT_TRUE(std::regex_search(out, std::regex("view 2/3 \\[[#.]+\\]  t \\+--- mm  r \\+--- deg  [0-9]+:[0-9]{2} left"))) << out;
  EXPECT_EQ(out.find("view 1 of 3"), std::string::npos) << "views are not printed as lines on a terminal: " << out;
  // No bar drawn past column 99 (each drawing starts after a carriage return), and the bar never
  // scrolled: the lines on screen are the notices and the final line.
  int drawings = 0;
  for (std::size_t at = out.find("\rview "); at != std::string::npos; at = out.find("\rview ", at + 1)) {
    ++drawings;
    EXPECT_LE(out.find_first_of("\r\n", at + 1) - (at + 1), 99u) << out.substr(at + 1, 200);
  }
  EXPECT_EQ(drawings, 1 + 3) << "the empty bar after the plan, then one drawing per view";
  const auto lines = screen_lines(out);
  ASSERT_GE(lines.size(), 2u) << out;
  EXPECT_EQ(lines[lines.size() - 2], handeye::cli::describe_line(kDone));
  EXPECT_EQ(lines.size(), 6u + 1u) << out;  // accepted, start, planned, solved, returned, done + ""
}

TEST(ProgressTerminal, HandeyectlCalibrateOnAPipePrintsLines) {
  const fs::path sock = temp_socket("pipe");
  ScriptedDaemon daemon(sock, three_view_script(), 5);
  ASSERT_TRUE(daemon.ok()) << sock;
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::dup2(fds[1], STDOUT_FILENO);
    ::close(fds[0]);
    ::close(fds[1]);
    ::execl(HANDEYECTL_PATH, "handeyectl", "--socket", sock.c_str(), "calibrate", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::close(fds[1]);
  const std::string out = read_all(fds[0]);
  ::close(fds[0]);
  EXPECT_EQ(wait_child(pid), 0) << out;
  std::string expected;
  for (const auto& line : three_view_script()) expected += handeye::cli::describe_line(line) + "\n";
  EXPECT_EQ(out, expected);
  EXPECT_NE(out.find("[view] view 1 of 3: 100 mask points detected\n"), std::string::npos) << out;
  EXPECT_EQ(out.find('\r'), std::string::npos);
}

}  // namespace
