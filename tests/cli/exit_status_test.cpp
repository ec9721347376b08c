// handeyectl's exit status comes from the kind of handeyed's failed answer (wire/error_kind.hpp,
// cli exit_status_of), never from its message: the real handeyectl against a scripted daemon that
// answers with each kind, and the table itself for every kind the protocol has.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <set>
#include <string>
#include <thread>

#include "handeye/cli/commands.hpp"
#include "handeye/wire/error_kind.hpp"
#include "build_paths.hpp"
#include "scripted_daemon.hpp"

namespace {

using handeye::wire::ErrorKind;
using json = nlohmann::json;
namespace fs = std::filesystem;
namespace cli = handeye::cli;

int wait_child(pid_t pid) {
  int status = 0;
  for (int i = 0; i < 300; ++i) {
    if (::waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ::kill(pid, SIGKILL);
  ::waitpid(pid, &status, 0);
  return -1;
}

// Runs `handeyectl --socket S status` against a daemon that answers `answer`; its exit status.
int status_exit(const std::string& answer, const std::string& name) {
  const fs::path sock = fs::temp_directory_path() / ("handeye_exit_" + name + "_" + std::to_string(::getpid()) + ".sock");
  handeye::test::ScriptedDaemon daemon(sock, {answer}, 0);
  if (!daemon.ok()) return -2;
  const pid_t pid = ::fork();
  if (pid < 0) return -3;
  if (pid == 0) {
    std::freopen("/dev/null", "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    ::execl(HANDEYECTL_PATH, "handeyectl", "--socket", sock.c_str(), "status", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  const int rc = wait_child(pid);
  EXPECT_EQ(json::parse(daemon.request()).value("cmd", ""), "status");
  return rc;
}

std::string failed(ErrorKind kind, const std::string& message) {
  return json{{"ok", false}, {"kind", std::string(handeye::wire::to_string(kind))}, {"error", message}}.dump();
}

TEST(ExitStatus, HandeyectlExitsByTheAnswersKindNotItsMessage) {
  EXPECT_EQ(status_exit(json{{"ok", true}}.dump(), "ok"), 0);
  // The same message under different kinds gives each kind's status.
  const std::string message = "status: a calibration is running: not permitted";
  EXPECT_EQ(status_exit(failed(ErrorKind::kBusy, message), "busy"), 75);
  EXPECT_EQ(status_exit(failed(ErrorKind::kNotPermitted, message), "perm"), 77);
  EXPECT_EQ(status_exit(failed(ErrorKind::kBadRequest, message), "bad"), 64);
  EXPECT_EQ(status_exit(failed(ErrorKind::kNotFound, message), "nf"), 66);
  EXPECT_EQ(status_exit(failed(ErrorKind::kDegenerate, message), "deg"), 65);
  EXPECT_EQ(status_exit(failed(ErrorKind::kStorageFailed, message), "io"), 74);
  EXPECT_EQ(status_exit(failed(ErrorKind::kInternal, message), "int"), 70);
  EXPECT_EQ(status_exit(failed(ErrorKind::kRobotFailed, message), "robot"), 1);
  // No kind (an older daemon), or one this build does not know: 1.
  EXPECT_EQ(status_exit(json{{"ok", false}, {"error", "not authenticated"}}.dump(), "nokind"), 1);
  EXPECT_EQ(status_exit(json{{"ok", false}, {"kind", "from_the_future"}, {"error", "busy"}}.dump(), "newer"), 1);
}

TEST(ExitStatus, EveryKindHasAWireNameAndAStatus) {
  std::set<std::string> names;
  for (const auto& [kind, name] : handeye::wire::kErrorKindNames) {
    EXPECT_TRUE(names.insert(std::string(name)).second) << name << " twice";
    EXPECT_EQ(handeye::wire::error_kind_from_string(name), kind) << name;
    const int status = cli::exit_status_of(kind);
    EXPECT_TRUE(status == cli::kExitFailed || (status >= 64 && status <= 78)) << name << ": " << status;
  }
  EXPECT_EQ(names.size(), static_cast<std::size_t>(ErrorKind::kInternal) + 1) << "a kind without a wire name";
  EXPECT_FALSE(handeye::wire::error_kind_from_string("").has_value());
  // The cell's failures exit 1 (as before kinds existed); the daemon's refusals by their class.
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kCameraFailed), 1);
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kRefusedByLimits), 1);
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kDrifted), 1);
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kAborted), 1);
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kUnauthenticated), 77);
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kStopping), 75);
  EXPECT_EQ(cli::exit_status_of(ErrorKind::kValidationFailed), 65);
}

}  // namespace
