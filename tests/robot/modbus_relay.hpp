// A Modbus/TCP relay on 127.0.0.1 between the driver and the simulated robot that can hold back one
// reply: the late reply of a slow controller. hold_next_reply() arms it; the next reply the unit
// sends is kept until the driver has sent its next request (which it does only once the held
// request has timed out), and is then delivered just after that request has gone on to the unit,
// so that it arrives while the driver waits for the new request's answer: the sequence that
// libmodbus reports as "Invalid data" (a reply whose transaction id is not the request's). Replies
// keep their order. One thread, a poll loop bounded by a stop flag; each new connection from the
// driver gets a new one to the unit (connections() counts them).
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

namespace handeye::test {

class HoldingRelay {
 public:
  explicit HoldingRelay(int unit_port) : unit_port_(unit_port) {
    listen_fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a = loopback(0);
    if (listen_fd_ < 0 || bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
        listen(listen_fd_, 4) != 0) {
      throw std::runtime_error("relay: cannot listen on 127.0.0.1");
    }
    socklen_t len = sizeof a;
    getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] { run(); });
  }
  ~HoldingRelay() {
    stop_ = true;
    thread_.join();
    close_pair();
    close(listen_fd_);
  }
  HoldingRelay(const HoldingRelay&) = delete;
  HoldingRelay& operator=(const HoldingRelay&) = delete;

  [[nodiscard]] int port() const { return port_; }
  void hold_next_reply() { armed_ = true; }
  /// Replies held and then delivered after the driver's next request.
  [[nodiscard]] int released_late() const { return released_; }
  /// Connections the driver opened to the relay.
  [[nodiscard]] int connections() const { return connections_; }

 private:
  static sockaddr_in loopback(int port) {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    return a;
  }
  static void send_all(int fd, const std::uint8_t* p, std::size_t n) {
    while (n > 0 && fd >= 0) {
      const ssize_t w = send(fd, p, n, MSG_NOSIGNAL);
      if (w <= 0) return;
      p += w;
      n -= static_cast<std::size_t>(w);
    }
  }
  void close_pair() {
    if (driver_fd_ >= 0) close(driver_fd_);
    if (unit_fd_ >= 0) close(unit_fd_);
    driver_fd_ = unit_fd_ = -1;
    from_unit_.clear();
    held_.clear();
  }
  void accept_driver() {
    const int fd = accept(listen_fd_, nullptr, nullptr);
    if (fd < 0) return;
    close_pair();
    driver_fd_ = fd;
    unit_fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a = loopback(unit_port_);
    if (connect(unit_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) close_pair();
    ++connections_;
  }
  // The driver's bytes go on to the unit at once; a held reply follows them to the driver.
  void from_driver() {
    std::uint8_t buf[512];
    const ssize_t n = recv(driver_fd_, buf, sizeof buf, 0);
    if (n <= 0) return close_pair();
    send_all(unit_fd_, buf, static_cast<std::size_t>(n));
    if (!held_.empty()) {
      send_all(driver_fd_, held_.data(), held_.size());
      held_.clear();
      ++released_;
    }
  }
  // The unit's bytes, cut into MBAP frames (7-byte header, length in bytes 4-5 counting the unit
  // id): the first whole frame after hold_next_reply() is kept back, and so is what follows it.
  void from_unit() {
    std::uint8_t buf[512];
    const ssize_t n = recv(unit_fd_, buf, sizeof buf, 0);
    if (n <= 0) return close_pair();
    from_unit_.insert(from_unit_.end(), buf, buf + n);
    while (from_unit_.size() >= 7) {
      const std::size_t frame = 6 + (std::size_t{from_unit_[4]} << 8 | from_unit_[5]);
      if (from_unit_.size() < frame) break;
      if (armed_.exchange(false) || !held_.empty()) {
        held_.insert(held_.end(), from_unit_.begin(), from_unit_.begin() + static_cast<long>(frame));
      } else {
        send_all(driver_fd_, from_unit_.data(), frame);
      }
      from_unit_.erase(from_unit_.begin(), from_unit_.begin() + static_cast<long>(frame));
    }
  }
  void run() {
    while (!stop_) {
      pollfd fds[3] = {{listen_fd_, POLLIN, 0}, {driver_fd_, POLLIN, 0}, {unit_fd_, POLLIN, 0}};
      if (poll(fds, 3, 20) <= 0) continue;
      if ((fds[0].revents & POLLIN) != 0) accept_driver();
      else if (driver_fd_ >= 0 && (fds[1].revents & (POLLIN | POLLHUP | POLLERR)) != 0) from_driver();
      else if (unit_fd_ >= 0 && (fds[2].revents & (POLLIN | POLLHUP | POLLERR)) != 0) from_unit();
    }
  }

  int unit_port_;
  int port_ = 0;
  int listen_fd_ = -1;
  int driver_fd_ = -1;
  int unit_fd_ = -1;
  std::vector<std::uint8_t> from_unit_;
  std::vector<std::uint8_t> held_;
  std::atomic<bool> armed_{false};
  std::atomic<bool> stop_{false};
  std::atomic<int> released_{0};
  std::atomic<int> connections_{0};
  std::thread thread_;
};

}  // namespace handeye::test
