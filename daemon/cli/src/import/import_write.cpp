// Writing an imported session: the images into a new directory complete before the session names
// it, then session.json atomically; on failure nothing in DIR is left changed (import_steps.hpp).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <set>

#include "handeye/io/files.hpp"
#include "import_steps.hpp"

namespace handeye::cli::importer {

namespace {

namespace fs = std::filesystem;

// A new images-STAMP directory: filled under a hidden name, renamed when complete; removed again
// unless kept.
class ImageStage {
 public:
  explicit ImageStage(const fs::path& dir) : dir_(dir) {
    const std::string stamp = io::utc_now("%Y%m%dT%H%M%SZ");
    for (int i = 1;; ++i) {
      final_ = dir / ("images-" + stamp + (i > 1 ? "-" + std::to_string(i) : ""));
      staging_ = dir / ("." + final_.filename().string() + ".tmp");
      std::error_code ec;
      if (!fs::exists(final_, ec) && !fs::exists(staging_, ec)) break;
      if (i > 1000) throw std::runtime_error(dir.string() + ": no free images-" + stamp + " name");
    }
    fs::create_directory(staging_);
  }
  ImageStage(const ImageStage&) = delete;
  ImageStage& operator=(const ImageStage&) = delete;
  ~ImageStage() {
    std::error_code ec;
    fs::remove_all(staging_, ec);
    if (!keep_) fs::remove_all(final_, ec);
  }

  // Copies one image (through write_file_atomic: flushed); returns where the session will find it.
  fs::path add(const fs::path& source) {
    std::string name = source.filename().string();
    for (int i = 2; used_.count(name); ++i) name = source.stem().string() + "-" + std::to_string(i) + source.extension().string();
    used_.insert(name);
    io::write_file_atomic(staging_ / name, io::read_file(source));
    return final_ / name;
  }
  void publish() { fs::rename(staging_, final_); }
  void keep() { keep_ = true; }
  [[nodiscard]] const fs::path& final_dir() const { return final_; }

 private:
  fs::path dir_, final_, staging_;
  std::set<std::string> used_;
  bool keep_ = false;
};

// The images-* directories the session now in DIR uses (removed once the new one is in place).
std::set<fs::path> previous_image_dirs(const fs::path& dir) {
  std::set<fs::path> out;
  try {
    const io::Session old = io::load_session(dir / "session.json");
    for (const auto& v : old.views) {
      if (!v.image) continue;
      const fs::path parent = v.image->parent_path();
      if (parent.parent_path() == dir && parent.filename().string().rfind("images-", 0) == 0) out.insert(parent);
    }
  } catch (const std::exception&) {
    // no previous session, or one we cannot read: leave everything alone
  }
  return out;
}

std::string with_comments(const io::Session& s, const std::vector<std::string>& view_comments, const std::string& comment) {
  nlohmann::ordered_json j = nlohmann::ordered_json::parse(io::session_to_json(s));
  nlohmann::ordered_json out;
  out["format"] = j["format"];
  out["comment"] = comment;
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it.key() != "format") out[it.key()] = it.value();
  }
  for (std::size_t k = 0; k < view_comments.size() && k < out["views"].size(); ++k) {
    if (!view_comments[k].empty()) out["views"][k]["comment"] = view_comments[k];
  }
  return out.dump(1) + "\n";
}

}  // namespace

fs::path write_session(const ImportArgs& args, io::Session s, const std::vector<std::string>& view_comments,
                       const std::string& comment, bool& images_copied) {
  const fs::path dir = args.directory;
  std::error_code ec;
  const bool created = !fs::exists(dir, ec);
  if (created) fs::create_directories(dir);
  s.file = dir / "session.json";
  images_copied = false;
  try {
    const std::set<fs::path> old_dirs = previous_image_dirs(dir);
    std::optional<ImageStage> stage;
    if (args.copy_images && std::any_of(s.views.begin(), s.views.end(), [](const auto& v) { return v.image.has_value(); })) {
      stage.emplace(dir);
      for (auto& v : s.views) {
        if (v.image) v.image = stage->add(*v.image);
      }
    }
    const std::string text = with_comments(s, view_comments, comment);
    (void)io::parse_session(text, s.file);  // what we write must read back
    if (stage) stage->publish();
    io::write_file_atomic(s.file, text);
    if (stage) {
      stage->keep();
      images_copied = true;
      for (const fs::path& old : old_dirs) {
        if (old != stage->final_dir()) fs::remove_all(old, ec);
      }
    }
  } catch (...) {
    if (created) fs::remove_all(dir, ec);
    throw;
  }
  return s.file;
}

}  // namespace handeye::cli::importer
