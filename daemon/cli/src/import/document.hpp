// A parsed sample file of another tool (YAML, OpenCV FileStorage YAML/XML or JSON) as one tree of
// maps, sequences and scalars, each node knowing its key path and, where the parser gives it, its
// line: the readers of `handeyectl import` look keys up here and every error names the file, the
// key and the line. The parsers (yaml-cpp, cv::FileStorage, nlohmann) stay inside document.cpp.
//
// Contract: load_document() never returns a partial tree; it throws io::InputError naming the
// file (and the line, where the parser reports one) when the file cannot be read or parsed.
// Accessors throw io::InputError naming the file, the node's path and its line.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "handeye/io/session.hpp"

namespace handeye::cli::importer {

/// A file that cannot be read at all (missing, no permission), as opposed to one that is malformed
/// (io::InputError). what() names the file and the system error.
class UnreadableInput : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class DocNode {
 public:
  enum class Kind { kNull, kScalar, kSequence, kMap };

  Kind kind = Kind::kNull;
  std::string scalar;  ///< the text as written (kScalar)
  std::vector<DocNode> items;                            ///< kSequence
  std::vector<std::pair<std::string, DocNode>> members;  ///< kMap, in file order
  std::string path;  ///< e.g. "samples[3].robot.rotation.w"; empty for the root
  int line = 0;      ///< 1-based; 0 when the parser does not say
  std::string file;

  [[nodiscard]] bool is_map() const { return kind == Kind::kMap; }
  [[nodiscard]] bool is_sequence() const { return kind == Kind::kSequence; }
  [[nodiscard]] bool is_scalar() const { return kind == Kind::kScalar; }

  /// The member `key` of a map, or nullptr (also when this is not a map).
  [[nodiscard]] const DocNode* find(const std::string& key) const;
  /// The first of `keys` present, or nullptr.
  [[nodiscard]] const DocNode* find_any(const std::vector<std::string>& keys) const;
  /// The member `key`; throws naming the path when absent or when this is not a map.
  [[nodiscard]] const DocNode& at(const std::string& key) const;
  /// The sequence's items; throws unless this is a sequence.
  [[nodiscard]] const std::vector<DocNode>& sequence() const;

  /// A finite number; throws naming the path otherwise.
  [[nodiscard]] double number() const;
  /// An integer in [min_value, max_value]; throws naming the path otherwise.
  [[nodiscard]] int integer(int min_value, int max_value) const;
  /// A string scalar.
  [[nodiscard]] std::string text() const;
  /// Every number below this node, depth first (a number, a nested list of numbers, or an OpenCV
  /// matrix {rows, cols, dt, data}); throws naming the first node that is not a number.
  [[nodiscard]] std::vector<double> numbers() const;
  /// Rows x cols when this node is a nested list of equal-length lists of numbers or an OpenCV /
  /// ViSP matrix {rows, cols, data}; nullopt for a flat list or a scalar.
  [[nodiscard]] std::optional<std::pair<int, int>> matrix_shape() const;

  /// "FILE: PATH (line N): problem" as io::InputError.
  [[noreturn]] void fail(const std::string& problem) const;
  /// The path with the line, as error messages show it.
  [[nodiscard]] std::string where() const;
};

/// What a file's text is parsed as.
enum class DocumentSyntax { kYaml, kOpenCvStorage, kJson };

/// Chooses the parser from the text: "%YAML:1.0" or "<opencv_storage>" -> cv::FileStorage; '{' or
/// '[' first -> JSON; anything else -> YAML.
DocumentSyntax sniff_syntax(const std::string& text);

/// Reads and parses a whole file. Throws io::InputError (file, line) on failure.
DocNode load_document(const std::filesystem::path& file);
/// Parses text already read; `file` is used in messages.
DocNode parse_document(const std::string& text, const std::filesystem::path& file);

}  // namespace handeye::cli::importer
