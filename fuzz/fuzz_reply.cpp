// libFuzzer target: the reply and export paths of handeyed's service. The stored result file
// (state/result.json) holds arbitrary bytes, links are planted in exports/ (a file link to a file
// outside the state directory, a directory link to a folder outside), and control requests ask
// for the result in every format, export it, list the history, the status, and grab overlays,
// under names the fuzzer picks.
//
// Input: byte 0 picks the peer (root or an unprivileged Unix peer); bytes 1-2 (little endian) are
// the length N of the result file's contents, which follow; the rest is up to 8 request lines
// (none: a default set of result, export, history, status and grab requests).
// Oracles: handle() never throws; every line sent back is a JSON object; each request gets exactly
// one final line; nothing outside exports/ is created or changed, nothing outside the state
// directory is touched, result.json is never written, and every planted link is left as it was.
#include <sys/stat.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "fake_cell.hpp"
#include "handeye/service/service.hpp"

namespace fs = std::filesystem;

namespace {

fs::path g_dir;

void remove_state() {
  std::error_code ec;
  fs::remove_all(g_dir, ec);
}

[[noreturn]] void fail(const std::string& what, const std::string& detail) {
  std::fprintf(stderr, "fuzz_reply: %s: %s\n", what.c_str(), detail.c_str());
  std::abort();
}

struct Answers {
  std::mutex mutex;
  std::vector<std::pair<std::string, bool>> lines;
};

// Every entry under `root` (links not followed) with what it is: a file's contents, a link's
// target, "<dir>".
std::map<std::string, std::string> tree(const fs::path& root) {
  std::map<std::string, std::string> m;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    const fs::path p = it->path();
    const auto st = fs::symlink_status(p, ec);
    if (fs::is_symlink(st)) {
      m[p.string()] = "-> " + fs::read_symlink(p, ec).string();
    } else if (fs::is_directory(st)) {
      m[p.string()] = "<dir>";
    } else {
      std::ifstream f(p, std::ios::binary);
      m[p.string()] = std::string(std::istreambuf_iterator<char>(f), {});
    }
  }
  return m;
}

const std::vector<std::string> kDefaultRequests = {
    R"({"cmd": "result"})",
    R"({"cmd": "result", "format": "ros"})",
    R"({"cmd": "result", "format": "urdf"})",
    R"({"cmd": "export", "format": "opencv", "name": "link.json"})",
    R"({"cmd": "export", "format": "json"})",
    R"({"cmd": "history"})",
    R"({"cmd": "status"})",
    R"({"cmd": "grab", "overlay": "dir"})",
};

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  spdlog::set_level(spdlog::level::off);
  g_dir = fs::temp_directory_path() / ("handeye_fuzz_reply_" + std::to_string(::getpid()));
  std::atexit(remove_state);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using handeye::service::Peer;
  if (size < 3) return 0;
  Peer peer;
  peer.connection = 1;
  peer.uid = data[0] % 2 == 0 ? 0 : 65534;
  peer.gid = peer.uid;
  peer.may_move = peer.uid == 0;
  const std::size_t n = std::min<std::size_t>(size - 3, data[1] | (static_cast<std::size_t>(data[2]) << 8));
  const std::string result(reinterpret_cast<const char*>(data) + 3, n);
  std::vector<std::string> requests;
  std::string cur;
  for (std::size_t i = 3 + n; i < size && requests.size() < 8; ++i) {
    const char c = static_cast<char>(data[i]);
    if (c != '\n') {
      cur += c;
    } else {
      if (!cur.empty()) requests.push_back(cur);
      cur.clear();
    }
  }
  if (!cur.empty() && requests.size() < 8) requests.push_back(cur);
  if (requests.empty()) requests = kDefaultRequests;

  // The state directory, the planted links, and what lies outside.
  remove_state();
  const fs::path state = g_dir / "state", outside = g_dir / "outside";
  fs::create_directories(state / "exports");
  fs::create_directories(state / "history");
  fs::create_directories(state / "sessions");
  fs::create_directories(outside);
  { std::ofstream(outside / "secret", std::ios::binary) << "outside"; }
  { std::ofstream(state / "result.json", std::ios::binary) << result; }
  { std::ofstream(state / "history" / "20240101T000000Z.json", std::ios::binary) << result; }
  fs::create_symlink(outside / "secret", state / "exports" / "link.json");
  fs::create_symlink(outside, state / "exports" / "dir");
  const auto outside_before = tree(outside);
  const auto state_before = tree(state);

  std::vector<Answers> answers(requests.size());
  {
    handeye::service::Service service(handeye::fake::config(state, "fuzz-token-0123456789"), std::make_unique<handeye::fake::Robot>(),
                                      std::make_unique<handeye::fake::Camera>(64, 48), handeye::fake::no_mask_detector());
    for (std::size_t i = 0; i < requests.size(); ++i) {
      Answers* a = &answers[i];
      try {
        (void)service.handle(requests[i], peer, [a](const std::string& line, bool last) {
          std::lock_guard<std::mutex> lock(a->mutex);
          a->lines.emplace_back(line, last);
        });
      } catch (...) {
        fail("handle() threw", requests[i]);
      }
    }
    service.client_closed(peer);
    service.shutdown();
  }
  for (std::size_t i = 0; i < requests.size(); ++i) {
    int finals = 0;
    for (const auto& [line, last] : answers[i].lines) {
      if (!nlohmann::json::parse(line, nullptr, false).is_object()) fail("an answer is not a JSON object", line);
      finals += last ? 1 : 0;
    }
    if (finals != 1) fail("request answered with " + std::to_string(finals) + " final lines", requests[i]);
  }
  if (tree(outside) != outside_before) fail("something outside the state directory changed", requests.front());
  const auto state_after = tree(state);
  for (const auto& [path, what] : state_before) {
    const auto it = state_after.find(path);
    if (it == state_after.end() || it->second != what) fail("an entry that was there changed or went", path);
  }
  for (const auto& [path, what] : state_after) {
    if (state_before.count(path)) continue;
    const fs::path p = path;
    if (p.parent_path() != state / "exports" || what == "<dir>" || what.rfind("-> ", 0) == 0) fail("written outside exports/", path);
  }
  return 0;
}
