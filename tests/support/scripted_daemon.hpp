// A scripted handeyed for client tests: serves one connection on a Unix socket, reads the request
// line, then sends the script's lines gap_ms apart and closes. Bounded: gives up after 20 s
// without a client.
#pragma once

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

namespace handeye::test {

class ScriptedDaemon {
 public:
  ScriptedDaemon(const std::filesystem::path& socket, std::vector<std::string> script, int gap_ms) : path_(socket) {
    listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof a.sun_path, "%s", socket.c_str());
    ok_ = listen_fd_ >= 0 && ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 && ::listen(listen_fd_, 1) == 0;
    if (ok_) thread_ = std::thread([this, script = std::move(script), gap_ms] { serve(script, gap_ms); });
  }
  ~ScriptedDaemon() {
    if (thread_.joinable()) thread_.join();
    if (listen_fd_ >= 0) ::close(listen_fd_);
    std::filesystem::remove(path_);
  }
  [[nodiscard]] bool ok() const { return ok_; }
  [[nodiscard]] std::string request() {
    if (thread_.joinable()) thread_.join();
    return request_;
  }

 private:
  void serve(const std::vector<std::string>& script, int gap_ms) {
    pollfd p{listen_fd_, POLLIN, 0};
    if (::poll(&p, 1, 20000) != 1) return;
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (fd < 0) return;
    char c = 0;
    while (request_.size() < 4096 && ::recv(fd, &c, 1, 0) == 1 && c != '\n') request_.push_back(c);
    for (const auto& line : script) {
      std::this_thread::sleep_for(std::chrono::milliseconds(gap_ms));
      const std::string l = line + "\n";
      if (::send(fd, l.data(), l.size(), MSG_NOSIGNAL) != static_cast<ssize_t>(l.size())) break;
    }
    ::close(fd);
  }

  std::filesystem::path path_;
  int listen_fd_ = -1;
  bool ok_ = false;
  std::string request_;
  std::thread thread_;
};

}  // namespace handeye::test
