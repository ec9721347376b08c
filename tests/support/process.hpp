#pragma once
// A program a test starts and owns (handeyed, handeye-sim, handeyectl): forked and exec'd with its
// output (stdout and stderr) in a log file and extra environment entries, stopped (SIGTERM, then
// SIGKILL) when it goes out of scope. A test program killed outright takes it along
// (PR_SET_PDEATHSIG): a daemon left behind once held the camera of the next test.
// Every wait is bounded; the bounds are generous because a wait ends as soon as the process does.
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <thread>
#include <vector>

namespace handeye::test {

class Process {
 public:
  // How long stop() waits for the process to end after its signal before killing it.
  static constexpr std::chrono::milliseconds kStopBound{60000};

  // argv[0] is the program's path; env entries are "NAME=value".
  Process(const std::vector<std::string>& argv, const std::filesystem::path& log,
          const std::vector<std::string>& env = {}) {
    pid_ = ::fork();
    if (pid_ == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      for (const auto& e : env) ::putenv(const_cast<char*>(e.c_str()));
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;
  ~Process() { stop(); }

  [[nodiscard]] pid_t pid() const { return pid_; }

  // Sends sig and waits (at most kStopBound) for the exit; returns the exit status, -1 if the
  // process ended by a signal or had to be killed.
  int stop(int sig = SIGTERM) {
    if (pid_ <= 0) return status_;
    ::kill(pid_, sig);
    if (const auto st = wait_exit(kStopBound)) return *st;
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, nullptr, 0);
    pid_ = 0;
    return -1;
  }

  // Waits (at most timeout) for the process to exit by itself: its exit status (-1 if a signal
  // ended it), or nothing if it still runs.
  std::optional<int> wait_exit(std::chrono::milliseconds timeout) {
    const auto until = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < until) {
      int st = 0;
      if (::waitpid(pid_, &st, WNOHANG) == pid_) {
        pid_ = 0;
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
        signal_ = WIFSIGNALED(st) ? WTERMSIG(st) : 0;
        return status_;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return std::nullopt;
  }

  // The signal that ended the process (0 if it exited, or has not ended).
  [[nodiscard]] int signal() const { return signal_; }

 private:
  pid_t pid_ = -1;
  int status_ = -1;
  int signal_ = 0;
};

}  // namespace handeye::test
