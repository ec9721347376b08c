// libFuzzer target: handeyed's control-request handling (Service::handle, what the server calls
// for every line a client sends) on arbitrary bytes, with a robot and a camera that never block.
//
// The first byte picks the peer: root on the Unix socket, an unprivileged Unix peer, or a TCP peer
// that has not authenticated yet (the token is "fuzz-token-0123456789"). The rest is split into
// lines as the server splits a stream (at most 8, '\r' stripped, empty lines skipped) and handed
// over one by one to one connection's state; a Next::kClose ends the connection as the server
// would, and the client's close is then handed over (Service::client_closed). Oracles: handle()
// never throws, every line sent back is a JSON object, and each request gets exactly one final
// line (a watch too: its stream ends when the client closes) once the service has finished.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "fake_cell.hpp"
#include "handeye/service/service.hpp"

namespace {

std::filesystem::path g_dir;

void remove_state() {
  std::error_code ec;
  std::filesystem::remove_all(g_dir, ec);
}

[[noreturn]] void fail(const char* what, const std::string& line) {
  std::fprintf(stderr, "fuzz_request: %s: %s\n", what, line.c_str());
  std::abort();
}

struct Answers {
  std::mutex mutex;
  std::vector<std::pair<std::string, bool>> lines;
};

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  spdlog::set_level(spdlog::level::off);
  g_dir = std::filesystem::temp_directory_path() / ("handeye_fuzz_request_" + std::to_string(::getpid()));
  std::atexit(remove_state);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using handeye::service::Peer;
  if (size == 0) return 0;
  Peer peer;
  peer.connection = 1;
  switch (data[0] % 3) {
    case 0:
      peer.uid = 0;
      peer.gid = 0;
      peer.may_move = true;
      break;
    case 1:
      peer.uid = 65534;
      peer.gid = 65534;
      break;
    default:
      peer.transport = Peer::Transport::kTcp;
      peer.address = "127.0.0.1:40000";
  }
  std::vector<std::string> requests;
  std::string cur;
  for (std::size_t i = 1; i < size && requests.size() < 8; ++i) {
    const char c = static_cast<char>(data[i]);
    if (c != '\n') {
      cur += c;
      continue;
    }
    while (!cur.empty() && cur.back() == '\r') cur.pop_back();
    if (!cur.empty()) requests.push_back(cur);
    cur.clear();
  }
  while (!cur.empty() && cur.back() == '\r') cur.pop_back();
  if (!cur.empty() && requests.size() < 8) requests.push_back(cur);

  std::vector<Answers> answers(requests.size());
  {
    handeye::service::Service service(handeye::fake::config(g_dir, "fuzz-token-0123456789"), std::make_unique<handeye::fake::Robot>(),
                                      std::make_unique<handeye::fake::Camera>(64, 48), handeye::fake::no_mask_detector());
    for (std::size_t i = 0; i < requests.size(); ++i) {
      Answers* a = &answers[i];
      handeye::service::Next next = handeye::service::Next::kRead;
      try {
        next = service.handle(requests[i], peer, [a](const std::string& line, bool last) {
          std::lock_guard<std::mutex> lock(a->mutex);
          a->lines.emplace_back(line, last);
        });
      } catch (...) {
        fail("handle() threw", requests[i]);
      }
      if (next == handeye::service::Next::kClose) {
        requests.resize(i + 1);
        break;
      }
    }
    service.client_closed(peer);
    service.shutdown();  // every queued request has run or was answered
  }
  for (std::size_t i = 0; i < requests.size(); ++i) {
    int finals = 0;
    for (const auto& [line, last] : answers[i].lines) {
      const auto j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_object()) fail("an answer is not a JSON object", line);
      if (last) {
        ++finals;
        if (!j.contains("ok")) fail("a final line without \"ok\"", line);
      }
    }
    if (finals != 1) fail(("request answered with " + std::to_string(finals) + " final lines").c_str(), requests[i]);
  }
  return 0;
}
