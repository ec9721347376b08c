// The parts of Service that its source files share (service.cpp, check_command.cpp): a parsed
// request, an event, the state directory.
#pragma once

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <memory>

#include "handeye/io/files.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

struct Service::Request {
  nlohmann::ordered_json body;
};

struct Service::Event {
  nlohmann::ordered_json body;
};

// The state directory and its subdirectories, opened once at start, never through a link; every
// file the service reads or writes there goes through these (io::ConfinedDir). Directories get
// 0750 (the group reads results, nobody else anything; nobody but the service creates, renames
// or removes an entry, so nobody else can plant a link); one found more open is tightened.
struct Service::StateDirs {
  io::ConfinedDir root, history, sessions, exports;

  static io::ConfinedDir tightened(io::ConfinedDir d) {
    const unsigned mode = d.mode();
    if ((mode & 0027) != 0) {
      d.set_mode(mode & 0750);
      spdlog::warn("{}: mode {:04o} let the group write or others in: set to {:04o}", d.path().string(), mode, mode & 0750);
    }
    return d;
  }
  static std::unique_ptr<StateDirs> open(const std::filesystem::path& state_dir) {
    try {
      if (state_dir.has_parent_path()) std::filesystem::create_directories(state_dir.parent_path());
      io::ConfinedDir root = tightened(io::ConfinedDir::open(state_dir, true, 0750));
      io::ConfinedDir history = tightened(root.subdir("history", true, 0750));
      io::ConfinedDir sessions = tightened(root.subdir("sessions", true, 0750));
      io::ConfinedDir exports = tightened(root.subdir("exports", true, 0750));
      return std::make_unique<StateDirs>(StateDirs{std::move(root), std::move(history), std::move(sessions), std::move(exports)});
    } catch (const std::exception& e) {
      throw StateDirError(std::string("storage.state_dir: ") + e.what());
    }
  }
};

}  // namespace handeye::service
