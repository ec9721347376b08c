#include "handeye/service/server.hpp"

#include <fcntl.h>
#include <grp.h>
#include <pwd.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <utility>  // before Boost 1.74 asio with GCC 12 (std::exchange)

#include <boost/asio.hpp>
#include <spdlog/spdlog.h>

#include <array>
#include <cstring>
#include <deque>
#include <optional>
#include <set>

#include "service_parts.hpp"  // wire::error_line

namespace handeye::service {

namespace asio = boost::asio;
using local = asio::local::stream_protocol;
using tcp = asio::ip::tcp;

namespace {

Peer peer_of(int fd, const std::string& group_name) {
  Peer p;
  ucred cred{};
  socklen_t len = sizeof cred;
  if (::getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cred, &len) != 0) return p;
  p.uid = static_cast<int>(cred.uid);
  p.gid = static_cast<int>(cred.gid);
  gid_t allowed = static_cast<gid_t>(-1);
  if (!group_name.empty()) {
    if (const struct group* g = ::getgrnam(group_name.c_str())) allowed = g->gr_gid;
  }
  if (const passwd* pw = ::getpwuid(cred.uid)) {
    int n = 64;
    std::vector<gid_t> groups(static_cast<std::size_t>(n));
    if (::getgrouplist(pw->pw_name, pw->pw_gid, groups.data(), &n) >= 0) {
      for (int i = 0; i < n; ++i) p.groups.push_back(static_cast<int>(groups[static_cast<std::size_t>(i)]));
    }
  }
  p.may_move = cred.uid == 0 || (allowed != static_cast<gid_t>(-1) &&
                                 (cred.gid == allowed || std::find(p.groups.begin(), p.groups.end(), static_cast<int>(allowed)) != p.groups.end()));
  return p;
}

std::string endpoint_name(const asio::ip::tcp::endpoint& ep) {
  const auto a = ep.address();
  return (a.is_v6() ? "[" + a.to_string() + "]" : a.to_string()) + ":" + std::to_string(ep.port());
}

// One client on either listener. Requests are read one line at a time (bounded by
// control.max_request_bytes) and handed to the service; its answers are queued (bounded by
// control.max_output_bytes: a client that does not read them is disconnected) and written in
// order. Every request line counts as pending until its final line is written.
//
// The connection ends gracefully: once it is closing (the client sent EOF, a request was too
// long, a wrong token, a deadline passed), it waits (bounded) for the final lines of the requests
// still pending and writes them, shuts down its sending side, and reads and discards what the
// client still sends until EOF (bounded), so that no reset destroys an answer in flight. EOF
// tells the service the client sent its last request (Service::client_closed). Deadlines: a TCP
// peer must authenticate within control.auth_timeout_ms of connecting; a Unix peer that may not
// move the robot is closed after control.idle_timeout_ms without a request in progress.
template <typename Protocol>
class Connection : public std::enable_shared_from_this<Connection<Protocol>> {
 public:
  using Socket = typename Protocol::socket;
  using Set = std::set<std::shared_ptr<Connection>>;

  Connection(Socket socket, Service& service, Set& all, Peer peer)
      : socket_(std::move(socket)),
        service_(service),
        all_(all),
        buffer_(service.config().control.max_request_bytes),
        peer_(std::move(peer)),
        timer_(socket_.get_executor()) {}

  void start() {
    arm_deadline();
    read();
  }
  /// At once, without waiting for anything (the daemon is stopping).
  void close() {
    boost::system::error_code ec;
    timer_.cancel();
    socket_.shutdown(asio::socket_base::shutdown_both, ec);
    socket_.close(ec);
    closed_ = true;
  }
  [[nodiscard]] const Peer& peer() const { return peer_; }
  /// Counted with the peers that may move the robot (Unix: root or the group; TCP: authenticated).
  [[nodiscard]] bool privileged() const { return peer_.transport == Peer::Transport::kTcp ? peer_.authenticated : peer_.may_move; }

 private:
  static constexpr auto kPendingLinger = std::chrono::seconds(60);  // answers still due after EOF
  static constexpr auto kDrainLinger = std::chrono::seconds(2);     // discarding input before the close
  static constexpr std::size_t kDrainBytes = 1u << 20;

  const ControlConfig& cc() const { return service_.config().control; }
  void log(LogLimiter::Level level, const std::string& line) { service_.peer_log().log(level, source_of(peer_), line); }

  void read() {
    auto self = this->shared_from_this();
    reading_ = true;
    asio::async_read_until(socket_, buffer_, '\n', [this, self](boost::system::error_code ec, std::size_t n) {
      reading_ = false;
      if (closed_) return;
      if (closing_) return discard(ec);
      if (ec == asio::error::not_found) {
        send(wire::error_line(wire::ErrorKind::kBadRequest, "request too long (control.max_request_bytes = " + std::to_string(cc().max_request_bytes) + ")"), false);
        return begin_closing("a request longer than control.max_request_bytes");
      }
      if (ec) {
        eof_ = true;
        if (ec != asio::error::eof) return close_now();  // reset: nothing more can be written
        // EOF: a last request without its newline (printf '...' | nc -N) is still a request.
        const std::string rest(asio::buffers_begin(buffer_.data()), asio::buffers_end(buffer_.data()));
        buffer_.consume(buffer_.size());
        (void)request(rest);
        return begin_closing("");
      }
      std::string line(asio::buffers_begin(buffer_.data()), asio::buffers_begin(buffer_.data()) + static_cast<std::ptrdiff_t>(n));
      buffer_.consume(n);
      if (request(line) == Next::kClose) return begin_closing("");  // a wrong token: its answer is on its way
      read();
    });
  }
  // One request line to the service; its answers come back through send().
  Next request(std::string line) {
    while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.pop_back();
    if (line.empty()) return Next::kRead;
    ++pending_;
    arm_deadline();
    std::weak_ptr<Connection> weak = this->shared_from_this();
    auto exec = socket_.get_executor();
    return service_.handle(line, peer_, [weak, exec](const std::string& out, bool last) {
      asio::post(exec, [weak, out, last] {
        if (auto c = weak.lock()) c->send(out, last);
      });
    });
  }
  // No more requests are read. Tells the service (once), then closes when nothing is due.
  void begin_closing(const std::string& why) {
    if (!why.empty()) log(LogLimiter::Level::kWarn, "control: " + describe(peer_) + ": " + why + ": connection closed");
    closing_ = true;
    tell_service();
    timer_.expires_after(kPendingLinger);
    arm_timer();
    maybe_finish();
  }
  void tell_service() {
    if (told_) return;
    told_ = true;
    service_.client_closed(peer_);
  }
  void send(const std::string& line, bool last) {
    if (closed_) return;
    if (last) --pending_;
    if (queued_bytes_ + line.size() + 1 > cc().max_output_bytes) {
      log(LogLimiter::Level::kWarn, "control: " + describe(peer_) + ": " + std::to_string(queued_bytes_) +
                                        " bytes of answers not read (control.max_output_bytes = " + std::to_string(cc().max_output_bytes) +
                                        "): disconnected");
      return close_now();
    }
    const bool idle = queue_.empty();
    queue_.push_back(line + "\n");
    queued_bytes_ += queue_.back().size();
    if (idle) write();
  }
  void write() {
    auto self = this->shared_from_this();
    asio::async_write(socket_, asio::buffer(queue_.front()), [this, self](boost::system::error_code ec, std::size_t) {
      if (closed_) return;
      if (ec) return close_now();  // the peer is gone: its slot is freed now
      queued_bytes_ -= queue_.front().size();
      queue_.pop_front();
      if (!queue_.empty()) return write();
      maybe_finish();
    });
  }
  // Closing, everything due written: shut the sending side, discard what still comes, close.
  void maybe_finish() {
    if (!closing_ || closed_ || !queue_.empty() || pending_ > 0 || finishing_) return;
    finishing_ = true;
    boost::system::error_code ec;
    socket_.shutdown(asio::socket_base::shutdown_send, ec);
    if (eof_ || ec) return close_now();
    timer_.expires_after(kDrainLinger);
    arm_timer();
    if (!reading_) discard({});
  }
  void discard(boost::system::error_code ec) {
    buffer_.consume(buffer_.size());
    if (ec || drained_ > kDrainBytes) {
      eof_ = true;
      tell_service();
      return finishing_ ? close_now() : maybe_finish();
    }
    auto self = this->shared_from_this();
    reading_ = true;
    socket_.async_read_some(asio::buffer(scratch_), [this, self](boost::system::error_code rec, std::size_t n) {
      reading_ = false;
      if (closed_) return;
      drained_ += n;
      discard(rec);
    });
  }
  void close_now() {
    if (!closed_) close();
    tell_service();
    all_.erase(this->shared_from_this());
  }
  // The deadline of a peer that has not earned an open connection: authentication for TCP, a
  // request now and then for a Unix peer that may not move the robot.
  void arm_deadline() {
    if (closing_) return;
    if (peer_.transport == Peer::Transport::kTcp) {
      if (peer_.authenticated || deadline_armed_) return;
      timer_.expires_after(cc().auth_timeout);
    } else {
      if (peer_.may_move || cc().idle_timeout.count() == 0) return;
      timer_.expires_after(cc().idle_timeout);
    }
    deadline_armed_ = true;
    arm_timer();
  }
  void arm_timer() {
    auto self = this->shared_from_this();
    timer_.async_wait([this, self](boost::system::error_code ec) {
      if (ec || closed_) return;  // cancelled or re-armed
      if (closing_) return close_now();  // the linger bound passed
      if (peer_.transport == Peer::Transport::kTcp && peer_.authenticated) return;
      if (peer_.transport == Peer::Transport::kUnix && pending_ > 0) {  // a request in progress is not idleness
        timer_.expires_after(cc().idle_timeout);
        return arm_timer();
      }
      const bool tcp = peer_.transport == Peer::Transport::kTcp;
      const std::string why = tcp ? "not authenticated within control.auth_timeout_ms = " + std::to_string(cc().auth_timeout.count())
                                  : "idle for control.idle_timeout_ms = " + std::to_string(cc().idle_timeout.count()) + " (it may not move the robot)";
      send(wire::error_line(tcp ? wire::ErrorKind::kUnauthenticated : wire::ErrorKind::kTimedOut, why + " (connection closed)"), false);
      begin_closing(why);
    });
  }

  Socket socket_;
  Service& service_;
  Set& all_;
  asio::streambuf buffer_;
  std::deque<std::string> queue_;
  std::size_t queued_bytes_ = 0;
  Peer peer_;
  asio::steady_timer timer_;
  std::array<char, 4096> scratch_{};
  std::size_t drained_ = 0;
  int pending_ = 0;        ///< requests whose final line has not been written
  bool reading_ = false;   ///< a read is outstanding
  bool eof_ = false;       ///< the client sent EOF (or its input was given up)
  bool closing_ = false;   ///< no more requests: close once nothing is due
  bool finishing_ = false; ///< the sending side is shut down
  bool closed_ = false;
  bool told_ = false;      ///< Service::client_closed was called
  bool deadline_armed_ = false;
};

std::uint64_t g_next_connection = 0;  // both listeners, on the event loop's thread

// TCP keepalive: a client whose host vanished (a pulled cable) is noticed within about 16 s.
void keep_alive(tcp::socket& s) {
  boost::system::error_code ec;
  s.set_option(asio::socket_base::keep_alive(true), ec);
  const int idle = 10, interval = 2, count = 3;
  ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_KEEPIDLE, &idle, sizeof idle);
  ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_KEEPINTVL, &interval, sizeof interval);
  ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_KEEPCNT, &count, sizeof count);
}

// Accepts on `acceptor` until it is closed. Peers that may move the robot and those that may not
// are counted apart, control.max_clients each: the others can never take the slots an operator
// needs to stop the robot.
template <typename Protocol>
void accept_loop(typename Protocol::acceptor& acceptor, Service& service, typename Connection<Protocol>::Set& connections,
                 const std::function<Peer(typename Protocol::socket&)>& identify) {
  acceptor.async_accept([&acceptor, &service, &connections, identify](boost::system::error_code ec, typename Protocol::socket s) {
    if (ec) return;  // closed (stopping)
    const ControlConfig& cc = service.config().control;
    Peer peer = identify(s);
    peer.connection = ++g_next_connection;
    const bool privileged = peer.transport == Peer::Transport::kUnix && peer.may_move;
    const auto same_class = std::count_if(connections.begin(), connections.end(), [&](const auto& c) { return c->privileged() == privileged; });
    if (same_class >= cc.max_clients) {
      service.peer_log().log(LogLimiter::Level::kWarn, source_of(peer),
                             "control: " + describe(peer) + " refused: too many clients (control.max_clients = " + std::to_string(cc.max_clients) +
                                 (privileged ? " that may move the robot)" : " that may not move the robot)"));
      const std::string busy = wire::error_line(wire::ErrorKind::kBusy, "too many clients") + "\n";
      boost::system::error_code wec;
      asio::write(s, asio::buffer(busy), wec);
      // What the client already sent is read first, so that the close is not a reset that could
      // overtake the line just written.
      s.non_blocking(true, wec);
      std::array<char, 4096> discard{};
      for (int i = 0; i < 16 && !wec; ++i) (void)s.read_some(asio::buffer(discard), wec);
      s.shutdown(asio::socket_base::shutdown_send, wec);
    } else {
      if (peer.transport == Peer::Transport::kTcp) {
        service.peer_log().log(LogLimiter::Level::kInfo, source_of(peer), "control: " + describe(peer) + " connected (not yet authenticated)");
      }
      auto c = std::make_shared<Connection<Protocol>>(std::move(s), service, connections, std::move(peer));
      connections.insert(c);
      c->start();
    }
    accept_loop<Protocol>(acceptor, service, connections, identify);
  });
}

// Removes a stale socket file at `path` (a previous daemon's) before binding; never anything else
// (check_paths refuses a configuration naming another kind of file), and never the socket of a
// daemon that still answers on it. Returns why the path cannot be used, or "".
std::string clear_socket_path(const std::filesystem::path& path) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) != 0) return "";
  if (!S_ISSOCK(st.st_mode)) return "exists and is not a socket: it is never removed";
  const int probe = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::memcpy(addr.sun_path, path.c_str(), std::min(path.string().size(), sizeof addr.sun_path - 1));
  const bool live = probe >= 0 && ::connect(probe, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0;
  if (probe >= 0) ::close(probe);
  if (live) return "another process (a running handeyed?) answers on it: not taken over";
  ::unlink(path.c_str());
  return "";
}

}  // namespace

namespace {

// The control socket, bound and listening with its mode and group; false (logged) when it cannot be.
bool listen_unix(local::acceptor& acceptor, const ControlConfig& cc) {
  std::error_code fec;
  std::filesystem::create_directories(cc.socket.parent_path(), fec);
  if (const std::string refused = clear_socket_path(cc.socket); !refused.empty()) {
    spdlog::critical("control.socket {}: {}", cc.socket.string(), refused);
    return false;
  }
  try {
    acceptor.open(local());
    acceptor.bind(local::endpoint(cc.socket.string()));
    acceptor.listen();
  } catch (const boost::system::system_error& e) {
    spdlog::critical("control socket {}: {}", cc.socket.string(), e.what());
    return false;
  }
  // Never through a link (the socket file is the daemon's own; nothing else gets its mode or group).
  if (::fchmodat(AT_FDCWD, cc.socket.c_str(), cc.mode, AT_SYMLINK_NOFOLLOW) != 0) spdlog::warn("cannot set the mode of {}", cc.socket.string());
  if (!cc.group.empty()) {
    if (const struct group* g = ::getgrnam(cc.group.c_str())) {
      if (::lchown(cc.socket.c_str(), static_cast<uid_t>(-1), g->gr_gid) != 0) spdlog::warn("cannot chown {}", cc.socket.string());
    } else {
      spdlog::warn("control.group \"{}\" does not exist: only root may move the robot", cc.group);
    }
  }
  return true;
}

// The TCP listener (control.tcp_port, not 0), listening as `name`; false (logged) when it cannot be.
bool listen_tcp(tcp::acceptor& acceptor, const ControlConfig& cc, const std::string& name) {
  boost::system::error_code aec;
  const auto address = asio::ip::make_address(cc.tcp_address, aec);
  const tcp::endpoint ep(address, static_cast<unsigned short>(cc.tcp_port));
  try {
    if (aec) throw boost::system::system_error(aec);
    acceptor.open(ep.protocol());
    acceptor.set_option(asio::socket_base::reuse_address(true));
    acceptor.bind(ep);
    acceptor.listen();
  } catch (const boost::system::system_error& e) {
    spdlog::critical("control: tcp listener {} (control.tcp_address, control.tcp_port): {}", name, e.what());
    return false;
  }
  if (!is_loopback_address(cc.tcp_address)) {
    spdlog::warn("control: tcp listener {} accepts peers from other hosts (control.tcp_allow_remote = true)", name);
  }
  return true;
}

// The systemd notify protocol from the main loop: READY once the robot link is up; STATUS when it
// changes; WATCHDOG while healthy; the peer log flushed on every tick.
class Notifier {
 public:
  Notifier(asio::io_context& io, Service& service, std::string ready_line) : timer_(io), service_(service), ready_line_(std::move(ready_line)) {
    watchdog_ = sd_watchdog_enabled(0, &watchdog_us_) > 0;
    tick_ = std::chrono::milliseconds(watchdog_ ? std::max<uint64_t>(50, watchdog_us_ / 3000) : 500);
  }
  void tick() {
    const bool healthy = service_.healthy();
    if (healthy && !ready_) {
      ready_ = true;
      sd_notify(0, "READY=1");
      spdlog::info("{}", ready_line_);
    }
    const std::string st = service_.status_line();
    if (st != last_status_) {
      sd_notifyf(0, "STATUS=%s", st.c_str());
      last_status_ = st;
    }
    if (watchdog_ && healthy) sd_notify(0, "WATCHDOG=1");
    service_.peer_log().flush();
    timer_.expires_after(tick_);
    timer_.async_wait([this](boost::system::error_code ec) {
      if (!ec) tick();
    });
  }

 private:
  asio::steady_timer timer_;
  Service& service_;
  std::string ready_line_;
  uint64_t watchdog_us_ = 0;
  bool watchdog_ = false;
  std::chrono::milliseconds tick_{500};
  bool ready_ = false;
  std::string last_status_;
};

}  // namespace

int run_daemon(Service& service) {
  const ControlConfig& cc = service.config().control;
  asio::io_context io;
  local::acceptor acceptor(io);
  if (!listen_unix(acceptor, cc)) return 71;
  // The optional TCP listener (control.tcp_port): its peers must send the token first.
  std::optional<tcp::acceptor> tcp_acceptor;
  std::string tcp_name;
  if (cc.tcp_port != 0) {
    boost::system::error_code aec;
    tcp_name = endpoint_name(tcp::endpoint(asio::ip::make_address(cc.tcp_address, aec), static_cast<unsigned short>(cc.tcp_port)));
    if (!listen_tcp(tcp_acceptor.emplace(io), cc, tcp_name)) {
      ::unlink(cc.socket.c_str());
      return 71;
    }
  }

  Connection<local>::Set connections;
  Connection<tcp>::Set tcp_connections;
  const std::string group = cc.group;
  accept_loop<local>(acceptor, service, connections, [group](local::socket& s) { return peer_of(s.native_handle(), group); });
  if (tcp_acceptor) {
    accept_loop<tcp>(*tcp_acceptor, service, tcp_connections, [](tcp::socket& s) {
      keep_alive(s);
      Peer p;
      p.transport = Peer::Transport::kTcp;
      boost::system::error_code ec;
      const auto ep = s.remote_endpoint(ec);
      p.address = ec ? std::string("unknown peer") : endpoint_name(ep);
      return p;
    });
  }

  asio::signal_set signals(io, SIGTERM, SIGINT);
  signals.async_wait([&](boost::system::error_code, int sig) {
    spdlog::info("signal {}: stopping", sig);
    sd_notify(0, "STOPPING=1\nSTATUS=stopping");
    acceptor.close();
    if (tcp_acceptor) tcp_acceptor->close();
    for (auto& c : connections) c->close();
    for (auto& c : tcp_connections) c->close();
    io.stop();
  });

  Notifier notifier(io, service,
                    tcp_acceptor ? "ready: control socket " + cc.socket.string() + ", tcp " + tcp_name + " (token from " + cc.token_file.string() + ")"
                                 : "ready: control socket " + cc.socket.string());
  notifier.tick();
  io.run();
  service.shutdown();
  ::unlink(cc.socket.c_str());
  spdlog::info("stopped");
  return 0;
}

}  // namespace handeye::service
