// The service's request handling without the event loop: who may do what (Unix socket
// credentials, the TCP token), and the control configuration keys behind it.
#include "handeye/service/service.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <condition_variable>
#include <fstream>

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
  explicit Cell(const std::string& name) : dir(fresh_dir(name)) {
    auto r = std::make_unique<fake::Robot>();
    robot = r.get();
    auto c = std::make_unique<fake::Camera>(64, 48);
    camera = c.get();
    service = std::make_unique<service::Service>(fake::config(dir / "state", kToken), std::move(r), std::move(c),
                                                 fake::no_mask_detector());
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

service::Peer unix_peer(int uid, bool may_move) {
  service::Peer p;
  p.uid = uid;
  p.gid = uid;
  p.may_move = may_move;
  return p;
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
    EXPECT_NE(r.value("error", std::string()).find("not authenticated"), std::string::npos) << req << " -> " << r.dump();
    EXPECT_EQ(r.size(), 2u) << "an error line and nothing else: " << r.dump();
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
  EXPECT_NE(auth.value("error", std::string()).find("credentials decide"), std::string::npos) << auth.dump();
  EXPECT_FALSE(peer.may_move);
  cell.service->handle(kJog, peer, replies.responder());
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
  EXPECT_NE(e.find("jog: speed_m_s: speed 0.0005 m/s is below the speed resolution of the robot link, 0.001 m/s"), std::string::npos) << e;
  EXPECT_NE(e.find("holding register 136"), std::string::npos) << e;
  cell.service->handle(R"({"cmd": "jog", "translation_m": [0.01, 0, 0], "speed_m_s": 0.002})", peer, replies.responder());
  EXPECT_EQ(replies.final_line(2).value("ok", false), true);
  cell.service->shutdown();
  EXPECT_EQ(cell.robot->moves(), 1u);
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
