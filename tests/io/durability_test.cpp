// Durability of io::write_file_atomic: a writer killed with SIGKILL at random moments, and a disk
// that fills up during a write (a tmpfs of a few hundred kilobytes in a private mount namespace).
// After every fault the target holds exactly one complete version, and what the fault left behind
// is recognisably a temporary file, never a result. And confinement (io::ConfinedDir, the one path
// every file the daemon writes takes): links planted anywhere below the directory, by a member of
// the service's group say, are never followed, and nothing outside is read, written or removed.
#include <fcntl.h>
#include <sys/stat.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>
#include <map>
#include <set>
#include <thread>

#include "../support/private_tmpfs.hpp"
#include "handeye/io/files.hpp"

namespace fs = std::filesystem;
using namespace handeye;

namespace {

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("handeye_durability_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::set<std::string> entries(const fs::path& dir) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename().string());
  return names;
}

/// Version n of the file: a JSON document of about `payload.size()` bytes that names n at its
/// start and at its end (a truncated or mixed file fails to parse or to match).
std::string version_text(std::uint64_t n, const std::string& payload) {
  return "{\"write\": " + std::to_string(n) + ", \"payload\": \"" + payload + "\", \"end\": " + std::to_string(n) + "}\n";
}

std::string random_letters(std::size_t size, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> letter('a', 'z');
  std::string s(size, ' ');
  for (auto& c : s) c = static_cast<char>(letter(rng));
  return s;
}

/// Fills the file system holding `file` until a write fails; returns errno of that failure.
int fill_until_full(const fs::path& file) {
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return errno;
  const std::string chunk(4096, 'f');
  int err = 0;
  for (int i = 0; i < 1 << 20 && err == 0; ++i) {  // bounded: 4 GiB
    const ssize_t n = ::write(fd, chunk.data(), chunk.size());
    if (n < 0) err = errno;
  }
  ::close(fd);
  return err;
}

}  // namespace

TEST(Files, TemporaryNamesAreRecognisedAndStaleOnesRemoved) {
  EXPECT_TRUE(io::is_atomic_write_temporary(".result.json.tmp.AbC123"));
  EXPECT_TRUE(io::is_atomic_write_temporary("/some/dir/.r.tmp.000000"));
  EXPECT_FALSE(io::is_atomic_write_temporary("result.json"));
  EXPECT_FALSE(io::is_atomic_write_temporary(".tmp.AbC123"));           // names no target
  EXPECT_FALSE(io::is_atomic_write_temporary(".result.json.tmp.AbC12"));  // five characters
  EXPECT_FALSE(io::is_atomic_write_temporary(".result.json.tmp.AbC-23"));
  EXPECT_FALSE(io::is_atomic_write_temporary("result.json.tmp.AbC123"));  // not hidden
  EXPECT_FALSE(io::is_atomic_write_temporary(".hidden.json"));

  const fs::path dir = fresh_dir("stale");
  io::write_file_atomic(dir / "result.json", "kept");
  io::write_file_atomic(dir / ".hidden.json", "kept too");
  for (const char* n : {".result.json.tmp.aaaaaa", ".result.json.tmp.bbbbbb", ".x.tmp.cccccc"}) {
    io::write_file_atomic(dir / n, "left by a killed writer");
  }
  fs::create_directories(dir / ".folder.tmp.dddddd");  // a folder is never removed
  const auto removed = io::remove_stale_temporaries(dir);
  ASSERT_EQ(removed.size(), 3u);
  EXPECT_EQ(removed[0], dir / ".result.json.tmp.aaaaaa");
  EXPECT_EQ(entries(dir), (std::set<std::string>{".folder.tmp.dddddd", ".hidden.json", "result.json"}));
  EXPECT_EQ(io::read_file(dir / "result.json"), "kept");
  EXPECT_TRUE(io::remove_stale_temporaries(dir / "missing").empty());
  fs::remove_all(dir);
}

// A child process replaces the target again and again (distinct versions of 3 MB, each numbered);
// the parent kills it with SIGKILL at random moments spread over a few writes. After every kill
// the target parses as one complete version, the one the child last finished or the one it was
// renaming; at most one temporary is left, and remove_stale_temporaries removes exactly it.
TEST(Files, AtomicWriteKilledAtRandomMomentsLeavesOneCompleteVersion) {
  const fs::path dir = fresh_dir("sigkill");
  const fs::path target = dir / "result.json";
  const std::string payload[2] = {random_letters(3u << 20, 1), random_letters(3u << 20, 2)};
  auto text_of = [&](std::uint64_t n) { return version_text(n, payload[n % 2]); };

  // How long one write takes here, to spread the kills over a few writes.
  const auto t0 = std::chrono::steady_clock::now();
  for (std::uint64_t n = 1; n <= 3; ++n) io::write_file_atomic(target, text_of(n));
  const auto per_write_us = std::max<long long>(
      200, std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0).count() / 3);
  io::write_file_atomic(target, text_of(0));
  std::uint64_t current = 0;

  // The child's count of completed writes, and whether it has begun writing, shared with the
  // parent: each kill comes a random delay after the child began (not after the fork, which a
  // loaded machine may take long to schedule: every kill would land before the first write).
  const std::size_t shared_size = 2 * sizeof(std::atomic<std::uint64_t>);
  void* shared = ::mmap(nullptr, shared_size, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
  ASSERT_NE(shared, MAP_FAILED);
  auto* completed = new (shared) std::atomic<std::uint64_t>(0);
  auto* began = new (static_cast<std::atomic<std::uint64_t>*>(shared) + 1) std::atomic<std::uint64_t>(0);

  const std::uint32_t seed = 20240611;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<long long> delay_us(0, 3 * per_write_us);
  const int kills = 100;
  int temporaries_left = 0, renamed_in_flight = 0, before_any_write = 0;
  std::printf("seed %u, %d kills, one write of %zu bytes takes about %lld us\n", seed, kills, text_of(0).size(), per_write_us);
  for (int k = 0; k < kills; ++k) {
    completed->store(current);
    began->store(0);
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      // Bounded: if the kill never came the child ends by itself (and the check below fails).
      try {
        began->store(1);
        for (std::uint64_t n = current + 1; n <= current + 1000; ++n) {
          io::write_file_atomic(target, text_of(n));
          completed->store(n);
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "writer: %s\n", e.what());
        ::_exit(2);
      }
      ::_exit(0);
    }
    const auto began_by = std::chrono::steady_clock::now() + std::chrono::seconds(30);  // generous: it ends when the child begins
    while (began->load() == 0 && std::chrono::steady_clock::now() < began_by) std::this_thread::sleep_for(std::chrono::microseconds(50));
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us(rng)));
    ::kill(pid, SIGKILL);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "kill " << k << ": the writer was not killed";

    const std::uint64_t done = completed->load();
    const std::string text = io::read_file(target);
    const auto j = nlohmann::json::parse(text, nullptr, false);
    ASSERT_FALSE(j.is_discarded()) << "kill " << k << ": the target is not complete JSON (" << text.size() << " bytes)";
    const std::uint64_t version = j.at("write").get<std::uint64_t>();
    ASSERT_TRUE(version == done || version == done + 1)
        << "kill " << k << ": the target holds write " << version << ", the child had completed " << done;
    ASSERT_EQ(text, text_of(version)) << "kill " << k << ": write " << version << " is not intact";
    renamed_in_flight += version == done + 1;
    before_any_write += version == current;
    current = version;

    std::set<std::string> left = entries(dir);
    left.erase("result.json");
    ASSERT_LE(left.size(), 1u) << "kill " << k;
    for (const auto& n : left) EXPECT_TRUE(io::is_atomic_write_temporary(n)) << n << " is not a temporary name";
    temporaries_left += static_cast<int>(left.size());
    const auto removed = io::remove_stale_temporaries(dir);
    EXPECT_EQ(removed.size(), left.size()) << "kill " << k;
    EXPECT_EQ(entries(dir), std::set<std::string>{"result.json"}) << "kill " << k;
    EXPECT_EQ(io::read_file(target), text) << "kill " << k << ": removing temporaries touched the target";
  }
  std::printf("%d kills: %d left a temporary (killed mid-write), %d right after the rename of the write in progress, "
              "%d before the child's first write completed; last version %llu\n",
              kills, temporaries_left, renamed_in_flight, before_any_write, static_cast<unsigned long long>(current));
  // The kills did land inside writes (else this test would prove nothing).
  EXPECT_GT(temporaries_left, 0);
  ::munmap(shared, shared_size);
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// A full disk: a tmpfs of 512 KiB that only this test sees. The new version cannot be written
// (no space at all, space for part of it, no inode for the temporary): each time the error names
// the target and the system error, the previous version is intact, no temporary is left. Once
// space is freed the write succeeds.
TEST(Files, AtomicWriteOnAFullDiskKeepsThePreviousVersionAndNamesTheFile) {
  const fs::path dir = fresh_dir("full");
  test::PrivateTmpfs disk(dir, "size=512k,nr_inodes=64,mode=0755");
  if (!disk.ok()) GTEST_SKIP() << "no private tmpfs here (" << disk.error() << ")";
  const fs::path target = disk.path() / "result.json";
  const std::string v1 = version_text(1, random_letters(100'000, 3));
  const std::string v2 = version_text(2, random_letters(200'000, 4));
  io::write_file_atomic(target, v1);
  ASSERT_EQ(io::read_file(target), v1);

  auto expect_refused = [&](const std::string& what, const std::string& error) {
    std::string msg;
    try {
      io::write_file_atomic(target, v2);
    } catch (const std::runtime_error& e) {
      msg = e.what();
    }
    std::printf("%s: %s\n", what.c_str(), msg.c_str());
    EXPECT_NE(msg.find(target.string()), std::string::npos) << what << ": " << msg;
    EXPECT_NE(msg.find(error), std::string::npos) << what << ": " << msg;
    EXPECT_EQ(io::read_file(target), v1) << what;
    for (const auto& n : entries(disk.path())) EXPECT_FALSE(io::is_atomic_write_temporary(n)) << what << ": " << n << " left";
  };

  // No space at all.
  ASSERT_EQ(fill_until_full(disk.path() / "filler"), ENOSPC);
  expect_refused("disk full", "No space left on device");
  EXPECT_NE(entries(disk.path()).count("filler"), 0u);

  // Space for about half of the new version: the write fails part way.
  const auto filler_size = fs::file_size(disk.path() / "filler");
  fs::resize_file(disk.path() / "filler", filler_size - 100'000);
  expect_refused("space for half", "No space left on device");

  // Space, but no inode for the temporary file.
  fs::remove(disk.path() / "filler");
  int files = 0;
  for (; files < 1000; ++files) {
    const int fd = ::open((disk.path() / ("f" + std::to_string(files))).c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) break;
    ::close(fd);
  }
  ASSERT_LT(files, 1000) << "the tmpfs has no inode limit";
  expect_refused("no inode left", "No space left on device");

  // Space again: the new version replaces the old one.
  for (int i = 0; i < files; ++i) fs::remove(disk.path() / ("f" + std::to_string(i)));
  io::write_file_atomic(target, v2);
  EXPECT_EQ(io::read_file(target), v2);
  EXPECT_EQ(entries(disk.path()), std::set<std::string>{"result.json"});
  disk.stop();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

// ---- Confinement ---------------------------------------------------------------------------------

namespace {

// A state directory and, beside it, files and a folder that must never change: whatever links are
// planted inside the state directory point there.
struct Planted {
  explicit Planted(const std::string& name) : root(fresh_dir(name)), state(root / "state"), outside(root / "outside") {
    fs::create_directories(state / "exports");
    fs::create_directories(outside);
    io::write_file_atomic(outside / "secret", "outside, never to be read or written\n");
    io::write_file_atomic(state / "result.json", "{\"the\": \"result\"}\n");
  }
  ~Planted() { fs::remove_all(root); }
  // Everything outside the state directory, with contents, and the result: compared before and after.
  [[nodiscard]] std::map<std::string, std::string> snapshot() const {
    std::map<std::string, std::string> m;
    for (const auto& e : fs::recursive_directory_iterator(outside)) {
      m[e.path().string()] = e.is_regular_file() ? io::read_file(e.path()) : std::string("<dir>");
    }
    m["result.json"] = io::read_file(state / "result.json");
    return m;
  }
  fs::path root, state, outside;
};

template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(Confinement, PlainNamesOnly) {
  for (const std::string& bad : std::vector<std::string>{"", ".", "..", "a/b", "/etc/passwd", "../result.json", std::string("a\0b", 3), std::string(256, 'x')}) {
    EXPECT_THROW(io::check_plain_name(bad), io::ConfinedPathError) << bad;
  }
  for (const std::string& good : std::vector<std::string>{"a", "result.json", ".hidden", "..x", std::string(255, 'x')}) EXPECT_NO_THROW(io::check_plain_name(good)) << good;
  Planted p("plain");
  const auto before = p.snapshot();
  const io::ConfinedDir state = io::ConfinedDir::open(p.state);
  EXPECT_THROW(state.write_file("../outside/secret", "x"), io::ConfinedPathError);
  EXPECT_THROW(state.write_file("exports/../../outside/secret", "x"), io::ConfinedPathError);
  EXPECT_THROW((void)state.subdir(".."), io::ConfinedPathError);
  EXPECT_THROW((void)state.read_file("../outside/secret", 1000), io::ConfinedPathError);
  EXPECT_EQ(p.snapshot(), before);
}

// A file name in exports/ planted as a link to the result and to a file outside: writing under
// that name is refused, the link is left, and neither target changes (a grab overlay once wrote
// through such a link). Reading through a link is refused too.
TEST(Confinement, AFileLinkIsNeverWrittenThroughNorRead) {
  Planted p("filelink");
  fs::create_symlink("../result.json", p.state / "exports" / "overlay.png");
  fs::create_symlink(p.outside / "secret", p.state / "exports" / "flange_T_camera.json");
  fs::create_symlink(p.outside / "secret", p.state / "history.json");
  const auto before = p.snapshot();
  const io::ConfinedDir state = io::ConfinedDir::open(p.state);
  const io::ConfinedDir exports = state.subdir("exports");
  for (const char* name : {"overlay.png", "flange_T_camera.json"}) {
    const std::string e = error_of([&] { exports.write_file(name, "written through the link"); });
    EXPECT_NE(e.find("it is a symbolic link, not a regular file (left as it is)"), std::string::npos) << e;
    EXPECT_NE(e.find((p.state / "exports" / name).string()), std::string::npos) << e;
    EXPECT_TRUE(fs::is_symlink(p.state / "exports" / name));
  }
  const std::string r = error_of([&] { (void)state.read_file("history.json", 1 << 20); });
  EXPECT_NE(r.find("is a symbolic link: it is not followed"), std::string::npos) << r;
  EXPECT_EQ(p.snapshot(), before);
  // Every temporary was removed: only the links are there.
  EXPECT_EQ(entries(p.state / "exports"), (std::set<std::string>{"flange_T_camera.json", "overlay.png"}));
}

// A directory link: exports/ itself, and a session folder, planted as links to a folder outside.
// Opening them is refused; a handle opened before the swap keeps writing into the directory it
// opened, never through the link put in its place.
TEST(Confinement, ADirectoryLinkIsNeverEntered) {
  Planted p("dirlink");
  const io::ConfinedDir state = io::ConfinedDir::open(p.state);
  const io::ConfinedDir exports = state.subdir("exports");
  fs::rename(p.state / "exports", p.state / "exports.moved");
  fs::create_symlink(p.outside, p.state / "exports");
  fs::create_directories(p.state / "sessions");
  fs::create_symlink(p.outside, p.state / "sessions" / "20240101T000000Z");
  const auto before = p.snapshot();
  std::string e = error_of([&] { (void)state.subdir("exports", true); });
  EXPECT_NE(e.find((p.state / "exports").string() + " is a symbolic link, not a directory: it is not followed"), std::string::npos) << e;
  e = error_of([&] { (void)state.subdir("sessions").subdir("20240101T000000Z", true).write_file("session.json", "x"); });
  EXPECT_NE(e.find("is a symbolic link, not a directory"), std::string::npos) << e;
  exports.write_file("a.json", "into the directory opened");
  EXPECT_EQ(io::read_file(p.state / "exports.moved" / "a.json"), "into the directory opened");
  EXPECT_EQ(p.snapshot(), before);
}

// remove_tree (a session that could not be recorded) removes a planted link, never what it points to.
TEST(Confinement, RemovingATreeRemovesLinksNotTheirTargets) {
  Planted p("removetree");
  fs::create_directories(p.state / "sessions" / "S" / "images");
  io::write_file_atomic(p.state / "sessions" / "S" / "images" / "000.png", "png");
  fs::create_symlink(p.outside, p.state / "sessions" / "S" / "images" / "dir-link");
  fs::create_symlink(p.outside / "secret", p.state / "sessions" / "S" / "file-link");
  const auto before = p.snapshot();
  io::ConfinedDir::open(p.state).subdir("sessions").remove_tree("S");
  EXPECT_FALSE(fs::exists(p.state / "sessions" / "S"));
  EXPECT_EQ(p.snapshot(), before);
}

// Special files: a FIFO named like the result is refused at once (a reader never hangs on it), and
// a file larger than the caller's bound is refused, not read into memory.
TEST(Confinement, SpecialAndOversizedFilesAreRefused) {
  Planted p("special");
  ASSERT_EQ(::mkfifo((p.state / "fifo.json").c_str(), 0600), 0);
  const io::ConfinedDir state = io::ConfinedDir::open(p.state);
  std::string e = error_of([&] { (void)state.read_file("fifo.json", 1000); });
  EXPECT_NE(e.find("fifo.json is a special file, not a regular file"), std::string::npos) << e;
  e = error_of([&] { state.write_file("fifo.json", "x"); });
  EXPECT_NE(e.find("it is a special file, not a regular file (left as it is)"), std::string::npos) << e;
  e = error_of([&] { (void)state.read_file("result.json", 4); });
  EXPECT_NE(e.find("result.json is too large (18 bytes; at most 4)"), std::string::npos) << e;
  EXPECT_FALSE(state.read_file("missing.json", 10).has_value());
  EXPECT_EQ(state.read_file("result.json", 100).value_or(""), "{\"the\": \"result\"}\n");
}

// Modes: files get exactly the mode asked for (the process umask aside), directories made with
// their mode, and set_mode tightens an existing one.
TEST(Confinement, ModesAreTheOnesAskedFor) {
  Planted p("modes");
  const mode_t old = ::umask(0);
  const io::ConfinedDir state = io::ConfinedDir::open(p.state);
  state.write_file("a.json", "a", 0640);
  const io::ConfinedDir sub = state.subdir("history", true, 0750);
  ::umask(old);
  struct stat st {};
  ASSERT_EQ(::stat((p.state / "a.json").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 07777, 0640u);
  EXPECT_EQ(sub.mode(), 0750u);
  ASSERT_EQ(::chmod((p.state / "exports").c_str(), 0777), 0);
  const io::ConfinedDir exports = state.subdir("exports");
  exports.set_mode(0750);
  EXPECT_EQ(exports.mode(), 0750u);
}
