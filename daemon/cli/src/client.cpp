#include "handeye/cli/client.hpp"

#include <netdb.h>
#include <poll.h>
#include <signal.h>
#include <fcntl.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <ostream>
#include <sstream>

#include "handeye/cli/commands.hpp"
#include "handeye/core/rotation.hpp"
#include "handeye/io/files.hpp"
#include "handeye/io/pose_json.hpp"
#include "handeye/io/session.hpp"

namespace handeye::cli {

using json = nlohmann::json;

namespace {

// Connects to the Unix socket; -1 with a message on err.
int connect_unix(const std::filesystem::path& socket_path, std::ostream& err, int& status) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    err << "handeyectl: socket: " << std::strerror(errno) << "\n";
    return -1;
  }
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string path = socket_path.string();
  if (path.size() >= sizeof addr.sun_path) {
    err << "handeyectl: socket path too long: " << path << "\n";
    ::close(fd);
    status = 64;
    return -1;
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    err << "handeyectl: cannot reach handeyed at " << path << ": " << std::strerror(errno)
        << " (is the service running? --socket sets the path)\n";
    ::close(fd);
    return -1;
  }
  return fd;
}

// Connects to HOST:PORT ([V6]:PORT); -1 with a message on err.
int connect_tcp(const std::string& target, std::ostream& err, int& status) {
  std::string host, port;
  if (!target.empty() && target.front() == '[') {
    const auto close = target.find("]:");
    if (close != std::string::npos) {
      host = target.substr(1, close - 1);
      port = target.substr(close + 2);
    }
  } else if (const auto colon = target.rfind(':'); colon != std::string::npos) {
    host = target.substr(0, colon);
    port = target.substr(colon + 1);
  }
  if (host.empty() || port.empty() || port.find_first_not_of("0123456789") != std::string::npos) {
    err << "handeyectl: --tcp " << target << ": expected HOST:PORT (or [IPV6]:PORT)\n";
    status = 64;
    return -1;
  }
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_NUMERICSERV;
  addrinfo* res = nullptr;
  if (const int rc = ::getaddrinfo(host.c_str(), port.c_str(), &hints, &res); rc != 0) {
    err << "handeyectl: --tcp " << target << ": " << ::gai_strerror(rc) << "\n";
    return -1;
  }
  int fd = -1;
  std::string why = "no address";
  for (addrinfo* a = res; a && fd < 0; a = a->ai_next) {
    fd = ::socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0) {
      why = std::strerror(errno);
      continue;
    }
    if (::connect(fd, a->ai_addr, a->ai_addrlen) != 0) {
      why = std::strerror(errno);
      ::close(fd);
      fd = -1;
    }
  }
  ::freeaddrinfo(res);
  if (fd < 0) err << "handeyectl: cannot reach handeyed at " << target << ": " << why << " (is control.tcp_port set?)\n";
  return fd;
}

bool send_line(int fd, const std::string& json_line) {
  const std::string line = json_line + "\n";
  return ::send(fd, line.data(), line.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(line.size());
}

// While it lives, SIGINT and SIGTERM become a byte on a pipe that read_answer polls, instead of
// ending the process: the request they interrupt is aborted first.
int g_interrupt_pipe[2] = {-1, -1};
volatile sig_atomic_t g_signal = 0;
extern "C" void on_interrupt(int sig) {
  g_signal = sig;
  const char c = 1;
  (void)!::write(g_interrupt_pipe[1], &c, 1);
}
class InterruptPipe {
 public:
  explicit InterruptPipe(bool wanted) {
    if (!wanted || ::pipe2(g_interrupt_pipe, O_CLOEXEC | O_NONBLOCK) != 0) return;
    struct sigaction sa {};
    sa.sa_handler = on_interrupt;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGINT, &sa, &old_int_);
    ::sigaction(SIGTERM, &sa, &old_term_);
    active_ = true;
  }
  ~InterruptPipe() {
    if (!active_) return;
    ::sigaction(SIGINT, &old_int_, nullptr);
    ::sigaction(SIGTERM, &old_term_, nullptr);
    ::close(g_interrupt_pipe[0]);
    ::close(g_interrupt_pipe[1]);
    g_interrupt_pipe[0] = g_interrupt_pipe[1] = -1;
  }
  InterruptPipe(const InterruptPipe&) = delete;
  InterruptPipe& operator=(const InterruptPipe&) = delete;
  [[nodiscard]] int fd() const { return active_ ? g_interrupt_pipe[0] : -1; }

 private:
  bool active_ = false;
  struct sigaction old_int_ {};
  struct sigaction old_term_ {};
};

constexpr std::chrono::milliseconds kAbortAnswerTimeout{10000};

// The exit status a final line gives: 0 for "ok", else by its "kind" (exit_status_of); 1 for a
// failed line naming no kind this build knows.
int exit_status_of_answer(const json& j) {
  if (!j.is_object()) return kExitFailed;
  if (j.value("ok", false)) return kExitOk;
  const auto kind = j.contains("kind") && j["kind"].is_string() ? wire::error_kind_from_string(j["kind"].get<std::string>()) : std::nullopt;
  return kind ? exit_status_of(*kind) : kExitFailed;
}

// Reads the lines of one request until its final line; returns its exit status (above), or 69. With an
// interrupt pipe: a signal sends an abort on the connection, then both final lines (the
// request's and the abort's) are awaited and 128 + the signal is returned.
int read_answer(int fd, std::string& buf, std::chrono::milliseconds timeout, const std::function<void(const std::string&)>& on_line,
                std::ostream& err, int interrupt_fd = -1, bool until_accepted = false) {
  int finals_due = 1;
  int interrupted_by = 0;
  for (;;) {
    std::size_t pos;
    while ((pos = buf.find('\n')) != std::string::npos) {
      const std::string l = buf.substr(0, pos);
      buf.erase(0, pos + 1);
      on_line(l);
      json j = json::parse(l, nullptr, false);
      const std::string ev = j.is_object() ? j.value("event", std::string()) : std::string();
      if (ev == "accepted" && until_accepted && interrupted_by == 0) return 0;
      if (ev == "accepted" || ev == "progress") continue;
      if (--finals_due > 0) continue;
      if (interrupted_by != 0) return 128 + interrupted_by;
      return exit_status_of_answer(j);
    }
    pollfd p[2] = {{fd, POLLIN, 0}, {interrupt_fd, POLLIN, 0}};
    const int r = ::poll(p, interrupt_fd >= 0 ? 2 : 1, static_cast<int>(timeout.count()));
    if (r == 0) {
      err << "handeyectl: no answer from handeyed within " << timeout.count() << " ms\n";
      return interrupted_by != 0 ? 128 + interrupted_by : kExitUnavailable;
    }
    if (r < 0) {
      if (errno == EINTR) continue;
      return kExitUnavailable;
    }
    if (interrupt_fd >= 0 && (p[1].revents & POLLIN) != 0) {
      char drain[16];
      while (::read(interrupt_fd, drain, sizeof drain) > 0) {
      }
      if (interrupted_by != 0) {
        err << "handeyectl: interrupted again: leaving without waiting (closing the connection stops what it started)\n";
        return 128 + interrupted_by;
      }
      interrupted_by = g_signal;
      err << "handeyectl: interrupted: asking handeyed to abort (again to leave at once)\n";
      if (!send_line(fd, R"({"cmd": "abort"})")) return 128 + interrupted_by;
      ++finals_due;
      timeout = kAbortAnswerTimeout;
      continue;
    }
    char chunk[4096];
    const ssize_t n = ::recv(fd, chunk, sizeof chunk, 0);
    if (n <= 0) {
      err << "handeyectl: handeyed closed the connection\n";
      return interrupted_by != 0 ? 128 + interrupted_by : kExitUnavailable;
    }
    buf.append(chunk, static_cast<std::size_t>(n));
  }
}

}  // namespace

int request(const ClientOptions& o, const std::string& request_json, const std::function<void(const std::string&)>& on_line,
            std::ostream& err) {
  std::string token;
  if (!o.tcp.empty()) {
    try {
      token = io::read_file(o.token_file);
    } catch (const std::exception& e) {
      err << "handeyectl: --token-file: " << e.what() << "\n";
      return kExitNoInput;
    }
    while (!token.empty() && (token.back() == '\n' || token.back() == '\r')) token.pop_back();
  }
  int status = kExitUnavailable;
  const int fd = o.tcp.empty() ? connect_unix(o.socket, err, status) : connect_tcp(o.tcp, err, status);
  if (fd < 0) return status;
  const std::string where = o.tcp.empty() ? o.socket.string() : o.tcp;
  std::string buf;
  if (!o.tcp.empty()) {
    std::string refusal;
    if (!send_line(fd, json{{"cmd", "auth"}, {"token", token}}.dump())) {
      err << "handeyectl: cannot send to " << where << ": " << std::strerror(errno) << "\n";
      ::close(fd);
      return kExitUnavailable;
    }
    const int auth = read_answer(fd, buf, o.timeout, [&](const std::string& l) {
      const json j = json::parse(l, nullptr, false);
      refusal = j.is_object() ? j.value("error", l) : l;
    }, err);
    if (auth != 0) {
      if (auth == kExitFailed || auth == kExitNoPermission) err << "handeyectl: handeyed at " << where << " refused the token from " << o.token_file.string() << ": " << refusal << "\n";
      ::close(fd);
      return auth == kExitFailed ? kExitNoPermission : auth;
    }
  }
  const InterruptPipe interrupts(o.abort_on_interrupt);  // from before the request is sent
  if (!send_line(fd, request_json)) {
    err << "handeyectl: cannot send to " << where << ": " << std::strerror(errno) << "\n";
    ::close(fd);
    return kExitUnavailable;
  }
  status = read_answer(fd, buf, o.timeout, on_line, err, interrupts.fd(), o.until_accepted);
  ::close(fd);
  return status;
}

std::string describe_line(const std::string& line) {
  const json j = json::parse(line, nullptr, false);
  if (!j.is_object()) return line;
  const std::string ev = j.value("event", std::string());
  std::ostringstream s;
  s << std::fixed;
  if (ev == "accepted" && j.value("watching", false)) return "watching every calibration";
  if (ev == "accepted" && j.value("check", false)) return "check of the stored result accepted (" + std::to_string(j.value("views", 0)) + " views)";
  if (ev == "done" && j.value("check", false)) {
    std::string out = j.contains("sentence") ? j.value("sentence", std::string()) : "check failed: " + j.value("error", std::string("?"));
    if (j.contains("since_previous")) out += "\nstored result: " + j.value("since_previous", std::string());
    if (j.contains("history_error")) out += "\n" + j.value("history_error", std::string());
    return out;
  }
  if (ev == "accepted") {
    return j.value("detached", false) ? "calibration accepted, detached: it goes on without this client (handeyectl watch follows it)"
                                      : "calibration accepted";
  }
  if (ev == "progress") {
    s << "[" << j.value("stage", std::string()) << "] ";
    if (j.value("views_planned", 0) > 0 && j.value("view", 0) > 0) s << "view " << j.value("view", 0) << " of " << j.value("views_planned", 0) << ": ";
    s << j.value("message", std::string());
    // The live estimate of the camera's mount, under its name (`setup`: absent from older daemons,
    // eye_in_hand); an eye-to-hand line names it.
    const core::Setup setup = core::setup_from_string(j.value("setup", std::string("eye_in_hand"))).value_or(core::Setup::kEyeInHand);
    const std::string mount = core::camera_mount_name(setup);
    if (j.contains(mount) && j.contains("stddev")) {
      const Eigen::Vector3d t = io::pose_from_json(j[mount]).translation();
      const auto& st = j["stddev"]["translation_m"];
      const auto& sr = j["stddev"]["rotation_deg"];
      s << std::setprecision(2) << " | " << (setup == core::Setup::kEyeInHand ? "" : mount + " ") << "t = (" << t[0] * 1e3 << ", " << t[1] * 1e3 << ", " << t[2] * 1e3 << ") mm +- ("
        << st[0].get<double>() * 1e3 << ", " << st[1].get<double>() * 1e3 << ", " << st[2].get<double>() * 1e3 << ") mm, rotation +- " << std::setprecision(4)
        << std::max({sr[0].get<double>(), sr[1].get<double>(), sr[2].get<double>()}) << " deg";
    }
    return s.str();
  }
  if (ev == "done") {
    if (!j.value("ok", false)) return "calibration failed: " + j.value("error", std::string("?"));
    const auto& r = j["result"];
    // The camera's mount by the result's set-up (flange_T_camera, base_T_camera in eye_to_hand).
    const auto setup = core::setup_from_string(r.value("setup", std::string("eye_in_hand")));
    const std::string mount = core::camera_mount_name(setup.value_or(core::Setup::kEyeInHand));
    const Eigen::Vector3d t = io::pose_from_json(r[mount]).translation();
    s << std::setprecision(3) << "calibration stored: " << mount << " t = (" << t[0] * 1e3 << ", " << t[1] * 1e3 << ", "
      << t[2] * 1e3 << ") mm, reprojection RMS "
      << r["reprojection_rms_px"].get<double>() << " px, " << r["views_used"].get<int>() << " views";
    return s.str();
  }
  if (!j.value("ok", true)) return "error: " + j.value("error", std::string("?"));
  if (j.contains("text")) return j["text"].get<std::string>();
  return j.dump(2);
}

int run_compare(const std::filesystem::path& result, const std::filesystem::path& truth_file, std::ostream& out,
                std::ostream& err) {
  io::StoredResult r;
  io::Truth t;
  try {
    r = io::parse_result(io::read_file(result), result.string());
    t = io::parse_truth(io::read_file(truth_file), truth_file);
  } catch (const std::exception& e) {
    err << "handeyectl compare: " << e.what() << "\n";
    return 65;
  }
  if (r.setup != t.setup) {
    err << "handeyectl compare: " << result.string() << " is " << core::to_string(r.setup) << ", " << truth_file.string() << " "
        << core::to_string(t.setup) << ": not the same cell\n";
    return 65;
  }
  try {
    const core::Pose& X = r.flange_T_camera;
    const Eigen::Vector3d sdt = r.stddev.translation_m;
    const Eigen::Vector3d sdr = r.stddev.rotation_deg;
    const Eigen::Vector3d dt = X.translation() - t.flange_T_camera.translation();
    const Eigen::Vector3d w =
        core::matrix_to_rotation_vector(X.linear() * t.flange_T_camera.linear().transpose()) * 180.0 / M_PI;
    std::ostringstream s;
    std::string title = core::camera_mount_name(r.setup);
    title.resize(23, ' ');
    s << std::fixed << title << "estimated        truth        error      3-sigma\n";
    const char* axis = "xyz";
    bool inside = true;
    for (int i = 0; i < 3; ++i) {
      const bool ok = std::abs(dt[i]) <= 3 * sdt[i];
      inside &= ok;
      s << "  t" << axis[i] << " (mm)       " << std::setprecision(3) << std::setw(12) << X.translation()[i] * 1e3
        << std::setw(13) << t.flange_T_camera.translation()[i] * 1e3 << std::setw(13) << dt[i] * 1e3 << std::setw(13)
        << 3e3 * sdt[i] << (ok ? "  ok" : "  OUTSIDE") << "\n";
    }
    for (int i = 0; i < 3; ++i) {
      const bool ok = std::abs(w[i]) <= 3 * sdr[i];
      inside &= ok;
      s << "  r" << axis[i] << " (deg)      " << std::setw(25) << " " << std::setprecision(4) << std::setw(13) << w[i]
        << std::setw(13) << 3 * sdr[i] << (ok ? "  ok" : "  OUTSIDE") << "\n";
    }
    s << "  rotation error " << std::setprecision(4) << core::rotation_error_deg(X, t.flange_T_camera)
      << " deg, translation error " << std::setprecision(3) << dt.norm() * 1e3 << " mm; truth "
      << (inside ? "within" : "NOT within") << " the result's 3-sigma\n";
    out << s.str();
    return 0;
  } catch (const std::exception& e) {
    err << "handeyectl compare: " << result.string() << ": malformed result: " << e.what() << "\n";
    return 65;
  }
}

}  // namespace handeye::cli
