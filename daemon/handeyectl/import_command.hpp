// handeyectl's `import` subcommand: its options on the command line and the call into
// handeye::cli::import_samples (daemon/cli). Kept apart from main.cpp so that the program's main
// only registers it.
#pragma once

#include <CLI/CLI.hpp>

#include <iosfwd>
#include <memory>

namespace handeye::ctl {

class ImportCommand {
 public:
  /// Adds `import FORMAT SRC DIR` and its options to `app`.
  explicit ImportCommand(CLI::App& app);
  ~ImportCommand();
  ImportCommand(const ImportCommand&) = delete;
  ImportCommand& operator=(const ImportCommand&) = delete;

  /// Whether the command line chose `import`.
  [[nodiscard]] bool chosen() const;
  /// Runs it; returns the exit status.
  int run(std::ostream& out, std::ostream& err);

 private:
  struct Options;
  std::unique_ptr<Options> options_;
  CLI::App* command_ = nullptr;
};

}  // namespace handeye::ctl
