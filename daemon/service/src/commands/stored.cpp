// result, export and history: the stored result in a format (io/export.hpp), written under
// exports/ within the quotas (storage.export_*), and the list of stored results.
#include <nlohmann/json.hpp>

#include <map>
#include <set>

#include "../service_parts.hpp"
#include "handeye/io/export.hpp"
#include "handeye/service/service.hpp"

namespace handeye::service {

using json = nlohmann::ordered_json;
using wire::encode;
using wire::error_line;

void Service::cmd_stored(Call& call) {
  const std::string& cmd = call.cmd;
  const std::string format = call.req.value("format", std::string("json"));
  io::ExportFormat f;
  try {
    f = io::parse_export_format(format);
  } catch (const std::exception& e) {
    return call.respond(error_line(wire::ErrorKind::kBadRequest, cmd + ": " + e.what()), true);
  }
  const std::string where = (dirs_->root.path() / "result.json").string();
  std::string out;
  core::Setup setup = core::Setup::kEyeInHand;  // names the export's default file
  try {
    const auto stored = dirs_->root.read_file("result.json", wire::kMaxStoredResultBytes);
    if (!stored) return call.respond(error_line(wire::ErrorKind::kNotFound, "no calibration result stored yet"), true);
    [[maybe_unused]] const json parsed = json::parse(*stored);  // a file that is not JSON, or not UTF-8, is refused here
    out = io::export_result(*stored, where, f, config_.export_frames);
    setup = io::parse_result(*stored, where).setup;
  } catch (const std::exception& e) {
    peer_log_.log(LogLimiter::Level::kWarn, source_of(call.peer), where + " is unreadable: " + e.what());  // any peer may ask, often
    return call.respond(error_line(wire::ErrorKind::kStorageFailed, cmd + ": " + where + " is unreadable: " + e.what()), true);
  }
  json j{{"ok", true}, {"format", format}, {"text", out}};
  if (cmd == "export") {
    const std::string name = call.req.value("name", io::default_export_name(f, setup));
    if (!wire::safe_name(name)) {
      return call.respond(error_line(wire::ErrorKind::kBadRequest, "export: name \"" + name + "\" must be a plain file name (it is written under the state directory's exports/)"), true);
    }
    try {
      write_export(source_of(call.peer), name, out);
    } catch (const std::exception& e) {
      return call.respond(error_line(wire::ErrorKind::kStorageFailed, std::string("export: ") + e.what()), true);
    }
    j["path"] = (dirs_->exports.path() / name).string();
  }
  call.respond(encode(j), true);
}

void Service::cmd_history(Call& call) {
  json list = json::array();
  try {
    for (const auto& n : dirs_->history.list()) {
      // Results only: not a write in progress (.NAME.tmp.XXXXXX), not a result's report (STAMP.html).
      if (!n.empty() && n[0] != '.' && std::filesystem::path(n).extension() == ".json") list.push_back(n);
    }
  } catch (const std::exception& e) {
    return call.respond(error_line(wire::ErrorKind::kStorageFailed, std::string("history: ") + e.what()), true);
  }
  call.respond(encode(json{{"ok", true}, {"history", list}}), true);
}

void Service::write_export(const std::string& source, const std::string& name, const std::string& data) {
  const ExportLimits& lim = config_.exports;
  std::lock_guard<std::mutex> lock(exports_->mutex);
  std::set<std::string>& mine = exports_->by_source[source];
  std::int64_t my_files = 0, my_bytes = 0, all_bytes = 0;
  for (auto it = mine.begin(); it != mine.end();) {  // what the operator removed no longer counts
    if (dirs_->exports.kind(*it) != io::ConfinedDir::Kind::kFile) {
      it = mine.erase(it);
      continue;
    }
    if (*it != name) {
      ++my_files;
      my_bytes += static_cast<std::int64_t>(dirs_->exports.file_size(*it));
    }
    ++it;
  }
  for (const auto& n : dirs_->exports.list()) {
    if (n != name) all_bytes += static_cast<std::int64_t>(dirs_->exports.file_size(n));
  }
  const auto size = static_cast<std::int64_t>(data.size());
  const std::string who = "the exports of " + source;
  if (my_files + 1 > lim.max_files_per_peer) {
    throw std::runtime_error(who + " would pass storage.export_max_files_per_peer = " + std::to_string(lim.max_files_per_peer) +
                             " (it wrote " + std::to_string(my_files) + " files still in exports/): remove some, or reuse a name");
  }
  if (my_bytes + size > lim.max_bytes_per_peer) {
    throw std::runtime_error(who + " would pass storage.export_max_bytes_per_peer = " + std::to_string(lim.max_bytes_per_peer) + " (its files hold " +
                             std::to_string(my_bytes) + " bytes, this one " + std::to_string(size) + ")");
  }
  if (all_bytes + size > lim.max_bytes) {
    throw std::runtime_error("exports/ would pass storage.exports_max_bytes = " + std::to_string(lim.max_bytes) + " (it holds " +
                             std::to_string(all_bytes) + " bytes, this file " + std::to_string(size) + ")");
  }
  dirs_->exports.write_file(name, data);
  for (auto& [other, names] : exports_->by_source) {
    if (other != source) names.erase(name);  // replaced: it counts for its new writer
  }
  mine.insert(name);
}

}  // namespace handeye::service
