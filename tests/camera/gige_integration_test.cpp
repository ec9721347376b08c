// The GigE Vision driver against the simulated camera, over the real protocol on 127.0.0.1:
// grab a rendered frame, detect the mask, compare with the renderer's ground truth.
//
// The simulated camera owns UDP port 3956 on 127.0.0.1: each test holds a lock file for its whole
// run (waiting at most 60 s for another test process), so parallel ctest runs do not mix cameras.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/file.h>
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
#include <regex>
#include <thread>

#include "handeye/camera/camera.hpp"
#include "handeye/camera/watched_camera.hpp"
#include "handeye/sim/gige_camera.hpp"
#include "handeye/sim/renderer.hpp"
#include "handeye/vision/detection.hpp"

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
    const auto path = std::filesystem::temp_directory_path() / "handeye-gige-loopback-tests.lock";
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
  const auto frame = cam->grab(asked, milliseconds(5000));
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

  // A frame source callback: a new rendering per frame, each frame requested after the change.
  std::atomic<int> calls{0};
  const auto s2 = scene(6);
  const auto pose2 = hs::look_at_mask(s2.mask, 0.5, 10.0, 0.0, -8.0);
  const auto rendered2 = hs::render_mask(s2, pose2);
  server.set_frame_source([&] {
    ++calls;
    return rendered2.image;
  });
  const std::int64_t asked2 = hc::system_now_ns();
  const auto frame2 = cam->grab(asked2, milliseconds(5000));
  EXPECT_GT(calls.load(), 0);
  EXPECT_EQ(frame2.pixels, rendered2.image.pixels);
  const auto d2 = hv::detect(frame2, s2.mask);
  ASSERT_TRUE(d2.ok()) << d2.reason;
  EXPECT_LT(rms_error(d2, rendered2), 0.06);

  // Software trigger: one frame per trigger.
  ASSERT_TRUE(cam->has_trigger());
  cam->set_trigger(hc::TriggerMode::kSoftware);
  const auto frame3 = cam->grab(hc::system_now_ns(), milliseconds(5000));
  EXPECT_EQ(frame3.width, s.width_px);
  cam->set_trigger(hc::TriggerMode::kFreeRun);

  // A frame that cannot arrive in time: bounded by the timeout, and the error says so.
  std::string msg;
  const auto t0 = std::chrono::steady_clock::now();
  try {
    (void)cam->grab(hc::system_now_ns() + 60'000'000'000, milliseconds(300));
  } catch (const hc::CameraError& e) {
    msg = e.what();
  }
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_NE(msg.find("gige:127.0.0.1"), std::string::npos) << msg;
  EXPECT_NE(msg.find("300 ms"), std::string::npos) << msg;
  EXPECT_LT(waited, milliseconds(2000));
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
      const auto t0 = std::chrono::steady_clock::now();
      const std::int64_t asked = hc::system_now_ns();
      const auto frame = cam->grab(asked, milliseconds(5000));
      const auto took = std::chrono::steady_clock::now() - t0;
      std::printf("exposure %.0f us: frame %d in hand after %.1f ms\n", exposure_us, i,
                  std::chrono::duration<double, std::milli>(took).count());
      EXPECT_GE(took, std::chrono::microseconds(static_cast<long long>(exposure_us)));
      EXPECT_GE(frame.timestamp_ns, asked);
      EXPECT_EQ(server.frames_served(), served + 1) << "one trigger, one frame: none discarded";
    }
    cam->set_trigger(hc::TriggerMode::kFreeRun);
  }
}

// The standalone program: serves a rendering for a bounded time, writes its ground truth, and
// exits by itself.
TEST(GigELoopback, StandaloneProgramServesItsRenderingAndStops) {
  const LoopbackLock lock;
  ASSERT_TRUE(lock.held()) << "another test kept GigE loopback for 60 s";
  namespace fs = std::filesystem;
  const fs::path program = fs::path(HANDEYE_BINARY_DIR) / "sim" / "camera" / "handeye-sim-camera";
  ASSERT_TRUE(fs::exists(program)) << program;
  const fs::path truth = fs::path(HANDEYE_BINARY_DIR) / "tests" / "camera" / "program_truth.json";
  fs::create_directories(truth.parent_path());
  fs::remove(truth);
  std::vector<std::string> args{program.string(), "--seconds", "6",      "--tilt-deg", "20",
                                "--noise",        "2",         "--seed", "9",          "--truth",
                                truth.string()};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::printf("starting %s (seed 9)\n", program.c_str());
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, program.c_str(), nullptr, nullptr, argv.data(), environ), 0);

  std::unique_ptr<hc::Camera> cam;
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (!cam && std::chrono::steady_clock::now() < end) {
    try {
      cam = hc::open_gige_camera("127.0.0.1");
    } catch (const hc::CameraError&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }
  ASSERT_TRUE(cam) << "the program's camera never answered on 127.0.0.1";
  const auto frame = cam->grab(hc::system_now_ns(), milliseconds(3000));
  cam.reset();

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

  // It stops by itself (6 s); give it 10 s, then end it by its pid.
  int status = 0;
  pid_t done = 0;
  const auto stop_by = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while ((done = waitpid(pid, &status, WNOHANG)) == 0 &&
         std::chrono::steady_clock::now() < stop_by) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (done == 0) {
    kill(pid, SIGTERM);
    waitpid(pid, &status, 0);
    FAIL() << "handeye-sim-camera did not stop by itself";
  }
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

TEST(GigELoopback, SimulatedCameraSettingsAreChecked) {
  EXPECT_THROW(hs::SimGigECamera(640, 480, "A-SERIAL-OF-16-CH"), std::invalid_argument);
  EXPECT_THROW(hs::SimGigECamera(4096, 480), std::invalid_argument);
}

// Lost stream packets: the fake camera drops each GVSP packet with a probability and never
// resends, so a frame that lost one arrives incomplete. Every grab either returns the frame
// bit-exact (incomplete frames are skipped and the next one waited for) or fails within its
// timeout with an error naming the camera and counting the incomplete frames; never a corrupt
// image. The fraction of grabs that succeed is measured per loss ratio, free-running and
// software-triggered.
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
  (void)cam->grab(hc::system_now_ns(), milliseconds(5000));  // streaming, packet size set up
  const std::uint32_t packet = server.stream_packet_size();
  ASSERT_GT(packet, 36u);
  // Leader + payload packets + trailer; IP, UDP and GVSP headers take 36 bytes of each.
  const std::size_t pixels = static_cast<std::size_t>(s.width_px) * static_cast<std::size_t>(s.height_px);
  const std::size_t packets = 2 + (pixels + packet - 37) / (packet - 36);
  std::printf("%d x %d Mono8 frames in %zu GVSP packets of %u bytes\n", s.width_px, s.height_px, packets, packet);

  const int grabs = 8;
  const auto timeout = milliseconds(600);
  std::regex counted(R"(within 600 ms \(([0-9]+) incomplete frames)");
  for (const bool software : {false, true}) {
    cam->set_trigger(software ? hc::TriggerMode::kSoftware : hc::TriggerMode::kFreeRun);
    for (const double ratio : {0.0, 0.0005, 0.002, 0.01, 0.3}) {
      server.set_packet_loss(ratio);
      const std::uint64_t incomplete_before = cam->incomplete_frames();
      int ok = 0;
      std::string last_error;
      for (int g = 0; g < grabs; ++g) {
        try {
          const auto frame = cam->grab(hc::system_now_ns(), timeout);
          ASSERT_EQ(frame.width, s.width_px);
          ASSERT_EQ(frame.height, s.height_px);
          ASSERT_EQ(frame.pixels, rendered.image.pixels) << "a corrupt frame at packet loss " << ratio;
          ++ok;
        } catch (const hc::CameraError& e) {
          last_error = e.what();
          EXPECT_NE(last_error.find("gige:127.0.0.1"), std::string::npos) << last_error;
          std::smatch m;
          ASSERT_TRUE(std::regex_search(last_error, m, counted)) << last_error;
          if (ratio >= 0.3) {
            EXPECT_GT(std::stoi(m[1].str()), 0) << last_error;
          }
        }
      }
      const double frame_ok = std::pow(1.0 - ratio, static_cast<double>(packets));
      std::printf("%s, packet loss %.4f: %d of %d grabs succeeded; %llu incomplete frames discarded "
                  "(a frame arrives whole with probability %.3f)%s%s\n",
                  software ? "software trigger" : "free run", ratio, ok, grabs,
                  static_cast<unsigned long long>(cam->incomplete_frames() - incomplete_before), frame_ok,
                  last_error.empty() ? "" : "; last error: ", last_error.c_str());
      if (ratio == 0.0) {
        EXPECT_EQ(ok, grabs) << last_error;  // nothing lost: every grab succeeds
      }
      if (ratio >= 0.3) {
        EXPECT_EQ(ok, 0);  // every frame loses packets
      }
    }
  }
  server.set_packet_loss(0.0);
  cam->set_trigger(hc::TriggerMode::kFreeRun);
  EXPECT_EQ(cam->grab(hc::system_now_ns(), milliseconds(5000)).pixels, rendered.image.pixels);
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
