// The service's request handling without the event loop: who may do what (Unix socket
// credentials, the TCP token), what abort and a closing client stop, replies that cannot fail to
// encode, bounded exports and watchers, the peer-caused log limit, and the configuration keys
// behind them.
#include "handeye/service/service.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <condition_variable>
#include <sstream>
#include <fstream>
#include <thread>

#include "handeye/service/log_limiter.hpp"
#include "handeye/service/motion_gate.hpp"

#include "fake_cell.hpp"
#include "handeye/io/files.hpp"

using namespace handeye;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const std::string kToken = "s3cret-token-0123456789";

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_service_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// Every line a Service sent for the requests of one client.
class Replies {
 public:
  service::Responder responder() {
    return [this](const std::string& line, bool last) {
      std::lock_guard<std::mutex> lock(mutex_);
      lines_.push_back(line);
      finals_ += last ? 1 : 0;
      cv_.notify_all();
    };
  }
  // The n-th final line (1-based); waits, bounded, for queued requests (pose, jog) to answer.
  json final_line(int n) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (!cv_.wait_for(lock, std::chrono::seconds(20), [&] { return finals_ >= n; })) return json{{"missing", n}};
    return json::parse(lines_.back());
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<std::string> lines_;
  int finals_ = 0;
};

// A service on the fake robot and camera; the test keeps pointers to both.
struct Cell {
  explicit Cell(const std::string& name, const std::function<void(service::Config&)>& adjust = {}) : dir(fresh_dir(name)) {
    auto r = std::make_unique<fake::Robot>();
    robot = r.get();
    auto cam = std::make_unique<fake::Camera>(64, 48);
    camera = cam.get();
    service::Config c = fake::config(dir / "state", kToken);
    if (adjust) adjust(c);
    service = std::make_unique<service::Service>(c, std::move(r), std::move(cam), fake::no_mask_detector());
  }
  ~Cell() {
    service.reset();
    fs::remove_all(dir);
  }
  fs::path dir;
  fake::Robot* robot = nullptr;
  fake::Camera* camera = nullptr;
  std::unique_ptr<service::Service> service;
};

service::Peer tcp_peer() {
  service::Peer p;
  p.transport = service::Peer::Transport::kTcp;
  p.address = "127.0.0.1:40000";
  return p;
}

service::Peer unix_peer(int uid, bool may_move, std::uint64_t connection = 0) {
  service::Peer p;
  p.uid = uid;
  p.gid = uid;
  p.may_move = may_move;
  p.connection = connection;
  return p;
}

// Every line one client received, final lines apart; waits (bounded) for what the worker sends.
class Client {
 public:
  service::Responder responder() {
    return [this](const std::string& line, bool last) {
      std::lock_guard<std::mutex> lock(mutex_);
      lines_.push_back(line);
      if (last) finals_.push_back(line);
      cv_.notify_all();
    };
  }
  // The final lines once there are n of them (fewer if they do not come within 20 s).
  std::vector<json> finals(std::size_t n) {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait_for(lock, std::chrono::seconds(20), [&] { return finals_.size() >= n; });
    std::vector<json> out;
    for (const auto& l : finals_) out.push_back(json::parse(l, nullptr, false));
    return out;
  }
  // Every line so far, parsed (a line that is not JSON is kept as a discarded value).
  std::vector<json> lines() {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<json> out;
    for (const auto& l : lines_) out.push_back(json::parse(l, nullptr, false));
    return out;
  }
  bool wait_for_line(const std::function<bool(const json&)>& match) {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, std::chrono::seconds(20), [&] {
      return std::any_of(lines_.begin(), lines_.end(), [&](const std::string& l) { return match(json::parse(l, nullptr, false)); });
    });
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<std::string> lines_, finals_;
};

bool wait_until(const std::function<bool()>& done) {
  for (int i = 0; i < 2000; ++i) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

const std::string kJog = R"({"cmd": "jog", "translation_m": [0.01, 0, 0]})";

}  // namespace

TEST(ServiceAuth, TcpPeerIsServedNothingBeforeTheToken) {
  Replies replies;
  Cell cell("tcp_noauth");
  service::Peer peer = tcp_peer();
  int n = 0;
  for (const std::string& req : std::vector<std::string>{R"({"cmd": "status"})", kJog, R"({"cmd": "calibrate"})", R"({"cmd": "result"})",
                                                         "not json", "{}"}) {
    EXPECT_EQ(cell.service->handle(req, peer, replies.responder()), service::Next::kRead) << req;
    const json r = replies.final_line(++n);
    EXPECT_EQ(r.value("ok", true), false) << req << " -> " << r.dump();
    EXPECT_EQ(r.value("kind", std::string()), "unauthenticated") << req << " -> " << r.dump();
    EXPECT_NE(r.value("error", std::string()).find("not authenticated"), std::string::npos) << req << " -> " << r.dump();
    EXPECT_EQ(r.size(), 3u) << "an error line (ok, kind, error) and nothing else: " << r.dump();
  }
  EXPECT_FALSE(peer.authenticated);
  EXPECT_FALSE(peer.may_move);
  EXPECT_FALSE(cell.service->calibrating());
  cell.service->shutdown();
  EXPECT_EQ(cell.robot->moves(), 0u);
}

TEST(ServiceAuth, WrongOrMissingTokenClosesTheConnection) {
  Replies replies;
  Cell cell("tcp_wrong");
  int n = 0;
  for (const char* req : {R"({"cmd": "auth", "token": "s3cret-token-0123456788"})", R"({"cmd": "auth", "token": "s3cret"})",
                                R"({"cmd": "auth", "token": "s3cret-token-0123456789x"})", R"({"cmd": "auth"})",
                                R"({"cmd": "auth", "token": 12})"}) {
    service::Peer peer = tcp_peer();
    EXPECT_EQ(cell.service->handle(req, peer, replies.responder()), service::Next::kClose) << req;
    const json r = replies.final_line(++n);
    EXPECT_EQ(r.value("ok", true), false) << r.dump();
    EXPECT_EQ(r.value("kind", std::string()), "unauthenticated") << r.dump();
    EXPECT_NE(r.value("error", std::string()).find("connection closed"), std::string::npos) << r.dump();
    EXPECT_FALSE(peer.authenticated) << req;
    EXPECT_FALSE(peer.may_move) << req;
  }
}

TEST(ServiceAuth, RightTokenServesStatusAndMayJog) {
  Replies replies;
  Cell cell("tcp_right");
  service::Peer peer = tcp_peer();
  EXPECT_EQ(cell.service->handle(R"({"cmd": "auth", "token": ")" + kToken + "\"}", peer, replies.responder()), service::Next::kRead);
  const json auth = replies.final_line(1);
  EXPECT_EQ(auth.value("ok", false), true) << auth.dump();
  EXPECT_TRUE(peer.authenticated);
  EXPECT_TRUE(peer.may_move);
  cell.service->handle(R"({"cmd": "status"})", peer, replies.responder());
  const json st = replies.final_line(2);
  EXPECT_EQ(st.value("ok", false), true) << st.dump();
  EXPECT_EQ(st.value("state", std::string()), "idle") << st.dump();
  cell.service->handle(kJog, peer, replies.responder());
  const json jog = replies.final_line(3);
  EXPECT_EQ(jog.value("ok", false), true) << jog.dump();
  EXPECT_EQ(cell.robot->moves(), 1u);
}

TEST(ServiceAuth, UnixSocketPeersDoNotAuthenticate) {
  Replies replies;
  Cell cell("unix_auth");
  service::Peer peer = unix_peer(65534, false);
  EXPECT_EQ(cell.service->handle(R"({"cmd": "auth", "token": ")" + kToken + "\"}", peer, replies.responder()), service::Next::kRead);
  const json auth = replies.final_line(1);
  EXPECT_EQ(auth.value("ok", true), false) << auth.dump();
  EXPECT_EQ(auth.value("kind", std::string()), "bad_request") << auth.dump();
  EXPECT_NE(auth.value("error", std::string()).find("credentials decide"), std::string::npos) << auth.dump();
  EXPECT_FALSE(peer.may_move);
  cell.service->handle(kJog, peer, replies.responder());
  EXPECT_EQ(replies.final_line(2).value("kind", std::string()), "not_permitted");
  EXPECT_NE(replies.final_line(2).value("error", std::string()).find("not permitted"), std::string::npos);
  cell.service->shutdown();
  EXPECT_EQ(cell.robot->moves(), 0u);
}

TEST(ServicePermissions, UnprivilegedUnixPeerMayNotMoveTheRobot) {
  Replies replies;
  Cell cell("unix_nobody");
  service::Peer peer = unix_peer(65534, false);
  int n = 0;
  for (const std::string& req : std::vector<std::string>{kJog, R"({"cmd": "calibrate"})"}) {
    cell.service->handle(req, peer, replies.responder());
    const json r = replies.final_line(++n);
    const std::string e = r.value("error", std::string());
    EXPECT_EQ(r.value("ok", true), false) << r.dump();
    EXPECT_EQ(r.value("kind", std::string()), "not_permitted") << r.dump();
    EXPECT_NE(e.find("not permitted"), std::string::npos) << e;
    EXPECT_NE(e.find("only root may move the robot (control.group is not set)"), std::string::npos) << e;
    EXPECT_NE(e.find("uid 65534"), std::string::npos) << e;
  }
  cell.service->handle(R"({"cmd": "status"})", peer, replies.responder());
  EXPECT_EQ(replies.final_line(++n).value("ok", false), true);
  EXPECT_FALSE(cell.service->calibrating());
  cell.service->shutdown();
  EXPECT_EQ(cell.robot->moves(), 0u);
}

TEST(ConstantTimeEqual, ComparesEveryByteAndTheLength) {
  EXPECT_TRUE(service::constant_time_equal("abcdefghijklmnop", "abcdefghijklmnop"));
  EXPECT_FALSE(service::constant_time_equal("abcdefghijklmnop", "abcdefghijklmnoq"));
  EXPECT_FALSE(service::constant_time_equal("abcdefghijklmnop", "bbcdefghijklmnop"));
  EXPECT_FALSE(service::constant_time_equal("abcdefghijklmnop", "abcdefghijklmno"));
  EXPECT_FALSE(service::constant_time_equal("abcdefghijklmnop", "abcdefghijklmnopabcdefghijklmnop"));  // the secret repeated
  EXPECT_FALSE(service::constant_time_equal("abcdefghijklmnop", ""));
  EXPECT_FALSE(service::constant_time_equal("", "a"));
}

TEST(ControlConfig, LoopbackAddresses) {
  for (const char* a : {"127.0.0.1", "127.1.2.3", "::1", "::ffff:127.0.0.1"}) EXPECT_TRUE(service::is_loopback_address(a)) << a;
  for (const char* a : {"0.0.0.0", "10.0.0.1", "128.0.0.1", "::", "fe80::1", "::ffff:10.0.0.1", "localhost", "", "127.0.0.1 "}) {
    EXPECT_FALSE(service::is_loopback_address(a)) << a;
  }
}

TEST(ControlConfig, TcpKeysAreValidated) {
  const std::string base = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n[control]\n";
  struct Case {
    std::string control;
    std::string expected;  // empty: valid
  };
  const std::vector<Case> cases = {
      {"", ""},
      {"tcp_port = 7000\ntoken_file = \"t\"\n", ""},
      {"tcp_port = 7000\n", "control.token_file: required when control.tcp_port is set"},
      {"tcp_port = 70000\ntoken_file = \"t\"\n", "control.tcp_port = 70000: must be in [0, 65535]"},
      {"tcp_port = 7000\ntoken_file = \"t\"\ntcp_address = \"192.168.1.10\"\n", "control.tcp_address = \"192.168.1.10\": is not a loopback address"},
      {"tcp_port = 7000\ntoken_file = \"t\"\ntcp_address = \"0.0.0.0\"\n", "control.tcp_address = \"0.0.0.0\": is not a loopback address"},
      {"tcp_port = 7000\ntoken_file = \"t\"\ntcp_address = \"0.0.0.0\"\ntcp_allow_remote = true\n", ""},
      {"tcp_port = 7000\ntoken_file = \"t\"\ntcp_address = \"::1\"\n", ""},
      {"tcp_port = 7000\ntoken_file = \"t\"\ntcp_address = \"localhost\"\ntcp_allow_remote = true\n",
       "control.tcp_address = \"localhost\": must be a numeric IPv4 or IPv6 address"},
      {"tcp_allow_remote = \"yes\"\n", "control.tcp_allow_remote = \"yes\": must be true or false"},
      {"tcp_prot = 7000\n", "control.tcp_prot: unknown key"},
  };
  for (const auto& c : cases) {
    try {
      const service::Config cfg = service::parse_config(base + c.control, "dir/h.toml");
      EXPECT_TRUE(c.expected.empty()) << c.control << "was accepted; expected: " << c.expected;
      if (cfg.control.tcp_port) {
        EXPECT_EQ(cfg.control.token_file, fs::path("dir/t"));
      }
    } catch (const service::ConfigError& e) {
      EXPECT_FALSE(c.expected.empty()) << c.control << "was refused: " << e.what();
      EXPECT_NE(std::string(e.what()).find("dir/h.toml: " + c.expected), std::string::npos)
          << "message: " << e.what() << "\nexpected: " << c.expected;
    }
  }
  // Without tcp_port there is no listener and no token.
  const service::Config off = service::parse_config(base, "h.toml");
  EXPECT_EQ(off.control.tcp_port, 0);
  EXPECT_TRUE(off.control.token.empty());
}

TEST(ControlConfig, TokenFileMustBePrivateAndLongEnough) {
  const fs::path dir = fresh_dir("token");
  const std::string base = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n"
                           "[control]\ntcp_port = 7000\ntoken_file = \"token\"\n";
  io::write_file_atomic(dir / "h.toml", base);
  struct Case {
    std::string content;
    unsigned mode;
    std::string expected;  // empty: valid
  };
  const std::vector<Case> cases = {
      {"0123456789abcdef\n", 0600, ""},
      {"0123456789abcdef", 0400, ""},
      {"0123456789abcdef\n", 0644, "is accessible by group or others (mode 0644)"},
      {"0123456789abcdef\n", 0640, "is accessible by group or others (mode 0640)"},
      {"0123456789abcdef\n", 0602, "is accessible by group or others (mode 0602)"},
      {"0123456789abcde\n", 0600, "the token is 15 characters long: at least 16 are required"},
      {"\n", 0600, "the token is 0 characters long"},
      {"0123456789abcdef\nsecond line\n", 0600, "must hold one line of printable characters"},
      {std::string(101, 'x'), 0600, "the token is longer than 100 characters"},
  };
  for (const auto& c : cases) {
    fs::remove(dir / "token");
    {
      std::ofstream f(dir / "token");
      f << c.content;
    }
    ASSERT_EQ(::chmod((dir / "token").c_str(), c.mode), 0);
    try {
      const service::Config cfg = service::load_config(dir / "h.toml");
      EXPECT_TRUE(c.expected.empty()) << "mode " << c.mode << " content \"" << c.content << "\" was accepted; expected: " << c.expected;
      EXPECT_EQ(cfg.control.token, "0123456789abcdef");
    } catch (const service::ConfigError& e) {
      EXPECT_FALSE(c.expected.empty()) << "refused: " << e.what();
      const std::string m = e.what();
      EXPECT_NE(m.find("control.token_file = \"" + (dir / "token").string() + "\""), std::string::npos) << m;
      EXPECT_NE(m.find(c.expected), std::string::npos) << "message: " << m << "\nexpected: " << c.expected;
    }
  }
  fs::remove(dir / "token");
  try {
    (void)service::load_config(dir / "h.toml");
    ADD_FAILURE() << "a missing token file was accepted";
  } catch (const service::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find((dir / "token").string() + "\": cannot read it"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

// Issue 12, class 6: the camera's state and reason are in status and in systemd's STATUS line.
TEST(ServiceStatus, TheCameraStateAndReasonAreReported) {
  Replies replies;
  Cell cell("camera_state");
  service::Peer peer = unix_peer(0, true);
  cell.service->handle(R"({"cmd": "status"})", peer, replies.responder());
  json st = replies.final_line(1);
  EXPECT_EQ(st["camera"]["device"], "fake") << st.dump();
  EXPECT_EQ(st["camera"]["state"], "ok") << st.dump();
  EXPECT_EQ(cell.service->status_line().find("camera"), std::string::npos) << cell.service->status_line();
  cell.camera->set_health({camera::CameraState::kLost, "fake: control channel lost", 2, 5});
  cell.service->handle(R"({"cmd": "status"})", peer, replies.responder());
  st = replies.final_line(2);
  EXPECT_EQ(st["camera"]["state"], "lost") << st.dump();
  EXPECT_EQ(st["camera"]["reason"], "fake: control channel lost") << st.dump();
  EXPECT_EQ(st["camera"]["reopens"], 2) << st.dump();
  EXPECT_EQ(st["camera"]["failed_grabs"], 5) << st.dump();
  EXPECT_NE(cell.service->status_line().find("; camera lost (fake: control channel lost)"), std::string::npos)
      << cell.service->status_line();
}

// Issue 12, class 9: a jog slower than the link's speed step is refused at the request, with the
// step in the message, and nothing moves (it reached the controller as 0).
TEST(ServiceJog, ASpeedBelowTheLinksResolutionIsRefusedAtTheRequest) {
  Replies replies;
  Cell cell("jog_resolution");
  cell.robot->set_speed_resolution({0.001, "target.speed (holding register 136, uint16 ABCD, 1 mm/s)"});
  service::Peer peer = unix_peer(0, true);
  cell.service->handle(R"({"cmd": "jog", "translation_m": [0.01, 0, 0], "speed_m_s": 0.0005})", peer, replies.responder());
  const json r = replies.final_line(1);
  const std::string e = r.value("error", std::string());
  EXPECT_EQ(r.value("ok", true), false) << r.dump();
  EXPECT_EQ(r.value("kind", std::string()), "refused_by_limits") << r.dump();
  EXPECT_NE(e.find("jog: speed_m_s: speed 0.0005 m/s is below the speed resolution of the robot link, 0.001 m/s"), std::string::npos) << e;
  EXPECT_NE(e.find("holding register 136"), std::string::npos) << e;
  cell.service->handle(R"({"cmd": "jog", "translation_m": [0.01, 0, 0], "speed_m_s": 0.002})", peer, replies.responder());
  EXPECT_EQ(replies.final_line(2).value("ok", false), true);
  cell.service->shutdown();
  EXPECT_EQ(cell.robot->moves(), 1u);
}

// Issue 13 item 2: a jog never turns an arm beyond limits.rotation (a gantry: no turn at all; a
// SCARA: turns about base z only); nothing is sent for a refused step, the allowed ones move.
TEST(ServiceJog, AStepBeyondTheRotationFreedomIsRefusedAndNothingMoves) {
  for (const auto freedom : {core::RotationFreedom::kNone, core::RotationFreedom::kAboutBaseZ}) {
    Replies replies;
    Cell cell("jog_freedom", [&](service::Config& c) { c.limits.plan.rotation = freedom; });
    service::Peer peer = unix_peer(0, true);
    int line = 0;
    auto jog = [&](const std::string& frame, const std::string& rotation_deg) {
      cell.service->handle(R"({"cmd": "jog", "frame": ")" + frame + R"(", "translation_m": [0.01, 0, 0], "rotation_deg": )" +
                               rotation_deg + "}",
                           peer, replies.responder());
      return replies.final_line(++line);
    };
    const json tilted = jog("base", "[2, 0, 0]");
    EXPECT_EQ(tilted.value("ok", true), false) << tilted.dump();
    EXPECT_EQ(tilted.value("kind", std::string()), "refused_by_limits") << tilted.dump();
    EXPECT_NE(tilted.value("error", std::string()).find("limits.rotation"), std::string::npos) << tilted.dump();
    EXPECT_EQ(jog("tool", "[0, 3, 0]").value("ok", true), false);
    const json turned = jog("base", "[0, 0, 2]");
    EXPECT_EQ(turned.value("ok", true), freedom == core::RotationFreedom::kAboutBaseZ) << turned.dump();
    EXPECT_EQ(jog("base", "[0, 0, 0]").value("ok", false), true);
    cell.service->shutdown();
    EXPECT_EQ(cell.robot->moves(), freedom == core::RotationFreedom::kAboutBaseZ ? 2u : 1u) << core::to_string(freedom);
  }
}

// Issue 12, classes 6 and 9: the new configuration keys and the speed check against the link.
TEST(CameraAndSpeedConfig, KeysAreValidatedAndSpeedsBelowTheLinksStepRefused) {
  const std::string base = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n"
                           "[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";
  const service::Config d = service::parse_config(base, "h.toml");
  EXPECT_EQ(d.camera.watch_period.count(), 1000);
  EXPECT_EQ(d.camera.reopen_backoff.count(), 500);
  EXPECT_EQ(d.camera.reopen_backoff_max.count(), 8000);
  EXPECT_EQ(d.procedure.max_frameless_views, 3);
  const auto error_of = [](const std::string& text) {
    try {
      (void)service::parse_config(text, "h.toml");
    } catch (const service::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error_of(base + "[procedure]\nmax_frameless_views = 0\n").find("procedure.max_frameless_views = 0: must be in [1, 200]"),
            std::string::npos);
  EXPECT_NE(error_of("[camera]\nwatch_period_ms = 5\n").find("camera.watch_period_ms = 5: must be in [100, 60000]"), std::string::npos);
  EXPECT_NE(error_of(base.substr(0, base.find("[mask]")) + "reopen_backoff_ms = 2000\nreopen_backoff_max_ms = 1000\n" +
                     base.substr(base.find("[mask]")))
                .find("camera.reopen_backoff_max_ms = 1000: must not be below camera.reopen_backoff_ms (2000)"),
            std::string::npos);

  const robot::SpeedResolution mm_s{0.001, "target.speed (holding register 136, uint16 ABCD, 1 mm/s)"};
  const auto speed_error = [&](const std::string& text) {
    try {
      service::check_speed_resolution(service::parse_config(text, "h.toml"), mm_s);
    } catch (const service::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(speed_error(base), "");
  EXPECT_NE(speed_error(base + "[procedure]\nspeed_m_s = 0.0001\n")
                .find("h.toml: procedure.speed_m_s = 0.0001: below the speed resolution of the robot link, 0.001 m/s (target.speed"),
            std::string::npos)
      << speed_error(base + "[procedure]\nspeed_m_s = 0.0001\n");
  EXPECT_NE(speed_error(base + "[procedure]\nspeed_m_s = 0.0001\n[limits]\nmax_speed_m_s = 0.0005\n").find("below the speed resolution"),
            std::string::npos);
  EXPECT_EQ(speed_error(base + "[procedure]\nspeed_m_s = 0.001\n"), "");
  EXPECT_EQ(speed_error(base + "[procedure]\nspeed_m_s = 0.0001\n").find("limits"), std::string::npos);
}

// ---- Class 1: a reply that cannot be encoded --------------------------------------------------

// A stored result that is not UTF-8, not JSON or not a result: every request about it is answered
// with a JSON line naming the file, and the service goes on (the daemon once exited 70 on a
// result request while result.json held one byte that is not UTF-8).
TEST(ServiceReplies, AStoredResultThatCannotBeEncodedIsReportedNeverFatal) {
  Cell cell("bad_result");
  const fs::path result = cell.dir / "state" / "result.json";
  const std::vector<std::string> contents = {"{\"format\": \"handeye-result/1\", \"note\": \"\xff\"}", std::string("\xff\xfe\x00garbage", 10),
                                             "not json \x80\x81", "{}", "[1, 2"};
  const std::vector<std::string> requests = {R"({"cmd": "result"})", R"({"cmd": "result", "format": "ros"})",
                                             R"({"cmd": "result", "format": "urdf"})", R"({"cmd": "result", "format": "opencv"})",
                                             R"({"cmd": "export", "format": "json", "name": "x.json"})"};
  for (const auto& text : contents) {
    {
      std::ofstream f(result, std::ios::binary | std::ios::trunc);
      f << text;
    }
    for (const auto& req : requests) {
      Client c;
      service::Peer peer = unix_peer(65534, false);
      ASSERT_NO_THROW(cell.service->handle(req, peer, c.responder())) << req;
      const auto finals = c.finals(1);
      ASSERT_EQ(finals.size(), 1u) << req;
      ASSERT_TRUE(finals[0].is_object()) << req;
      EXPECT_FALSE(finals[0].value("ok", true)) << finals[0].dump();
      EXPECT_EQ(finals[0].value("kind", ""), "storage_failed") << finals[0].dump();
      EXPECT_NE(finals[0].value("error", "").find(result.string() + " is unreadable: "), std::string::npos) << finals[0].dump();
    }
  }
  EXPECT_FALSE(fs::exists(cell.dir / "state" / "exports" / "x.json"));
  // A history entry whose name is not UTF-8, and a request string that is not: answered as JSON.
  { std::ofstream(cell.dir / "state" / "history" / "\xff\xfe.json") << "{}"; }
  for (const std::string req : {R"({"cmd": "history"})", "{\"cmd\": \"export\", \"name\": \"\xff\"}", R"({"cmd": "status"})"}) {
    Client c;
    service::Peer peer = unix_peer(0, true);
    ASSERT_NO_THROW(cell.service->handle(req, peer, c.responder())) << req;
    const auto finals = c.finals(1);
    ASSERT_EQ(finals.size(), 1u);
    EXPECT_TRUE(finals[0].is_object()) << req;
  }
}

// ---- Class 3: what stops motion ----------------------------------------------------------------

// Four jogs queued, the first in flight: abort (from another client) stops the first and drops
// the other three, each answered; the robot received one move and then a stop, nothing after.
TEST(ServiceMotion, AbortStopsTheJogInFlightAndDropsTheQueuedOnes) {
  Cell cell("abort_jogs");
  cell.robot->hold_moves(true);
  Client jogger, aborter;
  service::Peer a = unix_peer(0, true, 1), b = unix_peer(0, true, 2);
  for (int i = 0; i < 4; ++i) cell.service->handle(kJog, a, jogger.responder());
  ASSERT_TRUE(wait_until([&] { return cell.robot->moving(); }));
  cell.service->handle(R"({"cmd": "abort"})", b, aborter.responder());
  const auto reply = aborter.finals(1).at(0);
  EXPECT_TRUE(reply.value("ok", false)) << reply.dump();
  EXPECT_EQ(reply.value("dropped", -1), 3) << reply.dump();
  EXPECT_TRUE(reply.value("jog_stopped", false)) << reply.dump();
  const auto finals = jogger.finals(4);
  ASSERT_EQ(finals.size(), 4u);
  std::multiset<std::string> errors;
  for (const auto& f : finals) errors.insert(f.value("error", f.dump()));
  for (const auto& f : finals) EXPECT_EQ(f.value("kind", ""), "aborted") << f.dump();  // stopped or dropped alike
  EXPECT_EQ(errors.count("jog: stopped: stopped on request"), 1u) << ::testing::PrintToString(errors);
  EXPECT_EQ(errors.count("jog: dropped: the robot was stopped by abort from uid 0 before it started"), 3u) << ::testing::PrintToString(errors);
  EXPECT_EQ(cell.robot->commands(), (std::vector<std::string>{"move", "stop"}));
  // Motion requested after the abort runs as usual.
  cell.robot->hold_moves(false);
  Client again;
  cell.service->handle(kJog, a, again.responder());
  EXPECT_TRUE(again.finals(1).at(0).value("ok", false));
  EXPECT_EQ(cell.robot->moves(), 2u);
}

// "stop" is abort under the name an operator reaches for.
TEST(ServiceMotion, StopDoesWhatAbortDoes) {
  Cell cell("stop_jogs");
  cell.robot->hold_moves(true);
  Client jogger, stopper;
  service::Peer a = unix_peer(0, true, 1), b = unix_peer(65534, false, 2);
  cell.service->handle(kJog, a, jogger.responder());
  cell.service->handle(kJog, a, jogger.responder());
  ASSERT_TRUE(wait_until([&] { return cell.robot->moving(); }));
  cell.service->handle(R"({"cmd": "stop"})", b, stopper.responder());  // anyone who may connect may stop the robot
  EXPECT_EQ(stopper.finals(1).at(0).value("dropped", -1), 1);
  const auto finals = jogger.finals(2);
  ASSERT_EQ(finals.size(), 2u);
  EXPECT_TRUE(std::any_of(finals.begin(), finals.end(), [](const json& f) {
    return f.value("error", "") == "jog: dropped: the robot was stopped by stop from uid 65534 before it started";
  })) << finals[0].dump() << finals[1].dump();
  EXPECT_EQ(cell.robot->commands(), (std::vector<std::string>{"move", "stop"}));
}

// The gate: once stop() returned, no motion requested before it is sent; after it, motion is.
TEST(MotionGate, AStopIsFinalForEverythingRequestedBeforeIt) {
  fake::Robot robot;
  service::MotionGate gate(robot);
  const auto before = gate.ticket();
  auto gated = gate.gated(before);
  gate.stop("abort from uid 0", [](const robot::Error&) {});
  std::vector<robot::MoveResult> results;
  gate.move(before, {}, [&](const robot::MoveResult& r) { results.push_back(r); });
  gated->async_move({}, [&](const robot::MoveResult& r) { results.push_back(r); });
  ASSERT_EQ(results.size(), 2u);
  for (const auto& r : results) {
    EXPECT_EQ(r.error.code, robot::ErrorCode::kAborted);
    EXPECT_NE(r.error.message.find("not sent: the robot was stopped after this motion was requested (abort from uid 0)"), std::string::npos)
        << r.error.message;
  }
  EXPECT_EQ(robot.commands(), std::vector<std::string>{"stop"});
  gate.move(gate.ticket(), {}, [&](const robot::MoveResult& r) { results.push_back(r); });
  EXPECT_TRUE(results.back().ok());
  EXPECT_EQ(robot.commands(), (std::vector<std::string>{"stop", "move"}));
  // stop_one: that ticket only.
  const auto mine = gate.ticket(), theirs = gate.ticket();
  gate.stop_one(mine, "uid 0 closed the connection during its jog", [](const robot::Error&) {});
  gate.move(mine, {}, [&](const robot::MoveResult& r) { results.push_back(r); });
  EXPECT_NE(results.back().error.message.find("(uid 0 closed the connection during its jog)"), std::string::npos) << results.back().error.message;
  gate.move(theirs, {}, [&](const robot::MoveResult& r) { results.push_back(r); });
  EXPECT_TRUE(results.back().ok());
  EXPECT_EQ(robot.commands(), (std::vector<std::string>{"stop", "move", "stop", "move"}));
}

// A client that closes (or half-closes) its connection can no longer abort: its jog in flight is
// stopped and its queued jogs dropped; its grab is still answered; another client's jog is not
// touched.
TEST(ServiceMotion, AClientThatClosesStopsItsOwnJogOnly) {
  Cell cell("closed_jog");
  cell.robot->hold_moves(true);
  Client mine, other;
  service::Peer a = unix_peer(0, true, 7), b = unix_peer(0, true, 8);
  cell.service->handle(kJog, a, mine.responder());
  cell.service->handle(kJog, a, mine.responder());
  cell.service->handle(R"({"cmd": "grab"})", a, mine.responder());
  cell.service->handle(kJog, b, other.responder());
  ASSERT_TRUE(wait_until([&] { return cell.robot->moving(); }));
  cell.service->client_closed(a);
  const auto finals = mine.finals(3);
  ASSERT_EQ(finals.size(), 3u);
  std::multiset<std::string> seen;
  for (const auto& f : finals) seen.insert(f.value("error", f.contains("detected") ? "grab answered" : f.dump()));
  EXPECT_EQ(seen.count("grab answered"), 1u) << ::testing::PrintToString(seen);
  EXPECT_EQ(seen.count("jog: stopped: stopped on request"), 1u) << ::testing::PrintToString(seen);
  EXPECT_EQ(seen.count("jog: dropped: its client (uid 0) closed the connection"), 1u) << ::testing::PrintToString(seen);
  // The other client's jog then runs.
  ASSERT_TRUE(wait_until([&] { return cell.robot->moving(); }));
  EXPECT_TRUE(cell.robot->release());
  EXPECT_TRUE(other.finals(1).at(0).value("ok", false));
  EXPECT_EQ(cell.robot->commands(), (std::vector<std::string>{"move", "stop", "move"}));
}

// A client that reads its calibration's outcome and closes has not left a calibration running:
// nothing is stopped, nothing aborted (the service was still "calibrating" when the outcome went
// out, and the close was taken for one mid-calibration).
TEST(ServiceMotion, AClientThatClosesAfterItsCalibrationEndedStopsNothing) {
  Cell cell("closed_after");
  Client c;
  service::Peer a = unix_peer(0, true, 9);
  cell.service->handle(R"({"cmd": "calibrate"})", a, c.responder());  // ends at once: the fake sees no mask
  const auto finals = c.finals(1);
  ASSERT_EQ(finals.size(), 1u);
  EXPECT_EQ(finals[0].value("status", ""), "mask_not_found") << finals[0].dump();  // the done event's typed outcome
  EXPECT_EQ(finals[0].value("kind", ""), "mask_not_found") << finals[0].dump();       // and its kind on the wire
  EXPECT_FALSE(finals[0].value("ok", true)) << finals[0].dump();
  EXPECT_FALSE(cell.service->calibrating());
  cell.service->client_closed(a);
  EXPECT_EQ(cell.robot->stops(), 0) << ::testing::PrintToString(cell.robot->commands());
}

// ---- Class 5: bounded queues, exports, watchers and logs ----------------------------------------

// One client may not queue without bound: past control.max_queued_requests it gets "busy".
TEST(ServiceBounds, QueuedRequestsPerClientAreBounded) {
  Cell cell("queue", [](service::Config& c) { c.control.max_queued_requests = 3; });
  cell.robot->hold_moves(true);
  Client c;
  service::Peer a = unix_peer(0, true, 3);
  cell.service->handle(kJog, a, c.responder());
  ASSERT_TRUE(wait_until([&] { return cell.robot->moving(); }));
  for (int i = 0; i < 5; ++i) cell.service->handle(kJog, a, c.responder());  // 3 queued, 2 refused
  const auto busy = c.finals(2);
  ASSERT_EQ(busy.size(), 2u);
  for (const auto& b : busy) EXPECT_EQ(b.value("kind", ""), "busy") << b.dump();
  for (const auto& b : busy) EXPECT_NE(b.value("error", "").find("busy: 3 requests of this client are already waiting"), std::string::npos) << b.dump();
  cell.service->client_closed(a);
  EXPECT_EQ(c.finals(6).size(), 6u);
}

// A live watcher keeps getting events after any number of short watch sessions (the list was
// capped at 64 and never pruned, so the 65th pushed the live one out).
TEST(ServiceBounds, WatchersOfClosedClientsArePruned) {
  Cell cell("watchers");
  Client live;
  service::Peer watcher = unix_peer(65534, false, 1);
  cell.service->handle(R"({"cmd": "watch"})", watcher, live.responder());
  for (std::uint64_t i = 0; i < 300; ++i) {
    Client brief;
    service::Peer p = unix_peer(65534, false, 100 + i);
    cell.service->handle(R"({"cmd": "watch"})", p, brief.responder());
    cell.service->client_closed(p);
    const auto end = brief.finals(1);
    ASSERT_EQ(end.size(), 1u);
    EXPECT_FALSE(end[0].value("watching", true));
  }
  Client starter;
  service::Peer root = unix_peer(0, true, 2);
  cell.service->handle(R"({"cmd": "calibrate"})", root, starter.responder());  // fails at once: no mask
  ASSERT_EQ(starter.finals(1).size(), 1u);
  EXPECT_TRUE(live.wait_for_line([](const json& j) { return j.is_object() && j.value("stage", "") == "done"; }))
      << "the live watcher got no event";
}

// Exports one peer may write: at most storage.export_max_files_per_peer files and
// export_max_bytes_per_peer bytes still in exports/; exports/ as a whole at most
// exports_max_bytes. Replacing one's own file and removing files free the quota.
TEST(ServiceBounds, ExportsArePerPeerAndAsAWholeBounded) {
  auto grab = [](Cell& cell, service::Peer& peer, const std::string& name) {
    Client c;
    cell.service->handle(json{{"cmd", "grab"}, {"overlay", name}}.dump(), peer, c.responder());
    return c.finals(1).at(0);
  };
  std::uintmax_t size = 0;
  {
    Cell probe("export_probe");
    service::Peer root = unix_peer(0, true, 1);
    ASSERT_TRUE(grab(probe, root, "probe.png").contains("overlay"));
    size = fs::file_size(probe.dir / "state" / "exports" / "probe.png");
  }
  Cell cell("exports", [&](service::Config& c) {
    c.exports.max_files_per_peer = 3;
    c.exports.max_bytes = static_cast<std::int64_t>(5 * size + size / 2);
  });
  service::Peer alice = unix_peer(1000, false, 1), bob = unix_peer(1001, false, 2);
  for (const char* n : {"a.png", "b.png", "c.png"}) EXPECT_TRUE(grab(cell, alice, n).contains("overlay")) << n;
  const json refused = grab(cell, alice, "d.png");
  EXPECT_NE(refused.value("overlay_error", "").find("the exports of uid 1000 would pass storage.export_max_files_per_peer = 3"), std::string::npos)
      << refused.dump();
  EXPECT_FALSE(fs::exists(cell.dir / "state" / "exports" / "d.png"));
  EXPECT_TRUE(grab(cell, alice, "a.png").contains("overlay"));  // its own file, replaced
  for (const char* n : {"e.png", "f.png"}) EXPECT_TRUE(grab(cell, bob, n).contains("overlay")) << n;
  const json full = grab(cell, bob, "g.png");
  EXPECT_NE(full.value("overlay_error", "").find("exports/ would pass storage.exports_max_bytes"), std::string::npos) << full.dump();
  fs::remove(cell.dir / "state" / "exports" / "b.png");  // the operator clears some
  EXPECT_TRUE(grab(cell, alice, "d.png").contains("overlay"));
}

TEST(LogLimiter, RepeatedLinesFromOneSourceAreSummarised) {
  auto now = std::chrono::steady_clock::time_point{} + std::chrono::hours(1);
  std::vector<std::string> written;
  service::LogLimiter log(service::LogLimits{3, 5, std::chrono::milliseconds(1000), 4},
                          [&](service::LogLimiter::Level, const std::string& l) { written.push_back(l); }, [&] { return now; });
  for (int i = 0; i < 1000; ++i) log.log(service::LogLimiter::Level::kWarn, "tcp 127.0.0.1", "junk " + std::to_string(i));
  log.log(service::LogLimiter::Level::kWarn, "uid 0", "root's line");
  EXPECT_EQ(written, (std::vector<std::string>{"junk 0", "junk 1", "junk 2", "root's line"}));
  log.flush();  // the window has not ended
  EXPECT_EQ(written.size(), 4u);
  now += std::chrono::milliseconds(1001);
  log.flush();
  ASSERT_EQ(written.size(), 5u);
  EXPECT_EQ(written[4], "control: 997 similar lines from tcp 127.0.0.1 suppressed in the last 1 s (the last: junk 999)");
  // Many sources: each its share, all together at most `total` a window, the rest summarised.
  written.clear();
  for (int s = 0; s < 100; ++s) log.log(service::LogLimiter::Level::kInfo, "tcp 10.0.0." + std::to_string(s), "hello");
  EXPECT_EQ(written.size(), 5u);
  now += std::chrono::milliseconds(1001);
  log.flush();
  bool summary = false;
  for (const auto& l : written) summary |= l.find("similar lines from all sources suppressed") != std::string::npos;
  EXPECT_TRUE(summary) << ::testing::PrintToString(written);
}

// ---- Class 10: what --check-config refuses -----------------------------------------------------

TEST(ControlConfig, PathsAndThePrincipalPointAreChecked) {
  const std::string camera = "[camera]\nwidth_px = 640\nheight_px = 480\nfocal_length_px = 500\n";
  const std::string rest = "[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";
  struct Case {
    std::string text;
    std::string expected;  // empty: valid
  };
  const std::string long_name(120, 's');
  const std::vector<Case> cases = {
      {camera + rest + "[control]\nsocket = \"\"\n", "control.socket = \"\": must not be empty (leave the key out for the default)"},
      {camera + rest + "[storage]\nstate_dir = \"\"\n", "storage.state_dir = \"\": must not be empty"},
      {camera + rest + "[control]\nsocket = \"/run/" + long_name + "\"\n",
       "control.socket = \"/run/" + long_name + "\": is 125 bytes long: a Unix socket path holds at most 107"},
      {camera + rest + "[robot]\ncan_socket = \"/run/" + long_name + "\"\n", "robot.can_socket = \"/run/" + long_name + "\": is 125 bytes long"},
      {camera + "principal_point_px = [700, 240]\n" + rest,
       "camera.principal_point_px = [700, 240]: must lie inside the image (x in [0, 639], y in [0, 479] for camera.width_px = 640, "
       "camera.height_px = 480)"},
      {camera + "principal_point_px = [320, -1]\n" + rest, "camera.principal_point_px = [320, -1]: must lie inside the image"},
      {camera + "principal_point_px = [0, 0]\n" + rest, ""},  // a corner, given: kept, not replaced by the centre
      {camera + rest + "[control]\nidle_timeout_ms = 10\n", "control.idle_timeout_ms = 10: must be 0 (never) or at least 1000"},
      {camera + rest + "[storage]\nexport_max_files_per_peer = 0\n", "storage.export_max_files_per_peer = 0: must be in [1, 100000]"},
      {camera + rest + "[control]\nlog_lines_per_source = 0\n", "control.log_lines_per_source = 0: must be in [1, 100000]"},
      {camera + rest + "[control]\nlog_lines_per_source = 20\nlog_lines_total = 200\n", ""},
  };
  for (const auto& c : cases) {
    try {
      const service::Config cfg = service::parse_config(c.text, "dir/h.toml");
      EXPECT_TRUE(c.expected.empty()) << c.text << "was accepted; expected: " << c.expected;
      if (c.text.find("[0, 0]") != std::string::npos) {
        EXPECT_TRUE(cfg.camera.principal_point_px.isZero());
      }
      if (c.text.find("log_lines_total = 200") != std::string::npos) {
        EXPECT_EQ(cfg.control.log_lines_per_source, 20);
        EXPECT_EQ(cfg.control.log_lines_total, 200);
      }
    } catch (const service::ConfigError& e) {
      EXPECT_FALSE(c.expected.empty()) << c.text << "was refused: " << e.what();
      EXPECT_NE(std::string(e.what()).find("dir/h.toml: " + c.expected), std::string::npos) << "message: " << e.what() << "\nexpected: " << c.expected;
    }
  }
  // What the paths name on this machine: a regular file as the socket (never removed), a file as
  // the state directory.
  const fs::path dir = fresh_dir("paths");
  io::write_file_atomic(dir / "precious", "an operator's file\n");
  const std::string base = camera + rest;
  io::write_file_atomic(dir / "h.toml", base + "[control]\nsocket = \"precious\"\n");
  try {
    (void)service::load_config(dir / "h.toml");
    ADD_FAILURE() << "a regular file as control.socket was accepted";
  } catch (const service::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("control.socket = \"" + (dir / "precious").string() + "\": exists and is a regular file, not a socket"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(io::read_file(dir / "precious"), "an operator's file\n");
  io::write_file_atomic(dir / "h.toml", base + "[storage]\nstate_dir = \"precious\"\n[control]\nsocket = \"c.sock\"\n");
  try {
    (void)service::load_config(dir / "h.toml");
    ADD_FAILURE() << "a regular file as storage.state_dir was accepted";
  } catch (const service::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("storage.state_dir = \"" + (dir / "precious").string() + "\": exists and is not a directory"), std::string::npos)
        << e.what();
  }
  fs::remove_all(dir);
}

// Issue 13: the last check (state_dir/checks.jsonl) in status and the STATUS line; a corrupt
// history is reported by name and line, never fatal; verify needs a stored result and the
// permission to move.
TEST(ServiceCheck, LastCheckAndHistoryErrorsAreReported) {
  const fs::path dir = fresh_dir("check_history");
  fs::create_directories(dir / "keep");
  const std::string line =
      R"({"format": "handeye-check/1", "time_utc": "2026-12-15T05:03:01Z", "result": "20261215T050257Z", "outcome": "holds", )"
      R"("message": "holds: ...", "views": 4, "points": 252, "rms_px": 0.07, "expected_rms_px": 0.06})" "\n";
  {
    Cell cell("check_status", [&](service::Config& c) {
      fs::create_directories(c.state_dir);
      std::ofstream(c.state_dir / "checks.jsonl") << line;
    });
    Replies replies;
    service::Peer peer = unix_peer(0, true);
    cell.service->handle(R"({"cmd": "status"})", peer, replies.responder());
    const json st = replies.final_line(1);
    ASSERT_TRUE(st.contains("last_check")) << st.dump();
    EXPECT_EQ(st["last_check"]["outcome"], "holds");
    EXPECT_EQ(st["last_check"]["views"], 4);
    EXPECT_FALSE(st.contains("check_history_error")) << st.dump();
    EXPECT_NE(cell.service->status_line().find("; last check 2026-12-15T05:03:01Z: holds (0.07 px RMS, 0.06 expected)"),
              std::string::npos)
        << cell.service->status_line();
    // No stored result: the error names it; nothing moved.
    Client c;
    cell.service->handle(R"({"cmd": "verify"})", peer, c.responder());
    const auto f = c.finals(1);
    ASSERT_EQ(f.size(), 1u);
    EXPECT_EQ(f[0]["ok"], false);
    EXPECT_EQ(f[0].value("kind", ""), "not_found") << f[0].dump();
    EXPECT_NE(f[0]["error"].get<std::string>().find("no calibration result stored yet"), std::string::npos) << f[0].dump();
    EXPECT_NE(f[0]["error"].get<std::string>().find("result.json"), std::string::npos) << f[0].dump();
    EXPECT_EQ(cell.robot->moves(), 0u);
    // Bad views and a peer that may not move are refused at the request.
    Replies r2;
    cell.service->handle(R"({"cmd": "verify", "views": 0})", peer, r2.responder());
    EXPECT_EQ(r2.final_line(1).value("kind", ""), "bad_request");
    EXPECT_NE(r2.final_line(1)["error"].get<std::string>().find("\"views\" must be an integer from 1 to 20"), std::string::npos);
    service::Peer nobody = unix_peer(1000, false);
    cell.service->handle(R"({"cmd": "verify"})", nobody, r2.responder());
    EXPECT_NE(r2.final_line(2)["error"].get<std::string>().find("verify: not permitted"), std::string::npos);
  }
  {
    Cell cell("check_corrupt", [&](service::Config& c) {
      fs::create_directories(c.state_dir);
      std::ofstream(c.state_dir / "checks.jsonl") << line << "{\"format\": \"handeye-check/1\", \"outcome\": 7}\n";
    });
    Replies replies;
    service::Peer peer = unix_peer(0, true);
    cell.service->handle(R"({"cmd": "status"})", peer, replies.responder());
    const json st = replies.final_line(1);
    ASSERT_TRUE(st.contains("check_history_error")) << st.dump();
    EXPECT_NE(st["check_history_error"].get<std::string>().find("checks.jsonl: line 2"), std::string::npos) << st.dump();
    EXPECT_NE(cell.service->status_line().find("check history unreadable"), std::string::npos) << cell.service->status_line();
  }
  fs::remove_all(dir);
}

// Issue 16: procedure.plan = "adaptive" reaches the procedure through the plan options, and auto
// (the default) is the adaptive plan; fixed, translations and tilted are the fixed plans, fixed
// and auto with the kind following the mask; anything else is refused by name.
TEST(ProcedureConfig, PlanAdaptiveIsParsedAndUnknownPlansRefused) {
  const std::string base = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n"
                           "[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";
  const auto plan_of = [&](const std::string& plan) {
    return service::parse_config(base + "[procedure]\nplan = \"" + plan + "\"\n", "h.toml").procedure;
  };
  EXPECT_TRUE(service::parse_config(base, "h.toml").procedure.plan.adaptive) << "the default is auto: adaptive";
  for (const char* adaptive_plan : {"adaptive", "auto"}) {
    const auto adaptive = plan_of(adaptive_plan);
    EXPECT_TRUE(adaptive.plan.adaptive) << adaptive_plan;
    EXPECT_FALSE(adaptive.force_plan_kind) << adaptive_plan << ": the seed views' kind follows the mask";
  }
  for (const char* fixed : {"fixed", "translations", "tilted"}) {
    const auto p = plan_of(fixed);
    EXPECT_FALSE(p.plan.adaptive) << fixed;
    EXPECT_EQ(p.force_plan_kind, std::string(fixed) != "fixed") << fixed;
  }
  EXPECT_EQ(plan_of("tilted").plan.kind, core::PlanOptions::Kind::kTilted);
  try {
    (void)plan_of("greedy");
    ADD_FAILURE() << "an unknown plan was accepted";
  } catch (const service::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("procedure.plan"), std::string::npos) << e.what();
  }
}

// The command table (daemon/service/src/commands/table.cpp): an unknown command is answered with
// every name the table holds, and each of those names is served (answered, or refused for its
// permission), never "unknown".
TEST(ServiceCommands, AnUnknownCommandListsTheTableAndEveryListedNameIsServed) {
  std::vector<std::unique_ptr<Client>> clients;  // outlive the service: a watch keeps its responder
  Cell cell("commands");
  service::Peer nobody = unix_peer(65534, false, 7);
  Replies replies;
  cell.service->handle(R"({"cmd": "calibrat"})", nobody, replies.responder());
  const std::string e = replies.final_line(1).value("error", std::string());
  EXPECT_EQ(replies.final_line(1).value("kind", std::string()), "bad_request");
  const std::string head = "unknown cmd \"calibrat\" (";
  ASSERT_EQ(e.rfind(head, 0), 0u) << e;
  ASSERT_EQ(e.back(), ')') << e;
  std::vector<std::string> names;
  std::stringstream list(e.substr(head.size(), e.size() - head.size() - 1));
  for (std::string n; std::getline(list, n, ',');) names.push_back(n.substr(n[0] == ' ' ? 1 : 0));
  const std::vector<std::string> expected{"status", "pose", "jog",    "grab",    "calibrate", "verify", "watch",
                                          "abort",  "stop", "result", "history", "export",    "auth"};
  EXPECT_EQ(names, expected) << e;
  for (const std::string& n : names) {
    Client& c = *clients.emplace_back(std::make_unique<Client>());
    cell.service->handle(json{{"cmd", n}}.dump(), nobody, c.responder());
    ASSERT_TRUE(c.wait_for_line([](const json&) { return true; })) << n;
    for (const json& l : c.lines()) EXPECT_EQ(l.value("error", std::string()).find("unknown cmd"), std::string::npos) << n << ": " << l.dump();
  }
  cell.service->client_closed(nobody);  // ends the watch
  cell.service->shutdown();
  EXPECT_EQ(cell.robot->moves(), 0u) << "the peer may not move the robot";
}

// Issue 13 item 3: the check's defaults are configuration keys, validated by name; a verify request
// without "views" takes verify.views.
TEST(VerifyConfig, KeysAreParsedValidatedAndTheDefaultViewsReachTheRequest) {
  const std::string base = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n"
                           "[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";
  const service::VerifyConfig d = service::parse_config(base, "h.toml").verify;
  EXPECT_EQ(d.views, 4);
  EXPECT_DOUBLE_EQ(d.min_separation_m, 0.01);
  EXPECT_DOUBLE_EQ(d.min_separation_deg, 3.0);
  EXPECT_DOUBLE_EQ(d.false_alarm_rate, 1e-3);
  const service::VerifyConfig v = service::parse_config(base + "[verify]\nviews = 7\nmin_separation_m = 0.02\nmin_separation_deg = 5\n"
                                                               "false_alarm_rate = 0.01\n",
                                                        "h.toml")
                                      .verify;
  EXPECT_EQ(v.views, 7);
  EXPECT_DOUBLE_EQ(v.min_separation_m, 0.02);
  EXPECT_DOUBLE_EQ(v.min_separation_deg, 5.0);
  EXPECT_DOUBLE_EQ(v.false_alarm_rate, 0.01);
  for (const auto& [text, expected] : std::vector<std::pair<std::string, std::string>>{
           {"views = 0\n", "h.toml: verify.views = 0: must be in [1, 20]"},
           {"views = 21\n", "verify.views = 21"},
           {"min_separation_m = -0.01\n", "verify.min_separation_m = -0.01"},
           {"min_separation_deg = 91\n", "verify.min_separation_deg = 91"},
           {"false_alarm_rate = 0\n", "verify.false_alarm_rate = 0"},
           {"false_alarm_rate = 0.5\n", "verify.false_alarm_rate = 0.5"},
           {"false_alarm = 0.01\n", "verify.false_alarm: unknown key"}}) {
    try {
      (void)service::parse_config(base + "[verify]\n" + text, "h.toml");
      ADD_FAILURE() << text << " was accepted";
    } catch (const service::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  }
  Client c;  // outlives the service
  Cell cell("verify_views", [](service::Config& config) { config.verify.views = 7; });
  service::Peer root = unix_peer(0, true, 3);
  cell.service->handle(R"({"cmd": "verify"})", root, c.responder());
  ASSERT_TRUE(c.wait_for_line([](const json& l) { return l.value("event", std::string()) == "accepted"; }));
  for (const json& l : c.lines()) {
    if (l.value("event", std::string()) == "accepted") {
      EXPECT_EQ(l.value("views", 0), 7) << l.dump();
    }
  }
  const auto f = c.finals(1);
  ASSERT_EQ(f.size(), 1u);
  EXPECT_NE(f[0].value("error", std::string()).find("no calibration result stored yet"), std::string::npos) << f[0].dump();
}

// Issue 13 item 2: limits.rotation reaches the planner's limits (default "free"); a restricted arm
// with the mask not taught needs the camera position the views cannot determine, given by the
// procedure.flange_t_camera_*_m keys, or the configuration is refused naming what is missing.
TEST(LimitsConfig, RotationFreedomIsParsedAndAnUnobservableSetUpRefused) {
  const std::string base = "[camera]\nwidth_px = 64\nheight_px = 48\nfocal_length_px = 50\n"
                           "[mask]\nrows = 3\ncols = 3\npitch_m = 0.02\n";
  const std::string taught = "[mask.base_T_mask]\ntranslation_m = [0.5, 0, 0]\nquaternion_xyzw = [1, 0, 0, 0]\n";
  EXPECT_EQ(service::parse_config(base, "h.toml").limits.plan.rotation, core::RotationFreedom::kFree);
  for (const auto& [text, freedom] : std::vector<std::pair<std::string, core::RotationFreedom>>{
           {"free", core::RotationFreedom::kFree}, {"none", core::RotationFreedom::kNone}, {"about_z", core::RotationFreedom::kAboutBaseZ}}) {
    const service::Config c = service::parse_config(base + taught + "[limits]\nrotation = \"" + text + "\"\n", "h.toml");
    EXPECT_EQ(c.limits.plan.rotation, freedom) << text;
  }
  const auto refusal = [&](const std::string& text) {
    try {
      (void)service::parse_config(base + text, "h.toml");
    } catch (const service::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(refusal("[limits]\nrotation = \"about_y\"\n").find("limits.rotation"), std::string::npos);
  const std::string none = refusal("[limits]\nrotation = \"none\"\n");
  EXPECT_NE(none.find("flange_T_camera.tx, ty, tz"), std::string::npos) << none;
  EXPECT_NE(none.find("procedure.flange_t_camera_x_m"), std::string::npos) << none;
  const std::string about_z = refusal("[limits]\nrotation = \"about_z\"\n");
  EXPECT_NE(about_z.find("flange_T_camera.tz"), std::string::npos) << about_z;
  EXPECT_NE(about_z.find("procedure.flange_t_camera_z_m"), std::string::npos) << about_z;
  const service::Config given =
      service::parse_config(base + "[limits]\nrotation = \"about_z\"\n[procedure]\nflange_t_camera_z_m = 0.052\n", "h.toml");
  EXPECT_FALSE(given.procedure.given_flange_translation_m[0].has_value());
  EXPECT_EQ(given.procedure.given_flange_translation_m[2], 0.052);
  EXPECT_NE(refusal("[limits]\nrotation = \"none\"\n[procedure]\nflange_t_camera_z_m = 0.052\n").find("flange_t_camera_x_m"),
            std::string::npos);
  EXPECT_NE(refusal("[procedure]\nflange_t_camera_z_m = 5\n").find("procedure.flange_t_camera_z_m"), std::string::npos);
}
