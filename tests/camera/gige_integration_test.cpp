// The GigE Vision driver against the simulated camera, over the real protocol on 127.0.0.1:
// grab a rendered frame, detect the mask, compare with the renderer's ground truth.
//
// The simulated camera owns UDP port 3956 on 127.0.0.1: each test holds a lock file for its whole
// run (waiting at most 60 s for another test process), so parallel ctest runs do not mix cameras.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <regex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "handeye/camera/camera.hpp"
#include "handeye/camera/watched_camera.hpp"
#include "handeye/sim/gige_camera.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/vision/detection.hpp"
#include "build_paths.hpp"  // HANDEYE_SOURCE_DIR and the other paths of this build

namespace hc = handeye::camera;
namespace hs = handeye::sim;
namespace hv = handeye::vision;
using std::chrono::milliseconds;

namespace {
hs::RenderSettings scene(std::uint64_t seed) {
  hs::RenderSettings s;
  s.mask.type = hv::MaskType::kModifiedCircleGrid;
  s.mask.rows = 8;
  s.mask.cols = 10;
  s.mask.pitch_m = 0.02;
  s.mask.dot_diameter_m = 0.01;
  s.mask.origin_dot_diameter_m = 0.016;
  s.noise_sigma_grey = 2.0;
  s.seed = seed;
  std::printf("render seed %llu\n", static_cast<unsigned long long>(seed));
  return s;
}

/// Exclusive use of GigE Vision on 127.0.0.1 among test processes, for a test's lifetime.
class LoopbackLock {
 public:
  LoopbackLock() {
    struct stat ns {};  // per network namespace (tests/support/private_network.cpp)
    const std::string net = ::stat("/proc/self/ns/net", &ns) == 0 ? "-net" + std::to_string(ns.st_ino) : std::string();
    const auto path = std::filesystem::temp_directory_path() / ("handeye-gige-loopback-tests" + net + ".lock");
    fd_ = ::open(path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0666);
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (fd_ >= 0 && ::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      if (std::chrono::steady_clock::now() > end) {
        ::close(fd_);
        fd_ = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  ~LoopbackLock() {
    if (fd_ >= 0) ::close(fd_);
  }
  LoopbackLock(const LoopbackLock&) = delete;
  LoopbackLock& operator=(const LoopbackLock&) = delete;
  [[nodiscard]] bool held() const { return fd_ >= 0; }

 private:
  int fd_ = -1;
};

/// The bound of a grab that must succeed: it ends at the first whole frame, so a generous bound
/// costs nothing on an idle machine and fails only when no frame ever comes.
constexpr milliseconds kFrameMustArrive{30'000};

double rms_error(const hv::Detection& d, const hs::RenderResult& r) {
  double sum = 0.0;
  for (const auto& p : d.points) {
    const auto& g = r.truth[static_cast<std::size_t>(p.row * d.mask.cols + p.col)];
    sum += std::pow(p.u_px - g.u_px, 2) + std::pow(p.v_px - g.v_px, 2);
  }
  return std::sqrt(sum / static_cast<double>(d.points.size()));
}
}  // namespace

TEST(GigELoopback, RenderedFrameGrabbedDetectedAndMatchesTheTruth) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  // Nothing serves 127.0.0.2: the error names the address.
  {
    std::string msg;
    try {
      (void)hc::open_gige_camera("127.0.0.2");
    } catch (const hc::CameraError& e) {
      msg = e.what();
    }
    EXPECT_NE(msg.find("gige:127.0.0.2"), std::string::npos) << msg;
    EXPECT_NE(msg.find("cannot open"), std::string::npos) << msg;
  }

  const auto s = scene(5);
  const auto pose = hs::look_at_mask(s.mask, 0.45, 25.0, 30.0, 4.0);
  const auto rendered = hs::render_mask(s, pose);

  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-TEST-1");
  server.set_frame(rendered.image);

  auto cam = hc::open_gige_camera("127.0.0.1");
  EXPECT_EQ(cam->device(), "gige:127.0.0.1");
  ASSERT_TRUE(cam->has_exposure());
  cam->set_exposure_us(2000.0);
  if (cam->has_gain()) cam->set_gain_db(1.0);

  const std::int64_t asked = hc::system_now_ns();
  const auto frame = cam->grab(asked, kFrameMustArrive);
  EXPECT_GE(frame.timestamp_ns, asked);
  EXPECT_LT(frame.timestamp_ns, hc::system_now_ns());
  ASSERT_EQ(frame.width, s.width_px);
  ASSERT_EQ(frame.height, s.height_px);
  EXPECT_EQ(frame.pixels, rendered.image.pixels) << "the frame must arrive bit-exact";

  const auto d = hv::detect(frame, s.mask);
  ASSERT_TRUE(d.ok()) << d.reason;
  const double rms = rms_error(d, rendered);
  std::printf("detected over GigE loopback: %.4f px RMS against the ground truth\n", rms);
  EXPECT_LT(rms, 0.06);  // noise 2 grey levels, 25 deg tilt, ellipse bias uncorrected
  EXPECT_GT(rms, 0.001);

  // A frame source callback: a new rendering per frame. Free-running, a frame already on its way
  // when the source changes shows the old image, and the driver dates a frame by its receipt
  // (minus the exposure), which a loaded machine delays: so frames are taken until the new
  // rendering comes (at most 50), each bit-exact the old image or the new one, never a mix.
  // Triggered, the first frame after the change is the new rendering.
  std::atomic<int> calls{0};
  const auto s2 = scene(6);
  const auto pose2 = hs::look_at_mask(s2.mask, 0.5, 10.0, 0.0, -8.0);
  const auto rendered2 = hs::render_mask(s2, pose2);
  server.set_frame_source([&] {
    ++calls;
    return rendered2.image;
  });
  std::optional<hv::Image> frame2;
  int old_frames = 0;
  for (int i = 0; i < 50 && !frame2; ++i) {
    auto f = cam->grab(hc::system_now_ns(), kFrameMustArrive);
    if (f.pixels == rendered2.image.pixels) {
      frame2 = std::move(f);
    } else {
      EXPECT_TRUE(f.pixels == rendered.image.pixels) << "frame " << i << " is neither the old image nor the new one";
      ++old_frames;
    }
  }
  std::printf("the new rendering after %d frames of the old one\n", old_frames);
  EXPECT_GT(calls.load(), 0);
  ASSERT_TRUE(frame2.has_value()) << "the frame source's rendering never came";
  const auto d2 = hv::detect(*frame2, s2.mask);
  ASSERT_TRUE(d2.ok()) << d2.reason;
  EXPECT_LT(rms_error(d2, rendered2), 0.06);

  // Software trigger: one frame per trigger, filled after it.
  ASSERT_TRUE(cam->has_trigger());
  cam->set_trigger(hc::TriggerMode::kSoftware);
  const auto frame3 = cam->grab(hc::system_now_ns(), kFrameMustArrive);
  EXPECT_EQ(frame3.width, s.width_px);
  EXPECT_TRUE(frame3.pixels == rendered2.image.pixels) << "the triggered frame is not the source's rendering";
  cam->set_trigger(hc::TriggerMode::kFreeRun);

  // A frame that cannot arrive in time (its exposure an hour ahead): the grab ends at its timeout,
  // not before, and the error says so. One that waited for the frame would take the hour; the
  // upper bound is a hundredth of that, so that only a grab that ignored its timeout fails it.
  std::string msg;
  const auto timeout = milliseconds(300);
  const auto ahead = std::chrono::hours(1);
  const auto t0 = std::chrono::steady_clock::now();
  try {
    (void)cam->grab(hc::system_now_ns() + std::chrono::nanoseconds(ahead).count(), timeout);
  } catch (const hc::CameraError& e) {
    msg = e.what();
  }
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_NE(msg.find("gige:127.0.0.1"), std::string::npos) << msg;
  EXPECT_NE(msg.find("300 ms"), std::string::npos) << msg;
  EXPECT_GE(waited, timeout);
  EXPECT_LT(waited, std::chrono::seconds(ahead) / 100);
  EXPECT_GT(server.frames_served(), 2u);
  server.set_frame_source(nullptr);
}

// The simulated sensor integrates before it reads out: a triggered frame leaves the camera no
// sooner than its exposure time after the trigger, and the driver's estimate of when its exposure
// began (receipt minus exposure) is after the trigger was asked for. The first grab after the
// trigger is armed is the first frame the camera sends (set_trigger arms the stream).
TEST(GigELoopback, ATriggeredFrameArrivesNoSoonerThanItsExposure) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  const auto s = scene(11);
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-TEST-2");
  server.set_frame(hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 10.0, 0.0, 0.0)).image);
  auto cam = hc::open_gige_camera("127.0.0.1");
  ASSERT_TRUE(cam->has_exposure() && cam->has_trigger());
  for (const double exposure_us : {40'000.0, 5'000.0}) {
    cam->set_exposure_us(exposure_us);
    cam->set_trigger(hc::TriggerMode::kSoftware);
    for (int i = 0; i < 3; ++i) {
      const std::uint64_t served = server.frames_served();
      const std::uint64_t incomplete = cam->incomplete_frames();
      const auto t0 = std::chrono::steady_clock::now();
      const std::int64_t asked = hc::system_now_ns();
      const auto frame = cam->grab(asked, kFrameMustArrive);
      const auto took = std::chrono::steady_clock::now() - t0;
      std::printf("exposure %.0f us: frame %d in hand after %.1f ms\n", exposure_us, i,
                  std::chrono::duration<double, std::milli>(took).count());
      EXPECT_GE(took, std::chrono::microseconds(static_cast<long long>(exposure_us)));
      EXPECT_GE(frame.timestamp_ns, asked);
      // One trigger, one frame: no whole frame discarded as exposed too early. (A frame a loaded
      // host received incomplete is discarded and triggered again; the driver counts those.)
      EXPECT_EQ(server.frames_served(), served + 1 + (cam->incomplete_frames() - incomplete)) << "a whole frame was discarded";
    }
    cam->set_trigger(hc::TriggerMode::kFreeRun);
  }
}

namespace {
/// Starts handeye-sim-camera with `args` (after the program's path); 0 if it cannot start.
pid_t spawn_sim_camera(std::vector<std::string> args) {
  namespace fs = std::filesystem;
  const fs::path program = fs::path(HANDEYE_BINARY_DIR) / "sim" / "camera" / "handeye-sim-camera";
  args.insert(args.begin(), program.string());
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::printf("starting %s\n", program.c_str());
  pid_t pid = 0;
  return posix_spawn(&pid, program.c_str(), nullptr, nullptr, argv.data(), environ) == 0 ? pid : 0;
}

/// Waits for `pid` to exit, at most `bound`; its wait status, or nullopt (it is then killed).
std::optional<int> wait_exit(pid_t pid, std::chrono::milliseconds bound) {
  int status = 0;
  const auto until = std::chrono::steady_clock::now() + bound;
  while (waitpid(pid, &status, WNOHANG) == 0) {
    if (std::chrono::steady_clock::now() > until) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      return std::nullopt;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return status;
}
}  // namespace

// The standalone program: serves its rendering and writes its ground truth; SIGTERM ends it
// cleanly, and without one it stops by itself after --seconds. Its camera is waited for until it
// answers or the program ends (rendering first takes longer on a loaded machine), and its
// lifetime here is generous, since the test ends it once the frame is in hand.
TEST(GigELoopback, StandaloneProgramServesItsRenderingAndStops) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  namespace fs = std::filesystem;
  const fs::path truth = fs::path(HANDEYE_BINARY_DIR) / "tests" / "camera" / "program_truth.json";
  fs::create_directories(truth.parent_path());
  fs::remove(truth);
  std::printf("seed 9\n");
  const pid_t pid = spawn_sim_camera({"--seconds", "120", "--tilt-deg", "20", "--noise", "2", "--seed", "9", "--truth", truth.string()});
  ASSERT_GT(pid, 0);

  std::unique_ptr<hc::Camera> cam;
  int status = 0;
  while (!cam && waitpid(pid, &status, WNOHANG) == 0) {
    try {
      cam = hc::open_gige_camera("127.0.0.1");
    } catch (const hc::CameraError&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  ASSERT_TRUE(cam) << "the program ended (status " << status << ") before its camera answered on 127.0.0.1";
  const auto frame = cam->grab(hc::system_now_ns(), kFrameMustArrive);
  cam.reset();
  kill(pid, SIGTERM);
  const auto ended = wait_exit(pid, std::chrono::seconds(30));
  ASSERT_TRUE(ended.has_value()) << "handeye-sim-camera did not stop on SIGTERM";
  EXPECT_TRUE(WIFEXITED(*ended) && WEXITSTATUS(*ended) == 0) << "wait status " << *ended;

  std::ifstream in(truth);
  ASSERT_TRUE(in) << truth;
  const auto j = nlohmann::json::parse(in);
  hv::MaskSpec m;
  m.type = hv::parse_mask_type(j.at("mask").at("type").get<std::string>());
  m.rows = j.at("mask").at("rows");
  m.cols = j.at("mask").at("cols");
  m.pitch_m = j.at("mask").at("pitch_m");
  const auto d = hv::detect(frame, m);
  ASSERT_TRUE(d.ok()) << d.reason;
  double sum = 0.0;
  for (const auto& p : d.points) {
    const auto& g = j.at("points")[static_cast<std::size_t>(p.row * m.cols + p.col)];
    sum += std::pow(p.u_px - g.at("u_px").get<double>(), 2) +
           std::pow(p.v_px - g.at("v_px").get<double>(), 2);
  }
  const double rms = std::sqrt(sum / static_cast<double>(d.points.size()));
  std::printf("program frame: %.4f px RMS against its ground truth\n", rms);
  EXPECT_LT(rms, 0.08);

  // Unattended it stops by itself (0.5 s of serving); waited for generously.
  const pid_t brief = spawn_sim_camera({"--seconds", "0.5"});
  ASSERT_GT(brief, 0);
  const auto stopped = wait_exit(brief, std::chrono::seconds(60));
  ASSERT_TRUE(stopped.has_value()) << "handeye-sim-camera --seconds 0.5 did not stop by itself within 60 s";
  EXPECT_TRUE(WIFEXITED(*stopped) && WEXITSTATUS(*stopped) == 0) << "wait status " << *stopped;
}

TEST(GigELoopback, SimulatedCameraSettingsAreChecked) {
  EXPECT_THROW(hs::SimGigECamera(640, 480, "A-SERIAL-OF-16-CH"), std::invalid_argument);
  EXPECT_THROW(hs::SimGigECamera(4096, 480), std::invalid_argument);
}

namespace {
/// One grab under packet loss: the frame (checked bit-exact against `expected`), or the error,
/// the count of incomplete frames it names, and the frames the driver discarded meanwhile.
struct LossyGrab {
  bool ok = false;
  std::string error;
  long long counted = -1;  ///< the error's "(N incomplete frames", -1 if none or unreadable
  std::uint64_t discarded = 0;
};

LossyGrab grab_under_loss(hc::Camera& cam, const hv::Image& expected, milliseconds timeout) {
  static const std::regex counted(R"(within ([0-9]+) ms \(([0-9]+) incomplete frames)");
  LossyGrab g;
  const std::uint64_t before = cam.incomplete_frames();
  try {
    const auto frame = cam.grab(hc::system_now_ns(), timeout);
    EXPECT_EQ(frame.width, expected.width);
    EXPECT_EQ(frame.height, expected.height);
    EXPECT_TRUE(frame.pixels == expected.pixels) << "a corrupt frame was handed over";
    g.ok = true;
  } catch (const hc::CameraError& e) {
    g.error = e.what();
    EXPECT_NE(g.error.find("gige:127.0.0.1"), std::string::npos) << g.error;
    std::smatch m;
    if (std::regex_search(g.error, m, counted) && std::stoll(m[1].str()) == timeout.count()) g.counted = std::stoll(m[2].str());
    EXPECT_GE(g.counted, 0) << "the error does not name the timeout and count the incomplete frames: " << g.error;
  }
  g.discarded = cam.incomplete_frames() - before;
  return g;
}
}  // namespace

// Lost stream packets: the fake camera drops each GVSP packet with a probability and never
// resends, so a frame that lost one arrives incomplete. Every grab either returns the frame
// bit-exact (incomplete frames are skipped and the next one waited for) or fails at its timeout
// with an error naming the camera and counting the incomplete frames it discarded; never a
// corrupt image. Free-running and software-triggered. Asserted on what the driver must do, not on
// how many frames a machine delivers within a timeout (a loaded one delivers fewer): grabs that
// can succeed have a generous bound (they end at the first whole frame); at 30 % loss every frame
// loses packets, so those grabs end at their 600 ms timeout, and are repeated (bounded) until the
// driver has seen an incomplete frame. The share of grabs that succeed within a given timeout per
// loss ratio is a timing figure: bench/vision/bench_gige.cpp reports it.
TEST(GigELoopback, LostPacketsGiveCompleteFramesOrAClearErrorNeverACorruptOne) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  const auto s = scene(11);
  const auto rendered = hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 15.0, 20.0, 3.0));
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-LOSS");
  server.set_frame(rendered.image);
  EXPECT_THROW(server.set_packet_loss(-0.1), std::invalid_argument);
  EXPECT_THROW(server.set_packet_loss(1.5), std::invalid_argument);
  EXPECT_THROW(server.set_packet_loss(std::nan("")), std::invalid_argument);

  auto cam = hc::open_gige_camera("127.0.0.1");
  (void)cam->grab(hc::system_now_ns(), kFrameMustArrive);  // streaming, packet size set up
  const std::uint32_t packet = server.stream_packet_size();
  ASSERT_GT(packet, 36u);
  // Leader + payload packets + trailer; IP, UDP and GVSP headers take 36 bytes of each.
  const std::size_t pixels = static_cast<std::size_t>(s.width_px) * static_cast<std::size_t>(s.height_px);
  const std::size_t packets = 2 + (pixels + packet - 37) / (packet - 36);
  std::printf("%d x %d Mono8 frames in %zu GVSP packets of %u bytes\n", s.width_px, s.height_px, packets, packet);

  // Grabs per loss ratio. At 1 % a frame arrives whole with probability 0.10, so that the first
  // frame of all 2 x 6 grabs came whole (nothing to count) has probability 1e-12.
  const std::vector<std::pair<double, int>> plan = {{0.0, 4}, {0.002, 4}, {0.01, 6}};
  std::uint64_t discarded_at_1_percent = 0;
  for (const bool software : {false, true}) {
    const char* mode = software ? "software trigger" : "free run";
    cam->set_trigger(software ? hc::TriggerMode::kSoftware : hc::TriggerMode::kFreeRun);
    for (const auto& [ratio, grabs] : plan) {
      server.set_packet_loss(ratio);
      std::uint64_t discarded = 0;
      for (int g = 0; g < grabs; ++g) {
        const LossyGrab r = grab_under_loss(*cam, rendered.image, kFrameMustArrive);
        EXPECT_TRUE(r.ok) << mode << ", packet loss " << ratio << ": no whole frame within " << kFrameMustArrive.count() << " ms: " << r.error;
        discarded += r.discarded;
      }
      const double whole = std::pow(1.0 - ratio, static_cast<double>(packets));
      std::printf("%s, packet loss %.4f: %d whole frames, %llu incomplete frames discarded (a frame arrives whole with probability %.3f)\n",
                  mode, ratio, grabs, static_cast<unsigned long long>(discarded), whole);
      if (ratio == 0.01) discarded_at_1_percent += discarded;
    }
    server.set_packet_loss(0.3);
    const milliseconds timeout(600);
    long long counted = 0;
    int failed = 0;
    for (int g = 0; g < 50 && (g < 2 || counted == 0); ++g) {  // bounded: 50 x 600 ms
      const LossyGrab r = grab_under_loss(*cam, rendered.image, timeout);
      EXPECT_FALSE(r.ok) << mode << ": a whole frame at 30 % packet loss";
      if (r.ok) continue;
      ++failed;
      EXPECT_EQ(r.counted, static_cast<long long>(r.discarded)) << "the error counts what the grab discarded: " << r.error;
      counted += std::max(0LL, r.counted);
      if (g == 0) std::printf("%s, packet loss 0.3: %s\n", mode, r.error.c_str());
    }
    std::printf("%s, packet loss 0.3: %d grabs failed at their timeout, counting %lld incomplete frames\n", mode, failed, counted);
    EXPECT_GT(counted, 0) << mode << ": no incomplete frame was counted at 30 % packet loss in " << failed << " grabs";
  }
  EXPECT_GT(discarded_at_1_percent, 0u) << "packets were lost at 1 % and no incomplete frame was counted";
  server.set_packet_loss(0.0);
  cam->set_trigger(hc::TriggerMode::kFreeRun);
  EXPECT_EQ(cam->grab(hc::system_now_ns(), kFrameMustArrive).pixels, rendered.image.pixels);
}

TEST(GigELoopback, SecondSimulatedCameraOnTheSameAddressIsRefused) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  hs::SimGigECamera first(64, 64, "HANDEYE-FIRST");
  std::string msg;
  try {
    hs::SimGigECamera second(64, 64, "HANDEYE-SECOND");
  } catch (const std::runtime_error& e) {
    msg = e.what();
  }
  EXPECT_NE(msg.find("another simulated camera serves 127.0.0.1"), std::string::npos) << msg;
}

// Issue 12, class 6 over the real protocol: the simulated camera restarts (it then knows no
// controller), and goes off the network for a while (a freeze) before it comes back. The bare
// driver tells a lost control channel from a stall (CameraLostError); the watched camera shows each
// state with its reason, reopens the camera with backoff and serves bit-exact frames again.
TEST(GigELoopback, ACameraThatRestartsOrGoesOfflineIsReopenedAndServesAgain) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  const auto s = scene(12);
  const auto rendered = hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 15.0, 20.0, 3.0));
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-WATCH");
  server.set_frame(rendered.image);
  const auto opener = [] {
    auto c = hc::open_gige_camera("127.0.0.1");
    c->set_trigger(hc::TriggerMode::kSoftware);
    return c;
  };
  hc::CameraWatchOptions o;
  o.check_period = milliseconds(300);
  o.reopen_backoff_initial = milliseconds(200);
  o.reopen_backoff_max = milliseconds(800);
  hc::WatchedCamera cam("gige:127.0.0.1", opener, opener(), o);
  const auto grab_ok = [&] {
    try {
      return cam.grab(hc::system_now_ns(), milliseconds(2000)).pixels == rendered.image.pixels;
    } catch (const hc::CameraError&) {
      return false;
    }
  };
  const auto state_becomes = [&](hc::CameraState want, std::chrono::seconds bound) {
    const auto end = std::chrono::steady_clock::now() + bound;
    while (std::chrono::steady_clock::now() < end && cam.health().state != want) std::this_thread::sleep_for(milliseconds(20));
    return cam.health().state == want;
  };
  ASSERT_TRUE(grab_ok());

  // A restart: the control channel is lost (Aravis's heartbeat, or the check's read of CCP), the
  // camera is reopened without a grab asking for it.
  server.restart();
  ASSERT_TRUE([&] {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < end && cam.health().reopens < 1) std::this_thread::sleep_for(milliseconds(20));
    return cam.health().reopens >= 1;
  }()) << "state " << hc::to_string(cam.health().state) << ": " << cam.health().reason;
  EXPECT_EQ(cam.health().state, hc::CameraState::kOk) << cam.health().reason;
  EXPECT_TRUE(grab_ok()) << "no frame after the reopen";

  // Off the network: grabs fail with the camera named, the state says why; back: reopened.
  server.go_offline();
  std::string error;
  try {
    (void)cam.grab(hc::system_now_ns(), milliseconds(1000));
  } catch (const hc::CameraError& e) {
    error = e.what();
  }
  EXPECT_NE(error.find("gige:127.0.0.1"), std::string::npos) << error;
  ASSERT_TRUE(state_becomes(hc::CameraState::kLost, std::chrono::seconds(30))) << hc::to_string(cam.health().state);
  const std::string reason = cam.health().reason;
  EXPECT_NE(reason.find("gige:127.0.0.1"), std::string::npos) << reason;
  std::printf("off the network: %s\n", reason.c_str());
  server.come_back();
  ASSERT_TRUE([&] {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < end && cam.health().reopens < 2) std::this_thread::sleep_for(milliseconds(20));
    return cam.health().reopens >= 2;
  }()) << "state " << hc::to_string(cam.health().state) << ": " << cam.health().reason;
  EXPECT_TRUE(grab_ok()) << "no frame after the camera came back";
  EXPECT_GE(cam.health().failed_grabs, 1u);
}

// The bare driver: after a restart its check says the control channel is lost.
TEST(GigELoopback, TheDriverTellsARestartedCameraByItsControlChannel) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  hs::SimGigECamera server(64, 64, "HANDEYE-CCP");
  auto cam = hc::open_gige_camera("127.0.0.1");
  EXPECT_NO_THROW(cam->check());
  server.restart();
  std::string lost;
  try {
    cam->check();
  } catch (const hc::CameraLostError& e) {
    lost = e.what();
  }
  EXPECT_NE(lost.find("gige:127.0.0.1: control channel lost"), std::string::npos) << lost;
  server.go_offline();
  std::string silent;
  try {
    cam->check();
  } catch (const hc::CameraError& e) {
    silent = e.what();
  }
  EXPECT_NE(silent.find("gige:127.0.0.1"), std::string::npos) << silent;
}

// Closing a camera gives up its control channel before it returns: the camera has no controller
// right after, and a camera opened at once takes control and streams. (A controller left behind
// holds the camera until its heartbeat timeout, seconds later; meanwhile a new client's stream is
// refused: "Controller privilege required for streaming control".) While one client holds the
// camera, another is refused at open with an error that says so.
TEST(GigELoopback, ACameraOpenedRightAfterAnotherIsClosedGetsControl) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  const auto s = scene(12);
  const auto rendered = hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 10.0, 0.0, 0.0));
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-CTRL");
  server.set_frame(rendered.image);
  EXPECT_FALSE(server.has_controller());
  for (int i = 0; i < 3; ++i) {
    auto cam = hc::open_gige_camera("127.0.0.1");
    EXPECT_TRUE(server.has_controller()) << "camera " << i;
    if (i == 1) cam->set_trigger(hc::TriggerMode::kSoftware);  // the next camera starts free-running
    EXPECT_EQ(cam->grab(hc::system_now_ns(), kFrameMustArrive).pixels, rendered.image.pixels) << "camera " << i;
    cam.reset();
    EXPECT_FALSE(server.has_controller()) << "camera " << i << " kept the control channel after it was closed";
  }
  auto holder = hc::open_gige_camera("127.0.0.1");
  std::string msg;
  const auto t0 = std::chrono::steady_clock::now();
  try {
    (void)hc::open_gige_camera("127.0.0.1");
  } catch (const hc::CameraError& e) {
    msg = e.what();
  }
  std::printf("refused after %.1f s: %s\n", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), msg.c_str());
  EXPECT_NE(msg.find("gige:127.0.0.1: cannot take control of the camera: another client holds its control channel"), std::string::npos)
      << msg;
  EXPECT_EQ(holder->grab(hc::system_now_ns(), kFrameMustArrive).pixels, rendered.image.pixels) << "the holder lost the camera";
}

// A camera that missed its controller's heartbeat (a loaded host, a pulled cable) lets it go and
// streams to nobody. The driver takes control again when it next starts a stream.
TEST(GigELoopback, ControlIsTakenAgainAfterTheCameraLetItGo) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  const auto s = scene(13);
  const auto rendered = hs::render_mask(s, hs::look_at_mask(s.mask, 0.45, 10.0, 0.0, 0.0));
  hs::SimGigECamera server(s.width_px, s.height_px, "HANDEYE-LETGO");
  server.set_frame(rendered.image);
  auto cam = hc::open_gige_camera("127.0.0.1");
  EXPECT_EQ(cam->grab(hc::system_now_ns(), kFrameMustArrive).pixels, rendered.image.pixels);
  for (const auto mode : {hc::TriggerMode::kSoftware, hc::TriggerMode::kFreeRun}) {
    server.drop_controller();
    ASSERT_FALSE(server.has_controller());
    cam->set_trigger(mode);  // restarts the stream
    EXPECT_TRUE(server.has_controller());
    EXPECT_EQ(cam->grab(hc::system_now_ns(), kFrameMustArrive).pixels, rendered.image.pixels);
  }
}
