// File helpers: the one safe write path (a confined directory: atomic replacement, no link
// followed, nothing outside touched), atomic replacement of a plain path, and the simulator's
// ground-truth file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "handeye/core/camera.hpp"
#include "handeye/core/pose.hpp"
#include "handeye/core/setup.hpp"

namespace handeye::io {

/// A file or directory a ConfinedDir refuses to touch (a link, not a regular file, a name that is
/// not plain); the message names the path and why.
class ConfinedPathError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Throws ConfinedPathError unless `name` is one plain path component: not empty, not "." or
/// "..", no '/' and no NUL, at most 255 bytes.
void check_plain_name(const std::string& name);

/// A directory opened once, under which everything is done by plain names relative to its file
/// descriptor: every file and directory below it is opened with O_NOFOLLOW, so no symbolic link
/// is followed anywhere below it, and nothing outside it is read, written or removed, whatever is
/// planted there. The daemon's state directory is one; every file the daemon writes goes through
/// write_file. The directory itself is opened as named (its path is configuration).
///
/// Errors are std::runtime_error (ConfinedPathError for a refused path) naming the full path and
/// the system's reason. Thread-safe: every call works on its own descriptors.
class ConfinedDir {
 public:
  enum class Kind { kNone, kFile, kDirectory, kLink, kOther };

  /// Opens the directory `path`; with `create`, makes it first (mode `mode`) if it is missing
  /// (its parent must exist).
  static ConfinedDir open(const std::filesystem::path& path, bool create = false, unsigned mode = 0750);
  ConfinedDir(ConfinedDir&& other) noexcept;
  ConfinedDir& operator=(ConfinedDir&& other) noexcept;
  ConfinedDir(const ConfinedDir&) = delete;
  ConfinedDir& operator=(const ConfinedDir&) = delete;
  ~ConfinedDir();

  /// The subdirectory `name`, never through a link; with `create`, made (mode `mode`) if missing.
  [[nodiscard]] ConfinedDir subdir(const std::string& name, bool create = false, unsigned mode = 0750) const;

  /// Replaces the file `name` atomically with `data`: a temporary `.NAME.tmp.XXXXXX` created with
  /// O_CREAT | O_EXCL | O_NOFOLLOW, written, set to `mode`, fsync, renamed over `name`, then the
  /// directory flushed. At any moment, even if the process is killed, `name` holds the previous
  /// contents or the new ones, complete. An existing `name` that is not a regular file (a link, a
  /// directory, a FIFO) is refused and left as it is. Before the rename every failure (a full
  /// disk) leaves the previous file unchanged and removes the temporary; if only the final flush
  /// of the directory fails, the new file is in place and the message says it may not survive a
  /// power cut. A process killed while writing leaves its temporary: see remove_stale_temporaries.
  void write_file(const std::string& name, std::string_view data, unsigned mode = 0640) const;

  /// The regular file `name` (read without following a link, without blocking on a FIFO), at
  /// most `max_bytes`; nullopt if there is none. Throws ConfinedPathError for a link or anything
  /// but a regular file, and for a larger file.
  [[nodiscard]] std::optional<std::string> read_file(const std::string& name, std::size_t max_bytes) const;

  /// What `name` is, without following a link.
  [[nodiscard]] Kind kind(const std::string& name) const;
  /// The size of the regular file `name`; 0 for anything else.
  [[nodiscard]] std::uint64_t file_size(const std::string& name) const;
  /// The names in the directory ("." and ".." left out), sorted; at most `max_entries`.
  [[nodiscard]] std::vector<std::string> list(std::size_t max_entries = 100000) const;
  /// Removes `name` and, for a directory, everything below it; a link is removed, never followed.
  void remove_tree(const std::string& name) const;
  /// Removes the temporaries of writes whose process was killed (is_atomic_write_temporary
  /// names, not directories) from this directory; returns their names. Only for a directory no
  /// running writer uses.
  std::vector<std::string> remove_stale_temporaries() const;

  /// The directory's permission bits, and setting them.
  [[nodiscard]] unsigned mode() const;
  void set_mode(unsigned mode) const;

  /// The path it was opened by (for messages and for what is reported to clients).
  [[nodiscard]] const std::filesystem::path& path() const { return path_; }

 private:
  ConfinedDir(int fd, std::filesystem::path path) : fd_(fd), path_(std::move(path)) {}
  int fd_ = -1;
  std::filesystem::path path_;
};

/// Writes `text` to `path` atomically (ConfinedDir::write_file in `path`'s directory, mode 0644):
/// the directory is named by the caller (a user's --output), the file itself is never followed
/// through a link. Throws std::runtime_error naming `path` and the system error.
void write_file_atomic(const std::filesystem::path& path, const std::string& text);

/// True for the name of a temporary file of write_file_atomic (`.NAME.tmp.XXXXXX`): never a
/// result, whatever it contains.
bool is_atomic_write_temporary(const std::filesystem::path& file);

/// Removes, in `dir` (not below it), the temporaries that write_file_atomic left when its process
/// was killed; returns the files removed. Only for a directory no running writer uses (a writer's
/// rename would then fail, and it would report that). A missing directory has none; throws
/// std::runtime_error naming the file or directory that cannot be listed or removed.
/// (ConfinedDir::remove_stale_temporaries on `dir`.)
std::vector<std::filesystem::path> remove_stale_temporaries(const std::filesystem::path& dir);

/// The time now, UTC, in a strftime format: "%Y%m%dT%H%M%SZ" names history entries and sessions,
/// "%Y-%m-%dT%H:%M:%SZ" is ISO 8601 (records), "%Y-%m-%d %H:%M:%S UTC" is for people.
std::string utc_now(const char* strftime_format);

/// Reads a whole file; throws std::runtime_error naming the path.
std::string read_file(const std::filesystem::path& path);

/// Ground truth of a simulated cell, "handeye-truth/1".
/// Key `setup` (absent: eye_in_hand); in eye_to_hand the mounts are written and read as
/// base_T_camera and flange_T_mask (setup.hpp), held in the two fields below.
struct Truth {
  core::Pose flange_T_camera = core::Pose::Identity();  ///< the camera's mount
  core::Pose base_T_mask = core::Pose::Identity();      ///< the mask's mount
  core::CameraModel camera;
  double pixel_noise_px = 0.0;
  core::Setup setup = core::Setup::kEyeInHand;
};
std::string truth_to_json(const Truth& truth);
Truth parse_truth(const std::string& text, const std::filesystem::path& file);

}  // namespace handeye::io
