#include "handeye/service/server.hpp"

#include <grp.h>
#include <pwd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <utility>  // before Boost 1.74 asio with GCC 12 (std::exchange)

#include <boost/asio.hpp>
#include <spdlog/spdlog.h>

#include <deque>
#include <optional>
#include <set>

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
// control.max_request_bytes) and handed to the service; its responses are queued and written in
// order. A Next::kClose from the service (a wrong token) closes the connection once the lines
// already queued are written.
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
        peer_(std::move(peer)) {}

  void start() { read(); }
  void close() {
    boost::system::error_code ec;
    socket_.shutdown(asio::socket_base::shutdown_both, ec);
    socket_.close(ec);
  }

 private:
  void read() {
    auto self = this->shared_from_this();
    asio::async_read_until(socket_, buffer_, '\n', [this, self](boost::system::error_code ec, std::size_t n) {
      if (ec) {
        if (ec == asio::error::not_found) {
          send("{\"ok\":false,\"error\":\"request too long (control.max_request_bytes = " +
               std::to_string(service_.config().control.max_request_bytes) + ")\"}");
          finish();
        } else {
          all_.erase(self);
        }
        return;
      }
      std::string line(asio::buffers_begin(buffer_.data()), asio::buffers_begin(buffer_.data()) + static_cast<std::ptrdiff_t>(n));
      buffer_.consume(n);
      while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.pop_back();
      if (!line.empty()) {
        std::weak_ptr<Connection> weak = self;
        auto exec = socket_.get_executor();
        const Next next = service_.handle(line, peer_, [weak, exec](const std::string& out, bool) {
          asio::post(exec, [weak, out] {
            if (auto c = weak.lock()) c->send(out);
          });
        });
        if (next == Next::kClose) {
          // The service has answered (its answer is on its way to send()): close once it is written.
          closing_ = true;
          return;
        }
      }
      read();
    });
  }
  // Closes once every queued line is written.
  void finish() {
    closing_ = true;
    if (queue_.empty()) {
      close();
      all_.erase(this->shared_from_this());
    }
  }
  void send(const std::string& line) {
    const bool idle = queue_.empty();
    queue_.push_back(line + "\n");
    if (idle) write();
  }
  void write() {
    auto self = this->shared_from_this();
    asio::async_write(socket_, asio::buffer(queue_.front()), [this, self](boost::system::error_code ec, std::size_t) {
      if (ec) {
        // A pending read fails now and forgets the connection; a closing one has none pending
        // (a peer that resets right after a wrong token must not keep its slot).
        close();
        if (closing_) all_.erase(self);
        return;
      }
      queue_.pop_front();
      if (!queue_.empty()) {
        write();
      } else if (closing_) {
        close();
        all_.erase(self);
      }
    });
  }

  Socket socket_;
  Service& service_;
  Set& all_;
  asio::streambuf buffer_;
  std::deque<std::string> queue_;
  Peer peer_;
  bool closing_ = false;
};

// Accepts on `acceptor` until it is closed; at most control.max_clients connections at a time.
template <typename Protocol>
void accept_loop(typename Protocol::acceptor& acceptor, Service& service, typename Connection<Protocol>::Set& connections,
                 const std::function<Peer(typename Protocol::socket&)>& identify) {
  acceptor.async_accept([&acceptor, &service, &connections, identify](boost::system::error_code ec, typename Protocol::socket s) {
    if (ec) return;  // closed (stopping)
    const ControlConfig& cc = service.config().control;
    Peer peer = identify(s);
    if (static_cast<int>(connections.size()) >= cc.max_clients) {
      spdlog::warn("control: {} refused: too many clients (control.max_clients = {})", describe(peer), cc.max_clients);
      const std::string busy = "{\"ok\":false,\"error\":\"too many clients\"}\n";
      boost::system::error_code wec;
      asio::write(s, asio::buffer(busy), wec);
    } else {
      if (peer.transport == Peer::Transport::kTcp) spdlog::info("control: {} connected (not yet authenticated)", describe(peer));
      auto c = std::make_shared<Connection<Protocol>>(std::move(s), service, connections, std::move(peer));
      connections.insert(c);
      c->start();
    }
    accept_loop<Protocol>(acceptor, service, connections, identify);
  });
}

}  // namespace

int run_daemon(Service& service) {
  const ControlConfig& cc = service.config().control;
  asio::io_context io;
  std::error_code fec;
  std::filesystem::create_directories(cc.socket.parent_path(), fec);
  ::unlink(cc.socket.c_str());
  local::acceptor acceptor(io);
  try {
    acceptor.open(local());
    acceptor.bind(local::endpoint(cc.socket.string()));
    acceptor.listen();
  } catch (const boost::system::system_error& e) {
    spdlog::critical("control socket {}: {}", cc.socket.string(), e.what());
    return 71;
  }
  ::chmod(cc.socket.c_str(), cc.mode);
  if (!cc.group.empty()) {
    if (const struct group* g = ::getgrnam(cc.group.c_str())) {
      if (::chown(cc.socket.c_str(), static_cast<uid_t>(-1), g->gr_gid) != 0) spdlog::warn("cannot chown {}", cc.socket.string());
    } else {
      spdlog::warn("control.group \"{}\" does not exist: only root may move the robot", cc.group);
    }
  }
  // The optional TCP listener (control.tcp_port): its peers must send the token first.
  std::optional<tcp::acceptor> tcp_acceptor;
  std::string tcp_name;
  if (cc.tcp_port != 0) {
    boost::system::error_code aec;
    const auto address = asio::ip::make_address(cc.tcp_address, aec);
    const tcp::endpoint ep(address, static_cast<unsigned short>(cc.tcp_port));
    tcp_name = endpoint_name(ep);
    try {
      if (aec) throw boost::system::system_error(aec);
      tcp_acceptor.emplace(io);
      tcp_acceptor->open(ep.protocol());
      tcp_acceptor->set_option(asio::socket_base::reuse_address(true));
      tcp_acceptor->bind(ep);
      tcp_acceptor->listen();
    } catch (const boost::system::system_error& e) {
      spdlog::critical("control: tcp listener {} (control.tcp_address, control.tcp_port): {}", tcp_name, e.what());
      ::unlink(cc.socket.c_str());
      return 71;
    }
    if (!is_loopback_address(cc.tcp_address)) {
      spdlog::warn("control: tcp listener {} accepts peers from other hosts (control.tcp_allow_remote = true)", tcp_name);
    }
  }

  Connection<local>::Set connections;
  Connection<tcp>::Set tcp_connections;
  const std::string group = cc.group;
  accept_loop<local>(acceptor, service, connections, [group](local::socket& s) { return peer_of(s.native_handle(), group); });
  if (tcp_acceptor) {
    accept_loop<tcp>(*tcp_acceptor, service, tcp_connections, [](tcp::socket& s) {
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

  // READY once the robot link is up; STATUS and WATCHDOG from the main loop while healthy.
  uint64_t watchdog_us = 0;
  const bool watchdog = sd_watchdog_enabled(0, &watchdog_us) > 0;
  const auto tick = std::chrono::milliseconds(watchdog ? std::max<uint64_t>(50, watchdog_us / 3000) : 500);
  bool ready = false;
  std::string last_status;
  asio::steady_timer timer(io);
  std::function<void()> on_tick = [&] {
    const bool healthy = service.healthy();
    if (healthy && !ready) {
      ready = true;
      sd_notify(0, "READY=1");
      if (tcp_acceptor) {
        spdlog::info("ready: control socket {}, tcp {} (token from {})", cc.socket.string(), tcp_name, cc.token_file.string());
      } else {
        spdlog::info("ready: control socket {}", cc.socket.string());
      }
    }
    const std::string st = service.status_line();
    if (st != last_status) {
      sd_notifyf(0, "STATUS=%s", st.c_str());
      last_status = st;
    }
    if (watchdog && healthy) sd_notify(0, "WATCHDOG=1");
    timer.expires_after(tick);
    timer.async_wait([&](boost::system::error_code ec) {
      if (!ec) on_tick();
    });
  };
  on_tick();
  io.run();
  service.shutdown();
  ::unlink(cc.socket.c_str());
  spdlog::info("stopped");
  return 0;
}

}  // namespace handeye::service
