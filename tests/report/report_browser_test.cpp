// The calibration report in a real browser: Debian's Chromium, headless, loads each page from disk
// with every host unresolvable, prints no console line (an error, a failed load or a CSP violation
// would print one), and draws its plots: the page's script records where each plot landed
// (data-rect), and a screenshot shows the plotted series there (coloured pixels; the axes, grid
// and text are grey). Pages: `handeyectl report` of the real data set, the report handeyed writes
// after a calibration of the simulated cell, a result without its session. The checks are shown
// to fail on a page whose script throws and on the same page with its canvases left unpainted.
// Skipped, saying so, only where no chromium is installed (scripts/install-deps.sh installs it).
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <array>
#include <chrono>
#include <regex>
#include <sstream>
#include <thread>

#include "handeye/io/files.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build
#include "../support/process.hpp"

using namespace handeye;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_browser_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

struct CmdRun {
  int status = -1;
  std::string out;
};
// Runs a shell command (bounded by `timeout`); stdout captured, stderr to `err_file` if given.
CmdRun run(const std::string& cmd, const fs::path& err_file = {}) {
  CmdRun r;
  const std::string full = "timeout 180 " + cmd + (err_file.empty() ? " 2>&1" : " 2>'" + err_file.string() + "'");
  FILE* p = ::popen(full.c_str(), "r");
  std::array<char, 65536> b{};
  std::size_t n = 0;
  while (p && (n = std::fread(b.data(), 1, b.size(), p)) > 0) r.out.append(b.data(), n);
  const int st = p ? ::pclose(p) : -1;
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

std::optional<std::string> find_chromium() {
  for (const char* name : {"chromium", "chromium-browser"}) {
    const CmdRun r = run(std::string("sh -c 'command -v ") + name + "'");
    if (r.status == 0 && !r.out.empty()) return r.out.substr(0, r.out.find('\n'));
  }
  return std::nullopt;
}

struct Rect {
  int x = 0, y = 0, w = 0, h = 0;
  std::string id;
};

// What the browser made of a page.
struct PageInBrowser {
  int dump_status = -1;
  int shot_status = -1;
  std::vector<std::string> console;  ///< CONSOLE lines from either run
  std::string dom;                   ///< after the scripts ran
  std::vector<Rect> plots;           ///< where the script says each plot is
  int canvases = 0;
  int page_height_px = 0;
  bool shot_read = false;            ///< the screenshot was written and decoded
  std::vector<long> coloured_px;     ///< per plot: saturated pixels inside its rect
};

class Chromium {
 public:
  Chromium(std::string exe, fs::path work) : exe_(std::move(exe)), work_(std::move(work)) {}

  // --dump-dom, then a screenshot as tall as the page; `extra` goes to both runs.
  PageInBrowser load(const fs::path& page, const std::string& extra = "") const {
    PageInBrowser p;
    const fs::path err = work_ / "chromium.err";
    // The same width as the screenshot's, so that the layout (and the recorded rects) match.
    const CmdRun dump = run(command(extra) + " --window-size=1280,1000 --dump-dom 'file://" + fs::absolute(page).string() + "'", err);
    p.dump_status = dump.status;
    p.dom = dump.out;
    collect_console(err, p.console);
    static const std::regex rect(R"re(<div class="plot[^"]*" id="([a-z-]+)" data-rect="(\d+),(\d+),(\d+),(\d+)")re");
    for (auto it = std::sregex_iterator(p.dom.begin(), p.dom.end(), rect); it != std::sregex_iterator(); ++it) {
      p.plots.push_back({std::stoi((*it)[2]), std::stoi((*it)[3]), std::stoi((*it)[4]), std::stoi((*it)[5]), (*it)[1]});
    }
    std::smatch m;
    if (std::regex_search(p.dom, m, std::regex(R"re(data-page-height="(\d+)")re"))) p.page_height_px = std::stoi(m[1]);
    for (std::size_t i = p.dom.find("<canvas"); i != std::string::npos; i = p.dom.find("<canvas", i + 1)) ++p.canvases;
    screenshot(page, extra, std::max(800, std::min(p.page_height_px, 16000)), p);
    return p;
  }

  // The screenshot of `page` measured inside the plot rectangles of `p` (taken from another run).
  void screenshot(const fs::path& page, const std::string& extra, int height, PageInBrowser& p) const {
    const fs::path png = work_ / "shot.png";
    fs::remove(png);
    const fs::path err = work_ / "chromium.err";
    p.shot_status = run(command(extra) + " --window-size=1280," + std::to_string(height) + " --screenshot='" + png.string() +
                            "' 'file://" + fs::absolute(page).string() + "'",
                        err)
                        .status;
    collect_console(err, p.console);
    std::error_code ec;
    const cv::Mat img = fs::exists(png, ec) ? cv::imread(png.string(), cv::IMREAD_COLOR) : cv::Mat();
    p.shot_read = !img.empty();
    p.coloured_px.clear();
    for (const Rect& r : p.plots) {
      long n = 0;
      for (int y = std::max(0, r.y); y < std::min(img.rows, r.y + r.h); ++y) {
        for (int x = std::max(0, r.x); x < std::min(img.cols, r.x + r.w); ++x) {
          const cv::Vec3b c = img.at<cv::Vec3b>(y, x);
          const int hi = std::max({c[0], c[1], c[2]}), lo = std::min({c[0], c[1], c[2]});
          if (hi - lo > 60) ++n;  // a plotted series; text, axes and grid are grey
        }
      }
      p.coloured_px.push_back(n);
    }
  }

 private:
  std::string command(const std::string& extra) const {
    return exe_ + " --headless --no-sandbox --disable-gpu --no-first-run --disable-background-networking --disable-component-update"
                  " --disable-sync --user-data-dir='" + (work_ / "profile").string() +
           "' --enable-logging=stderr --v=0 --force-device-scale-factor=1 --hide-scrollbars --host-resolver-rules='MAP * ~NOTFOUND'"
           " --virtual-time-budget=5000 " + extra;
  }
  static void collect_console(const fs::path& err, std::vector<std::string>& console) {
    std::istringstream in(io::read_file(err));
    for (std::string line; std::getline(in, line);) {
      // Chromium's own pages (chrome://, e.g. its "slow network" notice where the test's network
      // namespace has nothing but a loopback) are not the report's.
      if (line.find(":CONSOLE") != std::string::npos && line.find("source: chrome://") == std::string::npos) console.push_back(line);
    }
  }

  std::string exe_;
  fs::path work_;
};

std::string joined(const std::vector<std::string>& lines) {
  std::string s;
  for (const auto& l : lines) s += l + "\n";
  return s;
}

// Every plot the page should have: in the DOM with a canvas, and drawn in the screenshot.
void expect_drawn(const PageInBrowser& p, const std::vector<std::string>& expected_plots) {
  EXPECT_EQ(p.dump_status, 0);
  EXPECT_EQ(p.shot_status, 0);
  EXPECT_TRUE(p.shot_read);
  EXPECT_TRUE(p.console.empty()) << joined(p.console);
  EXPECT_GT(p.page_height_px, 1000);
  EXPECT_EQ(p.canvases, static_cast<int>(expected_plots.size()));  // uPlot draws each chart on one canvas
  ASSERT_EQ(p.plots.size(), expected_plots.size());
  for (std::size_t i = 0; i < p.plots.size(); ++i) {
    EXPECT_EQ(p.plots[i].id, expected_plots[i]);
    EXPECT_GT(p.plots[i].w, 300) << p.plots[i].id;  // the canvas: plotting area and axes
    EXPECT_GT(p.plots[i].h, 150) << p.plots[i].id;
    // Series, bars or markers: unpainted, the same place counts fewer than 20 (the last test).
    EXPECT_GT(p.coloured_px[i], 300) << p.plots[i].id << " is blank";
  }
  std::string counts;
  for (std::size_t i = 0; i < p.plots.size(); ++i) counts += " " + p.plots[i].id + " " + std::to_string(p.coloured_px[i]);
  std::printf("plotted pixels:%s\n", counts.c_str());
}

const std::vector<std::string> kAllPlots = {"conv-t", "conv-r", "sd-t", "sd-r", "rms", "pose-xy", "pose-xz"};

class ReportInBrowser : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto exe = find_chromium();
    if (!exe) GTEST_SKIP() << "chromium is not installed (scripts/install-deps.sh installs it): the report's browser test cannot run";
    work_ = fresh_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    browser_ = std::make_unique<Chromium>(*exe, work_);
  }
  void TearDown() override {
    if (!work_.empty() && !HasFailure()) fs::remove_all(work_);
  }
  fs::path work_;
  std::unique_ptr<Chromium> browser_;
};

// A child process, stopped (SIGTERM, then SIGKILL) when it goes out of scope.
using test::Process;  // tests/support/process.hpp

bool wait_for(const std::function<bool()>& ready, std::chrono::milliseconds timeout) {
  for (const auto until = std::chrono::steady_clock::now() + timeout; std::chrono::steady_clock::now() < until;) {
    if (ready()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}

}  // namespace

TEST_F(ReportInBrowser, RealDataSetReportLoadsCleanlyAndDrawsEveryPlot) {
  const fs::path page = work_ / "rct.html";
  const CmdRun rep = run(std::string(HANDEYECTL_PATH) + " report " + HANDEYE_TESTDATA_DIR + "/rct_10x10 --output " + page.string());
  ASSERT_EQ(rep.status, 0) << rep.out;
  const PageInBrowser p = browser_->load(page);
  expect_drawn(p, kAllPlots);
  // The 15 views' thumbnails with their residual vectors are in the page as it was rendered.
  std::size_t svgs = 0;
  for (std::size_t i = p.dom.find("<svg"); i != std::string::npos; i = p.dom.find("<svg", i + 1)) ++svgs;
  EXPECT_EQ(svgs, 15u);
}

TEST_F(ReportInBrowser, TheDaemonWritesAReportBesideEveryStoredResult) {
  const fs::path dir = work_ / "cell";
  fs::create_directories(dir);
  Process sim({HANDEYE_SIM_PATH, "--port", "0", "--map", std::string(HANDEYE_SOURCE_DIR) + "/config/presets/generic.toml", "--truth",
               (dir / "truth.json").string(), "--daemon-config", (dir / "handeyed.toml").string(), "--views", "10", "--lifetime", "240"},
              dir / "sim.log");
  ASSERT_TRUE(wait_for([&] { std::error_code ec; return fs::file_size(dir / "handeyed.toml", ec) > 0 && !ec; }, std::chrono::seconds(20)))
      << io::read_file(dir / "sim.log");
  // Frame names from the configuration reach the exports in the report.
  {
    std::string cfg = io::read_file(dir / "handeyed.toml");
    cfg += "\n[export]\nflange_frame = \"tool0\"\ncamera_frame = \"wrist_camera\"\n";
    io::write_file_atomic(dir / "handeyed.toml", cfg);
  }
  Process daemon({HANDEYED_PATH, "--config", (dir / "handeyed.toml").string()}, dir / "handeyed.log");
  const std::string ctl = std::string(HANDEYECTL_PATH) + " --socket " + (dir / "control.sock").string();
  ASSERT_TRUE(wait_for([&] { return run(ctl + " status").status == 0; }, std::chrono::seconds(15))) << io::read_file(dir / "handeyed.log");
  const CmdRun cal = run(ctl + " --json calibrate");
  ASSERT_EQ(cal.status, 0) << cal.out << io::read_file(dir / "handeyed.log");
  json done;
  std::istringstream lines(cal.out);
  for (std::string l; std::getline(lines, l);) {
    const json j = json::parse(l, nullptr, false);
    if (j.is_object() && j.value("event", "") == "done") done = j;
  }
  ASSERT_TRUE(done.value("ok", false)) << cal.out;
  ASSERT_TRUE(done.contains("report")) << done.dump();
  const fs::path report = done["report"].get<std::string>();
  EXPECT_EQ(report, dir / "state" / "report.html");
  std::error_code ec;
  std::size_t history_pages = 0;
  for (const auto& e : fs::directory_iterator(dir / "state" / "history", ec)) history_pages += e.path().extension() == ".html";
  EXPECT_EQ(history_pages, 1u);
  // The history lists the stored result, not its report.
  const json history = json::parse(run(ctl + " --json history").out, nullptr, false);
  ASSERT_TRUE(history.is_object() && history.contains("history")) << history;
  ASSERT_EQ(history["history"].size(), 1u) << history;
  EXPECT_EQ(fs::path(history["history"][0].get<std::string>()).extension(), ".json") << history;
  EXPECT_EQ(daemon.stop(), 0);
  EXPECT_EQ(sim.stop(), 0);

  const std::string html = io::read_file(report);
  EXPECT_NE(html.find("robot_effector_frame: tool0"), std::string::npos);
  EXPECT_NE(html.find("tracking_base_frame: wrist_camera"), std::string::npos);
  EXPECT_NE(html.find("Planned: "), std::string::npos) << "the recorded session has no plan";
  const PageInBrowser p = browser_->load(report);
  expect_drawn(p, kAllPlots);
}

TEST_F(ReportInBrowser, AResultWithoutItsSessionDrawsItsBarChartAndSaysTheRestIsUnavailable) {
  const fs::path sim = work_ / "sim";
  ASSERT_EQ(run(std::string(HANDEYECTL_PATH) + " simulate " + sim.string()).status, 0);
  ASSERT_EQ(run(std::string(HANDEYECTL_PATH) + " solve " + sim.string() + " --output " + (work_ / "r.json").string() + " >/dev/null").status, 0);
  const fs::path page = work_ / "alone.html";
  const CmdRun rep = run(std::string(HANDEYECTL_PATH) + " report " + (work_ / "r.json").string() + " --output " + page.string());
  ASSERT_EQ(rep.status, 0) << rep.out;
  EXPECT_NE(rep.out.find("no session found"), std::string::npos) << rep.out;
  const PageInBrowser p = browser_->load(page);
  expect_drawn(p, {"rms"});
  EXPECT_NE(p.dom.find("session is not at hand"), std::string::npos);
}

TEST_F(ReportInBrowser, TheChecksFailOnAPageWhoseScriptThrowsOrWhosePlotsAreNotPainted) {
  const fs::path page = work_ / "rct.html";
  ASSERT_EQ(run(std::string(HANDEYECTL_PATH) + " report " + HANDEYE_TESTDATA_DIR + "/rct_10x10 --output " + page.string()).status, 0);
  // The same page with a script error before the plots: a console line, and nothing drawn.
  std::string html = io::read_file(page);
  const std::size_t data = html.find("<script id=\"report-data\"");
  ASSERT_NE(data, std::string::npos);
  html.insert(data, "<script>undefined_function_of_the_test();</script>");
  const std::size_t js = html.rfind("<script>");
  html.insert(js + 8, "throw new Error('the test broke the page');");
  const fs::path broken = work_ / "broken.html";
  io::write_file_atomic(broken, html);
  const PageInBrowser b = browser_->load(broken);
  EXPECT_GE(b.console.size(), 2u) << joined(b.console);
  EXPECT_TRUE(b.plots.empty());
  // The page laid out as it is but its canvases not painted: the plots' places hold no series.
  PageInBrowser p = browser_->load(page);
  expect_drawn(p, kAllPlots);
  std::string hidden = io::read_file(page);
  hidden.insert(hidden.find("</style>"), ".plot canvas { visibility: hidden; }");
  const fs::path unpainted = work_ / "unpainted.html";
  io::write_file_atomic(unpainted, hidden);
  browser_->screenshot(unpainted, "", std::min(p.page_height_px, 16000), p);
  ASSERT_TRUE(p.shot_read);
  for (std::size_t i = 0; i < p.plots.size(); ++i) EXPECT_LT(p.coloured_px[i], 20) << p.plots[i].id;
}
