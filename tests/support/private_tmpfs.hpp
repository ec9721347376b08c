// A small tmpfs that only the test sees: mounted on a folder inside a private mount namespace that
// a child process holds, so that a test can fill a disk without filling the machine's. The test
// (and any process of the same user it starts) reaches the mount through /proc/CHILD/root/FOLDER;
// everyone else sees the empty folder. The mount goes away with the child, which the destructor
// ends (and which the kernel ends if the test process dies first).
//
// Needs root, or unprivileged user namespaces (then the child maps the user to root in a user
// namespace of its own). When neither is available, ok() is false and error() says why.
#pragma once

#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <string>
#include <thread>

namespace handeye::test {

class PrivateTmpfs {
 public:
  /// Mounts a tmpfs with `options` (e.g. "size=1m,nr_inodes=64") on `folder`, which must exist.
  PrivateTmpfs(const std::filesystem::path& folder, const std::string& options) {
    const std::filesystem::path dir = std::filesystem::absolute(folder);
    int status[2];
    int hold[2];
    if (::pipe2(status, O_CLOEXEC) != 0) {
      error_ = std::string("pipe: ") + std::strerror(errno);
      return;
    }
    if (::pipe2(hold, O_CLOEXEC) != 0) {
      error_ = std::string("pipe: ") + std::strerror(errno);
      ::close(status[0]);
      ::close(status[1]);
      return;
    }
    const uid_t uid = ::geteuid();
    const gid_t gid = ::getegid();
    pid_ = ::fork();
    if (pid_ == 0) {
      ::close(status[0]);
      ::close(hold[1]);
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      const std::string err = enter(dir, options, uid, gid);
      const std::string msg = err.empty() ? std::string("ok") : err;
      (void)!::write(status[1], msg.data(), msg.size());
      ::close(status[1]);
      if (!err.empty()) ::_exit(1);
      char c = 0;
      while (::read(hold[0], &c, 1) < 0 && errno == EINTR) {
      }
      ::_exit(0);
    }
    ::close(status[1]);
    ::close(hold[0]);
    if (pid_ < 0) {
      error_ = std::string("fork: ") + std::strerror(errno);
      ::close(status[0]);
      ::close(hold[1]);
      return;
    }
    hold_fd_ = hold[1];
    std::string msg;
    char buf[512];
    for (;;) {
      const ssize_t n = ::read(status[0], buf, sizeof buf);
      if (n > 0) {
        msg.append(buf, static_cast<std::size_t>(n));
      } else if (n == 0 || errno != EINTR) {
        break;
      }
    }
    ::close(status[0]);
    if (msg == "ok") {
      path_ = std::filesystem::path("/proc") / std::to_string(pid_) / "root" / dir.relative_path();
    } else {
      error_ = msg.empty() ? std::string("the child holding the mount namespace ended") : msg;
      stop();
    }
  }
  ~PrivateTmpfs() { stop(); }
  PrivateTmpfs(const PrivateTmpfs&) = delete;
  PrivateTmpfs& operator=(const PrivateTmpfs&) = delete;

  [[nodiscard]] bool ok() const { return !path_.empty(); }
  [[nodiscard]] const std::string& error() const { return error_; }
  /// The mounted folder as this process reaches it.
  [[nodiscard]] const std::filesystem::path& path() const { return path_; }

  /// Ends the child (the mount goes with it); bounded.
  void stop() {
    if (hold_fd_ >= 0) {
      ::close(hold_fd_);
      hold_fd_ = -1;
    }
    if (pid_ <= 0) return;
    for (int i = 0; i < 250; ++i) {
      if (::waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        path_.clear();
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = -1;
    path_.clear();
  }

 private:
  // In the child: a mount namespace of its own (and a user namespace if needed), / made private
  // so that nothing propagates back, the tmpfs mounted. Returns what failed, or "".
  static std::string enter(const std::filesystem::path& dir, const std::string& options, uid_t uid, gid_t gid) {
    if (::unshare(CLONE_NEWNS) != 0) {
      const int first = errno;
      if (::unshare(CLONE_NEWUSER | CLONE_NEWNS) != 0) {
        return std::string("no private mount namespace: unshare(CLONE_NEWNS): ") + std::strerror(first) +
               "; unshare(CLONE_NEWUSER | CLONE_NEWNS): " + std::strerror(errno);
      }
      const std::string uid_map = "0 " + std::to_string(uid) + " 1\n";
      const std::string gid_map = "0 " + std::to_string(gid) + " 1\n";
      if (!write_proc("/proc/self/setgroups", "deny") || !write_proc("/proc/self/uid_map", uid_map) ||
          !write_proc("/proc/self/gid_map", gid_map)) {
        return std::string("cannot map the user into its namespace: ") + std::strerror(errno);
      }
    }
    if (::mount("none", "/", nullptr, MS_REC | MS_PRIVATE, nullptr) != 0) {
      return std::string("cannot make / private in the new namespace: ") + std::strerror(errno);
    }
    if (::mount("tmpfs", dir.c_str(), "tmpfs", MS_NOSUID | MS_NODEV, options.c_str()) != 0) {
      return "mount -t tmpfs -o " + options + " on " + dir.string() + ": " + std::strerror(errno);
    }
    return {};
  }
  static bool write_proc(const char* file, const std::string& text) {
    const int fd = ::open(file, O_WRONLY | O_CLOEXEC);
    if (fd < 0) return errno == ENOENT;  // no setgroups file on old kernels
    const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
    ::close(fd);
    return ok;
  }

  pid_t pid_ = -1;
  int hold_fd_ = -1;
  std::filesystem::path path_;
  std::string error_;
};

}  // namespace handeye::test
