// File helpers: atomic replacement, and the simulator's ground-truth file.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "handeye/core/camera.hpp"
#include "handeye/core/pose.hpp"

namespace handeye::io {

/// Writes `text` to `path` atomically: a temporary file `.NAME.tmp.XXXXXX` in the same directory,
/// fsync, rename over the target, fsync of the directory. At any moment, even if the process is
/// killed, `path` holds either the previous contents or the new ones, complete. Throws
/// std::runtime_error naming `path` and the system error: before the rename (a full disk, say) the
/// previous file is unchanged and the temporary removed; if only the final flush of the directory
/// fails, the new file is in place and the message says it may not survive a power cut. A process
/// killed while writing leaves its temporary behind: see remove_stale_temporaries.
void write_file_atomic(const std::filesystem::path& path, const std::string& text);

/// True for the name of a temporary file of write_file_atomic (`.NAME.tmp.XXXXXX`): never a
/// result, whatever it contains.
bool is_atomic_write_temporary(const std::filesystem::path& file);

/// Removes, in `dir` (not below it), the temporaries that write_file_atomic left when its process
/// was killed; returns the files removed. Only for a directory no running writer uses (a writer's
/// rename would then fail, and it would report that). A missing directory has none; throws
/// std::runtime_error naming the file or directory that cannot be listed or removed.
std::vector<std::filesystem::path> remove_stale_temporaries(const std::filesystem::path& dir);

/// Reads a whole file; throws std::runtime_error naming the path.
std::string read_file(const std::filesystem::path& path);

/// Ground truth of a simulated cell, "handeye-truth/1".
struct Truth {
  core::Pose flange_T_camera = core::Pose::Identity();
  core::Pose base_T_mask = core::Pose::Identity();
  core::CameraModel camera;
  double pixel_noise_px = 0.0;
};
std::string truth_to_json(const Truth& truth);
Truth parse_truth(const std::string& text, const std::filesystem::path& file);

}  // namespace handeye::io
