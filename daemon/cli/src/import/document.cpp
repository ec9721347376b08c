#include "document.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <yaml-cpp/yaml.h>

#include <charconv>
#include <cmath>
#include <cstdio>

#include "handeye/io/files.hpp"
#include "handeye/io/session.hpp"

namespace handeye::cli::importer {

namespace {

constexpr int kMaxDepth = 64;
// YAML aliases share nodes that the tree copies: a file of nested aliases would expand without
// bound ("billion laughs"). 500 000 values (about 230 MB of tree at most) hold some 800 views of
// 100 labelled points; sample files are far smaller.
constexpr std::size_t kMaxNodes = 500'000;

std::string child_path(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}
std::string item_path(const std::string& parent, std::size_t i) { return parent + "[" + std::to_string(i) + "]"; }

void check_depth(int depth, const std::string& file, const std::string& path) {
  if (depth > kMaxDepth) {
    throw io::InputError(file, path, "nested deeper than " + std::to_string(kMaxDepth) + " levels");
  }
}

void count_node(std::size_t& nodes, const std::string& file, const std::string& path) {
  if (++nodes > kMaxNodes) throw io::InputError(file, path, "more than " + std::to_string(kMaxNodes) + " values (aliases expanding?)");
}

// ---- yaml-cpp ------------------------------------------------------------------------------
DocNode from_yaml(const YAML::Node& y, const std::string& path, const std::string& file, int depth, std::size_t& nodes) {
  check_depth(depth, file, path);
  count_node(nodes, file, path);
  DocNode n;
  n.path = path;
  n.file = file;
  if (!y.Mark().is_null()) n.line = y.Mark().line + 1;
  switch (y.Type()) {
    case YAML::NodeType::Scalar:
      n.kind = DocNode::Kind::kScalar;
      n.scalar = y.Scalar();
      break;
    case YAML::NodeType::Sequence:
      n.kind = DocNode::Kind::kSequence;
      for (std::size_t i = 0; i < y.size(); ++i) n.items.push_back(from_yaml(y[i], item_path(path, i), file, depth + 1, nodes));
      break;
    case YAML::NodeType::Map:
      n.kind = DocNode::Kind::kMap;
      for (const auto& kv : y) {
        const std::string key = kv.first.IsScalar() ? kv.first.Scalar() : std::string("?");
        n.members.emplace_back(key, from_yaml(kv.second, child_path(path, key), file, depth + 1, nodes));
      }
      break;
    default:
      n.kind = DocNode::Kind::kNull;
  }
  return n;
}

DocNode parse_yaml(const std::string& text, const std::string& file) {
  try {
    std::size_t nodes = 0;
    return from_yaml(YAML::Load(text), "", file, 0, nodes);
  } catch (const YAML::Exception& e) {
    const std::string where = e.mark.is_null() ? std::string() : "(line " + std::to_string(e.mark.line + 1) + ")";
    throw io::InputError(file, where, "not valid YAML: " + e.msg);
  }
}

// ---- nlohmann ------------------------------------------------------------------------------
DocNode from_json(const nlohmann::ordered_json& j, const std::string& path, const std::string& file, int depth) {
  check_depth(depth, file, path);
  DocNode n;
  n.path = path;
  n.file = file;
  if (j.is_object()) {
    n.kind = DocNode::Kind::kMap;
    for (const auto& [k, v] : j.items()) n.members.emplace_back(k, from_json(v, child_path(path, k), file, depth + 1));
  } else if (j.is_array()) {
    n.kind = DocNode::Kind::kSequence;
    for (std::size_t i = 0; i < j.size(); ++i) n.items.push_back(from_json(j[i], item_path(path, i), file, depth + 1));
  } else if (j.is_string()) {
    n.kind = DocNode::Kind::kScalar;
    n.scalar = j.get<std::string>();
  } else if (j.is_number() || j.is_boolean()) {
    n.kind = DocNode::Kind::kScalar;
    n.scalar = j.dump();
  }
  return n;
}

DocNode parse_json(const std::string& text, const std::string& file) {
  nlohmann::ordered_json j;
  try {
    // Depth is bounded while converting; the parser itself is iterative for nesting.
    j = nlohmann::ordered_json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw io::InputError(file, "", std::string("not valid JSON: ") + e.what());
  }
  return from_json(j, "", file, 0);
}

// ---- cv::FileStorage -----------------------------------------------------------------------
std::string format_real(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

DocNode from_storage(const cv::FileNode& f, const std::string& path, const std::string& file, int depth) {
  check_depth(depth, file, path);
  DocNode n;
  n.path = path;
  n.file = file;
  if (f.isMap()) {
    n.kind = DocNode::Kind::kMap;
    for (const std::string& key : f.keys()) {
      n.members.emplace_back(key, from_storage(f[key], child_path(path, key), file, depth + 1));
    }
  } else if (f.isSeq()) {
    n.kind = DocNode::Kind::kSequence;
    for (std::size_t i = 0; i < f.size(); ++i) {
      n.items.push_back(from_storage(f[static_cast<int>(i)], item_path(path, i), file, depth + 1));
    }
  } else if (f.isInt()) {
    n.kind = DocNode::Kind::kScalar;
    n.scalar = std::to_string(static_cast<int>(f));
  } else if (f.isReal()) {
    n.kind = DocNode::Kind::kScalar;
    n.scalar = format_real(f.real());
  } else if (f.isString()) {
    n.kind = DocNode::Kind::kScalar;
    n.scalar = f.string();
  }
  return n;
}

DocNode parse_storage(const std::string& text, const std::string& file) {
  try {
    cv::FileStorage fs(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
    if (!fs.isOpened()) throw io::InputError(file, "", "not a valid OpenCV FileStorage file");
    return from_storage(fs.root(), "", file, 0);
  } catch (const cv::Exception& e) {
    throw io::InputError(file, "", "not a valid OpenCV FileStorage file: " + e.msg);
  }
}

bool parse_double(std::string s, double& out) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.erase(s.begin());
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.pop_back();
  if (!s.empty() && s.front() == '+') s.erase(s.begin());
  if (s.empty()) return false;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), out);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

std::string describe(const DocNode& n) {
  switch (n.kind) {
    case DocNode::Kind::kNull: return "nothing";
    case DocNode::Kind::kScalar: return "\"" + n.scalar + "\"";
    case DocNode::Kind::kSequence: return "a list of " + std::to_string(n.items.size());
    case DocNode::Kind::kMap: return "a map";
  }
  return "?";
}

// {rows, cols, data} (OpenCV's opencv-matrix, ViSP's vpArray2D YAML).
const DocNode* matrix_data(const DocNode& n, int& rows, int& cols) {
  if (!n.is_map()) return nullptr;
  const DocNode* r = n.find("rows");
  const DocNode* c = n.find("cols");
  const DocNode* d = n.find("data");
  if (!r || !c || !d) return nullptr;
  rows = r->integer(1, 1000000);
  cols = c->integer(1, 1000000);
  return d;
}

}  // namespace

const DocNode* DocNode::find(const std::string& key) const {
  if (!is_map()) return nullptr;
  for (const auto& [k, v] : members) {
    if (k == key) return &v;
  }
  return nullptr;
}

const DocNode* DocNode::find_any(const std::vector<std::string>& keys) const {
  for (const auto& k : keys) {
    if (const DocNode* n = find(k)) return n;
  }
  return nullptr;
}

const DocNode& DocNode::at(const std::string& key) const {
  if (!is_map()) fail("expected a map holding \"" + key + "\", got " + describe(*this));
  if (const DocNode* n = find(key)) return *n;
  throw io::InputError(file, child_path(path, key) + (line > 0 ? " (in the map at line " + std::to_string(line) + ")" : ""),
                       "missing (required)");
}

const std::vector<DocNode>& DocNode::sequence() const {
  if (!is_sequence()) fail("expected a list, got " + describe(*this));
  return items;
}

double DocNode::number() const {
  double v = 0.0;
  if (!is_scalar() || !parse_double(scalar, v)) fail("expected a number, got " + describe(*this));
  if (!std::isfinite(v)) fail("expected a finite number, got " + describe(*this));
  return v;
}

int DocNode::integer(int min_value, int max_value) const {
  const double v = number();
  if (v != std::floor(v) || v < min_value || v > max_value) {
    fail("expected an integer from " + std::to_string(min_value) + " to " + std::to_string(max_value) + ", got " + scalar);
  }
  return static_cast<int>(v);
}

std::string DocNode::text() const {
  if (!is_scalar()) fail("expected a string, got " + describe(*this));
  return scalar;
}

std::vector<double> DocNode::numbers() const {
  int rows = 0, cols = 0;
  if (const DocNode* d = matrix_data(*this, rows, cols)) {
    std::vector<double> v = d->numbers();
    if (v.size() != static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols) &&
        v.size() % (static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols)) != 0) {
      d->fail("holds " + std::to_string(v.size()) + " numbers, rows x cols is " + std::to_string(rows * cols));
    }
    return v;
  }
  if (is_scalar()) return {number()};
  if (!is_sequence()) fail("expected numbers, got " + describe(*this));
  std::vector<double> out;
  for (const DocNode& item : items) {
    const std::vector<double> v = item.numbers();
    out.insert(out.end(), v.begin(), v.end());
  }
  return out;
}

std::optional<std::pair<int, int>> DocNode::matrix_shape() const {
  int rows = 0, cols = 0;
  if (matrix_data(*this, rows, cols)) return std::make_pair(rows, cols);
  if (!is_sequence() || items.empty()) return std::nullopt;
  std::size_t width = 0;
  for (const DocNode& row : items) {
    if (!row.is_sequence()) return std::nullopt;
    for (const DocNode& x : row.items) {
      if (!x.is_scalar()) return std::nullopt;
    }
    if (width == 0) width = row.items.size();
    if (row.items.size() != width || width == 0) return std::nullopt;
  }
  return std::make_pair(static_cast<int>(items.size()), static_cast<int>(width));
}

std::string DocNode::where() const {
  std::string w = path;
  if (line > 0) w += (w.empty() ? "" : " ") + std::string("(line ") + std::to_string(line) + ")";
  return w;
}

void DocNode::fail(const std::string& problem) const { throw io::InputError(file, where(), problem); }

DocumentSyntax sniff_syntax(const std::string& text) {
  std::size_t i = 0;
  if (text.compare(0, 3, "\xEF\xBB\xBF") == 0) i = 3;  // UTF-8 byte order mark
  while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
  if (text.compare(i, 6, "%YAML:") == 0) return DocumentSyntax::kOpenCvStorage;
  if (text.compare(i, 5, "<?xml") == 0 || text.find("<opencv_storage>") != std::string::npos) {
    return DocumentSyntax::kOpenCvStorage;
  }
  if (i < text.size() && (text[i] == '{' || text[i] == '[')) return DocumentSyntax::kJson;
  return DocumentSyntax::kYaml;
}

DocNode parse_document(const std::string& text, const std::filesystem::path& file) {
  const std::string name = file.string();
  switch (sniff_syntax(text)) {
    case DocumentSyntax::kOpenCvStorage: return parse_storage(text, name);
    case DocumentSyntax::kJson: return parse_json(text, name);
    case DocumentSyntax::kYaml: return parse_yaml(text, name);
  }
  return {};
}

DocNode load_document(const std::filesystem::path& file) {
  std::string text;
  try {
    text = io::read_file(file);
  } catch (const std::exception& e) {
    throw UnreadableInput(e.what());
  }
  return parse_document(text, file);
}

}  // namespace handeye::cli::importer
