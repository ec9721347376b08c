#include "can_server.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <mutex>
#include <system_error>
#include <thread>

namespace handeye::sim {

struct SimCanServer::Impl {
  SimCanConfig config;
  std::filesystem::path path;
  int listen_fd = -1;
  std::thread thread;
  std::atomic<bool> stop_flag{false};
  mutable std::mutex mutex;
  std::unique_ptr<SimCanRobot> robot;     // the current connection's arm
  std::vector<CommandRecord> earlier;     // commands of closed connections
  core::Pose pose;                        // where the arm is when no connection holds it
  MotionTotals earlier_motion;            // moves of closed connections
  int connections = 0;

  // Serves each new connection with a fresh SimCanRobot that starts at the arm's current pose.
  void run() {
    while (!stop_flag) {
      pollfd p{listen_fd, POLLIN, 0};
      if (::poll(&p, 1, 100) <= 0) continue;
      const int fd = ::accept4(listen_fd, nullptr, nullptr, SOCK_CLOEXEC);
      if (fd < 0) continue;
      std::lock_guard<std::mutex> lock(mutex);
      if (robot) {
        pose = robot->true_base_T_flange();
        auto c = robot->commands();
        earlier.insert(earlier.end(), c.begin(), c.end());
        const MotionTotals m = robot->completed_motion();
        earlier_motion.moves += m.moves;
        earlier_motion.seconds += m.seconds;
        robot->stop();
        robot.reset();
      }
      SimCanConfig c = config;
      c.initial_base_T_flange = pose;
      c.seed = config.seed + static_cast<std::uint64_t>(connections);
      robot = std::make_unique<SimCanRobot>(c, fd);
      robot->start();
      ++connections;
    }
  }
};

SimCanServer::SimCanServer(SimCanConfig config, std::filesystem::path path) : impl_(std::make_unique<Impl>()) {
  impl_->config = std::move(config);
  impl_->path = std::move(path);
  impl_->pose = impl_->config.initial_base_T_flange;
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (impl_->path.string().size() >= sizeof addr.sun_path) {
    throw std::system_error(std::make_error_code(std::errc::filename_too_long), "CAN socket " + impl_->path.string());
  }
  std::strncpy(addr.sun_path, impl_->path.c_str(), sizeof addr.sun_path - 1);
  impl_->listen_fd = ::socket(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0);
  if (impl_->listen_fd < 0) throw std::system_error(errno, std::generic_category(), "CAN socket " + impl_->path.string() + ": socket");
  std::error_code ec;
  if (std::filesystem::is_socket(impl_->path, ec)) std::filesystem::remove(impl_->path, ec);
  if (::bind(impl_->listen_fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(impl_->listen_fd, 2) != 0) {
    const int e = errno;
    ::close(impl_->listen_fd);
    throw std::system_error(e, std::generic_category(), "CAN socket " + impl_->path.string() + ": bind/listen");
  }
}

SimCanServer::~SimCanServer() {
  stop();
  if (impl_->listen_fd >= 0) ::close(impl_->listen_fd);
}

void SimCanServer::start() {
  if (impl_->thread.joinable()) return;
  impl_->thread = std::thread([this] { impl_->run(); });
}

void SimCanServer::stop() {
  impl_->stop_flag = true;
  if (impl_->thread.joinable()) impl_->thread.join();
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (impl_->robot) {
    impl_->pose = impl_->robot->true_base_T_flange();
    auto c = impl_->robot->commands();
    impl_->earlier.insert(impl_->earlier.end(), c.begin(), c.end());
    const MotionTotals m = impl_->robot->completed_motion();
    impl_->earlier_motion.moves += m.moves;
    impl_->earlier_motion.seconds += m.seconds;
    impl_->robot->stop();
    impl_->robot.reset();
  }
  std::error_code ec;
  std::filesystem::remove(impl_->path, ec);
}

core::Pose SimCanServer::true_base_T_flange() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->robot ? impl_->robot->true_base_T_flange() : impl_->pose;
}

std::optional<core::Pose> SimCanServer::resting_base_T_flange() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  if (impl_->robot) return impl_->robot->resting_base_T_flange();
  return impl_->pose;
}

MotionTotals SimCanServer::completed_motion() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  MotionTotals t = impl_->earlier_motion;
  if (impl_->robot) {
    const MotionTotals m = impl_->robot->completed_motion();
    t.moves += m.moves;
    t.seconds += m.seconds;
  }
  return t;
}

std::vector<CommandRecord> SimCanServer::commands() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  std::vector<CommandRecord> all = impl_->earlier;
  if (impl_->robot) {
    auto c = impl_->robot->commands();
    all.insert(all.end(), c.begin(), c.end());
  }
  return all;
}

int SimCanServer::connections() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->connections;
}

}  // namespace handeye::sim
