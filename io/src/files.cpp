#include "handeye/io/files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include "handeye/core/rotation.hpp"
#include "handeye/io/session.hpp"

namespace handeye::io {

namespace {
[[noreturn]] void sys_fail(const std::string& what, const std::filesystem::path& p) {
  throw std::runtime_error(what + " " + p.string() + ": " + std::strerror(errno));
}

constexpr std::string_view kTemporaryMarker = ".tmp.";
constexpr std::size_t kTemporarySuffix = 6;  // mkstemp's XXXXXX

/// Closes a descriptor on every path out (errors on that close are not interesting).
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};
}  // namespace

bool is_atomic_write_temporary(const std::filesystem::path& file) {
  // "." + target name (at least one character) + ".tmp." + six letters or digits.
  const std::string n = file.filename().string();
  if (n.size() < 1 + 1 + kTemporaryMarker.size() + kTemporarySuffix || n[0] != '.') return false;
  const std::size_t marker = n.size() - kTemporarySuffix - kTemporaryMarker.size();
  if (n.compare(marker, kTemporaryMarker.size(), kTemporaryMarker) != 0) return false;
  for (std::size_t i = n.size() - kTemporarySuffix; i < n.size(); ++i) {
    if (!std::isalnum(static_cast<unsigned char>(n[i]))) return false;
  }
  return true;
}

std::vector<std::filesystem::path> remove_stale_temporaries(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> removed;
  std::error_code ec;
  std::filesystem::directory_iterator it(dir, ec);
  if (ec) {
    if (ec == std::errc::no_such_file_or_directory) return removed;
    throw std::runtime_error("cannot list " + dir.string() + ": " + ec.message());
  }
  for (const auto& e : it) {
    if (!is_atomic_write_temporary(e.path())) continue;
    const auto st = e.symlink_status(ec);
    if (ec || std::filesystem::is_directory(st)) continue;
    if (::unlink(e.path().c_str()) != 0) {
      if (errno == ENOENT) continue;
      sys_fail("cannot remove the stale temporary file", e.path());
    }
    removed.push_back(e.path());
  }
  std::sort(removed.begin(), removed.end());
  return removed;
}

void write_file_atomic(const std::filesystem::path& path, const std::string& text) {
  const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  // The directory is opened first, so that a directory that cannot be flushed changes nothing.
  Fd dfd{::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC)};
  if (dfd.fd < 0) sys_fail("cannot open the directory of", path);
  std::string name = path.filename().string();
  name.insert(0, 1, '.');
  name.append(kTemporaryMarker);
  name.append(kTemporarySuffix, 'X');
  std::string tmpl = (dir / name).string();
  Fd fd{::mkostemp(tmpl.data(), O_CLOEXEC)};
  if (fd.fd < 0) sys_fail("cannot create a temporary file for", path);
  const std::filesystem::path tmp = tmpl;
  // Every failure before the rename: the temporary is removed, the previous file is untouched, and
  // the message names the target, the system error and what became of the temporary.
  auto fail = [&](const std::string& what) {
    const int saved = errno;
    ::close(fd.fd);
    fd.fd = -1;
    const bool removed = ::unlink(tmp.c_str()) == 0;
    throw std::runtime_error(what + " " + path.string() + ": " + std::strerror(saved) +
                             " (the previous file is unchanged; the temporary " + tmp.string() +
                             (removed ? " was removed)" : " could not be removed)"));
  };
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd.fd, text.data() + done, text.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("cannot write");
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fchmod(fd.fd, 0644) != 0) fail("cannot set the mode of");
  if (::fsync(fd.fd) != 0) fail("cannot flush to disk");
  const int closed = ::close(fd.fd);
  fd.fd = -1;
  if (closed != 0) {
    const int saved = errno;
    ::unlink(tmp.c_str());
    errno = saved;
    sys_fail("cannot close the temporary file for", path);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int saved = errno;
    ::unlink(tmp.c_str());
    errno = saved;
    sys_fail("cannot replace", path);
  }
  // The rename is durable once the directory is flushed. If that fails the new contents are in
  // place (and served) but might not survive a power cut: the caller is told.
  if (::fsync(dfd.fd) != 0) {
    throw std::runtime_error("replaced " + path.string() + " but cannot flush its directory " + dir.string() + ": " +
                             std::strerror(errno) + " (the new file may not survive a power cut)");
  }
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) sys_fail("cannot open", path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string truth_to_json(const Truth& t) {
  nlohmann::ordered_json j;
  auto pose = [](const core::Pose& p) {
    const Eigen::Vector4d q = core::matrix_to_quaternion_xyzw(p.linear());
    return nlohmann::ordered_json{{"translation_m", {p.translation().x(), p.translation().y(), p.translation().z()}},
                          {"quaternion_xyzw", {q[0], q[1], q[2], q[3]}}};
  };
  j["format"] = "handeye-truth/1";
  j["flange_T_camera"] = pose(t.flange_T_camera);
  j["base_T_mask"] = pose(t.base_T_mask);
  j["camera"]["focal_length_px"] = t.camera.focal_length_px;
  j["camera"]["principal_point_px"] = {t.camera.principal_point_px.x(), t.camera.principal_point_px.y()};
  j["pixel_noise_px"] = t.pixel_noise_px;
  return j.dump(2) + "\n";
}

Truth parse_truth(const std::string& text, const std::filesystem::path& file) {
  Truth t;
  try {
    const auto j = nlohmann::ordered_json::parse(text);
    if (j.at("format") != "handeye-truth/1") throw InputError(file.string(), "format", "expected \"handeye-truth/1\"");
    auto pose = [&](const nlohmann::ordered_json& p) {
      const auto tr = p.at("translation_m").get<std::vector<double>>();
      const auto q = p.at("quaternion_xyzw").get<std::vector<double>>();
      if (tr.size() != 3 || q.size() != 4) throw InputError(file.string(), "", "malformed pose");
      return core::pose_from_translation_quaternion({tr[0], tr[1], tr[2]}, {q[0], q[1], q[2], q[3]});
    };
    t.flange_T_camera = pose(j.at("flange_T_camera"));
    t.base_T_mask = pose(j.at("base_T_mask"));
    t.camera.focal_length_px = j.at("camera").at("focal_length_px").get<double>();
    const auto pp = j.at("camera").at("principal_point_px").get<std::vector<double>>();
    if (pp.size() != 2) throw InputError(file.string(), "camera.principal_point_px", "expected 2 numbers");
    t.camera.principal_point_px = {pp[0], pp[1]};
    t.pixel_noise_px = j.value("pixel_noise_px", 0.0);
  } catch (const nlohmann::ordered_json::exception& e) {
    throw InputError(file.string(), "", std::string("malformed truth file: ") + e.what());
  }
  return t;
}

}  // namespace handeye::io
