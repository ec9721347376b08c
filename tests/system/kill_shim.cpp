// A fault injector for the system tests, preloaded into handeyed (LD_PRELOAD): the process kills
// itself with SIGKILL at one point of replacing one file (io::ConfinedDir::write_file, which
// io::write_file_atomic uses too).
//
//   HANDEYE_KILL_FILE  the file (e.g. STATE/result.json)
//   HANDEYE_KILL_AT    write:   half-way through the first write to its temporary file
//                      rename:  just before the temporary is renamed over it
//                      dirsync: just after the rename, before its directory is flushed
//
// Without both variables, or for any other file, every call goes straight to the C library.
#include <dlfcn.h>
#include <signal.h>
#include <unistd.h>

#include <climits>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace {

template <typename F>
F next_function(const char* name) {
  void* p = ::dlsym(RTLD_NEXT, name);
  F f = nullptr;
  static_assert(sizeof f == sizeof p);
  std::memcpy(&f, &p, sizeof f);
  return f;
}

std::string dir_of(const std::string& p) {
  const auto pos = p.rfind('/');
  return pos == std::string::npos ? std::string(".") : pos == 0 ? std::string("/") : p.substr(0, pos);
}

std::string base_of(const std::string& p) {
  const auto pos = p.rfind('/');
  return pos == std::string::npos ? p : p.substr(pos + 1);
}

// The path with its directory resolved (symbolic links, "..") as /proc/self/fd shows it.
std::string canonical(const std::string& p) {
  char buf[PATH_MAX];
  if (::realpath(dir_of(p).c_str(), buf) == nullptr) return p;
  return std::string(buf) + "/" + base_of(p);
}

const std::string& target() {
  static const std::string t = [] {
    const char* f = std::getenv("HANDEYE_KILL_FILE");
    return f != nullptr && *f != '\0' ? canonical(f) : std::string();
  }();
  return t;
}

bool armed(const char* point) {
  const char* at = std::getenv("HANDEYE_KILL_AT");
  return at != nullptr && std::strcmp(at, point) == 0 && !target().empty();
}

std::string fd_path(int fd) {
  char link[64];
  std::snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
  char buf[PATH_MAX];
  const ssize_t n = ::readlink(link, buf, sizeof buf - 1);
  return n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
}

[[noreturn]] void die() {
  ::kill(::getpid(), SIGKILL);
  for (;;) ::pause();
}

}  // namespace

extern "C" {

ssize_t write(int fd, const void* buf, size_t count) {
  static const auto next = next_function<ssize_t (*)(int, const void*, size_t)>("write");
  if (count > 1 && armed("write")) {
    const std::string prefix = dir_of(target()) + "/." + base_of(target()) + ".tmp.";
    if (fd_path(fd).compare(0, prefix.size(), prefix) == 0) {
      (void)next(fd, buf, count / 2);
      die();
    }
  }
  return next(fd, buf, count);
}

int rename(const char* from, const char* to) noexcept {
  static const auto next = next_function<int (*)(const char*, const char*)>("rename");
  if (to != nullptr && armed("rename") && canonical(to) == target()) die();
  return next(from, to);
}

// ConfinedDir::write_file renames relative to its directory's descriptor.
int renameat(int from_dir, const char* from, int to_dir, const char* to) noexcept {
  static const auto next = next_function<int (*)(int, const char*, int, const char*)>("renameat");
  if (to != nullptr && armed("rename") && to_dir >= 0 && canonical(fd_path(to_dir) + "/" + to) == target()) die();
  return next(from_dir, from, to_dir, to);
}

int fsync(int fd) {
  static const auto next = next_function<int (*)(int)>("fsync");
  if (armed("dirsync") && fd_path(fd) == dir_of(target())) die();
  return next(fd);
}

}  // extern "C"
