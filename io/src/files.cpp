#include "handeye/io/files.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include "handeye/core/rotation.hpp"
#include "handeye/io/pose_json.hpp"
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

void check_plain_name(const std::string& name) {
  const bool plain = !name.empty() && name.size() <= 255 && name != "." && name != ".." &&
                     name.find('/') == std::string::npos && name.find('\0') == std::string::npos;
  if (!plain) throw ConfinedPathError("\"" + name + "\" is not a plain file name (one path component, no '/', not \".\" or \"..\")");
}

namespace {

ConfinedDir::Kind kind_of(mode_t m) {
  if (S_ISREG(m)) return ConfinedDir::Kind::kFile;
  if (S_ISDIR(m)) return ConfinedDir::Kind::kDirectory;
  if (S_ISLNK(m)) return ConfinedDir::Kind::kLink;
  return ConfinedDir::Kind::kOther;
}

const char* describe_kind(ConfinedDir::Kind k) {
  switch (k) {
    case ConfinedDir::Kind::kNone: return "missing";
    case ConfinedDir::Kind::kFile: return "a regular file";
    case ConfinedDir::Kind::kDirectory: return "a directory";
    case ConfinedDir::Kind::kLink: return "a symbolic link";
    case ConfinedDir::Kind::kOther: return "a special file";
  }
  return "?";
}

// Six letters or digits from the kernel's random source (a temporary's unique part).
std::string random_suffix() {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789";
  unsigned char bytes[kTemporarySuffix];
  if (::getrandom(bytes, sizeof bytes, 0) != static_cast<ssize_t>(sizeof bytes)) {
    static std::atomic<unsigned> counter{0};
    const unsigned n = counter.fetch_add(1) ^ static_cast<unsigned>(::getpid()) * 2654435761u;
    for (std::size_t i = 0; i < sizeof bytes; ++i) bytes[i] = static_cast<unsigned char>(n >> (i * 5));
  }
  std::string s(kTemporarySuffix, 'X');
  for (std::size_t i = 0; i < kTemporarySuffix; ++i) s[i] = kAlphabet[bytes[i] % (sizeof kAlphabet - 1)];
  return s;
}

}  // namespace

ConfinedDir ConfinedDir::open(const std::filesystem::path& path, bool create, unsigned mode) {
  if (create && ::mkdir(path.c_str(), static_cast<mode_t>(mode)) != 0 && errno != EEXIST) sys_fail("cannot create the directory", path);
  const int fd = ::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) sys_fail("cannot open the directory", path);
  return ConfinedDir(fd, path);
}

ConfinedDir::ConfinedDir(ConfinedDir&& other) noexcept : fd_(other.fd_), path_(std::move(other.path_)) { other.fd_ = -1; }

ConfinedDir& ConfinedDir::operator=(ConfinedDir&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = other.fd_;
    path_ = std::move(other.path_);
    other.fd_ = -1;
  }
  return *this;
}

ConfinedDir::~ConfinedDir() {
  if (fd_ >= 0) ::close(fd_);
}

ConfinedDir::Kind ConfinedDir::kind(const std::string& name) const {
  check_plain_name(name);
  struct stat st {};
  if (::fstatat(fd_, name.c_str(), &st, AT_SYMLINK_NOFOLLOW) != 0) {
    if (errno == ENOENT) return Kind::kNone;
    sys_fail("cannot inspect", path_ / name);
  }
  return kind_of(st.st_mode);
}

std::uint64_t ConfinedDir::file_size(const std::string& name) const {
  check_plain_name(name);
  struct stat st {};
  if (::fstatat(fd_, name.c_str(), &st, AT_SYMLINK_NOFOLLOW) != 0 || !S_ISREG(st.st_mode)) return 0;
  return static_cast<std::uint64_t>(st.st_size);
}

ConfinedDir ConfinedDir::subdir(const std::string& name, bool create, unsigned mode) const {
  check_plain_name(name);
  const std::filesystem::path p = path_ / name;
  if (create && ::mkdirat(fd_, name.c_str(), static_cast<mode_t>(mode)) != 0 && errno != EEXIST) sys_fail("cannot create the directory", p);
  const int fd = ::openat(fd_, name.c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  if (fd < 0) {
    const int saved = errno;
    const Kind k = saved == ENOENT ? Kind::kNone : kind(name);
    if (k != Kind::kDirectory && k != Kind::kNone) {
      throw ConfinedPathError(p.string() + " is " + describe_kind(k) + ", not a directory: it is not followed");
    }
    errno = saved;
    sys_fail("cannot open the directory", p);
  }
  return ConfinedDir(fd, p);
}

void ConfinedDir::write_file(const std::string& name, std::string_view data, unsigned mode) const {
  check_plain_name(name);
  const std::filesystem::path path = path_ / name;
  if (const Kind k = kind(name); k != Kind::kNone && k != Kind::kFile) {
    throw ConfinedPathError("cannot replace " + path.string() + ": it is " + describe_kind(k) + ", not a regular file (left as it is)");
  }
  Fd fd;
  std::string tmp;
  for (int attempt = 0; attempt < 100 && fd.fd < 0; ++attempt) {
    tmp = "." + name + std::string(kTemporaryMarker) + random_suffix();
    fd.fd = ::openat(fd_, tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
    if (fd.fd < 0 && errno != EEXIST) break;
  }
  if (fd.fd < 0) sys_fail("cannot create a temporary file for", path);
  // Every failure before the rename: the temporary is removed, the previous file is untouched, and
  // the message names the target, the system error and what became of the temporary.
  auto fail = [&](const std::string& what) {
    const int saved = errno;
    ::close(fd.fd);
    fd.fd = -1;
    const bool removed = ::unlinkat(fd_, tmp.c_str(), 0) == 0;
    throw std::runtime_error(what + " " + path.string() + ": " + std::strerror(saved) + " (the previous file is unchanged; the temporary " +
                             (path_ / tmp).string() + (removed ? " was removed)" : " could not be removed)"));
  };
  std::size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd.fd, data.data() + done, data.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      fail("cannot write");
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fchmod(fd.fd, static_cast<mode_t>(mode)) != 0) fail("cannot set the mode of");
  if (::fsync(fd.fd) != 0) fail("cannot flush to disk");
  const int closed = ::close(fd.fd);
  fd.fd = -1;
  if (closed != 0) {
    const int saved = errno;
    ::unlinkat(fd_, tmp.c_str(), 0);
    errno = saved;
    sys_fail("cannot close the temporary file for", path);
  }
  if (::renameat(fd_, tmp.c_str(), fd_, name.c_str()) != 0) {
    const int saved = errno;
    ::unlinkat(fd_, tmp.c_str(), 0);
    errno = saved;
    sys_fail("cannot replace", path);
  }
  // The rename is durable once the directory is flushed. If that fails the new contents are in
  // place (and served) but might not survive a power cut: the caller is told.
  if (::fsync(fd_) != 0) {
    throw std::runtime_error("replaced " + path.string() + " but cannot flush its directory " + path_.string() + ": " + std::strerror(errno) +
                             " (the new file may not survive a power cut)");
  }
}

std::optional<std::string> ConfinedDir::read_file(const std::string& name, std::size_t max_bytes) const {
  check_plain_name(name);
  const std::filesystem::path path = path_ / name;
  // O_NONBLOCK: a FIFO planted under the name must not hang the reader (it is refused below).
  Fd fd{::openat(fd_, name.c_str(), O_RDONLY | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC)};
  if (fd.fd < 0) {
    if (errno == ENOENT) return std::nullopt;
    if (errno == ELOOP) throw ConfinedPathError(path.string() + " is a symbolic link: it is not followed");
    sys_fail("cannot open", path);
  }
  struct stat st {};
  if (::fstat(fd.fd, &st) != 0) sys_fail("cannot inspect", path);
  if (!S_ISREG(st.st_mode)) throw ConfinedPathError(path.string() + " is " + describe_kind(kind_of(st.st_mode)) + ", not a regular file");
  if (static_cast<std::uint64_t>(st.st_size) > max_bytes) {
    throw ConfinedPathError(path.string() + " is too large (" + std::to_string(st.st_size) + " bytes; at most " + std::to_string(max_bytes) + ")");
  }
  std::string text;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd.fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) sys_fail("cannot read", path);
    if (n == 0) break;
    text.append(buf, static_cast<std::size_t>(n));
    if (text.size() > max_bytes) throw ConfinedPathError(path.string() + " is too large (more than " + std::to_string(max_bytes) + " bytes)");
  }
  return text;
}

std::vector<std::string> ConfinedDir::list(std::size_t max_entries) const {
  const int fd = ::openat(fd_, ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);  // its own position
  if (fd < 0) sys_fail("cannot list", path_);
  DIR* d = ::fdopendir(fd);
  if (d == nullptr) {
    ::close(fd);
    sys_fail("cannot list", path_);
  }
  std::vector<std::string> names;
  while (names.size() < max_entries) {
    errno = 0;
    const dirent* e = ::readdir(d);
    if (e == nullptr) break;
    const std::string n = e->d_name;
    if (n != "." && n != "..") names.push_back(n);
  }
  const int saved = errno;
  ::closedir(d);
  if (saved != 0) {
    errno = saved;
    sys_fail("cannot list", path_);
  }
  std::sort(names.begin(), names.end());
  return names;
}

void ConfinedDir::remove_tree(const std::string& name) const {
  const Kind k = kind(name);
  if (k == Kind::kNone) return;
  if (k == Kind::kDirectory) {
    const ConfinedDir sub = subdir(name);
    for (const auto& n : sub.list()) sub.remove_tree(n);
  }
  if (::unlinkat(fd_, name.c_str(), k == Kind::kDirectory ? AT_REMOVEDIR : 0) != 0 && errno != ENOENT) sys_fail("cannot remove", path_ / name);
}

std::vector<std::string> ConfinedDir::remove_stale_temporaries() const {
  std::vector<std::string> removed;
  for (const auto& n : list()) {
    if (!is_atomic_write_temporary(n) || kind(n) == Kind::kDirectory) continue;
    if (::unlinkat(fd_, n.c_str(), 0) != 0) {
      if (errno == ENOENT) continue;
      sys_fail("cannot remove the stale temporary file", path_ / n);
    }
    removed.push_back(n);
  }
  return removed;
}

unsigned ConfinedDir::mode() const {
  struct stat st {};
  if (::fstat(fd_, &st) != 0) sys_fail("cannot inspect", path_);
  return static_cast<unsigned>(st.st_mode & 07777);
}

void ConfinedDir::set_mode(unsigned mode) const {
  if (::fchmod(fd_, static_cast<mode_t>(mode)) != 0) sys_fail("cannot set the mode of", path_);
}

std::vector<std::filesystem::path> remove_stale_temporaries(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> removed;
  const int probe = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (probe < 0) {
    if (errno == ENOENT) return removed;
    sys_fail("cannot list", dir);
  }
  ::close(probe);
  for (const auto& n : ConfinedDir::open(dir).remove_stale_temporaries()) removed.push_back(dir / n);
  return removed;
}

void write_file_atomic(const std::filesystem::path& path, const std::string& text) {
  const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  // The directory is opened first, so that a directory that cannot be flushed changes nothing.
  ConfinedDir::open(dir).write_file(path.filename().string(), text, 0644);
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
  j["format"] = "handeye-truth/1";
  j["setup"] = core::to_string(t.setup);
  j[core::camera_mount_name(t.setup)] = pose_to_json(t.flange_T_camera);
  j[core::mask_mount_name(t.setup)] = pose_to_json(t.base_T_mask);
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
    auto pose = [&](const char* key) {
      try {
        return pose_from_json(j.at(key));
      } catch (const PoseJsonError& e) {
        throw InputError(file.string(), e.key().empty() ? std::string(key) : std::string(key) + "." + e.key(), e.problem());
      }
    };
    if (j.contains("setup")) {
      const auto setup = core::setup_from_string(j.at("setup").get<std::string>());
      if (!setup) throw InputError(file.string(), "setup", "expected \"eye_in_hand\" or \"eye_to_hand\"");
      t.setup = *setup;
    }
    t.flange_T_camera = pose(core::camera_mount_name(t.setup).c_str());
    t.base_T_mask = pose(core::mask_mount_name(t.setup).c_str());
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

std::string utc_now(const char* strftime_format) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char b[64];
  return std::strftime(b, sizeof b, strftime_format, &tm) > 0 ? std::string(b) : std::string();
}

}  // namespace handeye::io
